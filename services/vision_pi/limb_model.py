"""Limb-model fit for a partial Moon (pure, no I/O): a blurred, limb-darkened disc edge
fitted to the pixels of the lit limb by variable projection (see :func:`fit_limb_model`).

Used by :mod:`skyhold.vision_pi.detector` for every phase but the full disc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LimbModelFit:
    """Result of :func:`fit_limb_model`: centre and radius (px), blur sigma (px, PSF and
    pixel together), limb-darkening coefficient, pixels used, RMS residual (DN)."""

    u: float
    v: float
    radius: float
    sigma: float
    limb_darkening: float
    pixels: int
    rms_dn: float


_GRID = 0.05  # px, the 1-D edge profile's sampling
LD_MAX = 0.95  # the limb-darkening coefficient's upper bound
SIGMA_MAX = 4.0  # px, the blur sigma's upper bound (lower: 0.3)
#: a rejected step whose Gauss-Newton model promised less than this decrease of the
#: cost, in units of the residual variance (a chi^2 of 0.1: the parameters within ~0.3
#: standard errors of the minimum along the step), ends the fit: further lam x 10
#: retries only shrink a step already within the noise (2592x1944 half Moon: 24 %
#: fewer profile tables, centre RMS 0.0437 -> 0.0439 px over 40 tracked frames)
_CHI2_TOL = 0.1


def _grid(lo: float, hi: float, sigma: float) -> FloatArray:
    """A fixed grid (multiples of 0.05 px, so the profile is smooth in d) covering
    [lo, hi] plus the blur kernel's reach."""
    reach = 5.0 * sigma + 2.0 * _GRID
    x0 = _GRID * math.floor((lo - reach) / _GRID)
    return np.asarray(
        x0 + _GRID * np.arange(math.ceil((hi + reach - x0) / _GRID) + 1), dtype=np.float64
    )


