"""The Moon's candidates in a window: connected components above the threshold, the Moon
among them by size and shape (:func:`_pick_moon`), and whether one touches the frame's
or the window's border (px)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.frame import Window


@dataclass(frozen=True)
class _Candidate:
    """A connected component: its label, bounding box (px, in the window) and area (px)."""

    label: int
    x0: int
    y0: int
    w: int
    h: int
    area: int


def _candidates(
    mask: NDArray[np.uint8], min_area: int
) -> tuple[NDArray[np.int32], list[_Candidate]]:
    """Connected components of ``mask`` of at least ``min_area`` px, largest first."""
    n, labels_any, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    labels: NDArray[np.int32] = np.asarray(labels_any, dtype=np.int32)
    out = []
    for k in range(1, n):
        s = stats[k]
        if int(s[cv2.CC_STAT_AREA]) >= min_area:
            out.append(
                _Candidate(
                    k,
                    int(s[cv2.CC_STAT_LEFT]),
                    int(s[cv2.CC_STAT_TOP]),
                    int(s[cv2.CC_STAT_WIDTH]),
                    int(s[cv2.CC_STAT_HEIGHT]),
                    int(s[cv2.CC_STAT_AREA]),
                )
            )
    out.sort(key=lambda c: -c.area)
    return labels, out


def _largest_component(
    mask: NDArray[np.uint8], min_area: int
) -> tuple[NDArray[np.int32], _Candidate | None]:
    labels, cands = _candidates(mask, min_area)
    return labels, (cands[0] if cands else None)


def _pick_moon(
    labels: NDArray[np.int32],
    cands: list[_Candidate],
    signal: NDArray[np.float32],
    expected_radius: float | None,
) -> _Candidate:
    """The Moon among the components, by size and shape, not brightness: a street
    light or a planet is small or, with its halo, a bright core in a soft glow, while
    the Moon's lit part is mostly a plateau with a sharp limb. Score: the area brighter
    than half the component's 90th-percentile level (its plateau); with an expected
    radius, components whose extent does not fit the disc are passed over first."""
    big = [c for c in cands[:4] if c.area >= 0.05 * cands[0].area]
    if len(big) == 1:
        return big[0]
    if expected_radius is not None and expected_radius > 0:
        fits = [c for c in big if max(c.w, c.h) >= 0.6 * 2.0 * expected_radius]
        if fits:
            big = fits
        if len(big) == 1:
            return big[0]
    best, best_score = big[0], -1.0
    for c in big:
        sl = (slice(c.y0, c.y0 + c.h), slice(c.x0, c.x0 + c.w))
        vals = signal[sl][labels[sl] == c.label]
        p90 = float(np.percentile(vals, 90))
        score = float(np.count_nonzero(vals > 0.5 * p90))
        if score > best_score:
            best, best_score = c, score
    return best


def outline(
    inside: NDArray[np.bool_], offset: tuple[int, int]
) -> tuple[NDArray[np.float64], tuple[float, float]]:
    """A candidate's outer contour (N, 2 px) and binary centroid (u, v px): ``inside`` its
    pixels in its box, which starts at ``offset`` (x, y px) in the window."""
    comp = inside.view(np.uint8)
    contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    contour += offset
    mom = cv2.moments(comp, binaryImage=True)
    return contour, (mom["m10"] / mom["m00"] + offset[0], mom["m01"] / mom["m00"] + offset[1])


def _touches(c: _Candidate, win: Window, width: int, height: int, margin: int) -> tuple[bool, bool]:
    """(touches the frame border, touches the window border)."""
    x0, y0 = win.x0 + c.x0, win.y0 + c.y0
    x1, y1 = x0 + c.w, y0 + c.h
    frame = x0 < margin or y0 < margin or x1 > width - margin or y1 > height - margin
    window = c.x0 == 0 or c.y0 == 0 or c.x0 + c.w >= win.width or c.y0 + c.h >= win.height
    return frame, window and not frame
