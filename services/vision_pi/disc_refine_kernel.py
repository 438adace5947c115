"""Compiled (numba) Tukey circle and terminator test of the disc refine.

The same arithmetic as :func:`skyhold.vision_pi.disc_refine._ray_circle_numpy` and
:func:`skyhold.vision_pi.disc_refine._ray_deficit_numpy` (which run where numba is
missing, e.g. 32-bit Pi OS): on ~100 points numpy's per-call overhead is most of their
~0.2 ms a frame; these loops take a few microseconds. They agree with the numpy ones
within 1e-9 px (tests/vision_pi/test_disc_refine.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray


@njit(cache=True)
def _quantile(values: NDArray[np.float64], q: float) -> float:  # pragma: no cover - compiled
    """As :func:`skyhold.vision_pi.order_stats._quantile`: the nearest rank below."""
    n = values.size
    k = min(n - 1, max(0, int(q * (n - 1) + 0.5)))
    return float(np.sort(values)[k])


@njit(cache=True)
def _solve3(
    m: NDArray[np.float64], v: NDArray[np.float64]
) -> tuple[bool, float, float, float]:  # pragma: no cover - compiled
    """As :func:`skyhold.vision_pi.circle_fit._solve3` (Cramer's rule): (ok, x, y, z)."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    p, q, w = v[0], v[1], v[2]
    c0, c1, c2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c0 + b * c1 + c * c2
    if not abs(det) > 1e-300:
        return False, 0.0, 0.0, 0.0
    x = (p * c0 + b * (f * w - q * i) + c * (q * h - e * w)) / det
    y = (a * (q * i - f * w) + p * c1 + c * (d * w - q * g)) / det
    z = (a * (e * w - q * h) + b * (q * g - d * w) + p * c2) / det
    return True, x, y, z


@njit(cache=True)
def ray_circle_kernel(
    points: NDArray[np.float64],
    cu: float,
    cv: float,
    r: float,
    jac: NDArray[np.float64],
    iterations: int,
    c: float,
    prior: NDArray[np.float64],
) -> tuple[
    float, float, float, NDArray[np.bool_], NDArray[np.float64]
]:  # pragma: no cover - compiled
    """:func:`skyhold.vision_pi.disc_refine.ray_circle`, compiled (``prior``: the
    points' weights the biweight's multiply, ones for none)."""
    n = points.shape[0]
    res = np.empty(n)
    for k in range(n):
        res[k] = math.hypot(points[k, 0] - cu, points[k, 1] - cv) - r
    sel = np.ones(n, dtype=np.bool_)
    w = np.empty(n)
    m = np.empty((3, 3))
    v = np.empty(3)
    for _ in range(iterations):
        med = _quantile(res, 0.5)
        s = max(0.02, 1.4826 * _quantile(np.abs(res - med), 0.5))
        scale = 1.0 / (c * s)
        count = 0
        for k in range(n):
            t = (res[k] - med) * scale
            u = max(1.0 - t * t, 0.0)
            w[k] = u * u * prior[k]
            sel[k] = w[k] > 0
            count += sel[k]
        if count < 8:
            break
        m[:, :] = 0.0
        v[:] = 0.0
        for k in range(n):
            for a in range(3):
                ja = jac[a, k] * w[k]
                v[a] += ja * res[k]
                for b in range(3):
                    m[a, b] += ja * jac[b, k]
        ok, du, dv, dr = _solve3(m, v)
        if not ok:
            break
        cu, cv, r = cu + du, cv + dv, r + dr
        for k in range(n):
            res[k] = math.hypot(points[k, 0] - cu, points[k, 1] - cv) - r
        if abs(du) + abs(dv) + abs(dr) < 1e-3:
            break
    return cu, cv, r, sel, res


@njit(cache=True)
def ray_deficit_kernel(
    res: NDArray[np.float64],
    kept: NDArray[np.bool_],
    t2: NDArray[np.float64],
    base: NDArray[np.float64],
) -> tuple[float, float]:  # pragma: no cover - compiled
    """:func:`skyhold.vision_pi.disc_refine.ray_deficit` on its templates ``t2`` (J, N)
    and circle basis ``base`` (3, N), compiled: (d px, its sigma px). Plain loops (no
    matrix products: numba's need SciPy's BLAS)."""
    n_dir, n = t2.shape
    mm = np.zeros((3, 3))
    for k in range(n):
        if kept[k]:
            for a in range(3):
                for b in range(3):
                    mm[a, b] += base[a, k] * base[b, k]
    a0, b0, c0 = mm[0, 0], mm[0, 1], mm[0, 2]
    d0, e0, f0 = mm[1, 0], mm[1, 1], mm[1, 2]
    g0, h0, i0 = mm[2, 0], mm[2, 1], mm[2, 2]
    k00, k01, k02 = e0 * i0 - f0 * h0, f0 * g0 - d0 * i0, d0 * h0 - e0 * g0
    det = a0 * k00 + b0 * k01 + c0 * k02
    if not abs(det) > 1e-300:
        return 0.0, math.inf
    inv = np.empty((3, 3))
    inv[0, 0], inv[0, 1], inv[0, 2] = k00, c0 * h0 - b0 * i0, b0 * f0 - c0 * e0
    inv[1, 0], inv[1, 1], inv[1, 2] = k01, a0 * i0 - c0 * g0, c0 * d0 - a0 * f0
    inv[2, 0], inv[2, 1], inv[2, 2] = k02, b0 * g0 - a0 * h0, a0 * e0 - b0 * d0
    inv /= det
    # per direction: the template less its projection on the basis, on the kept rays
    best, best_j, best_d, best_n2 = -math.inf, 0, 0.0, 1.0
    tj = np.empty(n)
    proj = np.empty(3)
    for j in range(n_dir):
        bt = np.zeros(3)
        for k in range(n):
            if kept[k]:
                for a in range(3):
                    bt[a] += base[a, k] * t2[j, k]
        for a in range(3):
            proj[a] = inv[a, 0] * bt[0] + inv[a, 1] * bt[1] + inv[a, 2] * bt[2]
        nn, tr = 0.0, 0.0
        for k in range(n):
            if kept[k]:
                t = t2[j, k] - (proj[0] * base[0, k] + proj[1] * base[1, k] + proj[2] * base[2, k])
                nn += t * t
                tr += t * res[k]
        nn = max(nn, 1e-12)
        d = -tr / nn
        score = d * math.sqrt(nn)
        if score > best:
            best, best_j, best_d, best_n2 = score, j, d, nn
    # what the circle correction and that deficit leave, on the kept rays
    br = np.zeros(3)
    bt = np.zeros(3)
    for k in range(n):
        if kept[k]:
            for a in range(3):
                br[a] += base[a, k] * res[k]
                bt[a] += base[a, k] * t2[best_j, k]
    coef = np.empty(3)
    for a in range(3):
        coef[a] = inv[a, 0] * br[0] + inv[a, 1] * br[1] + inv[a, 2] * br[2]
        proj[a] = inv[a, 0] * bt[0] + inv[a, 1] * bt[1] + inv[a, 2] * bt[2]
    m = 0
    for k in range(n):
        if kept[k]:
            fit = coef[0] * base[0, k] + coef[1] * base[1, k] + coef[2] * base[2, k]
            t = t2[best_j, k] - (proj[0] * base[0, k] + proj[1] * base[1, k] + proj[2] * base[2, k])
            tj[m] = res[k] - fit + best_d * t
            m += 1
    left = tj[:m]
    spread = 1.4826 * np.median(np.abs(left - np.median(left)))
    return best_d, float(spread) / math.sqrt(best_n2)
