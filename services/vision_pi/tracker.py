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
after a miss. A blur found by a search is one measurement (a mare on the limb once
gave 0.31 px on a 1.04 px limb at a lock, and tracked frames held it: 0.40 px off a
half Moon, 0.10 re-measured): the detector checks it on the next frame against its
neighbours x / 1.25 and searches afresh where it does not fit (``BlurHint.checked``).
A partial Moon's phase angle (:class:`PhaseHint`: the phase-bias model's, refined
through the lit area by two renders of the lit disc, ~3 ms of a tracked half Moon's
~12 ms at 2592x1944) is carried the same way and measured afresh every
``phase_refit_every`` detect() calls, after a miss or a whole-frame search (its phase is
not carried, as its sky is not), and by the detector itself where the
lit fill departs from the hint's (``DetectorConfig.phase_carry_fill``: a cloud, an
exposure step). No radius is carried as a prior: the lock's radius of a partial Moon
is biased (+0.27 px mean, up to +2.3 px, on the tracking suite's scenes), and even the
true radius as a prior (sigma 0.2 px) put 22 of 81 tracked partial-Moon cases out of bound against
14 without (the limb-model fit trusted with a prior: 6 px on a blurred crescent).

While locked on a full disc (the detector's method ``"disc"``), the next frames are
measured by the disc refine (:mod:`skyhold.vision_pi.disc_refine`: rays across the
predicted limb, the step + ramp edges at the known blur, a Tukey circle; method
``"disc_refine"``), armed by a refine on the detection's own frame that agrees with it;
a refine whose checks fail (a phase change, a cloud, a jump, saturation, ...) falls
back to ``detect()`` on the same frame. Every ``global_every`` refined frames the
refine also runs its global check (:func:`~skyhold.vision_pi.disc_refine.check_global`:
the thresholded area and binary centroid of the disc against the lock's: a cloud or
an occlusion inside the disc, a phase change, an exposure step; ~0.03 ms at r = 80
px). ``detect()`` runs anyway every ``refine_every`` frames, for what neither sees:
the blur the refine holds fixed (seeing and focus drift over seconds) and the lock's
references (the phase changes by ~0.5 deg an hour, the Moon's apparent size by < 0.3
% an hour): 32 frames is ~1 s at the camera's 30 Hz. The sky and blur ages count
``detect()`` calls (the refine checks the sky on every frame).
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
    PhaseHint,
    Reason,
    SkyModel,
    Window,
    detect,
)
from skyhold.vision_pi.disc_refine import DiscLock, RefineConfig, Refusal, arm, refine_disc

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
        refine_every: int = 32,
        refine: RefineConfig | None = None,
        global_every: int = 1,
        phase_refit_every: int = 32,
    ) -> None:
        """``refine_every``: ``detect()`` at least every this many frames while the
        disc refine is armed (0 or 1: no refine; 32: ~1 s at 30 Hz, the module's
        docstring); ``refine``: its settings; ``global_every``: the refine's global
        check on every this many refined frames (0: never); ``phase_refit_every``: a
        partial Moon's carried phase is measured afresh every this many ``detect()``
        calls (32: ~1 s at 30 Hz, as ``refine_every``: the phase moves 0.5 deg an hour,
        so the refit is there for what the fill check misses, not for the Moon)."""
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
        self.phase_refit_every = phase_refit_every
        self._phase: PhaseHint | None = None
        self._phase_age = 0
        self.refine_every = refine_every
        self.global_every = global_every
        self.refine = refine if refine is not None else RefineConfig()
        self._lock: DiscLock | None = None
        self._refine_age = 0
        #: why the last refine was refused or the refine not armed (None: it stood)
        self.last_refusal: Refusal | None = None

    def reset(self) -> None:
        """Forget the target (the next frame is searched whole, any size accepted)."""
        self.state = TrackState()
        self._sky = None
        self._blur = None
        self._phase = None
        self._lock = None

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
        previous = (s.u, s.v) if s.locked and s.misses == 0 else None
        if self._lock is not None and win is not None:
            if self._refine_age + 1 < self.refine_every:
                k = self.global_every
                full = k > 0 and (self._refine_age + 1) % k == 0
                out = refine_disc(frame, self._lock, win, self.config, self.refine, full)
                if not isinstance(out, Refusal):
                    refined, self._lock = out
                    self._refine_age += 1
                    self.last_refusal = None
                    self.state = TrackState(refined.u, refined.v, refined.radius, 0)
                    return refined
                self.last_refusal = out
            self._lock = None
        det: Detection | None = None
        if win is not None:
            sky = self._sky if self._sky_age < self.sky_refit_every else None
            blur = self._blur if self._blur_age < self.blur_refit_every else self._refit_hint()
            phase = self._phase if self._phase_age < self.phase_refit_every else None
            det = detect(frame, self.config, win, expected, sky, blur, phase)
            self._blur_age = self._blur_age + 1 if blur is not None and blur is self._blur else 0
            if det.phase is not None and det.phase is phase:
                self._phase_age += 1
            else:
                self._phase, self._phase_age = det.phase, 0
            if det.sky is not None and det.sky is sky:
                self._sky_age += 1
            else:
                self._sky, self._sky_age = det.sky, 0
            if det.reason in (Reason.SIZE_JUMP, Reason.SATURATED, Reason.CAMERA_ERROR):
                return self._miss(det)  # the whole frame would not change the verdict
        if det is None or not det.found:
            self._sky = None  # a whole-frame sky is not the window's local one
            det = detect(frame, self.config, None, expected)
            # a whole-frame phase is not carried, as its sky is not: the lit area's threshold
            # is the whole frame's sky and noise (tracking suite, refined phase error of
            # the lock against the windowed frames: 1296x972 1.16 against 0.96 deg mean,
            # 640x480 2.25 / 2.08, 2592x1944 0.83 / 0.84)
            self._phase = None
        if not det.found:
            return self._miss(det)
        self.state = TrackState(det.u, det.v, det.radius, 0)
        self._blur = det.blur
        if det.method == "disc" and det.used_roi and self.refine_every > 1:
            lock = arm(frame, det, self.config, self.refine, previous)
            self._lock, self._refine_age = (None, 0) if isinstance(lock, Refusal) else (lock, 0)
            if isinstance(lock, Refusal):
                self.last_refusal = lock
        return det

    def _refit_hint(self) -> BlurHint | None:
        """At the blur refit: no blur (searched afresh), only the PSF's carried shape
        from the outer fall (:attr:`BlurHint.outer`), kept where the refit's own
        measure resolves none; None without one."""
        if self._blur is None or self._blur.outer is None:
            return None
        return BlurHint(outer=self._blur.outer)

    def _miss(self, det: Detection) -> Detection:
        self._sky = None
        self._blur = None
        self._phase = None
        self._lock = None
        self.state.misses += 1
        if self.state.misses >= self.lost_after:
            self.reset()
        return det
