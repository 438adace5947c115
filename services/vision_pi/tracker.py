"""Region-of-interest tracking around the detector (pure, no I/O).

After a detection, the next frame is searched only in a square window centred on the
last position, ``roi_factor`` disc diameters on a side; if the target is not found
there (moved out, touching the window, ...) the whole frame is searched in the same
call. The size-jump check compares with the last accepted radius; after ``lost_after``
consecutive misses the tracker forgets it, so a real change of size is accepted.

The sky fitted on a tracking window is reused on the next ones (the detector checks
that it still covers the window and fits its outer ring) and refitted every
``sky_refit_every`` frames, after a miss, or when it no longer fits. Likewise the blur
(:class:`BlurHint`: the step + ramp edges' sigma, the limb-model fit's start) is taken
from the last detection and searched afresh every ``blur_refit_every`` frames and
after a miss.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.detector import (
    BlurHint,
    Detection,
    DetectorConfig,
    Reason,
    SkyModel,
    Window,
    detect,
)

DEFAULT_CONFIG = DetectorConfig()


@dataclass
class TrackState:
    """The last accepted target: centre (px) and radius (px); misses since (count)."""

    u: float = math.nan
    v: float = math.nan
    radius: float = math.nan
    misses: int = 0

    @property
    def locked(self) -> bool:
        return math.isfinite(self.u)


class Tracker:
    """Detect with a tracking window, falling back to the full frame."""

    def __init__(
        self,
        config: DetectorConfig = DEFAULT_CONFIG,
        lost_after: int = 3,
        use_roi: bool = True,
        sky_refit_every: int = 8,
        blur_refit_every: int = 8,
    ) -> None:
        self.config = config
        self.lost_after = lost_after
        self.use_roi = use_roi
        self.sky_refit_every = sky_refit_every
        self.state = TrackState()
        self._sky: SkyModel | None = None
        self._sky_age = 0
        self.blur_refit_every = blur_refit_every
        self._blur: BlurHint | None = None
        self._blur_age = 0

    def reset(self) -> None:
        """Forget the target (the next frame is searched whole, any size accepted)."""
        self.state = TrackState()
        self._sky = None
        self._blur = None

    def window(self, width: int, height: int) -> Window | None:
        """The tracking window for a frame of this size, or None (search everything)."""
        s = self.state
        if not (self.use_roi and s.locked):
            return None
        return Window.around(s.u, s.v, self.config.roi_factor * s.radius, width, height)

    def process(self, frame: NDArray[np.generic]) -> Detection:
        """One frame -> one detection, updating the track."""
        s = self.state
        expected = s.radius if s.locked else None
        height, width = frame.shape[:2]
        win = self.window(width, height)
        det: Detection | None = None
        if win is not None:
            sky = self._sky if self._sky_age < self.sky_refit_every else None
            blur = self._blur if self._blur_age < self.blur_refit_every else None
            det = detect(frame, self.config, win, expected, sky, blur)
            self._blur_age = self._blur_age + 1 if blur is not None else 0
            if det.sky is not None and det.sky is sky:
                self._sky_age += 1
            else:
                self._sky, self._sky_age = det.sky, 0
            if det.reason in (Reason.SIZE_JUMP, Reason.SATURATED, Reason.CAMERA_ERROR):
                return self._miss(det)  # the whole frame would not change the verdict
        if det is None or not det.found:
            self._sky = None  # a whole-frame sky is not the window's local one
            det = detect(frame, self.config, None, expected)
        if not det.found:
            return self._miss(det)
        self.state = TrackState(det.u, det.v, det.radius, 0)
        self._blur = det.blur
        return det

    def _miss(self, det: Detection) -> Detection:
        self._sky = None
        self._blur = None
        self.state.misses += 1
        if self.state.misses >= self.lost_after:
            self.reset()
        return det
