"""Colour mode (the paper's laboratory targets): the centroid (binary moments, px) of the
largest blob inside a configured HSV range (OpenCV ranges: H 0-179, S and V 0-255; a
hue range with ``low > high`` wraps through red)."""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.candidates import _largest_component, _touches
from skyhold.vision_pi.detection import Detection, Reason, not_found
from skyhold.vision_pi.detector_config import DetectorConfig
from skyhold.vision_pi.frame import Window


def _detect_colour(
    crop: NDArray[np.generic],
    cfg: DetectorConfig,
    win: Window,
    used_roi: bool,
    width: int,
    height: int,
    expected_radius: float | None,
) -> Detection:
    """The colour target in the window ``crop`` (BGR): its blob's binary centroid (px,
    frame) and the radius of a disc of its area, or why not found."""
    img: Any = crop[:, :, :3]
    if img.dtype != np.uint8:
        img = (img >> max(0, cfg.bit_depth - 8)).clip(0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2HSV)
    lo, hi = cfg.hsv_low, cfg.hsv_high
    if lo[0] <= hi[0]:
        mask = cv2.inRange(hsv, np.array(lo), np.array(hi))
    else:  # hue wraps through red
        a = cv2.inRange(hsv, np.array(lo), np.array((179, hi[1], hi[2])))
        b = cv2.inRange(hsv, np.array((0, lo[1], lo[2])), np.array(hi))
        mask = cv2.bitwise_or(a, b)
    common: dict[str, object] = {"window": win, "used_roi": used_roi}
    labels, cand = _largest_component((mask > 0).view(np.uint8), cfg.min_area_px)
    if cand is None:
        return not_found(Reason.NO_CANDIDATE, "no pixel in the colour range", **common)
    on_frame_edge, on_window_edge = _touches(cand, win, width, height, cfg.edge_margin_px)
    if on_frame_edge or on_window_edge:
        return not_found(Reason.TOUCHING_EDGE, "blob touches the border", **common)
    comp = labels[cand.y0 : cand.y0 + cand.h, cand.x0 : cand.x0 + cand.w] == cand.label
    m = cv2.moments(comp.view(np.uint8), binaryImage=True)
    r = math.sqrt(cand.area / math.pi)
    if r < cfg.min_radius_px:
        return not_found(Reason.TOO_SMALL, f"area {cand.area} px", **common)
    if expected_radius and abs(r - expected_radius) / expected_radius > cfg.size_jump_ratio:
        return not_found(
            Reason.SIZE_JUMP, f"radius {r:.1f} px, expected {expected_radius:.1f}", **common
        )
    return Detection(
        found=True,
        u=m["m10"] / m["m00"] + cand.x0 + win.x0,
        v=m["m01"] / m["m00"] + cand.y0 + win.y0,
        radius=r,
        reason=Reason.OK,
        method="colour",
        snr=math.inf,
        window=win,
        used_roi=used_roi,
    )
