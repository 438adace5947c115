"""Circles through limb points (px): the least-squares circle (:func:`fit_circle`), its
covariance, the terminator-rejecting limb circle (:func:`limb_circle`), the Tukey-weighted
circle (:func:`robust_circle`), and the points' weights and coverage round it."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.biweight import tukey_weights
from skyhold.vision_pi.order_stats import _median, _quantile

FloatArray = NDArray[np.float64]

_COMPILED: tuple[Any, Any, Any] | None
try:  # numba has no wheels for 32-bit ARM (a Pi OS armv7l): numpy there
    from skyhold.vision_pi.circle_fit_kernel import (
        fit_circle_kernel,
        limb_circle_kernel,
        robust_circle_kernel,
    )

    _COMPILED = (robust_circle_kernel, fit_circle_kernel, limb_circle_kernel)
except ImportError:  # pragma: no cover - exercised where numba is missing
    _COMPILED = None
#: the kernels in use (robust, fit, limb circle), or None: numpy
_KERNELS: tuple[Any, Any, Any] | None = _COMPILED


def warm_up() -> None:
    """Load (on a fresh install: compile) the compiled circles now rather than on the
    first frame; a no-op without numba. Compiles the kernels themselves, whichever
    :func:`use_kernels` chose."""
    if _COMPILED is not None:
        robust, fit, limb = _COMPILED
        ring = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
        pts = np.column_stack([np.cos(ring), np.sin(ring)]) * 10.0
        robust(pts, 0.0, 0.0, 10.0, 4.0, 2, np.ones(16), math.nan, 1.0)
        fit(pts)
        limb(pts, 0.0, 0.0, 10.0, 3, False)


def use_kernels(compiled: bool) -> None:
    """The circles (:func:`robust_circle`, :func:`fit_circle`, :func:`limb_circle`) by
    their compiled kernels (when numba has them) or by numpy (as where numba is
    missing; while a service's kernels compile on another thread)."""
    global _KERNELS
    _KERNELS = _COMPILED if compiled else None


def _solve3(m: FloatArray, v: FloatArray) -> tuple[float, float, float] | None:
    """x with m x = v for a 3 x 3 ``m`` (Cramer's rule in floats: a numpy solve costs
    more than the fit's arithmetic), or None when singular."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    p, q, w = v.tolist()
    c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c0 + b * c1 + c * c2
    if not abs(det) > 1e-300:
        return None
    x = (p * c0 + b * (f * w - q * i) + c * (q * h - e * w)) / det
    y = (a * (q * i - f * w) + p * c1 + c * (d * w - q * g)) / det
    z = (a * (e * w - q * h) + b * (q * g - d * w) + p * c2) / det
    return x, y, z


def _kasa_centred(pc: FloatArray) -> tuple[float, float, float]:
    """The algebraic (Kasa) circle through mean-centred (N, 2) points ``pc``: its
    centre (px, in ``pc``'s coordinates) and squared radius (px^2, not clipped), by the
    3 x 3 normal equations (least squares on them where Cramer's rule finds them
    singular)."""
    u = np.empty((3, pc.shape[0]))
    u[0], u[1], u[2] = pc[:, 0], pc[:, 1], 1.0
    b = u[0] * u[0] + u[1] * u[1]
    m = u @ u.T
    sol = _solve3(m, u @ b)
    if sol is None:
        lsq = np.linalg.lstsq(m, u @ b, rcond=None)[0]
        sol = (float(lsq[0]), float(lsq[1]), float(lsq[2]))
    cu, cv = sol[0] / 2.0, sol[1] / 2.0
    return cu, cv, sol[2] + cu * cu + cv * cv


def kasa_circle(points: FloatArray) -> tuple[float, float, float] | None:
    """Algebraic (Kasa) least-squares circle (u, v, r) px through (N, 2) ``points``
    (:func:`fit_circle`'s start); None for fewer than 3 points, all on a line (the
    design's rank below 3, at lstsq's own tolerance) or no real radius."""
    if points.shape[0] < 3:
        return None
    mean = points.mean(axis=0)
    pc = points - mean
    if np.linalg.matrix_rank(np.column_stack([pc, np.ones(pc.shape[0])])) < 3:
        return None
    cu, cv, r2 = _kasa_centred(pc)
    if not r2 > 0.0:
        return None
    return cu + float(mean[0]), cv + float(mean[1]), math.sqrt(r2)


def fit_circle(points: FloatArray) -> tuple[float, float, float]:
    """Least-squares circle through (N, 2) points: algebraic (Kasa) start, then
    Gauss-Newton on the geometric distances. Returns (u, v, r) px.

    Both are solved by their 3 x 3 normal equations (not an N-row lstsq: the detector
    fits a few dozen circles a frame). By the compiled kernel
    (:mod:`skyhold.vision_pi.circle_fit_kernel`) where :func:`use_kernels` chose it,
    except where the Kasa start's equations are singular."""
    if _KERNELS is not None and points.shape[0] >= 3:
        ok, cu, cv, r = _KERNELS[1](np.ascontiguousarray(points, dtype=np.float64))
        if ok:
            return float(cu), float(cv), float(r)
    return _fit_circle_numpy(points)


def _fit_circle_numpy(points: FloatArray) -> tuple[float, float, float]:
    """:func:`fit_circle` in numpy."""
    mean = points.mean(axis=0)
    pc = points - mean
    cu, cv, r2 = _kasa_centred(pc)
    r = math.sqrt(max(r2, 1e-12))
    u = np.empty((3, pc.shape[0]))
    u[2] = 1.0
    for _ in range(5):
        dx, dy = pc[:, 0] - cu, pc[:, 1] - cv
        d = np.maximum(np.hypot(dx, dy), 1e-9)
        u[0], u[1] = dx / d, dy / d  # J = -u^T, so J^T J = u u^T
        step = _solve3(u @ u.T, u @ (d - r))
        if step is None:
            break
        cu, cv, r = cu + step[0], cv + step[1], r + step[2]
        if abs(step[0]) + abs(step[1]) + abs(step[2]) < 1e-6:
            break
    return float(cu + mean[0]), float(cv + mean[1]), float(abs(r))


def circle_covariance(points: FloatArray, cu: float, cv: float, r: float) -> FloatArray:
    """Covariance (3 x 3, px^2) of a least-squares circle (u, v, r) through ``points``:
    s^2 (J^T J)^-1, J the geometric distances' Jacobian and s their RMS residual (3 dof
    taken). On a short arc it is long along the direction that moves the centre towards
    the arc while shrinking the radius, which the arc hardly constrains."""
    dx, dy = points[:, 0] - cu, points[:, 1] - cv
    d = np.maximum(np.hypot(dx, dy), 1e-9)
    jac = np.column_stack([-dx / d, -dy / d, -np.ones_like(d)])
    n = points.shape[0]
    s2 = float(np.sum((d - r) ** 2)) / max(1, n - 3)
    try:
        return np.asarray(s2 * np.linalg.inv(jac.T @ jac))
    except np.linalg.LinAlgError:
        return np.full((3, 3), np.inf)


def angular_coverage(points: FloatArray, cu: float, cv: float, bins: int = 36) -> float:
    """Fraction of the full turn around (cu, cv) covered by the points (0-1)."""
    ang = np.arctan2(points[:, 1] - cv, points[:, 0] - cu)
    idx = ((ang + math.pi) / (2 * math.pi) * bins).astype(np.int64) % bins
    return float(np.unique(idx).size) / bins


def position_angles(
    points: FloatArray, centre: tuple[float, float], direction: float
) -> FloatArray:
    """Position angles (rad) of ``points`` (N, 2) px about ``centre`` (u, v) px, from
    ``direction`` (rad, image angle), wrapped to [-pi, pi)."""
    ang = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0]) - direction
    return np.asarray((ang + math.pi) % (2.0 * math.pi) - math.pi, dtype=np.float64)


