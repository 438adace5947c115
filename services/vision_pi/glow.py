"""A glow round the Moon (an aureole: dew or dust on the lens, thin cloud; px, DN above
the sky): the candidate's threshold takes it in, its contour lies in the smooth halo
outside the limb, and the rays the limb's edges are searched on (a few px either side of
that contour) never reach the limb. On rays inward, a glow ray has the limb's step (its
steepest rise: sharp, most of the level inside it) well inside the ray's start, over a
smooth rise from there: :func:`measure_glow` on rays from the candidate's contour (a
full Moon's aureole), :func:`lit_limb_glow` on rays from a fitted circle's lit side (a
partial Moon's circle out in the glow beyond its bright limb). The core is then the
candidate above the glow's foot plus a part of the limb's step (:meth:`Glow.core_level`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.edge_points import ray_profiles
from skyhold.vision_pi.order_stats import _median, _quantile

FloatArray = NDArray[np.float64]

#: rays sampled round the contour
GLOW_RAYS = 64
#: the step's least part of the level inside it: a limb rises from the glow's foot (at
#: most ~0.3 of the disc's level) to the disc
MIN_STEP_OF_TOP = 0.5
#: the steepest rise's part of its step: a limb blurred by sigma = 3 px rises 0.38 of
#: its step in the middle 3 px of the step's 11, a terminator's ramp about 3 / 11
MIN_SHARPNESS = 0.33


@dataclass(frozen=True)
class Glow:
    """The candidate's rays whose contour point lies in a glow (``rays`` of ``of``),
    the level just outside the limb's step on them (``foot`` DN, their 0.9 quantile),
    the step's height (``step`` DN, their median), and the level just inside the
    steepest rise (``top`` DN, the median over all rays)."""

    rays: int
    of: int
    foot: float
    step: float
    top: float

    def core_level(self, fraction: float) -> float:
        """A level (DN) above the glow round the limb and below the limb's top: the
        glow's foot plus ``fraction`` of the limb's step."""
        return self.foot + fraction * self.step


def _ray_glow(
    signal: NDArray[np.float32],
    starts: FloatArray,
    inward: FloatArray,
    lengths: FloatArray,
    min_depth_px: float,
    rise_px: int,
    foot_px: int,
    max_outer_rise: float,
) -> Glow:
    """The glow rays among rays from ``starts`` (N, 2 px) along the unit vectors
    ``inward`` (N, 2) for ``lengths`` (N,) px, sampled each px (see :func:`measure_glow`)."""
    n = math.ceil(float(lengths.max())) + 1
    s = np.arange(n, dtype=np.float64)
    prof = ray_profiles(signal, starts, inward, s).astype(np.float64)
    valid = s[None, :] <= lengths[:, None]
    k = rise_px
    rise = np.where(valid[:, k:], prof[:, k:] - prof[:, :-k], -np.inf)
    at = np.argmax(rise, axis=1)
    rows = np.arange(prof.shape[0])
    last = np.floor(lengths).astype(np.int64)
    foot_at = np.maximum(at - foot_px, 0)
    foot = prof[rows, foot_at]
    top = prof[rows, np.minimum(at + k + foot_px, last)]
    step = top - foot
    # the largest rise between the ray's start and the foot: a glow's is a small part of
    # the limb's step; a limb at the start with a mare's or a terminator's step deeper
    # inside has its own step there
    cols = np.arange(rise.shape[1])[None, :]
    outer_rise = np.where(cols < foot_at[:, None] - k, rise, -np.inf).max(axis=1)
    sharp = rise[rows, at] >= MIN_SHARPNESS * step
    glow = (
        (at > min_depth_px)
        & sharp
        & (step > MIN_STEP_OF_TOP * top)
        & (outer_rise < max_outer_rise * step)
        & (step > foot - prof[:, 0])
    )
    n_glow = int(glow.sum())
    top_all = _median(top)
    if n_glow == 0:
        return Glow(0, starts.shape[0], math.nan, math.nan, top_all)
    return Glow(
        n_glow,
        starts.shape[0],
        _quantile(foot[glow], 0.9),
        _median(step[glow]),
        top_all,
    )


def measure_glow(
    signal: NDArray[np.float32],
    contour: FloatArray,
    centroid: tuple[float, float],
    min_depth_px: float,
    rise_px: int = 3,
    foot_px: int = 4,
    max_outer_rise: float = 0.2,
    prescreen: float = 0.0,
) -> Glow | None:
    """The candidate's glow rays: its outer ``contour`` (N, 2 px in ``signal``) and its
    ``centroid`` (u, v px). On each ray inward from a contour point towards the
    centroid, the steepest rise over ``rise_px``; the ray is in a glow where that rise
    lies more than ``min_depth_px`` inside the contour, no rise between the contour and
    the step's foot (``foot_px`` outside it) exceeds ``max_outer_rise`` of the step
    (the level ``foot_px`` inside it minus the foot's), and the step is larger than the
    whole rise from the contour to its foot (a limb's step, not a terminator's or a
    smear's ramp). None when it has too few contour points. With ``prescreen``, every
    fourth ray first: where fewer than that part of them are glow rays, their count is
    the answer (a frame with no glow costs a quarter of the rays)."""
    if contour.shape[0] < 16:
        return None
    cx, cy = centroid
    idx = np.linspace(0, contour.shape[0], GLOW_RAYS, endpoint=False).astype(np.int64)
    pts = contour[idx]
    d = np.column_stack([cx - pts[:, 0], cy - pts[:, 1]])
    dist = np.hypot(d[:, 0], d[:, 1])
    keep = dist > 2.0 * (min_depth_px + foot_px)
    if int(keep.sum()) < 16:
        return None
    pts, d, dist = pts[keep], d[keep], dist[keep]
    inward = d / dist[:, None]
    if prescreen > 0.0:
        few = _ray_glow(
            signal,
            pts[::4],
            inward[::4],
            dist[::4],
            min_depth_px,
            rise_px,
            foot_px,
            max_outer_rise,
        )
        if few.rays < prescreen * few.of:
            return few
    return _ray_glow(signal, pts, inward, dist, min_depth_px, rise_px, foot_px, max_outer_rise)


def lit_limb_glow(
    signal: NDArray[np.float32],
    circle: tuple[float, float, float],
    theta: float,
    min_depth_px: float,
    half_arc: float = math.pi / 4.0,
    outside_px: float = 2.0,
    rise_px: int = 3,
    foot_px: int = 4,
    max_outer_rise: float = 0.2,
) -> Glow:
    """The glow rays (as :func:`measure_glow`'s) on ``GLOW_RAYS`` / 2 rays within
    ``half_arc`` rad of the lit direction ``theta`` (image angle, rad) of a fitted
    ``circle`` (u, v, r px), each from ``outside_px`` outside it to its centre: a
    circle fitted out in a glow beyond the bright limb has the limb's step well inside
    it there."""
    cu, cv, r = circle
    ang = theta + np.linspace(-half_arc, half_arc, GLOW_RAYS // 2)
    out = np.column_stack([np.cos(ang), np.sin(ang)])
    starts = np.column_stack([cu, cv]) + (r + outside_px) * out
    lengths = np.full(ang.shape[0], r + outside_px)
    return _ray_glow(signal, starts, -out, lengths, min_depth_px, rise_px, foot_px, max_outer_rise)
