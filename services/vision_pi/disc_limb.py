"""A full disc's limb points by their step heights (pure): their weights, and the
heights' fall towards a terminator (:func:`shading_fall`).

A limb point's edge position, fitted to a blurred step of height ``a`` over noise of
sigma ``n`` (DN), has a standard error proportional to ``n / a``: its inverse-variance
weight goes as ``a^2``. At full phase the shading is the same all round the limb, so
the highlands' step is one height everywhere; only an albedo or transmission change
within the profile's window lowers it. A dark mare at or just inside the limb does,
and it also moves the step + ramp edge: its own boundary, inside the limb by less
than the blur, merges with the limb's step (measured at 640x480, r = 20 px, 2.8 px
blur: rays at 0.25-0.7 of the highlands' height lie 0.2-1.0 px outside the true limb,
rays at the full height 0.4 px inside it, uniformly). Weighting each point by its
squared height is the inverse-variance weight and takes these points down with it.

The reference is the upper quartile of the heights (maria reach up to half the limb,
at 0.45-0.6 of the highlands' albedo). Nothing on a full Moon is brighter than its
highlands, so a step fitted above their height is a profile the step + ramp model does
not fit either: two levels within its window (a mare on the limb with the highlands a
blur width inside, whose steeper inner step the model places as the edge, inward:
measured on a maria full Moon at 640x480, r = 20 px, 0.85 px blur, 0.8-1.0 px inside
at 1.1-1.3 of the highlands' height over 60 deg of the limb). Such a point is weighted as a
deficit of the same ratio: (a_ref / a)^2 for a > a_ref (the weight is symmetric in
log a / a_ref), so a clean limb's heights (within the noise of a_ref) keep ~1.

A ray's fitted edge and height also move together with the noise (the model's step
trades with its ramp, or the step alone with the limb darkening inside its window): a
height fitted high comes with an edge fitted inward. Over clean limbs the radial
residual about the true circle falls along a line in q - 1 (q = a / a_ref; slope k, px)
with a spread s0 about it nearly the same for every q (measured on 12 frames without
maria at 2592x1944, 0.7-1.5 px blur, ~2800 points: mean +0.24, +0.09, +0.01, -0.08,
-0.13 px for q in 0.7-0.8, 0.85-0.9, 0.95-1, 1.05-1.1, 1.1-1.2; sd 0.07-0.10 px), so a
point's expected squared residual given its q is s0^2 + k^2 (q - 1)^2, not s0^2.
:func:`conditional_weights` weights each point by the inverse of that (with the
inverse-variance weight above as its noise term), k and s0 measured on the frame's own
points about a first circle.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.order_stats import _quantile

FloatArray = NDArray[np.float64]

#: the heights' quantile taken as the highlands' step (maria cover less of the limb)
HIGHLAND_QUANTILE = 0.75


def highland_height(heights: FloatArray) -> float | None:
    """The highlands' step height (DN): the heights' upper quartile by nearest rank;
    None for fewer than 8 heights or a reference that is not positive."""
    h = np.asarray(heights, dtype=np.float64)
    n = int(h.size)
    if n < 8:
        return None
    k = min(n - 1, int(HIGHLAND_QUANTILE * (n - 1) + 0.5))  # nearest rank (a partition:
    ref = float(np.partition(h, k)[k])  # np.quantile costs ~10x more on ~100 values)
    return ref if ref > 0 else None


def limb_weights(heights: FloatArray) -> FloatArray | None:
    """Per limb point, min(a / a_ref, a_ref / a)^2 for its step height ``a`` (DN) and
    the highlands' ``a_ref`` (the heights' upper quartile), 0 for a <= 0; None when
    fewer than 8 points or no positive reference (then the points are equals)."""
    q = _height_ratios(heights)
    return None if q is None else _ratio_weights(q)


def _height_ratios(heights: FloatArray) -> FloatArray | None:
    """The step heights over the highlands' (:func:`highland_height`), or None where
    that has no value."""
    h = np.asarray(heights, dtype=np.float64)
    ref = highland_height(h)
    return None if ref is None else h * (1.0 / ref)


def _ratio_weights(q: FloatArray) -> FloatArray:
    """min(q, 1 / q)^2 for the heights' ratios ``q`` to the highlands', 0 for q <= 0."""
    q = np.maximum(q, 0.0)
    q = np.minimum(q, 1.0 / np.maximum(q, 1e-9))
    q *= q
    return q


def shading_fall(
    heights: FloatArray, points: FloatArray, cu: float, cv: float, dark: float
) -> tuple[float, float]:
    """How much the step heights fall towards direction ``dark`` (rad) on a disc centred
    at (cu, cv) px: the least-squares c1 (and its standard error) of
    q = c0 - c1 max(0, cos(phi - dark))^2, q = min(a / a_ref, 1) the heights over the
    highlands' reference (as :func:`limb_weights`) and phi each point's position angle.

    A terminator near full phase lies r (1 - cos a) cos^2(phi - dark) inside the limb,
    and at it the incidence angle is 90 deg: the surface brightness there is cos i -> 0
    under every scattering law, rising inward as x / (r sin a) at x px inside (2.9 px
    at r = 20 px, 8 deg). The step fitted at a terminator is therefore lower than the
    lit limb's, by more where the terminator lies deeper (the same cos^2 shape): c1 > 0.
    Maria that move limb points inward sit on the limb's highland level or lower it
    only where they are (they do not follow the terminator's shape over the dark half),
    so their c1 scatters about 0. Returns (0, inf) for fewer than 8 points."""
    ref = highland_height(heights)
    if ref is None:
        return 0.0, float("inf")
    h = np.asarray(heights, dtype=np.float64)
    n = int(h.size)
    q = np.minimum(np.maximum(h / ref, 0.0), 1.0)
    phi = np.arctan2(points[:, 1] - cv, points[:, 0] - cu)
    t = np.maximum(np.cos(phi - dark), 0.0)
    a = np.column_stack([np.ones(n), -(t * t)])
    ata = a.T @ a
    try:
        inv = np.linalg.inv(ata)
    except np.linalg.LinAlgError:
        return 0.0, float("inf")
    sol = inv @ (a.T @ q)
    res = q - a @ sol
    s2 = float(res @ res) / max(1, n - 2)
    return float(sol[1]), float(np.sqrt(max(float(inv[1, 1]) * s2, 0.0)))


def height_slope(
    heights: FloatArray, residuals: FloatArray, used: NDArray[np.bool_]
) -> float | None:
    """k / s0 (1 / unit q) of :func:`conditional_weights`: k (px) the slope of the
    ``residuals`` (px, about a first circle) on q - 1 (q = a / a_ref, the step heights
    ``a`` over the highlands'), s0 (px) their robust spread about that line, both from
    the points in ``used`` (that circle's) weighted by the :func:`limb_weights` (the
    slope of the points near a_ref, where the noise and not a mare moves them). None
    for fewer than 8 points used or no positive reference."""
    q = _height_ratios(heights)
    return None if q is None else _slope_at(q, residuals, used)


def _slope_at(q: FloatArray, residuals: FloatArray, used: NDArray[np.bool_]) -> float | None:
    """:func:`height_slope` of the points whose height ratios are ``q``."""
    if int(np.count_nonzero(used)) < 8:
        return None
    w = _ratio_weights(q) * used
    x = q - 1.0
    res = np.asarray(residuals, dtype=np.float64)
    sw = float(w.sum())
    if not sw > 0.0:
        return None
    dx = x - float(w @ x) / sw
    dr = res - float(w @ res) / sw
    sxx = float(w @ (dx * dx))
    k = float(w @ (dx * dr)) / sxx if sxx > 0.0 else 0.0
    # the spread about that line (its weighted mean is 0): the median absolute value
    s0 = max(0.01, 1.4826 * _quantile(np.abs(dr - k * dx)[used], 0.5))
    return k / s0


def slope_weights(heights: FloatArray, slope: float) -> FloatArray | None:
    """Per limb point, 1 / (1 / w + (slope (q - 1))^2) = w / (1 + w (slope (q - 1))^2):
    w the :func:`limb_weights`, q its height over the highlands', ``slope`` the
    :func:`height_slope` k / s0 (measured on this frame, or a tracked scene's on an
    earlier one). None where :func:`limb_weights` is."""
    q = _height_ratios(heights)
    return None if q is None else _weights_at(q, slope)


def _weights_at(q: FloatArray, slope: float) -> FloatArray:
    """:func:`slope_weights` of the points whose height ratios are ``q``."""
    w = _ratio_weights(q)
    t = slope * (q - 1.0)
    return w / (1.0 + w * t * t)


def conditional_weights(
    heights: FloatArray, residuals: FloatArray, used: NDArray[np.bool_]
) -> FloatArray | None:
    """Per limb point, the inverse of its expected squared residual given its step
    height ``a`` (DN), relative to a clean point's: 1 / (1 / w + (k (q - 1) / s0)^2),
    w the :func:`limb_weights`, q = a / a_ref, k / s0 the :func:`height_slope` of the
    ``residuals`` (px, about a first circle) of the points in ``used``. With no slope
    it is w. None where the slope or :func:`limb_weights` is."""
    q = _height_ratios(heights)  # the highlands' height found once for both
    slope = None if q is None else _slope_at(q, residuals, used)
    return None if q is None or slope is None else _weights_at(q, slope)
