"""The robustness classes through the Tracker, the path the vision service runs:
each scene locked on a whole-frame search, then followed in its tracking window with
the sky and the blur carried from frame to frame (tests/vision_pi/render.py scenes of
test_robustness, new noise on every frame).

Bound on every tracked frame, as in test_robustness (px of the frame): full 0.1,
half 0.3, crescent 1.0; a frame lost counts as out of bound. A case out of bound is an
``xfail(strict=True)`` naming the error measured
(``python -m tests.vision_pi.test_robustness_tracking`` prints them all).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.vision_pi.tracker import Tracker

from . import test_robustness as rob
from .render import render
from .robustness_cases import case_params, print_table

TRACKED = 2  # frames after the lock

#: (class, phase, mode) -> the worst error measured (px) where the bound is not met:
#: ``python -m tests.vision_pi.test_robustness_tracking``, 2026-12-16 (session 7; the
#: under-exposed half Moon at 640x480 re-measured 2026-12-17, session 9; the combined
#: gibbous Moon at 640x480, the full Moons at 640x480 (x1.78) and 2592x1944 with
#: ``blur_median``, 2026-12-17, session 9; the limb rays one per 2 contour px,
#: ``edge_ray_spacing_px``, re-measured 2026-12-17, session 17; the tracked partial Moons'
#: phase carried from the first windowed frame, ``PhaseHint``, re-measured 2026-12-17,
#: session 17 ``phc``; the full discs with the disc refine back on 96 rays,
#: ``RefineConfig.follow_spacing`` off, re-measured 2026-12-17, session 17; the full
#: discs' conditional weights, ``disc_conditional_weights``, re-measured 2026-12-18,
#: session 20), these seeds.
NOT_MET: dict[tuple[str, str, str], float] = {
    ("blur", "full", "2592x1944"): 0.128,
    ("blur", "gibbous", "640x480"): 0.323,
    ("blur", "half", "640x480"): 0.551,
    ("under", "half", "640x480"): 0.326,
    ("combined", "full", "1296x972"): 0.121,
    ("combined", "gibbous", "640x480"): 0.490,
    ("combined_large", "full", "640x480"): 0.116,
    ("combined_large", "gibbous", "640x480"): 0.317,
    ("combined_large", "gibbous", "1296x972"): 0.532,
    ("combined_large", "half", "640x480"): 0.387,
}


def tracked_errors(mode: str, cls: str, phase: str) -> list[float]:
    """Centre errors (px) of the tracked frames (inf where not found) of one scene."""
    rng = np.random.default_rng(rob._seed("tracking", mode, cls, phase))
    sc = rob.scene(mode, cls, phase, 1, rng)
    tracker = Tracker()
    tracker.process(render(sc, rng))
    out = []
    for _ in range(TRACKED):
        det = tracker.process(render(sc, rng))
        out.append(math.hypot(det.u - sc.u, det.v - sc.v) if det.found else math.inf)
    return out


CASES = case_params(rob.CLASSES, list(rob.PHASES), rob.MODES, rob.BOUND, NOT_MET)


@pytest.mark.parametrize("mode,cls,phase", CASES)
def test_tracked_class_within_bound_on_every_frame(mode: str, cls: str, phase: str) -> None:
    errs = tracked_errors(mode, cls, phase)
    assert max(errs) <= rob.BOUND[phase], errs


def main() -> int:
    """Print the worst and RMS error per class, phase and resolution."""
    print_table("class", rob.CLASSES, list(rob.PHASES), rob.MODES, rob.BOUND, tracked_errors)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
