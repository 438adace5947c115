"""The blur's bias of a partial Moon's limb points, from a noise-free model of the lit
disc (pure, no I/O).

Why: along a ray from the centre, a partial Moon's lit part is the strip between the
limb and the terminator. The terminator is the ellipse with the disc's centre and
radius as semi-major axis along the cusps' line and semi-minor axis r |cos a| (a the
phase angle), so the strip narrows towards the cusps (and, for a crescent, is only
r (1 - |cos a|) wide even in the lit direction: 7 px at 130 deg, r = 20 px). Once the
blur is not small against the strip, the step + ramp profile (one step at the limb, a
linear ramp inside) no longer describes the profile, and its limb point moves outward
by an amount that grows towards the cusps (+1..+2 px at 2 px blur, r = 20 px). A
circle through such points is too large and moves away from the lit limb. The bias is
a property of the geometry (circle, lit direction, phase) and the blur, and the
profile estimator: the same estimator run on a noise-free rendering of that geometry
measures it ray by ray, and the measured points are corrected by it.

The model's shading is McEwen's lunar-Lambert law (``LUNAR_LAMBERT_L``: the Moon's
photometry between a Lommel-Seeliger rim and a Lambert disc); maria are not modelled
(the step + ramp model absorbs an albedo step inside the limb).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: the lunar-Lambert weight of the Lommel-Seeliger term (McEwen 1991: ~1 at small phase
#: angles, falling to ~0.3-0.5 at 60-120 deg); the mid value
LUNAR_LAMBERT_L = 0.6
#: samples per pixel side: the limb's sub-pixel position within the pixel's box
SUPERSAMPLE = 3


def phase_from_fill(fill: float) -> float:
    """Phase angle (rad) of a disc whose lit part covers ``fill`` of it: the lit area
    of a sphere at phase a is (1 + cos a) / 2 of the disc."""
    return math.acos(min(1.0, max(-1.0, 2.0 * fill - 1.0)))


def shading(
    x: FloatArray, y: FloatArray, lit_direction: float, phase: float, law_l: float
) -> FloatArray:
    """Lunar-Lambert brightness L 2 mu0 / (mu0 + mu) + (1 - L) mu0 at normalised disc
    coordinates (x, y) (broadcast; 0 off the disc and on its night side)."""
    rho2 = x * x + y * y
    mu = np.sqrt(np.maximum(1.0 - rho2, 0.0))
    sa = math.sin(phase)
    mu0 = x * (sa * math.cos(lit_direction)) + y * (sa * math.sin(lit_direction))
    mu0 = mu0 + mu * math.cos(phase)
    lit = (rho2 < 1.0) & (mu0 > 0.0)
    mu0 = np.where(lit, mu0, 0.0)
    val = law_l * 2.0 * mu0 / np.maximum(mu0 + mu, 1e-9) + (1.0 - law_l) * mu0
    return np.asarray(np.where(lit, val, 0.0), dtype=np.float64)


def _day_box(
    cu: float, cv: float, r: float, cos_t: float, sin_t: float, cut: float
) -> tuple[int, int, int, int]:
    """Pixel box (x0, y0, x1, y1), ends exclusive, holding the part of the disc of
    centre (cu, cv) and radius ``r`` px where x cos_t + y sin_t > ``cut`` px (x, y
    from the centre): that convex part's extremes along x and y are the disc's own
    extremes where they lie on that side, else the chord's ends."""
    if cut <= -r:
        xs, ys = [-r, r], [-r, r]
    elif cut >= r:
        return 0, 0, 0, 0
    else:
        h = math.sqrt(r * r - cut * cut)
        xs = [cut * cos_t - h * sin_t, cut * cos_t + h * sin_t]
        ys = [cut * sin_t + h * cos_t, cut * sin_t - h * cos_t]
        xs += [e for e in (-r, r) if e * cos_t > cut]
        ys += [e for e in (-r, r) if e * sin_t > cut]
    return (
        math.floor(cu + min(xs)) - 1,
        math.floor(cv + min(ys)) - 1,
        math.ceil(cu + max(xs)) + 2,
        math.ceil(cv + max(ys)) + 2,
    )


