"""A second test-only renderer, written apart from render.py and the detector.

Where render.py varies the photometric law and blurs with a Gaussian, this one keeps
one law (Lommel-Seeliger, I = 2 mu0 / (mu0 + mu)) and varies what the optics and the
camera do to it:

* texture: about 60 small craters (caps of 1-7 deg, albedo x 0.5-1.3) over four large
  maria (0.45-0.6), so the disc is mottled at every scale, not only in large patches;
* point spread functions that are *not* Gaussian: a defocus disc (uniform, radius in
  px), a Moffat profile (beta 3: seeing, with wide wings) and a straight motion smear
  (length in px, any direction: the platform moving during the exposure);
* vignetting (brightness falling towards the corners) and JPEG compression.

Every PSF is symmetric about its centre, so the true centre of the Moon's light is the
geometric centre ``(u, v)`` of the disc (convention of skyhold.camera_model: centre of
the top-left pixel at (0, 0), u right, v down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
Psf = Literal["defocus", "moffat", "motion"]

SUPERSAMPLE = 4


@dataclass(frozen=True)
class Cap:
    """An albedo cap on the sphere: centre (unit vector, z towards the observer),
    angular radius (rad) and the factor it multiplies the albedo by."""

    centre: tuple[float, float, float]
    radius: float
    factor: float


@dataclass(frozen=True)
class OpticsScene:
    """One frame: geometry (px, rad), PSF and its size (px), camera effects."""

    width: int
    height: int
    u: float
    v: float
    radius: float
    phase: float = 0.0
    limb_angle: float = 0.0
    psf: Psf = "defocus"
    psf_size: float = 1.5  # defocus radius, Moffat alpha, motion length (px)
    psf_angle: float = 0.0  # direction of the motion smear (rad)
    maria: tuple[Cap, ...] = ()
    craters: tuple[Cap, ...] = ()
    moon_dn: float = 190.0
    sky_dn: float = 10.0
    vignette: float = 0.3  # fractional fall of brightness at the frame's corners
    jpeg_quality: int | None = None
    electrons_per_dn: float = 15.0
    read_noise_dn: float = 2.0


def random_caps(
    rng: np.random.Generator, n: int, radius: tuple[float, float], factor: tuple[float, float]
) -> tuple[Cap, ...]:
    """``n`` caps centred uniformly on the visible hemisphere."""
    out = []
    for _ in range(n):
        z = rng.uniform(0.0, 1.0)
        phi = rng.uniform(0.0, 2.0 * math.pi)
        s = math.sqrt(1.0 - z * z)
        out.append(
            Cap(
                (s * math.cos(phi), s * math.sin(phi), z),
                rng.uniform(*radius),
                rng.uniform(*factor),
            )
        )
    return tuple(out)


def textured(rng: np.random.Generator) -> tuple[tuple[Cap, ...], tuple[Cap, ...]]:
    """Four maria (0.25-0.5 rad, 0.45-0.6) and 60 craters (0.02-0.12 rad, x 0.5-1.3)."""
    return random_caps(rng, 4, (0.25, 0.5), (0.45, 0.6)), random_caps(
        rng, 60, (0.02, 0.12), (0.5, 1.3)
    )


def psf_kernel(scene: OpticsScene) -> F64:
    """The normalised, centre-symmetric kernel (odd size, centre at its middle)."""
    size = scene.psf_size
    if scene.psf == "defocus":
        half = math.ceil(size) + 1
        k = np.arange(-half, half + 1, dtype=np.float64)
        sub = (np.arange(8) + 0.5) / 8.0 - 0.5  # 8 x 8 samples a pixel: area coverage
        xs = (k[:, None] + sub[None, :]).ravel()
        inside = (xs[None, :] ** 2 + xs[:, None] ** 2) <= size * size
        kern = inside.reshape(k.size, 8, k.size, 8).mean(axis=(1, 3)).astype(np.float64)
    elif scene.psf == "moffat":
        half = math.ceil(6.0 * size)
        k = np.arange(-half, half + 1, dtype=np.float64)
        kern = (1.0 + (k[None, :] ** 2 + k[:, None] ** 2) / size**2) ** -3.0
    else:
        half = math.ceil(size / 2.0) + 3
        kern = np.zeros((2 * half + 1, 2 * half + 1))
        ca, sa = math.cos(scene.psf_angle), math.sin(scene.psf_angle)
        for t in np.linspace(-size / 2.0, size / 2.0, 201):  # symmetric in t
            kern[half + int(np.rint(t * sa)), half + int(np.rint(t * ca))] += 1.0
        kern = cv2.GaussianBlur(kern, (0, 0), 0.5)  # the lens under the smear
    return np.asarray(kern / kern.sum(), dtype=np.float64)


def _albedo(x: F64, y: F64, z: F64, caps: tuple[Cap, ...], multiply: bool) -> F64:
    a = np.ones_like(x)
    for c in caps:
        d = np.arccos(np.clip(x * c.centre[0] + y * c.centre[1] + z * c.centre[2], -1.0, 1.0))
        inside = d < c.radius
        a = (
            a * np.where(inside, c.factor, 1.0)
            if multiply
            else np.minimum(a, np.where(inside, c.factor, 1.0))
        )
    return a


def optics_signal(scene: OpticsScene) -> F64:
    """The noise-free frame (DN, float): textured Lommel-Seeliger Moon through the PSF,
    over the sky, vignetted; what :func:`render_optics` adds its noise to."""
    kern = psf_kernel(scene)
    margin = kern.shape[0] // 2 + 3
    x0 = math.floor(scene.u - scene.radius) - margin
    y0 = math.floor(scene.v - scene.radius) - margin
    n = math.ceil(2.0 * scene.radius) + 2 * margin + 2
    s = SUPERSAMPLE
    sub = (np.arange(n * s) + 0.5) / s - 0.5
    gx = (x0 + sub[None, :] - scene.u) / scene.radius
    gy = (y0 + sub[:, None] - scene.v) / scene.radius
    rho2 = gx * gx + gy * gy
    gz = np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
    a, t = scene.phase, scene.limb_angle
    mu0 = gx * math.sin(a) * math.cos(t) + gy * math.sin(a) * math.sin(t) + gz * math.cos(a)
    lit = (rho2 < 1.0) & (mu0 > 0.0)
    law = np.where(lit, 2.0 * mu0 / np.maximum(mu0 + gz, 1e-9), 0.0)
    alb = _albedo(gx, gy, gz, scene.maria, False) * _albedo(gx, gy, gz, scene.craters, True)
    fine = scene.moon_dn * law * alb / 2.0  # 2 mu0/(mu0+mu) is 1 at full phase's centre
    patch = fine.reshape(n, s, n, s).mean(axis=(1, 3))
    patch = cv2.filter2D(patch, -1, kern, borderType=cv2.BORDER_CONSTANT)
    h, w = scene.height, scene.width
    img = np.full((h, w), scene.sky_dn, dtype=np.float64)
    xa, ya = max(0, x0), max(0, y0)
    xb, yb = min(w, x0 + n), min(h, y0 + n)
    img[ya:yb, xa:xb] += patch[ya - y0 : yb - y0, xa - x0 : xb - x0]
    if scene.vignette:
        xs = (np.arange(w) - (w - 1) / 2.0) / (w / 2.0)
        ys = (np.arange(h) - (h - 1) / 2.0) / (h / 2.0)
        img *= 1.0 - scene.vignette * (xs[None, :] ** 2 + ys[:, None] ** 2) / 2.0
    return img


def render_optics(scene: OpticsScene, rng: np.random.Generator) -> NDArray[np.uint8]:
    """The 8-bit frame: textured Lommel-Seeliger Moon, PSF, sky, vignetting, noise, JPEG."""
    img = optics_signal(scene)
    var = np.maximum(img, 0.0) / scene.electrons_per_dn + scene.read_noise_dn**2
    img = img + np.sqrt(var) * rng.standard_normal(img.shape)
    out = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if scene.jpeg_quality:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, scene.jpeg_quality])
        assert ok
        return np.asarray(cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE), dtype=np.uint8)
    return out
