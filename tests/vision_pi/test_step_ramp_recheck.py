"""The step + ramp circle re-measured from its own centre where it disagrees with the
first-moment circle (DetectorConfig.step_ramp_recheck; docs/vision.md, session 10,
branch gross): on held-out frames of test_robustness (seed offset 7919, the seeds of
``python -m tests.vision_pi.heldout``, which no suite uses) the first-moment circle was the one off,
and the step + ramp circle, refused for disagreeing with it, was near the truth."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi.detector import DetectorConfig, detect

from . import heldout
from . import test_robustness as rob
from .render import Scene, render

HELD_OUT = 7919


def _frame(mode: str, cls: str, phase: str, k: int) -> tuple[Scene, np.ndarray]:
    """Frame ``k`` of a class's held-out draw at :data:`HELD_OUT`."""
    return heldout.robust_frame(mode, cls, phase, k, HELD_OUT)


def _err(sc: Scene, img: np.ndarray, recheck: bool, hull_start: bool = True) -> tuple[float, str]:
    det = detect(img, DetectorConfig(step_ramp_recheck=recheck, hull_start=hull_start))
    assert det.found
    return math.hypot(det.u - sc.u, det.v - sc.v), det.method


def test_wide_blur_gibbous_moon_keeps_the_step_ramp_circle() -> None:
    """A 45 deg gibbous Moon under 2.86 px blur (r = 20 px, maria): the first moment's
    window truncates the blur (1.59 px measured), its circle 2.8 px off; the step + ramp
    circle (blur 2.55) 2.1 px from it was refused, leaving the plain arc (1.53 px off)."""
    sc, img = _frame("640x480", "blur", "gibbous", 5)
    before, m_before = _err(sc, img, False)
    after, m_after = _err(sc, img, True)
    assert before > 1.0 and m_before == "limb"
    assert after < rob.BOUND["gibbous"] and m_after == "limb_phase"


def test_faint_crescent_recentres_its_first_moment_edges() -> None:
    """An under-exposed crescent (snr 13): the first-moment circle 6.6 px off, the step
    + ramp one 0.4 px; below low_snr the detector goes back to first-moment edges, now
    measured from the step + ramp circle's centre (3.76 -> < 1 px, the crescent bound).
    Its first limb circle held the cusps alone (19 of 65 points): with ``hull_start``
    (session 12) it starts 1.3 px off and needs no recheck (0.45 px either way), so the
    failure is reproduced with ``hull_start`` off."""
    sc, img = _frame("640x480", "under", "crescent", 1)
    before, _ = _err(sc, img, False, hull_start=False)
    after, m_after = _err(sc, img, True, hull_start=False)
    assert before > 3.0
    assert after < rob.BOUND["crescent"] and m_after == "limb_phase"
    for recheck in (False, True):
        err, method = _err(sc, img, recheck)
        assert err < rob.BOUND["crescent"] and method == "limb_phase"


def test_agreeing_circles_are_not_rechecked() -> None:
    """Where the two circles agree (the suite's frames) nothing changes."""
    rng = np.random.default_rng(rob._seed("640x480", "maria", "half"))
    sc = rob.scene("640x480", "maria", "half", 0, rng)
    img = render(sc, rng)
    a = detect(img, DetectorConfig(step_ramp_recheck=False))
    b = detect(img, DetectorConfig(step_ramp_recheck=True))
    assert (a.u, a.v, a.radius, a.method) == (b.u, b.v, b.radius, b.method)
