"""A partial Moon's centre from every pixel of its lit limb: a forward model of the
blurred, shaded lit part with the shading law and the albedo along the limb free,
fitted by variable projection (see :func:`fit_limb_pixels`).

Test-only (scipy; a few seconds a frame): session 14's trace estimator (branch ``lpx``,
docs/vision.md), measured against the detector's phase-corrected circle on the
robustness suite's partial-Moon frames. Not used by the detector: on those frames it
is not better than the detector's circle (the doc's table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

FloatArray = NDArray[np.float64]
Law = Literal["ll", "minnaert", "ll_knot"]

SUPERSAMPLE = 4


@dataclass(frozen=True)
class LimbPixelFit:
    """Result of :func:`fit_limb_pixels`: centre, radius (px), blur sigma (px), phase
    and lit direction (rad), the law's parameter (Minnaert k or lunar-Lambert L; nan
    for a per-knot L), pixels used, RMS residual (DN), and the solver's evaluations."""

    u: float
    v: float
    radius: float
    sigma: float
    phase: float
    lit_direction: float
    law_param: float
    pixels: int
    rms_dn: float
    evaluations: int


def _hats(t: FloatArray, knots: FloatArray) -> FloatArray:
    """Piecewise-linear (hat) basis in ``t`` on ``knots`` (constant beyond the ends):
    (len(t), len(knots))."""
    tc = np.clip(t, knots[0], knots[-1])
    k = knots.size
    out = np.zeros((t.size, k))
    j = np.clip(np.searchsorted(knots, tc, side="right") - 1, 0, k - 2)
    w = (tc - knots[j]) / (knots[j + 1] - knots[j])
    rows = np.arange(t.size)
    out[rows, j] = 1.0 - w
    out[rows, j + 1] = w
    return out


def polar_box(
    shape: tuple[int, int],
    circle: tuple[float, float, float],
    reach: float,
    lit_direction: float,
) -> tuple[int, int, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The box round ``circle`` (u, v, r px) ``reach`` px beyond it, clipped to an image
    of ``shape`` (h, w): its corner (x0, y0), its pixels' columns and rows (px), and each
    pixel's distance from the centre (px) and position angle from ``lit_direction``
    (rad, wrapped to [-pi, pi))."""
    h, w = shape
    cu, cv, r = circle
    x0, y0 = max(0, math.floor(cu - r - reach)), max(0, math.floor(cv - r - reach))
    x1, y1 = min(w, math.ceil(cu + r + reach) + 1), min(h, math.ceil(cv + r + reach) + 1)
    gx = np.arange(x0, x1, dtype=np.float64)
    gy = np.arange(y0, y1, dtype=np.float64)
    dist = np.hypot(gx[None, :] - cu, gy[:, None] - cv)
    ang = np.arctan2(gy[:, None] - cv, gx[None, :] - cu) - lit_direction
    return x0, y0, gx, gy, dist, (ang + math.pi) % (2.0 * math.pi) - math.pi


def pixel_image(fine: FloatArray, bh: int, bw: int, s: int, sigma: float) -> FloatArray:
    """The (bh, bw) pixel image of ``fine``, a flat (bh s) x (bw s) sub-sample image:
    each pixel's s x s box averaged, then blurred by a Gaussian of ``sigma`` px (none
    below 0.05 px; zero beyond the box's border)."""
    img = fine.reshape(bh, s, bw, s).mean(axis=(1, 3))
    if sigma > 0.05:
        img = cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT)
    return np.asarray(img, dtype=np.float64)


