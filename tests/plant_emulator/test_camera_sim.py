"""The batch camera with a profile's camera (camera_sim.with_camera / camera_for)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from skyhold.plant_emulator.batch import RunConfig, run
from skyhold.plant_emulator.camera_sim import BatchCamera, camera_for, with_camera
from skyhold.plant_emulator.plant_params import load_preset
from skyhold.schemas.profiles import CameraSpec, ControlProfile

FULL = CameraSpec("2592x1944", 1, 25.0, 15.0, 0.1, 0.0, False)


def test_the_profile_camera_replaces_the_presets_and_none_keeps_it() -> None:
    p = load_preset()
    assert with_camera(p, None) is p
    q = with_camera(p, FULL)
    assert (q.cam_mode, q.cam_downscale, q.cam_focal_mm) == ("2592x1944", 1, 25.0)
    assert (q.cam_fps, q.cam_latency_s, q.cam_quantise) == (15.0, 0.1, False)
    assert q.inertia_p == p.inertia_p  # only the camera changes
    paper = camera_for(p)  # 640x480 (4x4 binned) / 2 behind 8 mm: 1.4 mrad a pixel (the preset)
    assert paper.width == 320 and paper.rad_per_px == pytest.approx(1.4e-6 * 4 * 2 / 8e-3)
    full = camera_for(p, FULL)  # 2592x1944 behind 25 mm: 0.056 mrad a pixel
    assert (full.width, full.height) == (2592, 1944)
    assert full.rad_per_px == pytest.approx(1.4e-6 / 25e-3)


def test_without_rounding_the_centre_is_sub_pixel_and_noise_is_applied() -> None:
    p = load_preset()
    d = (1.0, math.tan(1e-4), -math.tan(2e-4))  # 0.1 / 0.2 mrad off the axis
    whole = BatchCamera(p).observe(d)
    exact = BatchCamera(p, camera=FULL).observe(d)
    assert whole is not None and exact is not None
    assert whole == (round(whole[0]), round(whole[1]))
    model = camera_for(p, FULL)
    assert exact == pytest.approx(model.direction_to_pixel(d), abs=1e-9)
    assert exact[0] != round(exact[0])
    noisy = BatchCamera(p, seed=1, camera=replace(FULL, centroid_noise_px=0.05))
    spread = [noisy.observe(d) for _ in range(400)]
    du = [s[0] - exact[0] for s in spread if s is not None]
    rms = math.sqrt(sum(x * x for x in du) / len(du))
    assert 0.04 < rms < 0.06


def test_a_run_with_the_profile_camera_sends_its_frame_size_and_rate() -> None:
    """The run uses the profile's camera end to end (frames of 2592x1944, the core's
    pixel -> angle conversion for that size): a target 3 mrad off is held within 0.25
    mrad, which the preset's camera cannot resolve (its whole 1.4 mrad pixels leave the
    loop anywhere within +-0.7 mrad; measured 0.38-0.53 mrad max, 0.08 with this one)."""
    prof = ControlProfile("t", "test", {}, FULL)
    cfg = RunConfig(duration_s=8.0, target_yaw=3e-3, target_pitch=-2e-3, profile=prof)
    r = run(cfg)
    w = r.window(5.0)
    err = max(abs(float(x)) for x in (*r.col("err_yaw")[w], *r.col("err_pitch")[w]))
    assert err < 0.25e-3