def _edge_tables(
    x: FloatArray, r: float, sigma: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The 1-D convolutions across a locally straight limb at the grid ``x`` (signed
    distance, negative inside): the disc (1 inside), its limb-darkening part (1 - mu
    inside, mu of a sphere of radius ``r``) and the inward ramp (-x inside), each
    blurred by a Gaussian of ``sigma`` px."""
    inside = x < 0.0
    g, m = _kernel(sigma)
    disc, ramp = _step_tables(x, inside, g, m)
    return disc, _dark_table(x, r, g), ramp


def _kernel(sigma: float) -> tuple[FloatArray, NDArray[np.int64]]:
    """The Gaussian of ``sigma`` px sampled on the grid to 5 sigma (unit sum), and its
    offsets (samples)."""
    n = math.ceil(5.0 * sigma / _GRID)
    m = np.arange(-n, n + 1)
    g = np.exp(-0.5 * (_GRID * m / sigma) ** 2)
    return g / g.sum(), m


def _dark_table(x: FloatArray, r: float, g: FloatArray) -> FloatArray:
    """The limb-darkening part of :func:`_edge_tables` (1 - mu inside a sphere of radius
    ``r`` px, 0 outside) blurred by the kernel ``g``, on the grid ``x``."""
    # (np.minimum / np.maximum, not np.clip: ~9 us of call overhead each, ~50 a frame)
    s = np.maximum(1.0 + np.minimum(x, 0.0) / r, 0.0)  # <= 1 already
    mu = np.sqrt(np.minimum(np.maximum(1.0 - s * s, 0.0), 1.0))
    return np.asarray(np.convolve(np.where(x < 0.0, 1.0 - mu, 0.0), g, mode="same"))


def _step_tables(
    x: FloatArray, inside: NDArray[np.bool_], g: FloatArray, m: NDArray[np.int64]
) -> tuple[FloatArray, FloatArray]:
    """The blurred step (1 inside) and inward ramp (-x inside) on the grid ``x`` by
    tail sums of the kernel ``g`` (offsets ``m`` samples) instead of convolutions: at
    sample i, with j0 the first sample outside, the step is the kernel's sum over
    offsets >= i - j0 + 1 and the ramp is -x_i times that plus GRID x the sum of
    offset x kernel there (the grid reaches the kernel's half-width beyond the
    pixels, so the zero padding of a convolution does not differ)."""
    n = int(m[-1])
    tail = np.concatenate([np.cumsum(g[::-1])[::-1], [0.0]])
    tail_m = np.concatenate([np.cumsum((m * g)[::-1])[::-1], [0.0]])
    j0 = int(np.count_nonzero(inside))  # x is increasing: inside is a prefix
    k = np.minimum(np.maximum(np.arange(x.size) - j0 + 1 + n, 0), 2 * n + 1)
    disc = tail[k]
    ramp = -x * disc + _GRID * tail_m[k]
    return np.asarray(disc), np.asarray(ramp)


class _Lerp:
    """Linear interpolation of tables on one uniform grid (start ``x0``, ``n`` points)
    at fixed points ``q``, and the interpolant's slope there."""

    def __init__(self, x0: float, n: int, q: FloatArray) -> None:
        f = (q - x0) / _GRID
        i = np.minimum(np.maximum(np.floor(f).astype(np.int64), 0), n - 2)
        self.i, self.w = i, f - i

    def value(self, table: FloatArray) -> FloatArray:
        a, b = table[self.i], table[self.i + 1]
        return np.asarray(a + self.w * (b - a))

    def slope(self, table: FloatArray) -> FloatArray:
        return np.asarray((table[self.i + 1] - table[self.i]) / _GRID)


@dataclass(frozen=True)
class _Eval:
    """The model at one parameter vector, kept for its Jacobian: offsets of the pixels
    from the centre (dx, dy) and their distance, the profile tables on their grid, the
    interpolation at the pixels, the linear part's orthonormal basis Q and its coefficients."""

    dx: FloatArray
    dy: FloatArray
    dst: FloatArray
    grid: FloatArray
    dark: FloatArray
    ptab: FloatArray
    ramp: FloatArray
    lerp: _Lerp
    q: FloatArray
    coef: FloatArray


def _sector_box(
    r_in: float, r_out: float, direction: float, half_arc: float
) -> tuple[float, float, float, float]:
    """The bounding box (x0, y0, x1, y1) px, relative to the centre and grown by 1 px,
    of the annulus ``r_in`` to ``r_out`` px within ``half_arc`` rad of ``direction``:
    every pixel the band selection can keep lies in it (the selection is the same as
    over the disc's whole box, at a third to a half of the pixels for a half Moon)."""
    r_in = max(0.0, r_in)
    if half_arc >= math.pi:
        return -r_out - 1.0, -r_out - 1.0, r_out + 1.0, r_out + 1.0
    lo, hi = direction - half_arc, direction + half_arc
    angles = [lo, hi]
    k = math.ceil(lo / (0.5 * math.pi))
    while k * 0.5 * math.pi <= hi:  # the axis crossings within the arc
        angles.append(k * 0.5 * math.pi)
        k += 1
    xs = [rho * math.cos(a) for a in angles for rho in (r_in, r_out)]
    ys = [rho * math.sin(a) for a in angles for rho in (r_in, r_out)]
    return min(xs) - 1.0, min(ys) - 1.0, max(xs) + 1.0, max(ys) + 1.0


def fit_limb_model(
    image: NDArray[np.float32],
    start: tuple[float, float, float],
    lit_direction: float,
    half_arc: float,
    lit_mask: NDArray[np.bool_],
    radius_prior: tuple[float, float] | None = None,
    band_in: float = 4.0,
    band_out: float = 4.0,
    blur: tuple[float, float] = (1.0, 0.3),
    max_pixels: int = 0,
    tol_px: float = 1e-3,
    max_iter: int = 25,
) -> LimbModelFit | None:
    """Least-squares fit of a blurred, limb-darkened disc edge to the pixels of the lit
    limb (within ``half_arc`` rad of ``lit_direction``, ``band_in`` px inside to
    ``band_out`` px outside the ``start`` circle (u, v, r) px).

    Model per pixel: ``sky + B(t) x P(d) + C(t) x Q(d)``, d the pixel's distance from the
    limb, P the blurred limb-darkened edge of :func:`_edge_tables` (free: centre, radius,
    blur sigma, limb darkening; started at ``blur`` = (sigma, ld)), Q the blurred inward
    ramp, B and C quadratics in the position angle t (so albedo that varies along the limb
    does not move the centre) and sky a constant; the linear ones are solved at each step
    (variable projection). Solver: Levenberg-Marquardt on the 5 nonlinear parameters with
    the analytic Jacobian (Kaufman's projection; the chain rule through the tabulated
    profile, whose radius and sigma derivatives are differences of 1-D tables), stopped when
    a step moves the centre and radius by less than ``tol_px``. Pixels whose ray ``band_in +
    2`` px further inside leaves ``lit_mask`` (a thin horn, the terminator) are left out;
    ``max_pixels`` > 0 keeps an evenly spread subset of that many. ``radius_prior`` (r0,
    sigma_r) px adds (r - r0) / sigma_r, in units of the residual noise, to the cost.
    Returns None when too few pixels or the fit fails.
    """
    cu, cv, r = start
    h, w = image.shape
    bx0, by0, bx1, by1 = _sector_box(r - band_in, r + band_out, lit_direction, half_arc)
    x0, y0 = max(0, math.floor(cu + bx0)), max(0, math.floor(cv + by0))
    x1, y1 = min(w, math.ceil(cu + bx1) + 1), min(h, math.ceil(cv + by1) + 1)
    gx = np.arange(x0, x1, dtype=np.float64) - cu
    gy = np.arange(y0, y1, dtype=np.float64) - cv
    dist = np.hypot(gx[None, :], gy[:, None])
    sel = (dist > r - band_in) & (dist < r + band_out)
    iy, ix = np.nonzero(sel)
    ex, ey = gx[ix], gy[iy]
    ang = np.arctan2(ey, ex) - lit_direction
    ang = (ang + math.pi) % (2.0 * math.pi) - math.pi
    keep = np.abs(ang) < half_arc
    ix, iy, ang, rr = ix[keep], iy[keep], ang[keep], dist[iy[keep], ix[keep]]
    # the inner end of the band must be lit: no horn, no terminator
    depth = (r - band_in - 2.0) / np.maximum(rr, 1e-9)
    jx = np.rint(cu + (ix + x0 - cu) * depth).astype(np.int64)
    jy = np.rint(cv + (iy + y0 - cv) * depth).astype(np.int64)
    ok = (jx >= 0) & (jx < w) & (jy >= 0) & (jy < h)
    lit = np.zeros(ok.shape, dtype=bool)
    lit[ok] = lit_mask[jy[ok], jx[ok]]
    ix, iy, ang = ix[lit], iy[lit], ang[lit]
    if max_pixels > 0 and ix.size > max_pixels:
        pick = np.linspace(0, ix.size - 1, max_pixels).round().astype(np.int64)
        ix, iy, ang = ix[pick], iy[pick], ang[pick]
    n = int(ix.size)
    if n < 30:
        return None
    xs, ys, t = (ix + x0).astype(np.float64), (iy + y0).astype(np.float64), ang / half_arc
    y = image[iy + y0, ix + x0].astype(np.float64)
    tt = np.column_stack([np.ones(n), t, t * t])
    lo = np.array([cu - 3.0, cv - 3.0, 0.8 * r, 0.3, 0.0])
    hi = np.array([cu + 3.0, cv + 3.0, 1.2 * r, SIGMA_MAX, LD_MAX])

    def evaluate(p: FloatArray) -> tuple[FloatArray, _Eval] | None:
        u, v, rad, sig, ld = (float(q) for q in p)
        dx, dy = xs - u, ys - v
        dst = np.hypot(dx, dy)
        dd = dst - rad + sig * sig / (2.0 * rad)
        grid = _grid(float(dd.min()), float(dd.max()), sig)
        disc, dark, ramp = _edge_tables(grid, rad, sig)
        lerp = _Lerp(float(grid[0]), grid.size, dd)
        ptab = disc - ld * dark
        prof, rmp = lerp.value(ptab), lerp.value(ramp)
        a = np.empty((n, 7))
        a[:, 0] = 1.0
        a[:, 1:4] = prof[:, None] * tt
        a[:, 4:7] = rmp[:, None] * tt
        # orthonormal basis of the linear part by Cholesky of its 7 x 7 normal matrix
        # (half the cost of an explicit thin QR of the n x 7 matrix); q = a L^-T
        try:
            linv = np.linalg.inv(np.linalg.cholesky(a.T @ a))
        except np.linalg.LinAlgError:
            return None
        q = a @ linv.T
        coef = linv.T @ (q.T @ y)
        res = np.asarray(a @ coef - y)
        if not np.all(np.isfinite(res)):
            return None
        state = _Eval(dx, dy, dst, grid, dark, ptab, ramp, lerp, q, coef)
        return res, state

    def jacobian(p: FloatArray, st: _Eval) -> FloatArray:
        _, _, rad, sig, ld = (float(q) for q in p)
        lerp, coef = st.lerp, st.coef
        b, c = tt @ coef[1:4], tt @ coef[4:7]
        m_dd = b * lerp.slope(st.ptab) + c * lerp.slope(st.ramp)
        er, es = 1e-3 * rad, 1e-3
        dark_r = _dark_table(st.grid, rad + er, _kernel(sig)[0])  # disc, ramp: no r
        disc_s, dark_s, ramp_s = _edge_tables(st.grid, rad, sig + es)
        jac = np.empty((n, 5))
        jac[:, 0] = -m_dd * st.dx / st.dst
        jac[:, 1] = -m_dd * st.dy / st.dst
        jac[:, 2] = m_dd * (-1.0 - sig * sig / (2.0 * rad * rad)) - b * ld * lerp.value(
            (dark_r - st.dark) / er
        )
        jac[:, 3] = (
            m_dd * sig / rad
            + b * lerp.value((disc_s - ld * dark_s - st.ptab) / es)
            + c * lerp.value((ramp_s - st.ramp) / es)
        )
        jac[:, 4] = -b * lerp.value(st.dark)
        q = st.q
        return np.asarray(jac - q @ (q.T @ jac))  # Kaufman: project out the linear part

    def prior_res(p: FloatArray, scale: float) -> float:
        if radius_prior is None:
            return 0.0
        return scale * (float(p[2]) - radius_prior[0]) / radius_prior[1]

    p = np.clip(np.array([cu, cv, r, blur[0], blur[1]]), lo, hi)
    ev = evaluate(p)
    if ev is None:
        return None
    res, st = ev
    lam = 1e-3
    for _ in range(max_iter):
        scale = max(1e-6, float(np.std(res)))
        cost = float(res @ res) + prior_res(p, scale) ** 2
        jac = jacobian(p, st)
        jtj = jac.T @ jac
        grad = jac.T @ res
        if radius_prior is not None:
            pr = scale / radius_prior[1]
            jtj[2, 2] += pr * pr
            grad[2] += pr * prior_res(p, scale)
        diag = np.maximum(np.diag(jtj), 1e-12)
        step_px = math.inf
        converged = False
        for _ in range(8):
            try:
                delta = -np.linalg.solve(jtj + lam * np.diag(diag), grad)
            except np.linalg.LinAlgError:
                return None
            cand = np.minimum(np.maximum(p + delta, lo), hi)
            if lam <= 1e-2 and float(np.max(np.abs(cand - p)[:4])) < 0.5 * tol_px:
                converged = True  # the (nearly Gauss-Newton) step is below the tolerance
                break
            ev = evaluate(cand)
            if ev is not None:
                new_cost = float(ev[0] @ ev[0]) + prior_res(cand, scale) ** 2
                if new_cost <= cost:
                    step_px = float(np.max(np.abs(cand - p)[:4]))
                    p, (res, st) = cand, ev
                    lam = max(1e-7, 0.1 * lam)
                    break
                d = cand - p
                gain = -float(grad @ d + 0.5 * d @ jtj @ d)  # predicted cost decrease
                if 0.0 <= gain < _CHI2_TOL * scale * scale:
                    converged = True  # within the cost's noise of its minimum
                    break
            lam *= 10.0
        else:
            break  # no step lowers the cost: at the minimum (or stuck)
        if converged or step_px < tol_px:
            break
    if not np.all(np.isfinite(p)):
        return None
    rms = float(np.sqrt(np.mean(res**2)))
    return LimbModelFit(float(p[0]), float(p[1]), float(p[2]), float(p[3]), float(p[4]), n, rms)