def lit_disc_patch(
    shape: tuple[int, int],
    circle: tuple[float, float, float],
    lit_direction: float,
    phase: float,
    sigma: float,
    law_l: float = LUNAR_LAMBERT_L,
    cov: tuple[float, float, float] | None = None,
    band: tuple[float, float] | None = None,
    kernel: FloatArray | None = None,
) -> tuple[int, int, NDArray[np.float32]]:
    """Noise-free image of a sphere's lit disc on its box within ``shape`` = (h, w):
    (x0, y0, patch), the patch's top-left pixel in the frame: centre (u, v) and
    radius r px, bright limb towards ``lit_direction`` (rad, image angle), phase angle
    ``phase`` (rad), :func:`shading` (1 at the sub-solar point's normal view), then
    blurred by a Gaussian of ``sigma`` px (the PSF, without the pixel's own box), or by
    the elliptical Gaussian of covariance ``cov`` = (s_uu, s_uv, s_vv) px^2 if given (a
    smear or an astigmatic PSF: :class:`~skyhold.vision_pi.edge_blur.DirectionalBlur`'s
    sigma^2(phi) = n(phi)^T cov n(phi)).

    Each pixel is the shading at its centre, except within 1.5 px of the limb (the
    shading's one step, and the lunar-Lambert rim just inside it) where it is the mean
    of ``SUPERSAMPLE``^2 samples over the pixel. ``band`` = (inner, outer) px renders
    only the pixels at those distances from the centre (0 elsewhere; the blur then
    holds within inner + 4 sigma .. outer - 4 sigma). ``kernel`` (odd, unit sum,
    centre-symmetric; e.g. :meth:`~skyhold.vision_pi.smear_psf.Smear.kernel`), if
    given, is the PSF instead of either Gaussian."""
    h, w = shape
    cu, cv, r = circle
    empty = np.zeros((0, 0), dtype=np.float32)
    if cov is not None:
        sigma = math.sqrt(max(cov[0], cov[2], 0.0))
    m = math.ceil(4.0 * sigma) + 3 if kernel is None else kernel.shape[0] // 2 + 3
    x0, y0 = max(0, math.floor(cu - r) - m), max(0, math.floor(cv - r) - m)
    x1, y1 = min(w, math.ceil(cu + r) + m + 1), min(h, math.ceil(cv + r) + m + 1)
    if x1 <= x0 or y1 <= y0 or not r > 0:
        return 0, 0, empty
    # the night side: where the lit direction's coordinate is below min(0, -r cos a)
    # (the terminator's extreme, or the cusps' line) nothing is lit
    cos_t, sin_t = math.cos(lit_direction), math.sin(lit_direction)
    cut = min(0.0, -r * math.cos(phase)) - 1.5
    # only the box of the disc's part on the day side of that line is looked at (with
    # 2 px of slack: the same pixels taken, in less of the window)
    bx0, by0, bx1, by1 = _day_box(cu, cv, r + 3.0, cos_t, sin_t, cut - 2.0)
    bx0, by0, bx1, by1 = max(x0, bx0), max(y0, by0), min(x1, bx1), min(y1, by1)
    patch: NDArray[Any] = np.zeros((y1 - y0, x1 - x0), dtype=np.float32)
    if bx1 <= bx0 or by1 <= by0:
        return x0, y0, patch
    px = (np.arange(bx0, bx1) - cu).astype(np.float32)[None, :]
    py = (np.arange(by0, by1) - cv).astype(np.float32)[:, None]
    rho = np.sqrt(px * px + py * py)
    along = px * cos_t + py * sin_t
    take = (rho < r + 1.0) & (along > cut)
    if band is not None:
        take &= (rho >= band[0]) & (rho <= band[1])
    # boolean-mask gathers and scatter (row-major, the same pixels in the same order
    # as index arrays; np.nonzero's two index arrays cost more than the shading)
    rho_t = rho[take]
    dx32 = np.broadcast_to(px, take.shape)[take]
    dy32 = np.broadcast_to(py, take.shape)[take]
    rim = np.abs(rho_t - r) < 1.5
    # float64 as the supersampled rim needs (1 - rho^2 cancels at the limb), and
    # bitwise the values of a gather by index: the estimator's discrete choices (its
    # windows' steepest fall, the Tukey weights) turn a last-bit change of the model
    # into a changed point set (0.05 px on a smeared half Moon)
    dx, dy = dx32.astype(np.float64), dy32.astype(np.float64)
    inner = ~rim
    val = np.empty(rho_t.size, dtype=np.float64)
    # off the rim: the shading at the pixels' centres
    val[inner] = shading(dx[inner] / r, dy[inner] / r, lit_direction, phase, law_l)
    if rim.any():
        # within 1.5 px of the limb: the mean of SUPERSAMPLE^2 samples over the pixel
        s = SUPERSAMPLE
        sub = (np.arange(s) + 0.5) / s - 0.5
        sx = (dx[rim, None] + np.tile(sub, s)[None, :]) / r
        sy = (dy[rim, None] + np.repeat(sub, s)[None, :]) / r
        val[rim] = shading(sx, sy, lit_direction, phase, law_l).mean(axis=1)
    patch[by0 - y0 : by1 - y0, bx0 - x0 : bx1 - x0][take] = val
    if kernel is None and cov is not None:
        kernel = gaussian_kernel(cov)
    if kernel is not None:
        patch = cv2.filter2D(patch, -1, kernel.astype(np.float32), borderType=cv2.BORDER_CONSTANT)
    elif sigma > 0:
        patch = cv2.GaussianBlur(patch, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
    return x0, y0, np.asarray(patch, dtype=np.float32)


def lit_disc(
    shape: tuple[int, int],
    circle: tuple[float, float, float],
    lit_direction: float,
    phase: float,
    sigma: float,
    law_l: float = LUNAR_LAMBERT_L,
    cov: tuple[float, float, float] | None = None,
    band: tuple[float, float] | None = None,
) -> NDArray[np.float32]:
    """:func:`lit_disc_patch` placed on a (h, w) = ``shape`` frame of zeros."""
    out = np.zeros(shape, dtype=np.float32)
    x0, y0, patch = lit_disc_patch(shape, circle, lit_direction, phase, sigma, law_l, cov, band)
    out[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
    return out


def gaussian_kernel(cov: tuple[float, float, float]) -> FloatArray:
    """The elliptical Gaussian of covariance ``cov`` = (s_uu, s_uv, s_vv) px^2 sampled
    on the pixel grid to 4 sigma of its widest axis (rows v, columns u; unit sum); its
    eigenvalues are held at >= 0.01 px^2 (a smear's narrow axis)."""
    suu, suv, svv = cov
    m = np.array([[suu, suv], [suv, svv]], dtype=np.float64)
    vals, vecs = np.linalg.eigh(m)
    vals = np.maximum(vals, 0.01)
    inv = vecs @ np.diag(1.0 / vals) @ vecs.T
    n = max(1, math.ceil(4.0 * math.sqrt(float(vals.max()))))
    g = np.arange(-n, n + 1, dtype=np.float64)
    x, y = g[None, :], g[:, None]
    k = np.exp(-0.5 * (inv[0, 0] * x * x + 2.0 * inv[0, 1] * x * y + inv[1, 1] * y * y))
    return np.asarray(k / k.sum(), dtype=np.float64)


def radial_bias(
    measured: FloatArray,
    model: FloatArray,
    centre: tuple[float, float],
    circle: tuple[float, float, float],
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Per ``measured`` point (N, 2) px, the ``model`` estimator's radial error on the
    same ray: its point at the same position angle from the rays' ``centre`` (within
    1e-6 rad), its distance from the model's true ``circle`` (u, v, r) centre less r;
    and the mask of the points whose ray the model also fitted."""
    cu, cv = centre
    am = np.arctan2(measured[:, 1] - cv, measured[:, 0] - cu)
    bias = np.zeros(measured.shape[0])
    ok = np.zeros(measured.shape[0], dtype=bool)
    if model.shape[0] == 0:
        return bias, ok
    ao = np.arctan2(model[:, 1] - cv, model[:, 0] - cu)
    order = np.argsort(ao)
    ao_s = ao[order]
    mu, mv, r = circle
    rho = np.hypot(model[order, 0] - mu, model[order, 1] - mv) - r
    k = np.clip(np.searchsorted(ao_s, am), 0, ao_s.size - 1)
    for shift in (0, -1):
        kk = np.clip(k + shift, 0, ao_s.size - 1)
        hit = np.abs(ao_s[kk] - am) < 1e-6
        bias = np.where(hit & ~ok, rho[kk], bias)
        ok |= hit
    return bias, ok


def corrected_points(
    measured: FloatArray, bias: FloatArray, centre: tuple[float, float]
) -> FloatArray:
    """The ``measured`` points moved by ``-bias`` px along their rays from ``centre``."""
    d = measured - np.array(centre)
    dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    return np.asarray(measured - d * (bias / dist)[:, None], dtype=np.float64)
