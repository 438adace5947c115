"""The blur by direction: the model's fit from the search's residuals, and its use on
a smeared Moon (tests/vision_pi/render_optics.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from skyhold.camera_model import CameraModel
from skyhold.vision_pi import detector as det_mod
from skyhold.vision_pi import smear_estimate, step_ramp
from skyhold.vision_pi.detector import BlurHint, detect
from skyhold.vision_pi.edge_blur import (
    ANISOTROPY_MIN,
    DirectionalBlur,
    fit_directional_blur,
    robust_harmonic_fit,
)
from skyhold.vision_pi.tracker import Tracker

from .render_optics import OpticsScene, render_optics, textured

SIGMAS = np.array([0.5, 0.7, 0.9, 1.15, 1.45, 1.85, 2.35])


def _residuals(phi: np.ndarray, truth: DirectionalBlur, rng: np.random.Generator) -> np.ndarray:
    """SSE curves with their minimum at each direction's true blur, plus noise."""
    want = truth.sigma(phi, 0.1, 10.0)
    sse = (np.log(SIGMAS[None, :]) - np.log(want[:, None])) ** 2 * 100.0 + 5.0
    return np.asarray(sse + rng.normal(0.0, 0.5, sse.shape))


def test_the_model_is_the_projection_of_the_psf_covariance() -> None:
    """sigma^2(phi) = n^T S n: a smear of length L along 30 deg over a 0.5 px lens."""
    length, ang, lens = 4.0, math.radians(30.0), 0.5
    sxx = lens**2 + length**2 / 12.0 * math.cos(ang) ** 2
    syy = lens**2 + length**2 / 12.0 * math.sin(ang) ** 2
    sxy = length**2 / 12.0 * math.sin(ang) * math.cos(ang)
    model = DirectionalBlur((sxx + syy) / 2.0, (sxx - syy) / 2.0, sxy)
    phi = np.linspace(0.0, math.pi, 7)
    n = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    proj = np.einsum("ni,ij,nj->n", n, np.array([[sxx, sxy], [sxy, syy]]), n)
    np.testing.assert_allclose(model.sigma(phi, 0.0, 10.0) ** 2, proj, rtol=1e-12)
    assert model.axis == pytest.approx(ang)
    assert model.anisotropy > ANISOTROPY_MIN


@pytest.mark.parametrize("coverage", [2.0 * math.pi, math.pi])  # a full disc, a lit half
def test_fit_recovers_a_smear_from_the_search_residuals(coverage: float) -> None:
    rng = np.random.default_rng(3)
    truth = DirectionalBlur(1.6, 0.9, -0.5)  # widest at -14.5 deg
    phi = np.linspace(0.0, coverage, 24, endpoint=False) + 0.3
    sse = _residuals(phi, truth, rng)
    fit = fit_directional_blur(phi, sse, np.ones_like(sse, dtype=bool), SIGMAS)
    assert fit is not None
    assert fit.anisotropy > ANISOTROPY_MIN
    assert math.degrees(abs(fit.axis - truth.axis)) < 10.0
    assert fit.mean_sigma == pytest.approx(truth.mean_sigma, rel=0.15)


def test_a_round_blur_stays_round_and_a_short_arc_is_refused() -> None:
    rng = np.random.default_rng(4)
    phi = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    round_ = fit_directional_blur(
        phi, _residuals(phi, DirectionalBlur(1.2, 0.0, 0.0), rng), np.ones((24, 7), bool), SIGMAS
    )
    assert round_ is not None and round_.anisotropy < ANISOTROPY_MIN
    arc = np.linspace(0.0, math.radians(40.0), 24)  # a thin crescent's limb: no axis
    sse = _residuals(arc, DirectionalBlur(1.6, 0.9, -0.5), rng)
    assert fit_directional_blur(arc, sse, np.ones_like(sse, dtype=bool), SIGMAS) is None
    few = fit_directional_blur(phi[:8], sse[:8], np.ones((8, 7), bool), SIGMAS)
    assert few is None