def correlation_inflation(points: FloatArray, cu: float, cv: float, r: float) -> float:
    """How much a least-squares centre sigma understates the truth when the circle's
    radial residuals are correlated along the limb: sqrt((1 + rho) / (1 - rho)) for
    their lag-1 autocorrelation rho in position-angle order (an AR(1) sequence's
    variance inflation of a mean), between 1 and sqrt(N)."""
    if int(points.shape[0]) < 4:
        return 1.0
    order = np.argsort(np.arctan2(points[:, 1] - cv, points[:, 0] - cu))
    return lag1_inflation(np.hypot(points[order, 0] - cu, points[order, 1] - cv) - r)


def lag1_inflation(seq: FloatArray) -> float:
    """sqrt((1 + rho) / (1 - rho)) for the lag-1 autocorrelation rho (clipped to
    0..0.99) of ``seq`` (residuals in their order along the limb, less their mean):
    the variance inflation of a mean of an AR(1) sequence, between 1 and sqrt(N); 1
    for fewer than 4 values or none that vary."""
    n = int(seq.shape[0])
    if n < 4:
        return 1.0
    res = seq - seq.mean()
    den = float(res @ res)
    if not den > 0:
        return 1.0
    rho = min(0.99, max(0.0, float(res[1:] @ res[:-1]) / den))
    return min(math.sqrt(n), math.sqrt((1.0 + rho) / (1.0 - rho)))


