"""No directional blur fit below low_snr (DetectorConfig.directional_low_snr False;
docs/vision.md, session 10, branch cres): on faint crescents (snr 37-41, the step
alone) the per-direction best blurs scatter with the noise, a round PSF reads as
anisotropic (0.40-0.64), and the phase-bias model's smear or ellipse from it moved the
circle 3-5 px. Frames of test_robustness's held-out draw at seed offset 104729 (the
second draw of ``python -m tests.vision_pi.heldout``, which no suite uses)."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.step_ramp import step_ramp_edges

from . import heldout
from . import test_robustness as rob
from .render import Scene

HELD_OUT = 104729


def _frame(mode: str, cls: str, phase: str, k: int) -> tuple[Scene, np.ndarray]:
    """Frame ``k`` of a class's held-out draw at :data:`HELD_OUT`."""
    return heldout.robust_frame(mode, cls, phase, k, HELD_OUT)


def _err(
    sc: Scene, img: np.ndarray, directional: bool, fall_mid: bool = True
) -> tuple[float, str, float]:
    det = detect(img, DetectorConfig(directional_low_snr=directional, smear_fall_mid=fall_mid))
    assert det.found
    return math.hypot(det.u - sc.u, det.v - sc.v), det.method, det.snr


def test_faint_crescent_is_not_pushed_out_by_a_spurious_smear() -> None:
    """640x480 combined_large crescent, frame 0 (r 35.9 px, round 1.85 px blur, maria,
    3x sky gradient): the directional fit read anisotropy 0.64, a 10.7 px smear, and
    the correction moved the circle from 0.96 to 5.17 px off; with a round blur 0.12.
    Session 11 (``moth2``): with the smear measure's search from each ray's fall middle
    (``smear_fall_mid``) no model reaches that anisotropy, the smear is refused and the
    directional path is 0.45 px off; the 5.1 px is that of ``smear_fall_mid`` off."""
    sc, img = _frame("640x480", "combined_large", "crescent", 0)
    before, _, snr = _err(sc, img, True, fall_mid=False)
    after, m_after, _ = _err(sc, img, False)
    assert snr < DetectorConfig().low_snr
    assert before > 3.0
    assert after < rob.BOUND["crescent"] and m_after == "limb_phase"
    assert _err(sc, img, True)[0] < rob.BOUND["crescent"]


def test_faint_crescent_without_a_smear_is_not_pushed_out_by_an_ellipse() -> None:
    """1296x972 combined crescent, frame 4 (round 2.93 px blur): anisotropy 0.40 and no
    smear, the elliptical model moved the circle from 2.1 to 3.73 px off; round: 0.35."""
    sc, img = _frame("1296x972", "combined", "crescent", 4)
    before, _, _ = _err(sc, img, True)
    after, m_after, _ = _err(sc, img, False)
    assert before > 3.0
    assert after < rob.BOUND["crescent"] and m_after == "limb_phase"


def test_step_ramp_edges_round_only_when_asked() -> None:
    """``directional_fit`` False: no directional model, a round blur of the trials."""
    sc, img = _frame("640x480", "combined_large", "crescent", 0)
    gray = img.astype(np.float32) - float(np.median(img))
    ang = np.linspace(-math.pi, math.pi, 96, endpoint=False)
    rays = np.stack([sc.u + sc.radius * np.cos(ang), sc.v + sc.radius * np.sin(ang)], axis=1)
    sigmas = (0.5, 0.75, 1.0, 1.3, 1.6, 2.0, 2.6)
    _, sigma, round_only = step_ramp_edges(
        gray, rays, (sc.u, sc.v), sigmas, full_model=False, directional_fit=False
    )
    assert round_only is None and sigma in sigmas
