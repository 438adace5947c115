"""A crescent's smear measured where the detector's 24-ray search resolves none
(DetectorConfig.crescent_smear; docs/vision.md, session 11, branch motc): frames of
test_robustness_optics's held-out draw at seed offset 104729 (the second draw of
``python -m tests.vision_pi.heldout optics``, which no suite uses)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.smear_psf import Smear

from . import heldout
from . import test_robustness_optics as opt
from .render_optics import OpticsScene, render_optics

HELD_OUT = 104729


def _frame(
    mode: str, psf: str, phase: str, k: int, offset: int = HELD_OUT
) -> tuple[OpticsScene, np.ndarray]:
    """Frame ``k`` of an optics case's held-out draw at ``offset``."""
    rng = np.random.default_rng(heldout._seed("optics", mode, psf, phase) + offset)
    for i in range(k + 1):
        sc = opt.scene(mode, psf, phase, i, rng)  # type: ignore[arg-type]
        img = render_optics(sc, rng)
    return sc, img


def _err(sc: OpticsScene, img: np.ndarray, on: bool) -> float:
    det = detect(img, DetectorConfig(crescent_smear=on))
    assert det.found and det.method == "limb_phase"
    return math.hypot(det.u - sc.u, det.v - sc.v)


def test_smeared_crescent_gets_its_smear() -> None:
    """640x480 motion crescent, frame 4 (r 35.1 px, a 5.65 px smear at 58 deg): the
    24-ray search read 0.23 anisotropy, the Gaussian model left 1.74 px; the wide
    measure's smear (5.3 px at 60 deg) 0.39."""
    sc, img = _frame("640x480", "motion", "crescent", 4)
    before, after = _err(sc, img, False), _err(sc, img, True)
    assert before > opt.BOUND["crescent"]
    assert after < 0.5 * opt.BOUND["crescent"]


@pytest.mark.parametrize(
    ("psf", "k", "offset"),
    [("defocus", 0, HELD_OUT), ("defocus", 1, HELD_OUT), ("moffat", 0, 7919)],
)
def test_round_psf_crescent_is_unchanged(psf: str, k: int, offset: int) -> None:
    """Crescents under a round PSF at 640x480: no smear, the same circle. The Moffat
    frame (offset 7919, frame 0: r 36 px, alpha 1.33 px) reads anisotropy 0.47 with
    its widest blur 9 deg off the lit direction, which a 2.5 px smear would take
    (0.049 -> 0.354 px); the measure along the lit direction is refused."""
    sc, img = _frame("640x480", psf, "crescent", k, offset)
    assert _err(sc, img, False) == _err(sc, img, True)


def test_smear_blur_inverts_from_blur() -> None:
    """Smear.blur is the covariance Smear.from_blur reads the smear off."""
    sm = Smear(5.0, 0.7, 0.6)
    back = Smear.from_blur(sm.blur())
    assert math.isclose(back.length, sm.length, rel_tol=1e-9)
    assert math.isclose(back.sigma, sm.sigma, rel_tol=1e-9)
    assert math.isclose(back.axis, sm.axis, abs_tol=1e-9)


@pytest.mark.parametrize("carry", [False, True])
def test_carried_crescent_smear_is_used(carry: bool) -> None:
    """The same frame with the blur a tracker carries from it (its round sigma, kept by
    the check: ``checked``, and its smear): no search runs, so no smear is measured;
    the carried smear is used (session 12, ``trk``), as it came, else the Gaussian
    model's 1.7 px again."""
    sc, img = _frame("640x480", "motion", "crescent", 4)
    cfg = DetectorConfig(crescent_smear_carry=carry)
    lock = detect(img, cfg)
    assert lock.blur is not None and lock.blur.directional is None
    assert lock.blur.smear is not None
    hint = replace(lock.blur, checked=True)
    det = detect(img, cfg, blur=hint)
    assert det.found and det.method == "limb_phase" and det.blur is not None
    err = math.hypot(det.u - sc.u, det.v - sc.v)
    if carry:
        assert det.blur.smear is lock.blur.smear
        assert err < 0.5 * opt.BOUND["crescent"]
    else:
        assert det.blur.smear is None
        assert err > opt.BOUND["crescent"]
