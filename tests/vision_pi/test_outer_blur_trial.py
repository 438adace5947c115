"""The outer-fall blur trial (tests/vision_pi/outer_blur_trial.py, not wired into the
detector): what it measures on an astigmatic and a round PSF."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi import detector
from skyhold.vision_pi.detector import detect

from . import outer_blur_trial as obt
from .indep import CASES, PHASES, seed_of
from .render_indep import Truth, render

MODE = "2592x1944"


def _frame(case: str, i: int) -> tuple[np.ndarray, Truth]:
    return render(MODE, PHASES["half"], CASES[case], seed_of(MODE, "half", case, i))


def test_astigmatic_half_moon_gets_its_axis_and_comes_in_bound() -> None:
    """Frame 0 of the astig half Moon (axis ratio 0.76, 0.400 px off as built): the
    measure finds the wide axis within 15 deg, far above its noise, and the centre
    moves within 0.1 px."""
    frame, t = _frame("astig", 0)
    base = detect(frame)
    assert math.hypot(base.u - t.u, base.v - t.v) > 0.3
    obt.LOG.clear()
    with obt.trial():
        det = detect(frame)
    z, blur = obt.LOG[-1]
    assert blur is not None and z > 2 * obt.MIN_Z
    off = (blur.axis - t.draws["axis_angle"]) % math.pi
    assert min(off, math.pi - off) < math.radians(15.0)
    assert math.hypot(det.u - t.u, det.v - t.v) < 0.1


def test_round_psf_is_left_to_the_round_model() -> None:
    """A Gaussian PSF (the baseline case): no anisotropy above its noise, the detection
    exactly as without the trial."""
    frame, _ = _frame("baseline", 1)
    base = detect(frame)
    obt.LOG.clear()
    with obt.trial():
        det = detect(frame)
    assert obt.LOG and all(blur is None and z < obt.MIN_Z for z, blur in obt.LOG)
    assert (det.u, det.v, det.radius) == (base.u, base.v, base.radius)


def test_the_detector_is_restored_after_the_trial() -> None:
    original = vars(detector)["_phase_corrected_circle"]
    with obt.trial():
        assert vars(detector)["_phase_corrected_circle"] is not original
    assert vars(detector)["_phase_corrected_circle"] is original
