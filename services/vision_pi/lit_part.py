"""Tests of a circle against the Moon's lit part (px): the terminator a gibbous Moon's
circle hides (:func:`terminator_deficit`), the lit centroid against the lit area
(:func:`phase_mismatch`), the lit fill of the disc (:func:`disc_fill`) and how far a
full disc's centroid may lie from its centre (:func:`centroid_tolerance`)."""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.order_stats import _quantile

FloatArray = NDArray[np.float64]


def terminator_deficit(
    points: FloatArray, cu: float, cv: float, r: float, directions: int = 36
) -> tuple[float, float, float, FloatArray]:
    """A gibbous Moon's terminator hidden in a circle through all its edge points.

    Near full phase the terminator lies only r (1 - cos phase) cos^2(phi - theta)
    inside the limb (phi the position angle, theta the dark side's direction): less
    than a pixel, so a circle fit takes it for limb and moves towards the lit side (0.6
    px at 10 deg for r = 40 px). The residuals from the circle (u, v, r) are fitted,
    linearised, by a circle correction (du, dv, dr) plus ``d`` x max(0, cos(phi -
    theta))^2 for each of ``directions`` theta; the best theta is kept.

    Returns (d px, its sigma px, theta rad, the correction (du, dv, dr) px)."""
    dx, dy = points[:, 0] - cu, points[:, 1] - cv
    dist = np.maximum(np.hypot(dx, dy), 1e-9)
    res = dist - r
    cx, cy = dx / dist, dy / dist
    n = int(points.shape[0])
    th = np.arange(directions) * (2.0 * math.pi / directions)
    t = np.clip(np.cos(th)[:, None] * cx[None, :] + np.sin(th)[:, None] * cy[None, :], 0, None)
    t2 = t * t  # (K, N): the deficit's shape for each direction
    # res = du cx + dv cy + dr - d t^2 (du = true u - u, ...): the normal equations of
    # every direction share the circle block
    base = np.stack([cx, cy, np.ones(n)])  # (3, N)
    ata = np.empty((directions, 4, 4))
    ata[:, :3, :3] = base @ base.T
    cross = -(t2 @ base.T)  # (K, 3)
    ata[:, :3, 3] = cross
    ata[:, 3, :3] = cross
    ata[:, 3, 3] = np.einsum("kn,kn->k", t2, t2)
    atb = np.empty((directions, 4))
    atb[:, :3] = base @ res
    atb[:, 3] = -(t2 @ res)
    try:
        sol = np.linalg.solve(ata, atb[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:
        return 0.0, math.inf, 0.0, np.zeros(3)
    sse = float(res @ res) - np.einsum("kp,kp->k", sol, atb)
    k = int(np.argmin(sse))
    s2 = max(float(sse[k]), 0.0) / max(1, n - 4)
    try:
        var = float(np.linalg.inv(ata[k])[3, 3]) * s2
    except np.linalg.LinAlgError:
        return 0.0, math.inf, 0.0, np.zeros(3)
    corr: FloatArray = np.asarray(sol[k, :3], dtype=np.float64).copy()
    return float(sol[k, 3]), math.sqrt(max(var, 0.0)), float(th[k]), corr


def phase_mismatch(contour: FloatArray, cu: float, cv: float, r: float) -> tuple[float, float]:
    """How far the lit part's centroid lies from where a circle (cu, cv, r) puts it.

    A disc of radius r lit at phase angle a (cos a = c) shows a lit area
    (1 + c) pi r^2 / 2 whose centroid lies 4 r (1 - c) / (3 pi) from the disc's
    centre towards the lit limb (the limb's half disc and the terminator's half
    ellipse in closed form): with the lit fraction f = A / (pi r^2), at
    d = 8 r (1 - f) / (3 pi) whatever the phase. ``contour`` is the lit part's outer
    contour (px). The threshold's contour lies outside the limb (the blur's reach),
    which makes f larger and d smaller, and the terminator's shading falls below the
    threshold before the terminator, which moves the centroid outwards: both make
    the returned difference larger, so a clearly negative one means a circle that is
    not the Moon's (one through a crescent's own arc: the centroid 4 px from its
    centre where the lit area puts it at 14 px).

    Returns (|centroid - centre| - d px, d px)."""
    m = cv2.moments(contour.astype(np.float32))
    area = abs(float(m["m00"]))
    if area <= 0.0 or not r > 0.0:
        return math.inf, math.nan
    gu, gv = m["m10"] / m["m00"], m["m01"] / m["m00"]
    f = min(1.0, area / (math.pi * r * r))
    d = 8.0 * r * (1.0 - f) / (3.0 * math.pi)
    return math.hypot(gu - cu, gv - cv) - d, d


def disc_fill(contour: FloatArray, cu: float, cv: float, r: float) -> float:
    """The lit part's area over the disc's, pi (r + g)^2 (0-1 and a little above for
    noise), ``contour`` the lit part's outer contour (px) and g how far it lies
    outside the limb circle (cu, cv, r) (the blur's reach at the threshold: the
    contour's upper quartile of radial distances, on the limb at any phase past a
    crescent's), so the threshold's growth does not count as lit area. A full Moon
    fills its circle (f ~ 1), a Moon at phase angle a fills (1 + cos a) / 2."""
    m = cv2.moments(contour.astype(np.float32))
    grow = max(0.0, _quantile(np.hypot(contour[:, 0] - cu, contour[:, 1] - cv) - r, 0.75))
    big = max(r + grow, 1e-6)
    return abs(float(m["m00"])) / (math.pi * big * big)


def centroid_tolerance(r: float, blur: float) -> float:
    """How far (px) a full disc's binary centroid may lie from its limb circle's
    centre: max(0.5 px, 2 % r) for the pixels, plus 0.25 ``blur`` (px) for maria on
    the limb: the threshold's contour (at ~10 % of the limb's level) moves in by
    sigma [Phi^-1(0.9) - Phi^-1(1 - 0.1 / 0.45)] ~ 0.5 sigma along a mare of albedo 0.45,
    and a mare over a quarter of the limb moves the centroid by 0.45 of that."""
    return max(0.5, 0.02 * r) + 0.25 * blur