def test_the_robust_fit_leaves_out_a_bump_at_the_limb() -> None:
    """Session 11 (``moth``): a held-out 1296x972 smeared half Moon (5.25 px along 129
    deg) had three directions at an end of the lit arc measured at the search's top
    blur (2.66 px for ~0.73 around them), and least squares turned them into a 7.7 px
    smear along 104 deg (2.87 px off). A smear's sigma^2 is one broad harmonic; the
    robust fit leaves such a bump out and finds the smear's axis and size."""
    truth = DirectionalBlur(1.4, -0.3, -1.1)
    phi = np.linspace(math.radians(87.0), math.radians(257.0), 60)
    best = truth.sigma(phi, 0.1, 10.0) + np.random.default_rng(5).normal(0.0, 0.02, phi.size)
    bump = np.abs(phi - math.radians(248.0)) < math.radians(10.0)
    best[bump] = 2.66
    design = np.stack([np.ones_like(phi), np.cos(2.0 * phi), np.sin(2.0 * phi)], axis=1)
    ls, *_ = np.linalg.lstsq(design, best * best, rcond=None)
    (a, b, c), w = robust_harmonic_fit(design, best)
    got, plain = DirectionalBlur(a, b, c), DirectionalBlur(*(float(x) for x in ls))
    assert math.degrees(abs(got.axis - truth.axis)) < 2.0
    assert math.degrees(abs(plain.axis - truth.axis)) > 10.0
    np.testing.assert_allclose((a, b, c), (truth.a, truth.b, truth.c), atol=0.05)
    assert np.all(w[bump] == 0.0) and np.all(w[~bump] > 0.5)
    # without a bump it is least squares' fit
    clean = truth.sigma(phi, 0.1, 10.0)
    (a2, b2, c2), _ = robust_harmonic_fit(design, clean)
    np.testing.assert_allclose((a2, b2, c2), (truth.a, truth.b, truth.c), atol=1e-6)


def test_a_robust_fit_carries_its_weights_to_a_model_fitted_alike() -> None:
    """fit_directional_blur(robust=True) returns each ray's weight; a model's blurs
    fitted with those weights leave out the same rays (the frame and its model are
    measured over the same directions)."""
    rng = np.random.default_rng(6)
    truth = DirectionalBlur(1.6, 0.9, -0.5)
    phi = np.linspace(0.0, math.pi, 48, endpoint=False) + 0.3
    sse = _residuals(phi, truth, rng)
    ok = np.ones_like(sse, dtype=bool)
    fit = fit_directional_blur(phi, sse, ok, SIGMAS, subgrid=True, robust=True)
    assert fit is not None and fit.weights is not None and fit.weights.shape == phi.shape
    again = fit_directional_blur(phi, sse, ok, SIGMAS, subgrid=True, weights=fit.weights)
    assert again is not None
    np.testing.assert_allclose((again.a, again.b, again.c), (fit.a, fit.b, fit.c), atol=1e-9)
    assert again.weights is None
    none = np.zeros_like(phi)
    assert fit_directional_blur(phi, sse, ok, SIGMAS, subgrid=True, weights=none) is None


def test_the_detector_fits_the_smear_robustly_by_default() -> None:
    assert det_mod.DetectorConfig().smear_robust


def _smeared(mode: str, i: int, rng: np.random.Generator) -> OpticsScene:
    cam = CameraModel.for_mode(mode)
    r = cam.moon_radius_px * 1.3
    maria, craters = textured(rng)
    return OpticsScene(
        width=cam.width,
        height=cam.height,
        u=cam.width / 2 + rng.uniform(-20, 20),
        v=cam.height / 2 + rng.uniform(-20, 20),
        radius=r,
        psf="motion",
        psf_size=5.0,
        psf_angle=math.radians(35.0 + 40.0 * i),
        maria=maria,
        craters=craters,
    )


