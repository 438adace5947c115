"""The outer-fall blur by direction (services/vision_pi/outer_blur.py): its moment, its
harmonic and jackknife, and what the detector does with it on an astigmatic and a
round PSF."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.vision_pi import detector
from skyhold.vision_pi import outer_blur as ob
from skyhold.vision_pi.detection import OuterBlur
from skyhold.vision_pi.detector import detect
from skyhold.vision_pi.detector_config import DetectorConfig

from .indep import BOUND, CASES, PHASES, seed_of, tracker_run
from .render_indep import Truth, render

MODE = "2592x1944"
OFF = DetectorConfig(outer_blur=False)


def _frame(case: str, phase: str, i: int) -> tuple[np.ndarray, Truth]:
    return render(MODE, PHASES[phase], CASES[case], seed_of(MODE, phase, case, i))


def _err(det: object, t: Truth) -> float:
    return math.hypot(det.u - t.u, det.v - t.v)  # type: ignore[attr-defined]


def _edge_image(sigma: float, sky: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A vertical step (100 DN left of x = 40.3 px) blurred by a Gaussian of ``sigma``
    px, on a sky rising ``sky[1]`` DN a px from ``sky[0]`` at x = 0."""
    x = np.arange(80, dtype=np.float64)
    from math import erf, sqrt

    prof = np.array([50.0 * (1.0 - erf((xi - 40.3) / (sqrt(2.0) * sigma))) for xi in x])
    prof += sky[0] + sky[1] * x
    return np.tile(prof.astype(np.float32), (40, 1))


def test_outer_variance_grows_with_the_blur_and_ignores_a_sloping_sky() -> None:
    """On a blurred straight edge the outer moment rises with the blur, by the same gain
    over a sky that slopes under the fall (the local sky line takes it out)."""
    pts = np.array([[40.3, 20.0]])
    centre = (0.0, 20.0)  # rays run along +x, out through the edge
    flat = [float(ob.outer_variance(_edge_image(s), pts, centre, 1.0)[0]) for s in (0.8, 1.0, 1.2)]
    assert flat[0] < flat[1] < flat[2]
    sloped = float(ob.outer_variance(_edge_image(1.0, (5.0, 0.3)), pts, centre, 1.0)[0])
    assert sloped == pytest.approx(flat[1], rel=0.02)


def test_outer_variance_is_nan_without_a_fall() -> None:
    img = np.full((40, 80), 7.0, dtype=np.float32)
    out = ob.outer_variance(img, np.array([[40.0, 20.0]]), (0.0, 20.0), 1.0)
    assert np.isnan(out[0])


def test_harmonic_recovers_its_coefficients_within_the_noise() -> None:
    rng = np.random.default_rng(3)
    phi = np.sort(rng.uniform(-0.5 * math.pi, 0.5 * math.pi, 200))
    y = 1.0 + 0.2 * np.cos(2 * phi) - 0.1 * np.sin(2 * phi) + rng.normal(0, 0.05, phi.size)
    coef, se = ob.harmonic(phi, y)
    assert np.allclose(coef, [1.0, 0.2, -0.1], atol=4 * se + 0.01)
    assert 0.002 < se < 0.02


def test_jackknife_refuses_one_stretch_and_keeps_a_whole_limb_pattern() -> None:
    """A bump on one stretch of the limb (a mare, a halo) reads as many residual
    standard errors of anisotropy; the block jackknife, which leaves that stretch out
    in turn, does not keep it. A true cos 2 phi over the whole limb passes both."""
    rng = np.random.default_rng(5)
    phi = np.sort(rng.uniform(-0.5 * math.pi, 0.5 * math.pi, 240))
    noise = rng.normal(0, 0.03, phi.size)
    local = 1.0 + 0.08 * np.exp(-0.5 * ((phi - 0.9) / 0.15) ** 2) + noise
    whole = 1.0 + 0.12 * np.cos(2 * (phi - 0.4)) + noise
    coef, se = ob.harmonic(phi, local)
    z_res = math.hypot(coef[1], coef[2]) / se
    z_jack = math.hypot(coef[1], coef[2]) / ob.jackknife_se(phi, local, ob.JACKKNIFE_BLOCKS)
    assert z_res > 4.0 > z_jack
    coef, se = ob.harmonic(phi, whole)
    se_j = ob.jackknife_se(phi, whole, ob.JACKKNIFE_BLOCKS)
    assert math.hypot(coef[1], coef[2]) / max(se, se_j) > 8.0