def fit_limb_pixels(
    image: NDArray[np.generic],
    start: tuple[float, float, float],
    lit_direction: float,
    phase: float,
    sigma: float,
    law: Law = "ll",
    knot_px: float = 12.0,
    half_arc: float = math.radians(80.0),
    band_in: float = 5.0,
    band_out: float = 5.0,
    rim_px: float = 0.0,
    saturation: float = math.inf,
    max_nfev: int = 60,
    fix_sun: bool = False,
) -> LimbPixelFit | None:
    """Least-squares fit of the lit limb's pixels (``band_in`` px inside to ``band_out``
    px outside the ``start`` circle (u, v, r), within ``half_arc`` of ``lit_direction``,
    below ``saturation``) by the model

        sky plane + G_sigma * [pixel box] * [A(t, depth) x S(mu0, mu)]

    S the shading of a sphere lit from (``phase``, ``lit_direction``): lunar-Lambert
    with L free (``"ll"``, nonlinear), Minnaert with k free (``"minnaert"``), or the two
    lunar-Lambert terms each with their own albedo along the limb (``"ll_knot"``: L free
    per knot, linear). A(t) is piecewise linear in the position angle with knots every
    ``knot_px`` px of arc; ``rim_px`` > 0 adds per knot a band albedo 1 - depth / rim_px
    just inside the limb (a mare seen edge-on). Nonlinear: u, v, r, sigma, phase, lit
    direction (and the law's parameter); linear (solved at each evaluation): the albedo
    coefficients and the sky plane. The shading and albedo are rendered on
    ``SUPERSAMPLE`` x ``SUPERSAMPLE`` samples a pixel, averaged and blurred by a
    Gaussian of sigma. Returns None when too few pixels."""
    img = np.asarray(image, dtype=np.float64)
    h, w = img.shape
    cu, cv, r = start
    reach = band_out + 4.0 * 3.5 + 2.0
    x0, y0, gx, gy, dist, ang = polar_box((h, w), start, reach, lit_direction)
    sel = (dist > r - band_in) & (dist < r + band_out) & (np.abs(ang) < half_arc)
    sel &= img[y0 : y0 + gy.size, x0 : x0 + gx.size] < saturation
    iy, ix = np.nonzero(sel)
    n = int(ix.size)
    if n < 40:
        return None
    # the rendered box: the fitted pixels plus the blur's reach
    m = 4.0 * 3.5 + 2
    bx0, by0 = max(0, int(ix.min() + x0 - m)), max(0, int(iy.min() + y0 - m))
    bx1, by1 = min(w, int(ix.max() + x0 + m) + 1), min(h, int(iy.max() + y0 + m) + 1)
    py, px = iy + y0 - by0, ix + x0 - bx0
    y = img[iy + y0, ix + x0]
    s = SUPERSAMPLE
    sub = (np.arange(s) + 0.5) / s - 0.5
    xs = (np.arange(bx0, bx1, dtype=np.float64)[:, None] + sub[None, :]).ravel()
    ys = (np.arange(by0, by1, dtype=np.float64)[:, None] + sub[None, :]).ravel()
    bw, bh = bx1 - bx0, by1 - by0
    xf, yf = np.asarray(px, np.float64) + bx0, np.asarray(py, np.float64) + by0
    sky_cols = np.column_stack([np.ones(n), (xf - cu) / (r + 1.0), (yf - cv) / (r + 1.0)])
    nk = max(2, math.ceil(2.0 * (half_arc + 0.3) * r / knot_px) + 1)
    knots = np.linspace(-(half_arc + 0.3), half_arc + 0.3, nk)
    nfev = [0]
    last: dict[str, object] = {}

    def columns(p: FloatArray) -> FloatArray:
        u, v, rad, sig, a, th = (float(q) for q in p[:6])
        nx = (xs[None, :] - u) / rad
        ny = (ys[:, None] - v) / rad
        rho2 = nx * nx + ny * ny
        # the limb anti-aliased over a sample's width (the model continuous in u, v, r)
        cover = np.clip((1.0 - np.sqrt(rho2)) * rad * s + 0.5, 0.0, 1.0)
        on = cover > 0.0
        z = np.sqrt(np.clip(1.0 - rho2, 0.0, 1.0))
        sx, sy, sz = math.sin(a) * math.cos(th), math.sin(a) * math.sin(th), math.cos(a)
        mu0 = nx * sx + ny * sy + z * sz
        lit = on & (mu0 > 0.0)
        mu0c = np.where(lit, mu0, 0.0)
        terms: list[FloatArray]
        if law == "minnaert":
            k = float(p[6])
            with np.errstate(divide="ignore", invalid="ignore"):
                val = mu0c**k * np.where(lit, np.maximum(z, 1e-6), 1.0) ** (k - 1.0)
            terms = [np.minimum(np.nan_to_num(val, nan=0.0, posinf=1.6), 1.6)]
        else:
            s1 = np.where(lit, 2.0 * mu0c / np.maximum(mu0c + z, 1e-9), 0.0)
            if law == "ll":
                big_l = float(p[6])
                terms = [big_l * s1 + (1.0 - big_l) * mu0c]
            else:
                terms = [s1, mu0c]
        t = np.arctan2(ny, nx) - th
        t = ((t + math.pi) % (2.0 * math.pi) - math.pi).ravel()
        hat = _hats(t, knots)  # (samples, nk)
        radial: list[FloatArray] = [np.ones(t.size)]
        if rim_px > 0:
            depth = (rad * (1.0 - np.sqrt(rho2))).ravel()
            radial.append(np.clip(1.0 - depth / rim_px, 0.0, 1.0) * on.ravel())
        cols = []
        for term in terms:
            tv = (term * cover).ravel()
            for g in radial:
                tg = tv * g
                for j in range(nk):
                    wj = hat[:, j]
                    if not np.any(wj):
                        continue
                    cols.append(pixel_image(tg * wj, bh, bw, s, sig)[py, px])
        return np.column_stack([*cols, sky_cols])

    def residual(p: FloatArray) -> FloatArray:
        nfev[0] += 1
        a = columns(p)
        coef, *_ = np.linalg.lstsq(a, y, rcond=1e-10)
        res = np.asarray(a @ coef - y)
        last["coef"] = coef
        return res

    p0 = [cu, cv, r, max(0.3, sigma), phase, lit_direction]
    lo = [cu - 4.0, cv - 4.0, 0.85 * r, 0.1, 0.0, lit_direction - 0.5]
    hi = [cu + 4.0, cv + 4.0, 1.15 * r, 4.0, math.pi - 0.05, lit_direction + 0.5]
    if law == "minnaert":
        p0, lo, hi = [*p0, 0.7], [*lo, 0.3], [*hi, 1.2]
    elif law == "ll":
        p0, lo, hi = [*p0, 0.6], [*lo, 0.0], [*hi, 1.0]
    # solved in offsets from the start, in units of ``scale`` (finite-difference steps
    # of 0.02 unit: 0.02 px in the centre)
    scale = np.array([1.0, 1.0, 1.0, 0.5, 0.1, 0.1] + ([0.2] if law != "ll_knot" else []))
    pa = np.clip(np.array(p0), np.array(lo) + 1e-6, np.array(hi) - 1e-6)

    free = np.ones(scale.size, dtype=bool)
    if fix_sun:  # the phase and lit direction held at the given ones
        free[4:6] = False

    def full(q: FloatArray) -> FloatArray:
        out: FloatArray = pa.copy()
        out[free] += q * scale[free]
        return out

    def res_q(q: FloatArray) -> FloatArray:
        return residual(full(q))

    sol = least_squares(
        res_q,
        np.zeros(int(free.sum())),
        bounds=(((np.array(lo) - pa) / scale)[free], ((np.array(hi) - pa) / scale)[free]),
        diff_step=0.02,
        max_nfev=max_nfev,
        xtol=1e-4,
        ftol=1e-6,
        x_scale=1.0,
    )
    p = full(sol.x)
    rms = float(np.sqrt(np.mean(sol.fun**2)))
    lp = float(p[6]) if law != "ll_knot" else math.nan
    return LimbPixelFit(
        float(p[0]),
        float(p[1]),
        float(p[2]),
        float(p[3]),
        float(p[4]),
        float(p[5]),
        lp,
        n,
        rms,
        nfev[0],
    )