@pytest.mark.parametrize("mode", ["1296x972", "2592x1944"])
def test_a_smeared_full_moon_is_fitted_by_direction(
    mode: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A 4 px smear: the model is resolved along the smear (on 3 frames of 4 at
    least), and the centre is within 0.15 px on every frame. With one blur for every
    direction the frames are discs within 0.15 px too: the smear's asymmetric limb
    points once passed the terminator test (1.1-1.6 px off as gibbous) but their step
    heights do not fall towards the deficit as at a terminator."""
    errs: dict[str, list[float]] = {}
    resolved = 0
    for name, threshold in (("one", math.inf), ("directional", ANISOTROPY_MIN)):
        for mod in (step_ramp, smear_estimate):  # where the directional model is used
            monkeypatch.setattr(mod, "ANISOTROPY_MIN", threshold)
        rng = np.random.default_rng(21)
        errs[name] = []
        for i in range(4):
            sc = replace(_smeared(mode, i, rng), psf_size=4.0)
            det = detect(render_optics(sc, rng))
            assert det.found and det.blur is not None, det
            assert det.method == "disc", (name, i, det.method)
            errs[name].append(math.hypot(det.u - sc.u, det.v - sc.v))
            model = det.blur.directional
            if name == "directional" and model is not None:
                resolved += 1
                assert model.anisotropy >= ANISOTROPY_MIN
                off = (model.axis - sc.psf_angle + math.pi / 2) % math.pi - math.pi / 2
                assert abs(math.degrees(off)) < 20.0  # trial blurs x 1.25-1.5 apart
            elif name == "one":
                assert model is None
    assert resolved >= 3  # a 4 px smear: anisotropy ~0.7 expected, 0.35 needed
    assert max(errs["directional"]) <= 0.15, errs
    assert max(errs["one"]) <= 0.15, errs


def test_the_tracker_carries_the_directional_blur_to_the_next_frames(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The model found on the first frame is the next frames' (no search over blurs)."""
    rng = np.random.default_rng(12)
    sc = replace(_smeared("1296x972", 0, rng), psf_size=4.0)
    given: list[object] = []
    real = step_ramp.step_ramp_edges  # patched where the detector's stages look it up

    def spy(*a: object, **kw: object) -> object:
        given.append(kw.get("directional"))
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(det_mod, "step_ramp_edges", spy)
    tracker = Tracker()
    first = tracker.process(render_optics(sc, rng))
    assert first.blur is not None and first.blur.directional is not None
    for _ in range(3):
        det = tracker.process(render_optics(sc, rng))
        assert det.found and det.blur is not None
        assert det.blur.directional == first.blur.directional
    assert given[0] is None and given[1:] == [first.blur.directional] * 3


def test_a_round_hint_on_a_smeared_moon_keeps_one_blur() -> None:
    """A hint without a direction means: the last frame had a round PSF; the frame
    is fitted with that one blur (and searched afresh at the tracker's refit)."""
    rng = np.random.default_rng(13)
    sc = replace(_smeared("1296x972", 1, rng), psf_size=4.0)
    img = render_optics(sc, rng)
    searched = detect(img)
    assert searched.blur is not None and searched.blur.directional is not None
    hinted = detect(img, blur=BlurHint(searched.blur.edge_sigma))
    assert hinted.found and hinted.blur is not None and hinted.blur.directional is None


def test_a_smeared_moon_is_not_armed_for_the_one_blur_refine() -> None:
    """The tracker's disc refine fits one blur: a smear keeps the full detector."""
    from skyhold.vision_pi.detector import DetectorConfig
    from skyhold.vision_pi.disc_refine import RefineConfig, Refusal, arm

    rng = np.random.default_rng(14)
    sc = replace(_smeared("1296x972", 2, rng), psf_size=4.0)
    img = render_optics(sc, rng)
    det = detect(img)
    assert det.found and det.blur is not None and det.blur.directional is not None
    assert arm(img, det, DetectorConfig(), RefineConfig()) is Refusal.DIRECTIONAL_BLUR
