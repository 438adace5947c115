"""Compiled (numba) edge search of the step + ramp limb model, one ray at a time.

The same search as :func:`skyhold.vision_pi.step_ramp._step_ramp_search_numpy`: per ray
and blur, 7 candidate edges within max(``search_px``, sigma) of the steepest fall, 5
around the best at half the spacing, a parabola through the residuals. Per candidate
the linear parameters (step height, constant, inner ramp slope) are solved by their
3 x 3 normal equations. Phi and the ramp by linear interpolation in 1/64-sigma tables
(float64 here, float32 in the numpy path; the two agree within 1e-3 px,
tests/vision_pi/test_detector.py).
numpy's per-call overhead was ~0.6 ms of a ~1.2 ms search on 96 rays; this loop does
the ~20 k model evaluations in a few tens of microseconds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

Z_STEP = 1.0 / 64.0
Z_MAX = 12.0
_Z = np.arange(-Z_MAX, Z_MAX + Z_STEP / 2, Z_STEP)
_ERF = np.array([math.erf(z / math.sqrt(2.0)) for z in _Z])
#: the blurred unit step Phi(z) and the blurred unit ramp z Phi(z) + phi(z), at
#: z = -Z_MAX + k Z_STEP (linear interpolation between: < 2e-5 of the step)
STEP_TABLE = 0.5 * (1.0 + _ERF)
RAMP_TABLE = _Z * STEP_TABLE + np.exp(-0.5 * _Z * _Z) / math.sqrt(2.0 * math.pi)


@njit(cache=True)
def _sse(
    xw: NDArray[np.float64],
    yw: NDArray[np.float64],
    ww: NDArray[np.float64],
    n: int,
    c: float,
    sigma: float,
    full_model: bool,
) -> tuple[float, float]:
    """(residual sum of squares, step height) of ray ``n``'s window with the edge at
    ``c`` px and blur ``sigma`` px (``full_model`` False: the step alone)."""
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    b0 = b1 = b2 = yy = 0.0
    scale = 1.0 / (sigma * Z_STEP)
    top = STEP_TABLE.shape[0] - 2
    for i in range(xw.shape[1]):
        w = ww[n, i]
        if w == 0.0:
            continue
        f = (c - xw[n, i]) * scale + Z_MAX / Z_STEP
        f = min(max(f, 0.0), top + 0.999)
        q = int(f)
        f -= q
        st = STEP_TABLE[q] + f * (STEP_TABLE[q + 1] - STEP_TABLE[q])
        rp = sigma * (RAMP_TABLE[q] + f * (RAMP_TABLE[q + 1] - RAMP_TABLE[q]))
        y = yw[n, i]
        m00 += st * st
        m01 += st
        m02 += st * rp
        m11 += 1.0
        m12 += rp
        m22 += rp * rp
        b0 += st * y
        b1 += y
        b2 += rp * y
        yy += y * y
    if not full_model:
        if m00 <= 1e-12:
            return yy, 0.0
        return yy - b0 * b0 / m00, b0 / m00
    c00 = m11 * m22 - m12 * m12
    c01 = m02 * m12 - m01 * m22
    c02 = m01 * m12 - m02 * m11
    c11 = m00 * m22 - m02 * m02
    c12 = m01 * m02 - m00 * m12
    c22 = m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    if abs(det) <= 1e-12:
        return yy, 0.0
    x0 = (c00 * b0 + c01 * b1 + c02 * b2) / det
    x1 = (c01 * b0 + c11 * b1 + c12 * b2) / det
    x2 = (c02 * b0 + c12 * b1 + c22 * b2) / det
    return yy - (x0 * b0 + x1 * b1 + x2 * b2), x0


@njit(cache=True)
def step_ramp_search(
    xw: NDArray[np.float64],
    yw: NDArray[np.float64],
    ww: NDArray[np.float64],
    e0: NDArray[np.float64],
    sigmas: NDArray[np.float64],
    search_px: float,
    full_model: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Edge (px), residual sum of squares, step height and validity, each (N, S), for
    rays with window samples ``xw, yw, ww`` (N, W), steepest falls ``e0`` (N,) and
    blurs ``sigmas`` (S,); ``full_model`` False fits the blurred step alone (no constant,
    no ramp: for noisy limbs)."""
    nr, ns = xw.shape[0], sigmas.shape[0]
    e = np.zeros((nr, ns))
    sse_out = np.zeros((nr, ns))
    h_out = np.zeros((nr, ns))
    ok = np.zeros((nr, ns), dtype=np.bool_)
    s1 = np.empty(7)
    h1 = np.empty(7)
    s2 = np.empty(5)
    h2 = np.empty(5)
    for n in range(nr):
        for k in range(ns):
            sg = sigmas[k]
            half = max(search_px, sg)
            centre = e0[n]
            j = 0
            for q in range(7):
                s1[q], h1[q] = _sse(xw, yw, ww, n, centre + half * (-1.0 + q / 3.0), sg, full_model)
                if s1[q] < s1[j]:
                    j = q
            valid = 0 < j < 6
            spacing = half / 3.0
            centre = centre + half * (-1.0 + min(max(j, 1), 5) / 3.0)
            half = spacing
            j = 0
            for q in range(5):
                s2[q], h2[q] = _sse(xw, yw, ww, n, centre + half * (-1.0 + q / 2.0), sg, full_model)
                if s2[q] < s2[j]:
                    j = q
            jc = min(max(j, 1), 3)
            spacing = half / 2.0
            lo, mid, hi = s2[jc - 1], s2[jc], s2[jc + 1]
            den = lo - 2.0 * mid + hi
            frac = 0.5 * (lo - hi) / den if den > 0 else 0.0
            frac = min(max(frac, -1.0), 1.0)
            e[n, k] = centre + half * (-1.0 + jc / 2.0) + frac * spacing
            sse_out[n, k] = mid
            h_out[n, k] = h2[jc]
            ok[n, k] = valid and h2[jc] > 0
    return e, sse_out, h_out, ok