def test_astigmatic_half_moon_gets_its_axis_and_comes_in_bound() -> None:
    """Frame 0 of the independent renderer's astig half Moon at 2592x1944 (axis ratio
    0.74, 0.400 px off without the measure): the wide axis within 15 deg, far above
    the gate, and the centre within 0.1 px."""
    frame, t = _frame("astig", "half", 0)
    assert _err(detect(frame, OFF), t) > 0.3
    seen: list[OuterBlur] = []
    real = ob.measure_outer_blur

    def spy(*a: object, **k: object) -> OuterBlur:
        seen.append(real(*a, **k))  # type: ignore[arg-type]
        return seen[-1]

    mp = pytest.MonkeyPatch()
    mp.setattr(detector, "measure_outer_blur", spy)
    try:
        det = detect(frame)
    finally:
        mp.undo()
    assert seen and seen[-1].blur is not None and seen[-1].z > 2 * DetectorConfig().outer_blur_min_z
    off = (seen[-1].blur.axis - t.draws["axis_angle"]) % math.pi
    assert min(off, math.pi - off) < math.radians(15.0)
    assert _err(det, t) < 0.1


@pytest.mark.parametrize("phase", ["gibbous", "half"])
def test_round_psf_is_left_to_the_round_model(phase: str) -> None:
    """The baseline case's Gaussian PSF: no anisotropy above the gate, the detection
    exactly as with the measure off."""
    frame, _ = _frame("baseline", phase, 1)
    det, base = detect(frame), detect(frame, OFF)
    assert (det.u, det.v, det.radius) == (base.u, base.v, base.radius)


def test_crescents_are_not_measured(monkeypatch: pytest.MonkeyPatch) -> None:
    """Past ``outer_blur_max_phase_deg`` (crescents, measured worse) the measure does
    not run."""
    frame, _ = _frame("astig", "crescent", 0)
    calls: list[object] = []
    monkeypatch.setattr(detector, "measure_outer_blur", lambda *a, **k: calls.append(a))
    det = detect(frame)
    assert det.found and not calls


def test_tracker_carries_the_shape_and_keeps_it_at_refits(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tracked astig gibbous Moon at 2592x1944 drifting 0.3 px a frame (12 frames, a
    blur refit at the tenth): the measure runs on the searched frames only, its shape
    carried between and kept at the refit, whose own measure reads under the gate; every
    frame within the 0.3 px bound, where the round model leaves two out."""
    calls: list[OuterBlur] = []
    real = ob.measure_outer_blur

    def spy(*a: object, **k: object) -> OuterBlur:
        calls.append(real(*a, **k))  # type: ignore[arg-type]
        return calls[-1]

    monkeypatch.setattr(detector, "measure_outer_blur", lambda *a, **k: OuterBlur(None, math.nan))
    off = tracker_run(MODE, "gibbous", "astig", 12)
    assert max(off) > BOUND["gibbous"]
    monkeypatch.setattr(detector, "measure_outer_blur", spy)
    on = tracker_run(MODE, "gibbous", "astig", 12)
    assert max(on) <= BOUND["gibbous"], on
    assert 2 <= len(calls) < 6 and calls[0].blur is not None
    assert any(c.blur is None for c in calls[1:])  # a refit's measure the shape outlived


def test_a_limb_without_points_is_not_measured_and_a_jackknife_needs_two_blocks() -> None:
    """A blank frame (no lit limb on the rays): no measure (None, NaN z), no error;
    a jackknife of one block is a usage error, said as such."""
    from skyhold.vision_pi.smear_estimate import EdgeEstimate

    img = np.zeros((200, 200), dtype=np.float32)
    ang = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
    rays = np.stack([100 + 40 * np.cos(ang), 100 + 40 * np.sin(ang)], 1)
    out = ob.measure_outer_blur(
        img, rays, (100.0, 100.0, 40.0), 0.0, 1.0, EdgeEstimate((1.0,), 6.0, True), 1.5, 4.0
    )
    assert out.blur is None and math.isnan(out.z)
    with pytest.raises(ValueError, match="at least 2 blocks"):
        ob.jackknife_se(ang, np.ones_like(ang), 1)
