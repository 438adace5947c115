"""An independent Moon renderer (session 18, issue 14): frames written from physics
without reading the project's own renderers, to find where the detector fails.

Every departure from our suites' renderers is a switch (:class:`Switches`) so a
failure can be traced to one of them:

* photometry: Lommel-Seeliger ``mu0 / (mu0 + mu)`` (flat-bright full Moon, no limb
  darkening) or a Hapke-like law (isotropic multiple scattering through Chandrasekhar's
  H functions, opposition surge), times an albedo map;
* albedo: uniform, or maria as irregular regions (a band-limited random field on the
  sphere thresholded with a soft edge, albedo 0.45-0.6 of the highlands), bright ray
  craters and small-scale texture;
* optics: a Gaussian, an elliptical Gaussian (astigmatism: axis ratio 0.7-0.95, below
  the anisotropy the detector resolves as a smear), a defocus pillbox times an Airy
  core, or a random seeing PSF per frame (an elliptical Moffat core plus speckle blobs,
  re-centred so its centroid is 0: image motion is not a centre error);
* sensor: photon (Poisson) and read noise; 8-bit frames, or raw 10-bit in uint16
  (0-1023) or 10-bit scaled to 16 bits (x64); the ISP's sRGB encoding, unsharp-mask
  sharpening and JPEG; BGR colour as picamera2 delivers it;
* sky: a flat background, a gradient, a bright planet near the limb, thin cloud
  (transmission and a forward-scattering aureole).

Geometry (orthographic: the Moon is 384 000 km away): a sphere of radius ``radius`` px
centred on (u, v) px, pixel centres at integers, ``u`` right, ``v`` down
(:mod:`skyhold.camera_model`). The Sun direction has phase angle ``phase`` (rad) from the
line of sight and its image-plane direction at ``bright_pa`` (rad, from +u towards -v,
i.e. counter-clockwise on the screen): the bright limb faces it. Radiance is sampled on
an ``ss`` x ``ss`` sub-pixel grid (default 8) over the whole disc box, convolved there
with the PSF and binned, so the limb is anti-aliased and the truth is the sphere's centre.
Deterministic from the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.camera_model import SENSOR_MODES, CameraModel

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Switches:
    """What the frame departs from a plain linear, uniform, Gaussian-blurred disc by.

    Attributes:
        photometry: ``"lommel"`` (Lommel-Seeliger), ``"hapke"`` or ``"uniform"`` (a flat
            disc, for the truth check).
        maria: irregular maria (albedo 0.45-0.6 of the highlands).
        rays: bright ray craters and small-scale albedo texture.
        psf: ``"gauss"``, ``"astig"`` (elliptical Gaussian), ``"defocus"`` (pillbox x
            Airy), ``"seeing"`` or ``"none"``.
        gamma: the ISP's sRGB encoding (8-bit frames only).
        sharpen: the ISP's unsharp mask after the encoding (8-bit frames only).
        jpeg: JPEG quality 85 (8-bit frames only).
        colour: BGR frame (8-bit only), else gray.
        depth: ``"8"``, ``"10"`` (raw 0-1023 in uint16) or ``"16"`` (raw 10-bit x 64).
        gradient: a sky gradient (0.5-1.5 x the sky level across the frame).
        planet: a planet of 0.5-1 x the full-scale level 1.3-2.2 radii from the centre.
        cloud: ``""`` none, ``"thin"`` (an aureole 0.5-1.5 deg wide with 5-30 % of
            the flux), ``"near"`` (0.08-0.2 deg wide, 5-15 %) or ``"dense"`` (0.08-0.2
            deg, 30-60 %); 0.6-0.9 transmission.
        noise: photon and read noise.
    """

    photometry: str = "lommel"
    maria: bool = False
    rays: bool = False
    psf: str = "gauss"
    gamma: bool = False
    sharpen: bool = False
    jpeg: bool = False
    colour: bool = False
    depth: str = "8"
    gradient: bool = False
    planet: bool = False
    cloud: str = ""
    noise: bool = True


@dataclass(frozen=True)
class Truth:
    """The rendered Moon: centre ``u, v`` and ``radius`` (px), ``phase`` and
    ``bright_pa`` (rad), the PSF's RMS radius (px) and the frame's random draws."""

    u: float
    v: float
    radius: float
    phase: float
    bright_pa: float
    psf_rms: float
    draws: dict[str, float] = field(default_factory=dict)


def _unit(rng: np.random.Generator, n: int) -> FloatArray:
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)  # type: ignore[no-any-return]


def _field(n: FloatArray, rng: np.random.Generator, k: int, kmin: float, kmax: float) -> FloatArray:
    """A band-limited random field of unit RMS on the sphere at unit normals ``n``
    (..., 3): ``k`` plane waves with wavenumbers in [kmin, kmax] per sphere radius."""
    dirs = _unit(rng, k) * rng.uniform(kmin, kmax, size=(k, 1))
    ph = rng.uniform(0.0, 2.0 * math.pi, size=k)
    out: FloatArray = np.cos(n @ dirs.T + ph).sum(axis=-1) * math.sqrt(2.0 / k)
    return out


def _craters(n: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Relative albedo added by 3-7 bright ray craters on the visible hemisphere."""
    out = np.zeros(n.shape[:-1])
    for _ in range(int(rng.integers(3, 8))):
        c = _unit(rng, 1)[0]
        c[2] = abs(c[2])
        e1 = np.cross(c, [0.0, 0.0, 1.0] if abs(c[2]) < 0.9 else [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(c, e1)
        d = np.arccos(np.clip(n @ c, -1.0, 1.0))  # geodesic distance (rad)
        beta = np.arctan2(n @ e2, n @ e1)
        rc = rng.uniform(0.02, 0.06)
        rays = np.maximum(np.cos(int(rng.integers(5, 13)) * beta + rng.uniform(0, 6.3)), 0.0) ** 8
        length = rng.uniform(0.2, 0.6)
        out += 0.5 * np.exp(-((d / rc) ** 2)) + 0.3 * rays * np.exp(-d / length) * (d > rc)
    return out


def albedo(n: FloatArray, sw: Switches, rng: np.random.Generator) -> FloatArray:
    """Normal albedo relative to the highlands (1) at unit normals ``n`` (..., 3)."""
    a = np.ones(n.shape[:-1])
    if sw.maria:
        ratio = rng.uniform(0.45, 0.6)
        # large basins with ragged shores: a low band plus a weaker higher band
        f = _field(n, rng, 40, 1.5, 5.0) + 0.4 * _field(n, rng, 40, 6.0, 14.0)
        t = rng.uniform(0.3, 0.6)  # ~27-38 % of the sphere in maria
        m = 1.0 / (1.0 + np.exp(-(f - t) / 0.1))
        a = a * (1.0 - (1.0 - ratio) * m)
    if sw.rays:
        a = a * (1.0 + 0.05 * _field(n, rng, 60, 20.0, 60.0)) + _craters(n, rng)
    return a


def _h(x: FloatArray, w: float) -> FloatArray:
    """Chandrasekhar's H function, Hapke's approximation."""
    g = math.sqrt(1.0 - w)
    return (1.0 + 2.0 * x) / (1.0 + 2.0 * g * x)


def reflectance(mu0: FloatArray, mu: FloatArray, phase: float, law: str) -> FloatArray:
    """Radiance factor (arbitrary scale) for incidence cosine ``mu0`` and emission
    cosine ``mu`` at phase angle ``phase`` (rad); 0 where unlit."""
    lit = mu0 > 0.0
    m0 = np.where(lit, mu0, 0.0)
    ls = m0 / np.maximum(m0 + mu, 1e-12)
    if law == "lommel":
        # a backscattering phase function with an opposition surge: a per-frame scale
        f = math.exp(-phase / 0.6) * 0.4 + 0.6 * (1.0 - phase / math.pi) ** 2
        return np.where(lit, ls * f, 0.0)
    if law == "hapke":
        w, b0, h = 0.25, 1.0, 0.06  # single-scattering albedo, surge amplitude, width
        surge = b0 / (1.0 + math.tan(phase / 2.0) / h)
        p = 1.0 + 0.5 * math.cos(phase)  # a backscattering single-particle function
        r = ls * ((1.0 + surge) * p + _h(m0, w) * _h(mu, w) - 1.0)
        return np.where(lit, r, 0.0)
    if law == "uniform":
        return np.where(lit, 1.0, 0.0)
    raise ValueError(law)


def _airy(r: FloatArray, r0: float) -> FloatArray:
    """Airy pattern with its first zero at ``r0``, J1 by its integral (pure numpy)."""
    x = 3.8317 * r / r0
    tau = np.linspace(0.0, math.pi, 65)
    j1 = np.trapezoid(np.cos(tau - x[..., None] * np.sin(tau)), tau, axis=-1) / math.pi
    out: FloatArray = np.where(x > 1e-9, (2.0 * j1 / np.maximum(x, 1e-9)) ** 2, 1.0)
    return out


def psf_kernel(
    kind: str, scale: float, ss: int, rng: np.random.Generator
) -> tuple[FloatArray, dict[str, float]]:
    """The PSF sampled on the sub-pixel grid (sum 1, centroid at its middle); ``scale``
    is the optics' size in frame px (1 at 2592x1944, 1/binning otherwise)."""
    if kind == "none":
        return np.ones((1, 1)), {}
    draws: dict[str, float] = {}
    if kind == "gauss":
        s = rng.uniform(0.5, 1.5) * max(scale, 0.4)
        draws["sigma"] = s
        half = math.ceil(4.0 * s * ss)
    elif kind == "astig":
        s = rng.uniform(0.5, 1.5) * max(scale, 0.4)  # the narrow axis' sigma
        q = rng.uniform(0.7, 0.95)  # narrow / wide: anisotropy (1 - q^2) / (1 + q^2) <= 0.34
        th = rng.uniform(0.0, math.pi)
        draws |= {"sigma": s, "axis_ratio": q, "axis_angle": th}
        half = math.ceil(4.0 * s / q * ss)
    elif kind == "defocus":
        rd = rng.uniform(1.0, 2.5) * max(scale, 0.4)
        r0 = 1.2 * max(scale, 0.4)
        draws |= {"defocus_r": rd, "airy_r0": r0}
        half = math.ceil((rd + 2.5 * r0) * ss)
    elif kind == "seeing":
        fwhm = rng.uniform(1.5, 4.0) * max(scale, 0.4)
        draws["fwhm"] = fwhm
        half = math.ceil(3.0 * fwhm * ss)
    else:
        raise ValueError(kind)
    y, x = (np.mgrid[-half : half + 1, -half : half + 1] / ss).astype(np.float64)
    if kind == "gauss":
        k = np.exp(-(x * x + y * y) / (2.0 * s * s))
    elif kind == "astig":
        c, s_ = math.cos(th), math.sin(th)
        xr, yr = (c * x + s_ * y) * q, -s_ * x + c * y  # xr along the wide axis
        k = np.exp(-(xr * xr + yr * yr) / (2.0 * s * s))
    elif kind == "defocus":
        r = np.hypot(x, y)
        disc = (r <= rd).astype(np.float64)
        hc = math.ceil(2.5 * r0 * ss)
        yc, xc = (np.mgrid[-hc : hc + 1, -hc : hc + 1] / ss).astype(np.float64)
        core = _airy(np.hypot(xc, yc), r0)
        k = cv2.filter2D(disc, -1, core / core.sum(), borderType=cv2.BORDER_CONSTANT)
    else:
        q = rng.uniform(0.7, 1.0)  # axis ratio
        th = rng.uniform(0.0, math.pi)
        c, s_ = math.cos(th), math.sin(th)
        xr, yr = c * x + s_ * y, (-s_ * x + c * y) / q
        alpha = fwhm / (2.0 * math.sqrt(2.0 ** (1.0 / 3.0) - 1.0))
        k = (1.0 + (xr * xr + yr * yr) / alpha**2) ** -3.0  # Moffat, beta 3
        for _ in range(int(rng.integers(2, 6))):
            ox, oy = rng.normal(0.0, 0.35 * fwhm, size=2)
            w = rng.uniform(0.15, 0.5) * fwhm
            k += rng.uniform(0.1, 0.4) * np.exp(-((x - ox) ** 2 + (y - oy) ** 2) / (2 * w * w))
        draws |= {"axis_ratio": q, "axis_angle": th}
    k = k / k.sum()
    return k, draws


def _encode_srgb(x: FloatArray) -> FloatArray:
    """sRGB transfer function on [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1.0 / 2.4) - 0.055)


def render(
    mode: str,
    phase_deg: float,
    sw: Switches = Switches(),
    seed: int = 0,
    ss: int = 8,
    radius_scale: float | None = None,
    centre: tuple[float, float] | None = None,
    bright_pa: float | None = None,
    noise_seed: int | None = None,
) -> tuple[NDArray[np.uint8] | NDArray[np.uint16], Truth]:
    """One frame of ``mode`` (a :data:`~skyhold.camera_model.SENSOR_MODES` key) at phase
    angle ``phase_deg`` (deg) and its :class:`Truth`; every random draw from ``seed``,
    the photon and read noise from ``noise_seed`` if given (a tracker's frames of one
    scene)."""
    rng = np.random.default_rng(seed)
    noise_rng = np.random.default_rng(noise_seed) if noise_seed is not None else rng
    width, height, binning = SENSOR_MODES[mode]
    cam = CameraModel.for_mode(mode)
    rs = radius_scale if radius_scale is not None else rng.uniform(0.94, 1.07)  # perigee..apogee
    radius = cam.moon_radius_px * rs
    phase = math.radians(phase_deg)
    pa = bright_pa if bright_pa is not None else rng.uniform(0.0, 2.0 * math.pi)
    kernel, draws = psf_kernel(sw.psf, 1.0 / binning, ss, rng)
    khalf = kernel.shape[0] // 2
    margin = math.ceil(khalf / ss + 3)
    if centre is None:
        edge = radius + margin + 4
        cu = rng.uniform(edge, width - 1 - edge)
        cv_ = rng.uniform(edge, height - 1 - edge)
    else:
        cu, cv_ = centre
    # the rendered box (frame px, clipped to the frame) and its sub-pixel sample grid
    x0, x1 = (
        max(0, math.floor(cu - radius - margin)),
        min(width, math.ceil(cu + radius + margin) + 1),
    )
    y0, y1 = (
        max(0, math.floor(cv_ - radius - margin)),
        min(height, math.ceil(cv_ + radius + margin) + 1),
    )
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(x0, x1)[:, None] + off[None, :]).ravel()
    ys = (np.arange(y0, y1)[:, None] + off[None, :]).ravel()
    gx = (xs - cu) / radius
    gy = -(ys - cv_) / radius  # up
    r2 = gx[None, :] ** 2 + gy[:, None] ** 2
    inside = r2 < 1.0
    mu = np.sqrt(np.maximum(1.0 - r2, 0.0))
    sun = np.array(
        [math.sin(phase) * math.cos(pa), math.sin(phase) * math.sin(pa), math.cos(phase)]
    )
    mu0 = gx[None, :] * sun[0] + gy[:, None] * sun[1] + mu * sun[2]
    rad = np.where(inside, reflectance(mu0, mu, phase, sw.photometry), 0.0)
    if sw.maria or sw.rays:
        # the albedo map on a 2x2 sub-grid per px (smooth at that scale), repeated to ss
        a_ss = 2
        ao = (np.arange(a_ss) + 0.5) / a_ss - 0.5
        ax = ((np.arange(x0, x1)[:, None] + ao[None, :]).ravel() - cu) / radius
        ay = -((np.arange(y0, y1)[:, None] + ao[None, :]).ravel() - cv_) / radius
        ar2 = np.minimum(ax[None, :] ** 2 + ay[:, None] ** 2, 1.0)
        nrm = (
            np.stack(np.broadcast_arrays(ax[None, :], ay[:, None], np.sqrt(1.0 - ar2)), axis=-1)
            / np.sqrt(np.maximum(ar2, 1.0))[..., None]
        )
        amap = albedo(nrm, sw, np.random.default_rng(seed + 7777))
        rad = rad * np.repeat(np.repeat(amap, ss // a_ss, axis=0), ss // a_ss, axis=1)
    peak = float(rad.max()) if rad.max() > 0 else 1.0
    rad = rad / peak
    # optics: convolve on the sub-pixel grid (FFT, linear), then bin to frame px
    if kernel.size > 1:
        ph, pw = rad.shape[0] + 2 * khalf, rad.shape[1] + 2 * khalf
        fr = np.fft.rfft2(rad, s=(ph, pw))
        fk = np.fft.rfft2(kernel, s=(ph, pw))
        # move the PSF's centroid onto its middle (sub-pixel, by the Fourier shift
        # theorem): seeing's image motion is not a centre error the detector can see
        yk, xk = np.mgrid[-khalf : khalf + 1, -khalf : khalf + 1]
        cy, cx = float((kernel * yk).sum()), float((kernel * xk).sum())
        fy, fx = np.fft.fftfreq(ph)[:, None], np.fft.rfftfreq(pw)[None, :]
        fk = fk * np.exp(2j * math.pi * (fy * cy + fx * cx))
        img = np.fft.irfft2(fr * fk, s=(ph, pw))[
            khalf : khalf + rad.shape[0], khalf : khalf + rad.shape[1]
        ]
    else:
        img = rad
    box = img.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
    box = np.maximum(box, 0.0)
    moon = np.zeros((height, width))
    moon[y0:y1, x0:x1] = box
    full = 255.0 if sw.depth == "8" else 1023.0
    exposure = rng.uniform(0.55, 0.85)  # the disc's brightest px as a fraction of full scale
    sky_frac = rng.uniform(0.01, 0.04)
    draws |= {"exposure": exposure, "sky": sky_frac, "radius_scale": rs}
    signal = moon * exposure
    if sw.cloud:
        # thin cloud: a fraction of the Moon's flux scattered forward into an aureole
        # (Gaussian, flux kept; ``"thin"``: ice crystals, 0.5-1.5 deg wide; ``"near"``:
        # a narrow wing, 0.08-0.2 deg, as dew or dust on the lens; ``"dense"``: that wing
        # with 30-60 % of the flux), the rest attenuated
        # by a transmission varying 10 % over 300-900 px
        span = {"thin": (0.05, 0.3), "near": (0.05, 0.15), "dense": (0.3, 0.6)}[sw.cloud]
        frac = rng.uniform(*span)
        width_r = rng.uniform(2.0, 6.0) if sw.cloud == "thin" else rng.uniform(0.3, 0.8)
        t = rng.uniform(0.6, 0.9) * (1.0 - frac)
        yy, xx = np.mgrid[0:height, 0:width]
        trans = t * (
            1.0
            + 0.1 * np.sin(2 * math.pi * (xx / rng.uniform(300, 900) + yy / rng.uniform(300, 900)))
        )
        # the aureole on a 4x coarser grid (it is smooth), flux-conserving
        small = cv2.resize(signal, (width // 4, height // 4), interpolation=cv2.INTER_AREA)
        small = cv2.GaussianBlur(small, (0, 0), width_r * radius / 4.0)
        aureole = cv2.resize(small, (width, height), interpolation=cv2.INTER_LINEAR)
        signal = trans * signal + frac * t * aureole
        draws |= {"aureole_frac": frac, "aureole_width_r": width_r}
        draws |= {"transmission": t}
    sky = np.full((height, width), sky_frac)
    if sw.gradient:
        ang = rng.uniform(0.0, 2.0 * math.pi)
        yy, xx = np.mgrid[0:height, 0:width]
        ramp = ((xx - width / 2) * math.cos(ang) + (yy - height / 2) * math.sin(ang)) / max(
            width, height
        )
        sky = sky_frac * (1.0 + 1.0 * ramp * 2.0)  # 0.5x..1.5x across the frame
        sky = np.maximum(sky, 0.0)
    signal = signal + sky
    if sw.planet:
        a = rng.uniform(0.0, 2.0 * math.pi)
        d = rng.uniform(1.3, 2.2) * radius
        pu, pv = cu + d * math.cos(a), cv_ - d * math.sin(a)
        s = 0.8 + 0.6 / binning
        yy, xx = np.mgrid[0:height, 0:width]
        signal = signal + rng.uniform(0.5, 1.0) * np.exp(
            -((xx - pu) ** 2 + (yy - pv) ** 2) / (2 * s * s)
        )
        draws |= {"planet_u": pu, "planet_v": pv}
    chans = [signal]
    if sw.colour and sw.depth == "8":
        # B, G, R: the Moon is slightly red, the twilight sky blue
        mw, sw_ = (0.80, 0.95, 1.0), (1.0, 0.85, 0.65)
        chans = [(signal - sky) * mw[i] + sky * sw_[i] for i in range(3)]
    out = []
    full_well = 4500.0 * binning * binning  # e- at full scale (binned px sum the charge)
    read_e = 3.0 * binning  # e- RMS
    for ch in chans:
        x = ch
        if sw.noise:
            e = noise_rng.poisson(np.clip(x, 0.0, 2.0) * full_well).astype(np.float64)
            x = (e + noise_rng.normal(0.0, read_e, size=e.shape)) / full_well
        if sw.depth == "8" and sw.gamma:
            x = _encode_srgb(x)
        out.append(x * full)
    img8 = np.stack(out, axis=-1) if len(out) == 3 else out[0]
    if sw.depth == "8":
        if sw.sharpen:
            blurred = cv2.GaussianBlur(img8, (0, 0), 1.0)
            img8 = img8 + 1.0 * (img8 - blurred)  # the ISP sharpens its encoded output
        frame8 = np.clip(np.rint(img8), 0, 255).astype(np.uint8)
        if sw.jpeg:
            ok, buf = cv2.imencode(".jpg", frame8, [cv2.IMWRITE_JPEG_QUALITY, 85])
            assert ok
            flag = cv2.IMREAD_COLOR if frame8.ndim == 3 else cv2.IMREAD_GRAYSCALE
            frame8 = cv2.imdecode(buf, flag)
        return frame8, Truth(cu, cv_, radius, phase, pa, _rms(kernel, ss), draws)
    raw = np.clip(np.rint(img8), 0, 1023).astype(np.uint16)
    if sw.depth == "16":
        raw = (raw * 64).astype(np.uint16)
    return raw, Truth(cu, cv_, radius, phase, pa, _rms(kernel, ss), draws)


def _rms(kernel: FloatArray, ss: int) -> float:
    """RMS radius of the PSF (frame px)."""
    if kernel.size == 1:
        return 0.0
    h = kernel.shape[0] // 2
    y, x = (np.mgrid[-h : h + 1, -h : h + 1] / ss).astype(np.float64)
    return float(math.sqrt((kernel * (x * x + y * y)).sum()))


def moments_centre(frame: NDArray[np.generic]) -> tuple[float, float]:
    """OpenCV's intensity moments centroid (u, v) of a gray frame (px)."""
    m = cv2.moments(frame.astype(np.float64))
    return m["m10"] / m["m00"], m["m01"] / m["m00"]


def truth_check(mode: str, seed: int, ss: int = 8) -> float:
    """Centre error (px) of OpenCV's moments on a noise-free, blur-free, linear,
    uniform full disc (16-bit so the 8-bit rounding does not enter)."""
    sw = Switches(photometry="uniform", psf="none", noise=False, depth="10")
    frame, truth = render(mode, 0.0, sw, seed, ss=ss)
    f = frame.astype(np.float64)
    f = f - np.median(f)  # the sky level
    u, v = moments_centre(np.where(f > 0, f, 0.0))
    return math.hypot(u - truth.u, v - truth.v)


__all__ = [
    "Switches",
    "Truth",
    "albedo",
    "psf_kernel",
    "reflectance",
    "render",
    "replace",
    "truth_check",
]
