"""Detector accuracy on rendered frames with known centres, and the not-found reasons."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import replace

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from skyhold.camera_model import CameraModel
from skyhold.vision_pi import detector as det_mod
from skyhold.vision_pi import step_ramp as sr_mod
from skyhold.vision_pi.circle_fit import fit_circle, limb_circle, position_angles, robust_circle
from skyhold.vision_pi.detector import DetectorConfig, Reason, Window, detect
from skyhold.vision_pi.edge_points import subpixel_edges
from skyhold.vision_pi.lit_part import disc_fill, phase_mismatch
from skyhold.vision_pi.phase_correction import _phase_corrected_circle
from skyhold.vision_pi.sky_model import fit_sky
from skyhold.vision_pi.smear_estimate import EdgeEstimate
from skyhold.vision_pi.step_ramp import psf_sigma, step_ramp_blurs, step_ramp_edges
from skyhold.vision_pi.synthetic_sky import (
    Image,
    SkyScene,
    expose,
    moon_patch,
    quantise,
    render,
)

from .render import Mare as IndependentMare
from .render import Scene as IndependentScene
from .render import render as render_independent

Renderer = Callable[[SkyScene, np.random.Generator], Image]


def _errors(
    mode: str,
    phase: float,
    n: int,
    seed: int,
    config: DetectorConfig | None = None,
    renderer: Renderer = render,
) -> tuple[np.ndarray, set[str]]:
    config = config or DetectorConfig()
    cam = CameraModel.for_mode(mode)
    rng = np.random.default_rng(seed)
    errs, methods = [], set()
    for _ in range(n):
        r = cam.moon_radius_px
        u = rng.uniform(3 * r, cam.width - 3 * r)
        v = rng.uniform(3 * r, cam.height - 3 * r)
        scene = SkyScene(
            u=u,
            v=v,
            phase_angle=phase,
            blur_sigma=rng.uniform(0.7, 1.5),
            bright_limb_angle=rng.uniform(0, 2 * math.pi),
        ).with_camera(cam)
        scene = SkyScene(**{**scene.__dict__, "u": u, "v": v})
        det = detect(renderer(scene, rng), config)
        assert det.found, det
        assert abs(det.radius - r) < 0.05 * r
        errs.append(math.hypot(det.u - u, det.v - v))
        methods.add(det.method)
    return np.asarray(errs), methods


@pytest.mark.parametrize("mode,n", [("640x480", 12), ("2592x1944", 2)])
def test_full_moon_centre_within_0p1_px_rms(mode: str, n: int) -> None:
    errs, methods = _errors(mode, 0.0, n, seed=1)
    assert float(np.sqrt(np.mean(errs**2))) < 0.1
    assert methods == {"disc"}


def test_half_moon_every_frame_within_0p5_px_at_640x480() -> None:
    # R = 20 px: 0.072 px RMS, 0.11 px max on these 12 frames (0.085 / 0.21 over 40 of
    # seed 7; with the limb model instead of the phase-bias circle 0.125 / 0.22 and
    # 0.123 / 0.29; docs/vision.md)
    errs, methods = _errors("640x480", math.pi / 2, 12, seed=2)
    assert float(errs.max()) < 0.5
    assert float(np.sqrt(np.mean(errs**2))) < 0.25
    assert methods == {"limb_phase"}


def test_half_moon_centre_within_0p5_px_at_full_resolution() -> None:
    errs, methods = _errors("2592x1944", math.pi / 2, 2, seed=2)
    assert float(errs.max()) < 0.25
    assert methods == {"limb_phase"}


@pytest.mark.parametrize(
    "phase_deg",
    [10.0, 20.0, 60.0, 115.0],
)
def test_other_phases_give_the_disc_not_the_lit_part(phase_deg: float) -> None:
    errs, _ = _errors("1296x972", math.radians(phase_deg), 3, seed=3)
    # the lit-part centroid would be off by a large fraction of the radius (~40 px);
    # at 115 deg the worst of 10 frames is 0.20 px
    assert float(errs.max()) < 0.5


def test_known_radius_prior_holds_a_130_deg_crescent_at_640x480() -> None:
    # free radius: 0.54 px RMS, 1.07 px max (20 frames); prior at the true radius
    # (sigma 0.1 px): 0.20 / 0.33 px; prior 1 % too large: 0.34 / 0.47 px
    # (the limb-model fit, ``--limb-fit model``: on these frames of its own law)
    r0 = CameraModel.for_mode("640x480").moon_radius_px
    cfg = DetectorConfig(radius_prior_px=r0, radius_prior_sigma_px=0.1, phase_bias=False)
    errs, methods = _errors("640x480", math.radians(130.0), 5, seed=2, config=cfg)
    assert float(errs.max()) < 0.5
    assert methods == {"limb_model"}


def test_radius_prior_flags_halve_the_error_on_a_130_deg_crescent() -> None:
    # the same 6 frames through the CLI's config: free radius 0.38 px RMS, 0.52 px max;
    # --radius-prior-px at the true radius, --radius-prior-sigma-px 0.1: 0.19 / 0.24 px
    from skyhold.vision_pi.cli import _add_detector_arguments, _config

    p = argparse.ArgumentParser()
    _add_detector_arguments(p)
    r0 = CameraModel.for_mode("640x480").moon_radius_px
    model = ["--limb-fit", "model"]
    prior = _config(
        p.parse_args([*model, "--radius-prior-px", repr(r0), "--radius-prior-sigma-px", "0.1"])
    )
    free_cfg = _config(p.parse_args(model))
    free, _ = _errors("640x480", math.radians(130.0), 6, seed=2, config=free_cfg)
    held, methods = _errors("640x480", math.radians(130.0), 6, seed=2, config=prior)
    assert methods == {"limb_model"}
    rms_free, rms_held = (float(np.sqrt(np.mean(e**2))) for e in (free, held))
    assert rms_held < 0.7 * rms_free
    assert float(held.max()) < 0.35


def test_radius_prior_keeps_the_phase_corrected_circle_on_a_crescent_with_maria() -> None:
    """With a known radius the default fit stays the phase-corrected circle, the prior
    one more observation in its Tukey fit: it used to hand the frame to the limb-model
    fit, which has no maria (this 130 deg crescent at 1296x972, Minnaert shading, four
    maria, one on the lit limb: 4.5-4.9 px off on 4 noise draws with the exact radius,
    0.02-0.11 px without a prior; with it now 0.03-0.11 px)."""
    mare = IndependentMare
    sc = IndependentScene.for_mode(
        "1296x972",
        u=1097.14, v=614.64, phase=math.radians(130.0), limb_angle=4.906,
        law="minnaert", law_k=0.616, blur=1.274,
        maria=(
            mare((0.4339, -0.6656, 0.6072), 0.4384, 0.505, 0.04),
            mare((0.4191, -0.8798, 0.2243), 0.3487, 0.454, 0.04),
            mare((-0.0514, -0.4058, 0.9125), 0.4276, 0.542, 0.04),
            mare((0.6678, 0.7236, 0.1742), 0.3086, 0.582, 0.04),
        ),
    )  # fmt: skip
    cfg = DetectorConfig(radius_prior_px=sc.radius, radius_prior_sigma_px=0.2)
    for seed in range(2):
        d = detect(render_independent(sc, np.random.default_rng(seed)), cfg)
        assert d.found and d.method == "limb_phase", d
        assert math.hypot(d.u - sc.u, d.v - sc.v) < 0.3, d


def test_an_over_exposed_half_moon_is_corrected_with_its_clipped_limb() -> None:
    """x1.5 exposure: a lunar-Lambert rim (up to 1 + L of the disc's centre) clips over
    ~500 px along the lit limb at 1296x972. The blurred limb then is a clipped step,
    which the step + ramp profile puts further out than a blurred one; the phase-bias
    model clipped on the same pixels measures that. Noise-free, the model's own law:
    0.04-0.10 px with the clip modelled, 0.24-0.32 without."""
    for angle in (0.3, 1.2, 2.0, 4.0):
        sc = IndependentScene.for_mode(
            "1296x972", phase=math.radians(90.0), limb_angle=angle, law="lunar_lambert",
            law_k=0.6, blur=1.8, exposure=1.5, read_noise_dn=0.0, electrons_per_dn=1e9,
        )  # fmt: skip
        sc = replace(sc, u=sc.u + 0.3, v=sc.v - 0.2)
        img = render_independent(sc, np.random.default_rng(1))
        assert int(np.count_nonzero(img == 255)) > 300
        on = detect(img)
        off = detect(img, DetectorConfig(phase_bias_clip=False))
        assert on.method == "limb_phase", on
        assert math.hypot(on.u - sc.u, on.v - sc.v) < 0.15, on
        assert math.hypot(off.u - sc.u, off.v - sc.v) > 0.2, off


def test_robust_circle_radius_prior_is_one_more_observation() -> None:
    """On a 60 deg arc the centre along the arc's axis trades against the radius; the
    known radius takes that out. A sigma far above the points' scatter leaves the
    free fit."""
    rng = np.random.default_rng(4)
    t = np.linspace(-math.pi / 6, math.pi / 6, 40)
    rad = 25.0 + rng.normal(0.0, 0.15, t.size)
    pts = np.column_stack([40.0 + rad * np.cos(t), 30.0 + rad * np.sin(t)])
    start = (39.0, 30.5, 24.0)
    free = robust_circle(pts, start)
    held = robust_circle(pts, start, radius_prior=(25.0, 0.01))
    loose = robust_circle(pts, start, radius_prior=(25.0, 1e6))
    assert abs(held[2] - 25.0) < 0.02
    err_free, err_held = (math.hypot(c[0] - 40.0, c[1] - 30.0) for c in (free, held))
    assert err_held < 0.5 * err_free
    assert loose[:3] == pytest.approx(free[:3], abs=1e-6)


def test_half_moon_with_albedo_texture() -> None:
    """Random low-frequency albedo (x0.6-1.4, cells of ~R/2) on the disc: the limb
    model's brightness, free along the limb and with a radial ramp, absorbs most of it.
    Over 12 seeds x 8 frames (either renderer): median ~0.3 px, RMS 0.3-1.8 px per seed,
    outliers up to ~4 px; here (seed 11, 16 frames) median 0.31 px, 13 of 16 within
    0.75 px. (Untextured: 0.12 px RMS, 0.25 px max.) The old bound, RMS < 0.4 px and max
    < 0.75 px over 8 frames, held for seed 11 on the old renderer only: its best seed
    of 12 (0.31 / 0.59 px); the median and the share of good frames are what is stable."""
    cam = CameraModel.for_mode("640x480")
    rng = np.random.default_rng(11)
    errs = []
    for _ in range(16):
        r = cam.moon_radius_px
        u, v = rng.uniform(3 * r, cam.width - 3 * r), rng.uniform(3 * r, cam.height - 3 * r)
        scene = SkyScene(
            u=u,
            v=v,
            radius=r,
            phase_angle=math.pi / 2,
            bright_limb_angle=rng.uniform(0, 2 * math.pi),
            blur_sigma=1.0,
        )
        x0, y0, patch = moon_patch(scene)
        coarse = rng.uniform(0.6, 1.4, size=(5, 5)).astype(np.float32)
        albedo = cv2.resize(coarse, patch.shape[::-1], interpolation=cv2.INTER_CUBIC)
        sky = np.full((scene.height, scene.width), scene.sky_level, np.float32)
        sky[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] += patch * albedo
        det = detect(quantise(expose(sky, scene, rng, exact=True), scene))
        assert det.found and det.method == "limb_phase", det
        errs.append(math.hypot(det.u - u, det.v - v))
    assert float(np.median(errs)) < 0.5
    assert sum(e < 0.75 for e in errs) >= 12


def test_lit_part_centroid_of_a_half_moon_is_far_off() -> None:
    """Why the limb fit exists: moments of a half Moon are ~0.4 R from the centre."""
    scene = SkyScene(radius=40.0, phase_angle=math.pi / 2)
    det = detect(render(scene, np.random.default_rng(0)), DetectorConfig(method="moments"))
    assert det.found
    assert math.hypot(det.u - scene.u, det.v - scene.v) > 0.3 * scene.radius


def test_fit_circle_exact_on_an_arc() -> None:
    t = np.linspace(-1.2, 1.2, 50)
    pts = np.column_stack([10.0 + 7.0 * np.cos(t), -3.0 + 7.0 * np.sin(t)])
    assert fit_circle(pts) == pytest.approx((10.0, -3.0, 7.0), abs=1e-9)


def test_roi_window_result_matches_full_frame() -> None:
    scene = SkyScene(u=200.3, v=300.8, radius=20.0, width=640, height=480)
    img = render(scene, np.random.default_rng(5))
    full = detect(img)
    roi = detect(img, window=Window.around(205, 296, 40, 640, 480))
    assert roi.found and roi.used_roi and not full.used_roi
    assert math.hypot(roi.u - full.u, roi.v - full.v) < 0.05


def _reason(img: np.ndarray, **kw: object) -> Reason:
    return detect(img, **kw).reason  # type: ignore[arg-type]


def test_reasons() -> None:
    rng = np.random.default_rng(7)
    assert _reason(render(SkyScene(radius=0.0), rng)) is Reason.NO_CANDIDATE
    faint = SkyScene(moon_level=0.05, sky_level=0.04, blur_sigma=0.0, read_noise_dn=0.6)
    assert _reason(render(faint, rng), config=DetectorConfig(min_snr=20.0)) is Reason.TOO_FAINT
    assert _reason(render(SkyScene(radius=1.2, blur_sigma=0.3), rng)) is Reason.TOO_SMALL
    assert _reason(render(SkyScene(u=5.0, v=200.0), rng)) is Reason.TOUCHING_EDGE
    assert _reason(render(SkyScene(moon_level=3.0), rng)) is Reason.SATURATED
    img = render(SkyScene(radius=20.0), rng)
    assert _reason(img, expected_radius=30.0) is Reason.SIZE_JUMP
    assert _reason(img, expected_radius=20.5) is Reason.OK


def test_bad_frames_are_reported_not_raised() -> None:
    assert detect(np.zeros((4, 4), np.uint8)).reason is Reason.CAMERA_ERROR
    assert detect(np.zeros((50, 50), np.float64)).reason is Reason.CAMERA_ERROR
    assert detect("not an image").reason is Reason.CAMERA_ERROR  # type: ignore[arg-type]


def test_colour_mode_finds_the_largest_green_blob() -> None:
    img = np.zeros((240, 320, 3), np.uint8)
    yy, xx = np.mgrid[0:240, 0:320]
    img[(xx - 100.0) ** 2 + (yy - 120.0) ** 2 < 20**2] = (40, 200, 40)  # green, BGR
    img[(xx - 250.0) ** 2 + (yy - 60.0) ** 2 < 8**2] = (40, 200, 40)  # smaller green
    img[(xx - 250.0) ** 2 + (yy - 180.0) ** 2 < 30**2] = (200, 40, 40)  # larger blue
    det = detect(img, DetectorConfig(mode="colour"))
    assert det.found and det.method == "colour"
    assert (det.u, det.v) == pytest.approx((100.0, 120.0), abs=0.05)
    assert det.radius == pytest.approx(20.0, rel=0.05)
    gray = detect(img[:, :, 0], DetectorConfig(mode="colour"))
    assert gray.reason is Reason.CAMERA_ERROR


def test_ten_bit_frames() -> None:
    scene = SkyScene(bit_depth=10, read_noise_dn=8.0, u=300.25, v=200.5)
    img = render(scene, np.random.default_rng(3))
    assert img.dtype == np.uint16 and int(img.max()) <= 1023
    det = detect(img)
    assert det.found and math.hypot(det.u - 300.25, det.v - 200.5) < 0.1


def test_fit_limb_model_recovers_the_centre_from_a_1_px_offset_start() -> None:
    from skyhold.vision_pi.limb_model import fit_limb_model

    scene = SkyScene(
        u=320.3,
        v=240.6,
        radius=40.0,
        phase_angle=math.pi / 2,
        bright_limb_angle=0.4,
        blur_sigma=1.0,
    )
    img = render(scene, np.random.default_rng(4)).astype(np.float32)
    lit = img > float(np.median(img)) + 10.0
    fit = fit_limb_model(img, (321.0, 239.9, 39.5), 0.4, math.radians(60.0), lit)
    assert fit is not None and fit.pixels > 500
    assert math.hypot(fit.u - scene.u, fit.v - scene.v) < 0.1
    assert abs(fit.radius - 40.0) < 0.2 and 0.5 < fit.sigma < 2.0


def _limb_darkened_disc(r: float, sigma: float, size: int = 128) -> np.ndarray:
    """A disc of radius ``r`` px at the image centre, brightness 200 x mu^0.4 (a
    Minnaert-like limb darkening: steep at the limb) on 0, 8 x 8 supersampled, blurred
    by a Gaussian of ``sigma`` px; float32, noise-free."""
    s = 8
    c = (size - 1) / 2.0
    g = (np.arange(size * s) + 0.5) / s - 0.5
    rho2 = ((g[None, :] - c) ** 2 + (g[:, None] - c) ** 2) / (r * r)
    fine = np.where(rho2 < 1.0, 200.0 * np.clip(1.0 - rho2, 0.0, 1.0) ** 0.2, 0.0)
    img = fine.reshape(size, s, size, s).mean(axis=(1, 3))
    return np.asarray(cv2.GaussianBlur(img, (0, 0), sigma), dtype=np.float32)


@pytest.mark.parametrize("sigma", [1.2, 2.5])
def test_step_ramp_edges_find_a_limb_darkened_limb_and_its_blur(sigma: float) -> None:
    """The first moment of the fall sits inside a steeply limb-darkened limb and
    measures a wide blur too narrow (its window truncates it); the step + ramp model,
    started from that blur as the detector does, puts the edge nearer the limb and
    finds the blur (measured: r 29.70 / 29.34 px against 29.44 / 29.19, blur 1.39 /
    2.75 px against 1.39 / 1.72; a noise-free r = 30 px disc)."""
    r = 30.0
    img = _limb_darkened_disc(r, sigma)
    c = (img.shape[1] - 1) / 2.0
    t = np.linspace(0, 2 * math.pi, 64, endpoint=False)
    rays = np.column_stack([c + (r + 1.0) * np.cos(t), c + (r + 1.0) * np.sin(t)])
    first = subpixel_edges(img, rays, (c, c), reach=8.0)
    first_blur = float(np.median(first.sigma))
    edges, found, directional = step_ramp_edges(
        img, rays, (c, c), step_ramp_blurs(first_blur), reach=8.0
    )
    assert directional is None  # a round PSF: one blur
    assert len(edges) == 64
    r_model = float(np.mean(np.hypot(edges.points[:, 0] - c, edges.points[:, 1] - c)))
    r_first = float(np.mean(np.hypot(first.points[:, 0] - c, first.points[:, 1] - c)))
    assert r_first + 0.1 < r_model < r
    assert abs(found - sigma) < 0.2 * sigma + 0.1


def test_robust_circle_ignores_outlying_edge_points() -> None:
    t = np.linspace(0, 2 * math.pi, 80, endpoint=False)
    rad = np.full(t.size, 25.0)
    rad[::5] += 2.0  # a cloud edge or a mare rim: 20 % of the points 2 px out
    pts = np.column_stack([40.0 + rad * np.cos(t), 30.0 + rad * np.sin(t)])
    u, v, r, sel = robust_circle(pts, (41.0, 29.0, 24.0))
    assert (u, v, r) == pytest.approx((40.0, 30.0, 25.0), abs=1e-6)
    assert int(sel.sum()) == 64


def test_compiled_and_numpy_step_ramp_searches_agree() -> None:
    if sr_mod.COMPILED_SEARCH is None:
        pytest.skip("numba not available")
    rng = np.random.default_rng(3)
    img = _limb_darkened_disc(30.0, 1.0) + rng.normal(0.0, 2.0, (128, 128)).astype(np.float32)
    c = 63.5
    t = np.linspace(0, 2 * math.pi, 48, endpoint=False)
    rays = np.column_stack([c + 31.0 * np.cos(t), c + 31.0 * np.sin(t)])
    blurs = step_ramp_blurs(1.3)
    out = []
    for search, dtype in (
        (sr_mod.COMPILED_SEARCH, np.float64),
        (sr_mod._step_ramp_search_numpy, np.float32),
    ):
        saved = sr_mod._SEARCH, sr_mod._WINDOW_DTYPE
        sr_mod._SEARCH, sr_mod._WINDOW_DTYPE = search, dtype
        try:
            out.append(sr_mod._step_ramp_fit(img, rays, (c, c), blurs, reach=8.0))
        finally:
            sr_mod._SEARCH, sr_mod._WINDOW_DTYPE = saved
    (a, sa, ca), (b, sb, cb) = out
    assert sa == sb and len(a) == len(b) == 48
    assert float(np.max(np.abs(a.points - b.points))) < 1e-3
    assert ca == pytest.approx(cb, rel=1e-3)


def test_a_blur_hint_replaces_the_search_over_blurs(monkeypatch: pytest.MonkeyPatch) -> None:
    from skyhold.vision_pi.detector import BlurHint

    rng = np.random.default_rng(12)
    scene = SkyScene(u=320.3, v=240.6, phase_angle=math.pi / 2, bright_limb_angle=0.4)
    img = render(scene, rng)
    tried: list[tuple[float, ...]] = []
    real = sr_mod.step_ramp_edges  # patched where the detector's stages look it up

    def spy(*a: object, **kw: object) -> object:
        tried.append(tuple(a[3]))  # type: ignore[arg-type]
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(det_mod, "step_ramp_edges", spy)
    searched = detect(img)  # (the phase-bias circle's own calls follow each detect's first)
    assert searched.found and searched.blur is not None and len(tried[0]) > 1
    sigma = searched.blur.edge_sigma
    assert tried[0][0] <= sigma <= tried[0][-1]
    tried.clear()
    hinted = detect(img, blur=BlurHint(sigma))  # the search's own pick: the same answer
    assert tried[0] == (sigma,) and hinted.blur is not None and hinted.blur.edge_sigma == sigma
    assert math.hypot(hinted.u - searched.u, hinted.v - searched.v) < 1e-9
    tried.clear()
    outside = detect(img, blur=BlurHint(10.0 * sigma))  # not a blur of this limb: searched
    assert len(tried[0]) > 1 and outside.found
    assert math.hypot(outside.u - scene.u, outside.v - scene.v) < 0.5


def test_a_tracking_window_keeps_the_expected_disc_out_of_its_sky() -> None:
    """A faint, flat full Moon fills a fifth of a two-diameter window: its inner tiles
    pass as sky and lift the quadratic under it, unless the expected disc is left out."""
    rng = np.random.default_rng(31)
    size, r = 324, 80.0
    yy, xx = np.mgrid[0:size, 0:size]
    c = (size - 1) / 2.0
    disc = np.hypot(xx - c, yy - c) <= r
    img = 2.0 + 25.0 * disc + rng.normal(0.0, 1.5, (size, size))
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    plain = fit_sky(img)
    kept_out = fit_sky(img, exclude=(c, c, 1.25 * r + 4.0))
    centre_plain = float(plain.surface()[int(c), int(c)])
    centre_kept = float(kept_out.surface()[int(c), int(c)])
    assert centre_plain > 6.0  # the disc's own tiles pulled the sky up
    assert abs(centre_kept - 2.0) < 1.0
    # a window too small to leave enough sky tiles outside the disc: no exclusion
    k = int(c)
    small = img[k - 60 : k + 60, k - 60 : k + 60]
    a, b = fit_sky(small, exclude=(59.5, 59.5, 100.0)), fit_sky(small)
    assert a.sky_tiles == b.sky_tiles and np.array_equal(a.coef, b.coef)


def _lit_contour(r: float, cos_phase: float, n: int = 720) -> np.ndarray:
    """Outer contour of a disc (centre 0, 0, radius r) lit at phase angle a (cos a =
    ``cos_phase``) from +u: the limb's half circle and the terminator's half ellipse."""
    t = np.linspace(-math.pi / 2, math.pi / 2, n // 2)
    limb = np.column_stack([r * np.cos(t), r * np.sin(t)])
    term = np.column_stack([-cos_phase * r * np.cos(t[::-1]), r * np.sin(t[::-1])])
    return np.vstack([limb, term])


@pytest.mark.parametrize("cos_phase", [1.0, 0.7, 0.0, -0.64])
def test_phase_mismatch_is_zero_for_the_moons_circle_at_any_phase(cos_phase: float) -> None:
    mismatch, d = phase_mismatch(_lit_contour(30.0, cos_phase), 0.0, 0.0, 30.0)
    assert d == pytest.approx(4 * 30.0 * (1 - cos_phase) / (3 * math.pi), rel=0.01, abs=0.01)
    assert abs(mismatch) < 0.02 * 30.0


def test_phase_mismatch_flags_a_circle_round_a_crescents_own_arc() -> None:
    # a crescent (130 deg) and a circle of about its radius centred in the lit part
    contour = _lit_contour(20.0, -0.64)
    mismatch, d = phase_mismatch(contour, 16.0, 0.0, 21.0)
    assert mismatch < -0.25 * 21.0 and d > 10.0


@pytest.mark.parametrize("cos_phase", [1.0, 0.0, -0.64])
def test_disc_fill_is_the_lit_fraction(cos_phase: float) -> None:
    # a contour grown 2 px outside the limb (the threshold's reach) does not count
    contour = _lit_contour(32.0, cos_phase)
    assert disc_fill(contour, 0.0, 0.0, 30.0) == pytest.approx((1 + cos_phase) / 2, abs=0.03)


@pytest.mark.parametrize("seed", range(3))
def test_limb_circle_shrink_only_keeps_a_gibbous_terminator_out(seed: int) -> None:
    """A 45 deg gibbous Moon's limb (lit from +u, 0.9 px edge noise) and terminator
    from the true circle: the tolerance that follows the residuals grows and the
    circle settles between limb and terminator; one that only shrinks does not."""
    rng = np.random.default_rng(seed)
    r = 20.0
    t = np.linspace(-math.pi / 2, math.pi / 2, 48)
    limb = np.column_stack([np.cos(t), np.sin(t)]) * (r + rng.normal(0, 0.9, 48))[:, None]
    term = np.column_stack([-math.cos(math.pi / 4) * r * np.cos(t), r * np.sin(t)])
    pts = np.vstack([limb, term]) + rng.normal(0, 0.3, (96, 2))
    grown = limb_circle(pts, (0.0, 0.0, r))
    shrunk = limb_circle(pts, (0.0, 0.0, r), shrink_only=True)
    assert math.hypot(grown[0], grown[1]) > 2.0 and int(grown[3][48:].sum()) == 48
    assert math.hypot(shrunk[0], shrunk[1]) < 1.5 and int(shrunk[3][48:].sum()) < 24


@pytest.mark.parametrize("law", ["lunar_lambert", "minnaert"])
@pytest.mark.parametrize("radius", [20.0, 40.0])
def test_a_gibbous_moon_near_full_is_found_by_its_terminator(law: str, radius: float) -> None:
    """20 deg from full, the lit part fills (1 + cos 20) / 2 = 0.97 of the disc: taken as
    full, then as gibbous by its terminator's inward deficit and the step heights that
    fall towards it (cos i -> 0 there). With the heights' test made impossible to pass
    the same frames are discs: that decision is what finds them."""

    for s in range(3):
        sc = IndependentScene(
            radius=radius,
            phase=math.radians(20.0),
            limb_angle=0.7 + s,
            law=law,  # type: ignore[arg-type]
            blur=1.0,
        )
        img = render_independent(sc, np.random.default_rng(s))
        det = detect(img)
        assert det.found and det.method.startswith("limb"), (s, det.method)
        assert math.hypot(det.u - sc.u, det.v - sc.v) <= 0.3
        blind = detect(img, DetectorConfig(gibbous_shading_sigma=math.inf))
        assert blind.method == "disc", (s, blind.method)


def _noise_free_partial_moon(
    phase_deg: float, law: str, blur: float = 2.2
) -> tuple[IndependentScene, NDArray[np.float32], NDArray[np.float64]]:
    """A noise-free partial Moon of the independent renderer (r = 20.2 px, ``blur`` px,
    lit towards 0.5 rad) on a 160 x 160 frame: (scene, image, 96 rays on its contour)."""
    from .render import Scene, moon_signal

    sc = Scene(width=160, height=160, u=80.3, v=79.6, radius=20.2, blur=blur)
    sc = replace(sc, phase=math.radians(phase_deg), limb_angle=0.5, law=law)  # type: ignore[arg-type]
    x0, y0, patch = moon_signal(sc)
    img = np.zeros((160, 160), np.float32)
    img[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
    mask = (img > 0.05 * img.max()).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    rays = det_mod._decimate(max(contours, key=len).reshape(-1, 2).astype(np.float64), 96)
    return sc, img, rays


@pytest.mark.parametrize("law", ["minnaert", "lunar_lambert"])
@pytest.mark.parametrize("phase_deg,plain_min", [(90.0, 0.0), (130.0, 0.8)])
def test_phase_corrected_circle_removes_the_blurs_bias_on_a_thin_lit_strip(
    law: str, phase_deg: float, plain_min: float
) -> None:
    """A noise-free crescent under 2.2 px blur (r = 20.2 px, the independent renderer's
    shading laws, not the model's): the Tukey circle through its step + ramp points is
    1.06 / 1.20 px off (Minnaert / lunar-Lambert; half Moon 0.11 / 0.27), the corrected
    one 0.19 / 0.05 (half 0.16 / 0.08), started 0.5 px off."""
    sc, img, rays = _noise_free_partial_moon(phase_deg, law)
    start = (sc.u + 0.4, sc.v - 0.3, sc.radius + 0.5)
    es = math.sqrt(2.2**2 + 1.0 / 12.0)  # the edge's width: PSF and pixel
    edges, _, _ = step_ramp_edges(img, rays, start[:2], (es,), reach=2.0 + 4.0 * es)
    d = edges.points - np.array(start[:2])
    ang = (np.arctan2(d[:, 1], d[:, 0]) - 0.5 + math.pi) % (2.0 * math.pi) - math.pi
    plain = robust_circle(edges.points[np.abs(ang) < math.radians(85.0)], start)
    est = EdgeEstimate((es,), 2.0 + 4.0 * es, True)  # measured from ``start``
    out = _phase_corrected_circle(img, rays, start, 0.5, sc.phase, est, math.radians(85.0))
    assert out is not None
    assert math.hypot(plain[0] - sc.u, plain[1] - sc.v) >= plain_min
    assert math.hypot(out[0] - sc.u, out[1] - sc.v) < 0.25
    assert abs(out[2] - sc.radius) < 0.25


def test_phase_corrected_circle_refuses_a_move_beyond_its_trust_bound() -> None:
    """From a start 9 px off (r = 20.2 px) the corrected circle would move back about
    8 px, more than r / 4 of the start: none is given (a short noisy arc once gave r = 3e5 px in
    detect())."""
    sc, img, rays = _noise_free_partial_moon(130.0, "lunar_lambert")
    es = math.sqrt(2.2**2 + 1.0 / 12.0)
    est = EdgeEstimate((es,), 2.0 + 4.0 * es, True)
    near = (sc.u + 0.4, sc.v - 0.3, sc.radius + 0.5)
    far = (sc.u - 9.0 * math.cos(0.5), sc.v - 9.0 * math.sin(0.5), sc.radius + 9.0)
    assert _phase_corrected_circle(img, rays, near, 0.5, sc.phase, est, 1.48) is not None
    assert _phase_corrected_circle(img, rays, far, 0.5, sc.phase, est, 1.48) is None


def test_edge_estimate_per_ray_gives_the_same_points_on_a_subset_of_rays() -> None:
    """With one trial blur and no directional model each ray's step + ramp point is its
    own (``EdgeEstimate.per_ray``): on every other ray of a half Moon the points are
    exactly those of the full set on the same rays (the phase-bias model runs on the
    on-arc rays alone); with several trial blurs the choice of blur couples the rays."""
    sc, img, rays = _noise_free_partial_moon(90.0, "lunar_lambert", blur=1.5)
    centre = (sc.u + 0.4, sc.v - 0.3)
    est = EdgeEstimate((1.6,), 8.4, True)
    assert est.per_ray
    assert not EdgeEstimate((1.2, 1.6), 8.4, True).per_ray
    full, half = est.on(img, rays, centre), est.on(img, rays[::2], centre)
    assert len(half) >= 20
    # each subset point is the full set's point on the same ray (matched by angle)
    af = np.arctan2(full.points[:, 1] - centre[1], full.points[:, 0] - centre[0])
    for p in half.points:
        a = math.atan2(p[1] - centre[1], p[0] - centre[0])
        k = int(np.argmin(np.abs(af - a)))
        assert abs(af[k] - a) < 1e-9
        assert np.array_equal(full.points[k], p)


def test_position_angles_are_wrapped_about_the_direction() -> None:
    pts = np.array([[6.0, 7.0], [5.0, 8.0], [4.0, 7.0], [5.0, 6.0]])  # round (5, 7)
    ang = position_angles(pts, (5.0, 7.0), math.pi / 2)
    assert np.allclose(ang, [-math.pi / 2, 0.0, math.pi / 2, -math.pi])


def test_psf_sigma_takes_the_pixel_box_out_of_the_edge_width() -> None:
    assert psf_sigma(math.sqrt(1.0 + 1.0 / 12.0)) == pytest.approx(1.0)
    assert psf_sigma(0.1) == pytest.approx(0.3)  # the floor


def test_right_justified_shifts_only_left_justified_uint16_counts() -> None:
    from skyhold.vision_pi.frame import right_justified

    counts = np.array([[0, 1, 1023], [512, 3, 700]], dtype=np.uint16)
    assert np.array_equal(right_justified(counts * np.uint16(64)), counts)  # 10 bits x 64
    assert np.array_equal(right_justified(counts * np.uint16(16)), counts)  # 12-bit style
    assert right_justified(counts) is counts  # an odd value: already counts
    zeros = np.zeros((4, 4), np.uint16)
    assert right_justified(zeros) is zeros
    even8 = np.full((4, 4), 64, np.uint8)
    assert right_justified(even8) is even8  # 8-bit frames are never shifted


def test_saturation_level_follows_a_uint16_frame_beyond_bit_depth() -> None:
    from skyhold.vision_pi.frame import saturation_level

    cfg = DetectorConfig()  # bit_depth 10
    assert saturation_level(np.full((4, 4), 200, np.uint8), cfg) == 255.0
    assert saturation_level(np.full((4, 4), 700, np.uint16), cfg) == 1023.0
    assert saturation_level(np.full((4, 4), 4095, np.uint16), cfg) == 4095.0  # 12 bits
    assert saturation_level(np.full((4, 4), 40000, np.uint16), cfg) == 65535.0
    assert (
        saturation_level(np.full((4, 4), 40000, np.uint16), DetectorConfig(saturation_dn=900.0))
        == 900.0
    )
