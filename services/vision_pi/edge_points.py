"""First-moment limb points (px): along rays from a centre through contour points, the
first moment of each profile's fall (:func:`subpixel_edges`), and the :class:`Edges` they
make (points, fall width sigma px, inside level DN above the sky); the rays' profiles by
:func:`ray_profiles` (also the step + ramp search's and the glow check's)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.order_stats import _quantile

FloatArray = NDArray[np.float64]


def ray_profiles(
    image: NDArray[np.float32], starts: FloatArray, unit: FloatArray, offsets: FloatArray
) -> NDArray[Any]:
    """Bilinear samples (N, M; the image's dtype) of ``image`` at ``starts`` (N, 2 px)
    plus each of ``offsets`` (M,) px along the unit vectors ``unit`` (N, 2): one
    ``cv2.remap``, the image's border replicated beyond it."""
    xs = (starts[:, 0:1] + unit[:, 0:1] * offsets[None, :]).astype(np.float32)
    ys = (starts[:, 1:2] + unit[:, 1:2] * offsets[None, :]).astype(np.float32)
    prof: NDArray[Any] = cv2.remap(image, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return prof


@dataclass(frozen=True)
class Edges:
    """Sub-pixel edge points (N, 2) px, and per point the width (sigma, px) of the
    profile's fall and the inside level (DN above the sky)."""

    points: FloatArray
    sigma: FloatArray
    inner: FloatArray

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def subset(self, sel: NDArray[np.bool_]) -> Edges:
        return Edges(self.points[sel], self.sigma[sel], self.inner[sel])


def subpixel_edges(
    image: NDArray[np.float32],
    contour: FloatArray,
    centre: tuple[float, float],
    reach: float = 6.0,
    step: float = 0.5,
    min_inner_fraction: float = 0.1,
    half_window: float = 3.0,
) -> Edges:
    """Sub-pixel edge points on the sky-subtracted ``image``: along the ray from
    ``centre`` through each contour point (sampled every ``step`` px within ``reach``
    px), where the profile falls: the first moment of its fall within ``half_window``
    px of the steepest point (for a blurred step, the true edge, whatever its height,
    so a dimmed or dark stretch of the limb does not move it). The fall's second
    moment gives the blur.

    Points whose fastest fall is at the end of the ray are dropped, and so are points
    whose inside level (brightest inner sample) is below ``min_inner_fraction`` of the
    brightest edges' (the thin cusps, the dim terminator)."""
    cu, cv = centre
    d = contour - np.array([cu, cv])
    dist = np.hypot(d[:, 0], d[:, 1])
    keep = dist > 1.0
    contour, d, dist = contour[keep], d[keep], dist[keep]
    empty = np.empty(0)
    if contour.shape[0] == 0:
        return Edges(np.empty((0, 2)), empty, empty)
    unit = d / dist[:, None]
    offsets = np.arange(-reach, reach + step / 2, step)  # along the outward ray
    prof = ray_profiles(image, contour, unit, offsets).astype(np.float64)
    inner = prof[:, : offsets.size // 2 + 1].max(axis=1)
    fall = prof[:, :-1] - prof[:, 1:]
    k = np.argmax(fall, axis=1)
    n = fall.shape[1]
    ok = (inner > 0) & (k > 0) & (k < n - 1)
    if ok.any():
        ok &= inner >= min_inner_fraction * _quantile(inner[ok], 0.9)
    rows = np.nonzero(ok)[0]
    # edge = first moment of the fall (the line spread function) within +-half_window
    # of its peak: unbiased for a symmetric PSF, and insensitive to the bilinear
    # interpolation's kinks, unlike a parabolic peak
    half = max(1, round(half_window / step))
    idx = k[rows, None] + np.arange(-half, half + 1)[None, :]
    valid = (idx >= 0) & (idx < n)
    f = np.where(valid, fall[rows[:, None], np.clip(idx, 0, n - 1)], 0.0)
    f = np.clip(f, 0.0, None)
    mid = offsets[np.clip(idx, 0, n - 1)] + 0.5 * step  # fall[j] is between samples j, j+1
    wsum = np.maximum(f.sum(axis=1), 1e-12)
    t = (f * mid).sum(axis=1) / wsum
    var = (f * (mid - t[:, None]) ** 2).sum(axis=1) / wsum
    pts = contour[rows] + unit[rows] * t[:, None]
    return Edges(np.asarray(pts, dtype=np.float64), np.sqrt(var), inner[rows])