def arc_weights(points: FloatArray, centre: tuple[float, float], r: float) -> FloatArray:
    """Per limb point, the length of limb (px, at most 1) it stands for: half the
    angular gaps to its neighbours in position angle from ``centre``, times ``r``.

    Why: the rays are the contour's points evenly along it, and a partial Moon's
    contour runs along the terminator too, whose rays from the centre cross the limb
    near the cusps: there the rays crowd (twice the density of the lit direction's on
    the under-exposed half Moons at 640x480), their samples share pixels and their
    errors are correlated, so a circle weighted per ray counts the cusps' pixels twice.
    One vote per pixel of limb: a point's weight is the arc it covers, capped at the
    ~1 px across which its ray's (bilinear) samples draw on the image."""
    n = int(points.shape[0])
    if n < 2:
        return np.ones(n)
    ang = np.arctan2(points[:, 1] - centre[1], points[:, 0] - centre[0])
    order = np.argsort(ang)
    gaps = np.diff(ang[order])
    left = np.concatenate([gaps[:1], gaps])
    right = np.concatenate([gaps, gaps[-1:]])
    out = np.empty(n)
    out[order] = np.minimum(0.5 * (left + right) * r, 1.0)
    return out


def robust_circle(
    points: FloatArray,
    start: tuple[float, float, float],
    c: float = 4.0,
    iterations: int = 8,
    prior: FloatArray | None = None,
    radius_prior: tuple[float, float] | None = None,
) -> tuple[float, float, float, NDArray[np.bool_]]:
    """Circle through ``points`` by iteratively reweighted least squares with Tukey's
    biweight on the radial residuals (``c`` robust sigmas, 1.4826 x MAD about their
    median), Gauss-Newton steps on the geometric distances from ``start`` (u, v, r).
    Edge points pulled by a cloud edge or a mare rim get a small or zero weight
    instead of a hard in/out decision. ``prior``: per point weights (>= 0) the
    biweight's multiply (:func:`~skyhold.vision_pi.disc_limb.limb_weights`).
    ``radius_prior`` = (r0, sigma) px: one more observation r = r0 of variance
    sigma^2 (a point of unit weight has the residuals' robust variance s^2, so the
    prior's weight is s^2 / sigma^2).
    Returns (u, v, r, mask of weight > 0). By the compiled kernel
    (:mod:`skyhold.vision_pi.circle_fit_kernel`) where :func:`use_kernels` chose it,
    else :func:`_robust_circle_numpy`."""
    if _KERNELS is None:
        return _robust_circle_numpy(points, start, c, iterations, prior, radius_prior)
    n = int(points.shape[0])
    cu, cv, r, sel = _KERNELS[0](
        np.ascontiguousarray(points, dtype=np.float64),
        float(start[0]),
        float(start[1]),
        float(start[2]),
        float(c),
        int(iterations),
        np.ones(n) if prior is None else np.ascontiguousarray(prior, dtype=np.float64),
        math.nan if radius_prior is None else float(radius_prior[0]),
        1.0 if radius_prior is None else float(radius_prior[1]),
    )
    return float(cu), float(cv), float(r), sel


