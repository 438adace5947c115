"""Compiled (numba) Tukey-weighted circle of the detector's limb points.

The same arithmetic as :func:`skyhold.vision_pi.circle_fit._robust_circle_numpy` (which
runs where numba is missing, e.g. 32-bit Pi OS): on the 50-300 limb points of a frame
numpy's per-call overhead is most of its ~0.2-0.4 ms a call, and a partial Moon's
detection calls it five times or more. They agree within 1e-9 px
(tests/vision_pi/test_circle_fit.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from skyhold.vision_pi.disc_refine_kernel import _quantile, _solve3


@njit(cache=True)
def _add_normal(
    m: NDArray[np.float64], v: NDArray[np.float64], a: float, b: float, w: float, y: float
) -> None:  # pragma: no cover - compiled
    """Add one row (a, b, 1) of weight ``w`` and value ``y`` to the normal equations
    ``m`` (upper triangle) x = ``v``."""
    wa, wb = a * w, b * w
    m[0, 0] += wa * a
    m[0, 1] += wa * b
    m[0, 2] += wa
    m[1, 1] += wb * b
    m[1, 2] += wb
    m[2, 2] += w
    v[0] += wa * y
    v[1] += wb * y
    v[2] += w * y


@njit(cache=True)
def _solve_normal(
    m: NDArray[np.float64], v: NDArray[np.float64]
) -> tuple[bool, float, float, float]:  # pragma: no cover - compiled
    """:func:`_solve3` of the normal equations whose upper triangle ``m`` holds, then
    cleared with ``v`` for the next."""
    m[1, 0], m[2, 0], m[2, 1] = m[0, 1], m[0, 2], m[1, 2]
    out = _solve3(m, v)
    m[:, :] = 0.0
    v[:] = 0.0
    return out


@njit(cache=True)
def robust_circle_kernel(
    points: NDArray[np.float64],
    cu: float,
    cv: float,
    r: float,
    c: float,
    iterations: int,
    prior: NDArray[np.float64],
    r0: float,
    r_sigma: float,
) -> tuple[float, float, float, NDArray[np.bool_]]:  # pragma: no cover - compiled
    """:func:`skyhold.vision_pi.circle_fit.robust_circle`, compiled: ``prior`` the
    points' weights (ones for none), (``r0``, ``r_sigma``) px the radius prior (NaN
    ``r0``: none)."""
    n = points.shape[0]
    sel = np.ones(n, dtype=np.bool_)
    if n < 8:  # the numpy loop stops at its first weights: fewer than 8 non-zero
        return cu, cv, r, sel
    res = np.empty(n)
    dev = np.empty(n)
    w = np.empty(n)
    ux = np.empty(n)
    uy = np.empty(n)
    m = np.zeros((3, 3))
    v = np.zeros(3)
    for _ in range(iterations):
        for k in range(n):
            dx, dy = points[k, 0] - cu, points[k, 1] - cv
            dist = max(math.hypot(dx, dy), 1e-9)
            res[k] = dist - r
            ux[k], uy[k] = dx / dist, dy / dist
        med = _quantile(res, 0.5)
        for k in range(n):
            dev[k] = abs(res[k] - med)
        s = max(0.02, 1.4826 * _quantile(dev, 0.5))
        scale = c * s
        count = 0
        for k in range(n):
            u = (res[k] - med) / scale
            w[k] = (1.0 - u * u) ** 2 * prior[k] if abs(u) < 1.0 else 0.0
            count += w[k] != 0.0
        if count < 8:
            break
        for k in range(n):
            sel[k] = w[k] > 0.0
            _add_normal(m, v, ux[k], uy[k], w[k], res[k])
        if not math.isnan(r0):
            wp = (s / max(r_sigma, 1e-6)) ** 2
            m[2, 2] += wp
            v[2] += wp * (r0 - r)
        ok, du, dv, dr = _solve_normal(m, v)
        if not ok:
            break
        cu, cv, r = cu + du, cv + dv, r + dr
        if abs(du) + abs(dv) + abs(dr) < 1e-4:
            break
    return cu, cv, r, sel


@njit(cache=True)
def _median(values: NDArray[np.float64]) -> float:  # pragma: no cover - compiled
    """As :func:`skyhold.vision_pi.order_stats._median` (n > 0)."""
    s = np.sort(values)
    n = s.size
    k = n // 2
    if n % 2:
        return float(s[k])
    return 0.5 * (float(s[k - 1]) + float(s[k]))


@njit(cache=True)
def fit_circle_kernel(
    points: NDArray[np.float64],
) -> tuple[bool, float, float, float]:  # pragma: no cover - compiled
    """:func:`skyhold.vision_pi.circle_fit.fit_circle`, compiled: (ok, u, v, r); ok
    False where the Kasa start's normal equations are singular (the numpy version then
    takes their least-squares solution)."""
    n = points.shape[0]
    mu = 0.0
    mv = 0.0
    for k in range(n):
        mu += points[k, 0]
        mv += points[k, 1]
    mu /= n
    mv /= n
    m = np.zeros((3, 3))
    v = np.zeros(3)
    for k in range(n):
        x, y = points[k, 0] - mu, points[k, 1] - mv
        _add_normal(m, v, x, y, 1.0, x * x + y * y)
    ok, s0, s1, s2 = _solve_normal(m, v)
    if not ok:
        return False, 0.0, 0.0, 0.0
    cu, cv = s0 / 2.0, s1 / 2.0
    r = math.sqrt(max(s2 + cu * cu + cv * cv, 1e-12))
    for _ in range(5):
        for k in range(n):
            dx, dy = points[k, 0] - mu - cu, points[k, 1] - mv - cv
            d = max(math.hypot(dx, dy), 1e-9)
            _add_normal(m, v, dx / d, dy / d, 1.0, d - r)
        ok, du, dv, dr = _solve_normal(m, v)
        if not ok:
            break
        cu, cv, r = cu + du, cv + dv, r + dr
        if abs(du) + abs(dv) + abs(dr) < 1e-6:
            break
    return True, cu + mu, cv + mv, abs(r)


@njit(cache=True)
def limb_circle_kernel(
    edges: NDArray[np.float64],
    cu: float,
    cv: float,
    r: float,
    iterations: int,
    shrink_only: bool,
) -> tuple[bool, float, float, float, NDArray[np.bool_]]:  # pragma: no cover - compiled
    """:func:`skyhold.vision_pi.circle_fit.limb_circle`, compiled: (ok, u, v, r, mask of
    the points used); ok False where a least-squares fit met singular normal equations
    (the numpy version runs instead)."""
    n = edges.shape[0]
    sel = np.ones(n, dtype=np.bool_)
    new = np.empty(n, dtype=np.bool_)
    res = np.empty(n)
    tol = max(1.0, 0.02 * r)
    res_used = np.empty(0)
    for it in range(iterations):
        count = 0
        for k in range(n):
            res[k] = math.hypot(edges[k, 0] - cu, edges[k, 1] - cv) - r
            new[k] = res[k] > -tol and res[k] < 3.0 * tol
            count += new[k]
        if count < 8:
            break
        same = True
        for k in range(n):
            if new[k] != sel[k]:
                same = False
                break
        if it >= 1 and same:
            if it >= 2:
                break
            moved = 0.0
        else:
            sel[:] = new
            used = edges[sel]
            ok, ncu, ncv, nr = fit_circle_kernel(used)
            if not ok:
                return False, cu, cv, r, sel
            moved = abs(ncu - cu) + abs(ncv - cv) + abs(nr - r)
            cu, cv, r = ncu, ncv, nr
            res_used = np.empty(used.shape[0])
            for k in range(used.shape[0]):
                res_used[k] = abs(math.hypot(used[k, 0] - cu, used[k, 1] - cv) - r)
        if it >= 1:
            new_tol = max(0.25, 3.0 * 1.4826 * _median(res_used))
            tol = min(tol, new_tol) if shrink_only else new_tol
        if moved < 1e-3 and it >= 2:
            break
    return True, cu, cv, r, sel
