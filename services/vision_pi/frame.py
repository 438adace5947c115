"""The frame given to the detector and its windows: gray views, checks, the saturated level.

Pixel convention (shared with :mod:`skyhold.camera_model`): the centre of the top-left
pixel is (0, 0), ``u`` to the right, ``v`` down; positions in px, levels in DN."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.detector_config import DetectorConfig

Frame = NDArray[np.uint8] | NDArray[np.uint16]


@dataclass(frozen=True)
class Window:
    """A rectangle of the frame: columns ``x0 <= u < x1``, rows ``y0 <= v < y1`` (px)."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @staticmethod
    def around(u: float, v: float, half: float, width: int, height: int) -> Window:
        """The window of half-size ``half`` px centred on (u, v), clipped to the frame."""
        return Window(
            max(0, math.floor(u - half)),
            max(0, math.floor(v - half)),
            min(width, math.ceil(u + half) + 1),
            min(height, math.ceil(v + half) + 1),
        )


def to_gray(frame: NDArray[np.generic]) -> Frame:
    """Gray (H, W) counts of a gray or BGR/BGRA frame (uint8 or uint16): a view where it
    can be, and uint16 counts saved left-justified shifted back (:func:`right_justified`)."""
    return right_justified(_gray(frame))


def _gray(frame: NDArray[np.generic]) -> Frame:
    img: Any = frame
    if img.ndim == 2:
        return img  # type: ignore[no-any-return]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)  # type: ignore[no-any-return]
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)  # type: ignore[no-any-return]
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]  # type: ignore[no-any-return]
    raise ValueError(f"frame must be (H, W) or (H, W, 1|3|4), got shape {frame.shape}")


def right_justified(gray: Frame) -> Frame:
    """A uint16 frame whose every value has its k lowest bits zero (k >= 1: counts
    left-justified in 16 bits, as 10-bit raw data scaled by 64) shifted right by k, so
    that one DN is one count again and :attr:`DetectorConfig.bit_depth` applies;
    other frames (uint8, or any odd value) unchanged. Shifting only drops zero bits."""
    if gray.dtype != np.uint16 or gray.size == 0:
        return gray
    bits = int(np.bitwise_or.reduce(gray, axis=None))
    if bits == 0 or bits & 1:
        return gray
    k = (bits & -bits).bit_length() - 1  # trailing zero bits common to every value
    return gray >> np.uint16(k)


def check_frame(frame: object) -> str:
    """An error message for a frame the detector cannot use, or ``""``."""
    if not isinstance(frame, np.ndarray):
        return f"frame is a {type(frame).__name__}, not a numpy array"
    if frame.dtype not in (np.uint8, np.uint16):
        return f"frame dtype must be uint8 or uint16, got {frame.dtype}"
    if frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] not in (1, 3, 4)):
        return f"frame must be (H, W) or (H, W, 1|3|4), got shape {frame.shape}"
    if frame.shape[0] < 8 or frame.shape[1] < 8:
        return f"frame too small: {frame.shape}"
    return ""


def saturation_level(gray: Frame, config: DetectorConfig) -> float:
    """The saturated level (DN) of this gray frame (or window): 255 for uint8; for uint16
    2^b - 1 with b :attr:`DetectorConfig.bit_depth`, or the bits its largest value needs
    where that is more (a 12- or 16-bit camera's frames; they were all refused as
    saturated at the 10-bit level). ``config.saturation_dn`` overrides."""
    if config.saturation_dn is not None:
        return config.saturation_dn
    if gray.dtype == np.uint8:
        return 255.0
    top = int(gray.max()) if gray.size else 0
    return float(2 ** max(config.bit_depth, top.bit_length()) - 1)