def _robust_circle_numpy(
    points: FloatArray,
    start: tuple[float, float, float],
    c: float = 4.0,
    iterations: int = 8,
    prior: FloatArray | None = None,
    radius_prior: tuple[float, float] | None = None,
) -> tuple[float, float, float, NDArray[np.bool_]]:
    """:func:`robust_circle` in numpy (where numba is missing)."""
    cu, cv, r = start
    sel = np.ones(points.shape[0], dtype=bool)
    jt = np.empty((3, points.shape[0]))
    for _ in range(iterations):
        dx, dy = points[:, 0] - cu, points[:, 1] - cv
        dist = np.maximum(np.hypot(dx, dy), 1e-9)
        res = dist - r
        med = _quantile(res, 0.5)
        s = max(0.02, 1.4826 * _quantile(np.abs(res - med), 0.5))
        w = tukey_weights(res - med, c * s)
        if prior is not None:
            w = w * prior
        if int(np.count_nonzero(w)) < 8:
            break
        sel = w > 0
        jt[0], jt[1], jt[2] = dx / dist, dy / dist, 1.0
        normal, rhs = (jt * w) @ jt.T, (jt * w) @ res
        if radius_prior is not None:
            wp = (s / max(radius_prior[1], 1e-6)) ** 2
            normal[2, 2] += wp
            rhs[2] += wp * (radius_prior[0] - r)
        sol = _solve3(normal, rhs)
        if sol is None:
            break
        cu, cv, r = cu + sol[0], cv + sol[1], r + sol[2]
        if abs(sol[0]) + abs(sol[1]) + abs(sol[2]) < 1e-4:
            break
    return cu, cv, r, sel


def limb_circle(
    edges: FloatArray,
    start: tuple[float, float, float],
    iterations: int = 12,
    shrink_only: bool = False,
) -> tuple[float, float, float, NDArray[np.bool_]]:
    """Circle through the limb, rejecting the terminator (edge points inside the disc).

    From ``start``, keep the points no more than a tolerance inside (and three
    tolerances outside) the current circle and refit. The tolerance starts at
    max(1 px, 2 % of r) and then shrinks to three times the robust sigma of the
    residuals of the points used (the terminator is always inward); ``shrink_only``:
    never above the last (on noisy edges a growing tolerance lets a gibbous Moon's
    terminator in, and the circle settles between limb and terminator).
    Returns (u, v, r, mask of the points used). By the compiled kernel where
    :func:`use_kernels` chose it (numpy where one of its fits was singular).
    """
    if _KERNELS is not None:
        ok, cu, cv, r, sel = _KERNELS[2](
            np.ascontiguousarray(edges, dtype=np.float64),
            float(start[0]),
            float(start[1]),
            float(start[2]),
            int(iterations),
            bool(shrink_only),
        )
        if ok:
            return float(cu), float(cv), float(r), sel
    return _limb_circle_numpy(edges, start, iterations, shrink_only)


def _limb_circle_numpy(
    edges: FloatArray,
    start: tuple[float, float, float],
    iterations: int = 12,
    shrink_only: bool = False,
) -> tuple[float, float, float, NDArray[np.bool_]]:
    """:func:`limb_circle` in numpy."""
    cu, cv, r = start
    sel = np.ones(edges.shape[0], dtype=bool)
    tol = max(1.0, 0.02 * r)
    res_used = np.empty(0)
    for it in range(iterations):
        res = np.hypot(edges[:, 0] - cu, edges[:, 1] - cv) - r
        new = (res > -tol) & (res < 3.0 * tol)
        if int(new.sum()) < 8:
            break
        if it >= 1 and bool(np.array_equal(new, sel)):
            # the same points: the fit would return this very circle (moved 0)
            if it >= 2:
                break
            moved = 0.0
        else:
            sel = new
            ncu, ncv, nr = _fit_circle_numpy(edges[sel])
            moved = abs(ncu - cu) + abs(ncv - cv) + abs(nr - r)
            cu, cv, r = ncu, ncv, nr
            used = edges[sel]
            res_used = np.hypot(used[:, 0] - cu, used[:, 1] - cv) - r
        if it >= 1:
            new_tol = max(0.25, 3.0 * 1.4826 * _median(np.abs(res_used)))
            tol = min(tol, new_tol) if shrink_only else new_tol
        if moved < 1e-3 and it >= 2:
            break
    return cu, cv, r, sel
