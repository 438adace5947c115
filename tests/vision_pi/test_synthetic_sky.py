"""The synthetic sky's cheap renderer against the old supersample-everything one."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from skyhold.camera_model import CameraModel
from skyhold.vision_pi.synthetic_sky import (
    Image,
    SkyScene,
    _moon_patch_reference,
    background,
    expose,
    moon_patch,
    quantise,
    render_on,
)

from .test_detector import _errors


def _scene(mode: str, phase_deg: float, blur: float = 1.0) -> SkyScene:
    cam = CameraModel.for_mode(mode)
    scene = SkyScene(
        phase_angle=math.radians(phase_deg), bright_limb_angle=0.4, blur_sigma=blur
    ).with_camera(cam)
    return replace(scene, u=cam.cx + 0.37, v=cam.cy - 0.21)


@pytest.mark.parametrize("mode", ["640x480", "2592x1944"])
@pytest.mark.parametrize("phase_deg", [0.0, 90.0, 130.0])
def test_patch_agrees_with_the_supersampled_everywhere_renderer(
    mode: str, phase_deg: float
) -> None:
    scene = _scene(mode, phase_deg)
    x0, y0, new = moon_patch(scene)
    rx0, ry0, old = _moon_patch_reference(scene)
    _, _, fine = _moon_patch_reference(replace(scene, supersample=16))
    assert (x0, y0, new.shape) == (rx0, ry0, old.shape)
    assert new.dtype == np.float32
    # measured: new - old <= 5.3e-3 of full scale (1.4 DN at 8 bit), at the limb; both
    # ~8e-3 (640x480) / 1.2-2.1e-2 (2592x1944) from 16 x 16 samples per pixel
    assert float(np.abs(new - old).max()) < 6e-3
    assert float(np.abs(new - fine).max()) <= float(np.abs(old - fine).max()) + 1e-3
    # total flux: new within 1.4e-3 of 16 x 16 (old within 1.4e-3 too)
    assert float(new.sum()) == pytest.approx(float(fine.sum()), rel=2e-3)


def _camera_path(scene: SkyScene, rng: np.random.Generator) -> Image:
    """A frame as SyntheticCamera makes it: a pre-rendered sky, the Moon pasted with
    the fast (normal-approximation) noise."""
    return render_on(background(scene, rng), scene, rng)


# the tolerances of the old renderer's tests in test_detector.py, same frames
@pytest.mark.parametrize("mode,n", [("640x480", 12), ("2592x1944", 2)])
def test_full_moon_centre_on_the_camera_path_within_0p1_px_rms(mode: str, n: int) -> None:
    errs, methods = _errors(mode, 0.0, n, seed=1, renderer=_camera_path)
    assert float(np.sqrt(np.mean(errs**2))) < 0.1
    assert methods == {"disc"}


def test_half_moon_centre_on_the_camera_path() -> None:
    errs, methods = _errors("640x480", math.pi / 2, 12, seed=2, renderer=_camera_path)
    assert float(errs.max()) < 0.5
    assert float(np.sqrt(np.mean(errs**2))) < 0.25
    assert methods == {"limb_phase"}
    errs, methods = _errors("2592x1944", math.pi / 2, 2, seed=2, renderer=_camera_path)
    assert float(errs.max()) < 0.25
    assert methods == {"limb_phase"}


@pytest.mark.parametrize("level", [0.04, 0.5, 0.001])
def test_fast_noise_has_the_exact_noise_statistics(level: float) -> None:
    """Sky (172 e-), Moon (2150 e-): normal approximation; 4.3 e-: Poisson, as exact."""
    scene = SkyScene()
    signal = np.full((200, 200), level, np.float32)
    fast = expose(signal, scene, np.random.default_rng(1))
    exact = expose(signal, scene, np.random.default_rng(2), exact=True)
    assert fast.dtype == np.float32
    assert float(fast.mean()) == pytest.approx(float(exact.mean()), abs=0.05)
    assert float(fast.std()) == pytest.approx(float(exact.std()), rel=0.03)
    fs, fw = scene.full_scale, scene.full_well_e
    assert float(fast.std()) == pytest.approx(math.sqrt(4.0 + level * fs * fs / fw), rel=0.03)


def test_background_noise_and_saturation() -> None:
    scene = SkyScene(width=320, height=240)
    sky = background(scene, np.random.default_rng(3)).astype(np.float64)
    assert sky.mean() == pytest.approx(0.04 * 255, abs=0.05)
    assert sky.std() == pytest.approx(math.sqrt(4.0 + 0.04 * 255**2 / 4300), rel=0.05)
    hot = replace(scene, moon_level=3.0, u=160.0, v=120.0)
    dark = quantise(np.zeros((240, 320), np.float32), scene)
    img = render_on(dark, hot, np.random.default_rng(4))
    assert img.dtype == np.uint8 and int(img[120, 160]) == 255
    ten = render_on(
        background(replace(scene, bit_depth=10), np.random.default_rng(5)),
        replace(hot, bit_depth=10),
        np.random.default_rng(6),
    )
    assert ten.dtype == np.uint16 and int(ten.max()) == 1023
