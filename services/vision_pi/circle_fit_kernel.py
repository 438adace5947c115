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
    m = np.empty((3, 3))
    v = np.empty(3)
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
        m[:, :] = 0.0
        v[:] = 0.0
        for k in range(n):
            sel[k] = w[k] > 0.0
            j0, j1 = ux[k] * w[k], uy[k] * w[k]
            m[0, 0] += j0 * ux[k]
            m[0, 1] += j0 * uy[k]
            m[0, 2] += j0
            m[1, 1] += j1 * uy[k]
            m[1, 2] += j1
            m[2, 2] += w[k]
            v[0] += j0 * res[k]
            v[1] += j1 * res[k]
            v[2] += w[k] * res[k]
        m[1, 0], m[2, 0], m[2, 1] = m[0, 1], m[0, 2], m[1, 2]
        if not math.isnan(r0):
            wp = (s / max(r_sigma, 1e-6)) ** 2
            m[2, 2] += wp
            v[2] += wp * (r0 - r)
        ok, du, dv, dr = _solve3(m, v)
        if not ok:
            break
        cu, cv, r = cu + du, cv + dv, r + dr
        if abs(du) + abs(dv) + abs(dr) < 1e-4:
            break
    return cu, cv, r, sel
