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


def lit_disc(
    shape: tuple[int, int],
    circle: tuple[float, float, float],
    lit_direction: float,
    phase: float,
    sigma: float,
    law_l: float = LUNAR_LAMBERT_L,
    cov: tuple[float, float, float] | None = None,
) -> NDArray[np.float32]:
    """Noise-free image (``shape`` = (h, w)) of a sphere's lit disc: centre (u, v) and
    radius r px, bright limb towards ``lit_direction`` (rad, image angle), phase angle
    ``phase`` (rad), shading I = L 2 mu0 / (mu0 + mu) + (1 - L) mu0 (1 at the sub-solar
    point's normal view), each pixel averaged over ``SUPERSAMPLE``^2 samples, then blurred
    by a Gaussian of ``sigma`` px (the PSF, without the pixel's own box), or by the
    elliptical Gaussian of covariance ``cov`` = (s_uu, s_uv, s_vv) px^2 if given (a
    smear or an astigmatic PSF: :class:`~skyhold.vision_pi.edge_blur.DirectionalBlur`'s
    sigma^2(phi) = n(phi)^T cov n(phi))."""
    h, w = shape
    cu, cv, r = circle
    out = np.zeros((h, w), dtype=np.float32)
    if cov is not None:
        sigma = math.sqrt(max(cov[0], cov[2], 0.0))
    m = math.ceil(4.0 * sigma) + 3
    x0, y0 = max(0, math.floor(cu - r) - m), max(0, math.floor(cv - r) - m)
    x1, y1 = min(w, math.ceil(cu + r) + m + 1), min(h, math.ceil(cv + r) + m + 1)
    if x1 <= x0 or y1 <= y0 or not r > 0:
        return out
    s = SUPERSAMPLE
    sub = (np.arange(s) + 0.5) / s - 0.5
    xs = ((np.arange(x0, x1)[:, None] + sub[None, :]).ravel() - cu) / r
    ys = ((np.arange(y0, y1)[:, None] + sub[None, :]).ravel() - cv) / r
    x, y = xs[None, :], ys[:, None]
    mu = np.sqrt(np.maximum(1.0 - x * x - y * y, 0.0))
    on = x * x + y * y < 1.0
    sa = math.sin(phase)
    mu0 = x * (sa * math.cos(lit_direction)) + y * (sa * math.sin(lit_direction))
    mu0 = mu0 + mu * math.cos(phase)
    lit = on & (mu0 > 0.0)
    mu0 = np.where(lit, mu0, 0.0)
    val = law_l * 2.0 * mu0 / np.maximum(mu0 + mu, 1e-9) + (1.0 - law_l) * mu0
    val = np.where(lit, val, 0.0)
    patch = val.reshape(y1 - y0, s, x1 - x0, s).mean(axis=(1, 3))
    if cov is not None:
        patch = cv2.filter2D(patch, -1, gaussian_kernel(cov), borderType=cv2.BORDER_CONSTANT)
    elif sigma > 0:
        patch = cv2.GaussianBlur(patch, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
    out[y0:y1, x0:x1] = patch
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
    r: float,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Per ``measured`` point (N, 2) px, the ``model`` estimator's radial error on the
    same ray (its point at the same position angle from ``centre``, within 1e-6 rad; the
    model's true radius ``r``), and the mask of the points whose ray the model also
    fitted."""
    cu, cv = centre
    am = np.arctan2(measured[:, 1] - cv, measured[:, 0] - cu)
    bias = np.zeros(measured.shape[0])
    ok = np.zeros(measured.shape[0], dtype=bool)
    if model.shape[0] == 0:
        return bias, ok
    ao = np.arctan2(model[:, 1] - cv, model[:, 0] - cu)
    order = np.argsort(ao)
    ao_s = ao[order]
    rho = np.hypot(model[order, 0] - cu, model[order, 1] - cv) - r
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
