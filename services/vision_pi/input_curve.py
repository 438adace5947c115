"""The input curve: gamma-encoded frames decoded to linear counts before detection.

The detector assumes frames linear in light. The Pi camera is tuned to deliver them so;
webcams (``opencv:``), video files (``video:``) and JPEG / PNG photos (``folder:``) are
usually sRGB-encoded. :func:`decode` maps such a frame through a look-up table:

* ``linear``: none (the frame itself, no copy);
* ``srgb``: the exact IEC 61966-2-1 inverse (linear below code 0.04045 of full scale,
  the 2.4 power above);
* a plain power ``G`` (e.g. 2.2): linear = encoded^G.

A uint8 frame decodes to uint16 counts 0..1023 (:data:`DECODED_BITS`, the detector's
:attr:`DetectorConfig.bit_depth`), so an encoded 255 is the saturated level of
:func:`~skyhold.vision_pi.frame.saturation_level` and the 10-bit noise handling applies;
a uint16 frame is taken as 16-bit full scale (a 16-bit PNG or TIFF) and decodes to
uint16 0..65535.

A BGR(A) frame is decoded per channel and left in colour; the detector's own gray
conversion (:func:`~skyhold.vision_pi.frame.to_gray`) then sums linear light, as it does
on a linear camera's frames. Decoding after the gray sum instead would apply the curve to
a weighted sum of encoded values, which is not the encoded value of the weighted linear
sum wherever the channels differ (a reddish Moon on a blue sky): exact per channel costs
three look-ups a pixel (see ``benchmarks/bench_input_curve.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

#: significant bits of a decoded uint8 frame (the OV5647's 10-bit raw, DetectorConfig.bit_depth)
DECODED_BITS = 10

Kind = Literal["linear", "srgb", "power"]


@dataclass(frozen=True)
class InputCurve:
    """How the frame's values encode light: ``kind`` ``"linear"``, ``"srgb"`` or
    ``"power"`` (linear = encoded^``gamma``, ``gamma`` > 0; 1.0 for the other kinds)."""

    kind: Kind = "linear"
    gamma: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gamma) and self.gamma > 0.0):
            raise ValueError(f"gamma must be a finite number > 0, got {self.gamma!r}")

    @property
    def is_linear(self) -> bool:
        """True where decoding leaves the frame as it is."""
        return self.kind == "linear" or (self.kind == "power" and self.gamma == 1.0)

    def __str__(self) -> str:
        return f"{self.gamma:g}" if self.kind == "power" else self.kind


LINEAR = InputCurve()
SRGB = InputCurve("srgb")


def parse_curve(text: str) -> InputCurve:
    """``linear``, ``srgb`` or a power G (a finite number > 0, e.g. ``2.2``);
    :class:`ValueError` with a one-line message otherwise."""
    name = text.strip().lower()
    if name in ("linear", "srgb"):
        return InputCurve(name)  # type: ignore[arg-type]
    try:
        gamma = float(name)
    except ValueError:
        raise ValueError(f"{text!r}: expected linear, srgb or a power such as 2.2") from None
    try:
        return InputCurve("power", gamma)  # its own check: finite and > 0
    except ValueError:
        raise ValueError(f"{text!r}: a power must be a finite number greater than 0") from None


def srgb_to_linear(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The IEC 61966-2-1 sRGB decoding of ``x`` (encoded, 0..1) to linear light (0..1)."""
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def to_linear(curve: InputCurve, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear light (0..1) of encoded values ``x`` (0..1) under ``curve``."""
    if curve.kind == "srgb":
        return srgb_to_linear(x)
    if curve.kind == "power":
        return np.asarray(x**curve.gamma, dtype=np.float64)
    return np.asarray(x, dtype=np.float64)


@cache
def lut(curve: InputCurve, in_bits: int = 8) -> NDArray[np.uint16]:
    """The uint16 look-up table of ``curve`` for ``in_bits``-bit input (8 or 16): 2^in_bits
    entries, linear counts rounded, full scale 2^:data:`DECODED_BITS` - 1 (8-bit input) or
    65535 (16-bit). Monotonic non-decreasing; 0 -> 0, full scale -> full scale."""
    if in_bits not in (8, 16):
        raise ValueError(f"in_bits must be 8 or 16, got {in_bits}")
    top_in = 2**in_bits - 1
    top_out = 2**DECODED_BITS - 1 if in_bits == 8 else 65535
    x = np.arange(top_in + 1, dtype=np.float64) / top_in
    table = np.rint(to_linear(curve, x) * top_out).astype(np.uint16)
    table.flags.writeable = False  # shared by the cache
    return table


def decode(frame: NDArray[Any], curve: InputCurve) -> NDArray[Any]:
    """``frame`` (uint8 or uint16; gray, BGR or BGRA) in linear counts: the same shape,
    uint16 (see the module's docstring for the scale); the frame itself for a linear
    curve or another dtype (the detector reports those). BGRA's alpha is decoded too
    (the gray conversion ignores it)."""
    if curve.is_linear or frame.dtype not in (np.uint8, np.uint16):
        return frame
    if frame.dtype == np.uint8:
        import cv2  # loaded only where a frame is decoded (the CLI's parsing stays light)

        out: NDArray[Any] = cv2.LUT(frame, lut(curve, 8))
        return out
    wide: NDArray[Any] = lut(curve, 16)[frame]
    return wide
