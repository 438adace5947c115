"""Camera back-ends: the synthetic camera follows the line of sight; files and errors."""

from __future__ import annotations

import logging
import math
import sys
import types
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import pytest

from skyhold.camera_model import CameraModel
from skyhold.schemas import messages
from skyhold.vision_pi.cameras import (
    CameraError,
    FolderCamera,
    OpenCVCamera,
    Picamera2Camera,
    SyntheticCamera,
    UnreadableFrame,
    linear_tuning,
    open_camera_spec,
    yaw_pitch_direction,
)
from skyhold.vision_pi.synthetic_sky import SkyScene, render
from skyhold.vision_pi.tracker import Tracker


def _truth(target_p: tuple[float, float, float]) -> messages.GroundTruth:
    return messages.GroundTruth(
        stamp_ns=1,
        seq=0,
        sim_time_s=0.0,
        psi=0.0,
        theta=0.0,
        los_i=(1.0, 0.0, 0.0),
        target_i=target_p,
        target_p=target_p,
        los_error_yaw=0.0,
        los_error_pitch=0.0,
        base_attitude_wxyz=(1.0, 0.0, 0.0, 0.0),
        base_rate_b=(0.0, 0.0, 0.0),
        platform_rate_p=(0.0, 0.0, 0.0),
    )


def test_synthetic_camera_follows_a_moved_line_of_sight() -> None:
    model = CameraModel.for_mode("640x480")
    truth = [_truth(yaw_pitch_direction(0.0, 0.0))]
    cam = SyntheticCamera(
        model, lambda: truth[0].target_p, rng=np.random.default_rng(1), sleep=None
    )
    cam.open()
    tracker = Tracker()
    first = tracker.process(cam.read().image)
    assert first.found
    assert (first.u, first.v) == pytest.approx((model.cx, model.cy), abs=0.1)
    # target 5 mrad to the left (yaw +) and 3 mrad down (pitch +): u falls, v rises
    truth[0] = _truth(yaw_pitch_direction(5e-3, 3e-3))
    moved = tracker.process(cam.read().image)
    assert moved.found
    du = -model.focal_px * math.tan(5e-3)
    dv = model.focal_px * math.tan(3e-3) / math.cos(5e-3)
    assert moved.u - first.u == pytest.approx(du, abs=0.15)
    assert moved.v - first.v == pytest.approx(dv, abs=0.15)
    assert model.pixel_to_errors(moved.u, moved.v) == pytest.approx((5e-3, 3e-3), abs=2e-5)


def test_synthetic_camera_without_target_renders_empty_sky() -> None:
    cam = SyntheticCamera(CameraModel.for_mode("640x480"), lambda: None, sleep=None)
    cam.open()
    assert Tracker().process(cam.read().image).reason == "no_candidate"
    behind = SyntheticCamera(CameraModel.for_mode("640x480"), lambda: (-1.0, 0.0, 0.0), sleep=None)
    behind.open()
    assert behind.read().seq == 0 and behind.last_pixel is None


def test_folder_camera_reads_in_order_and_reports_unreadable(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    cv2.imwrite(str(tmp_path / "a.png"), render(SkyScene(u=100.0), rng))
    (tmp_path / "b.png").write_bytes(b"not a png")
    cv2.imwrite(str(tmp_path / "c.png"), render(SkyScene(u=200.0), rng))
    cam = FolderCamera(str(tmp_path))
    cam.open()
    assert cam.read().source.endswith("a.png")
    with pytest.raises(UnreadableFrame, match=r"b\.png"):
        cam.read()
    assert cam.read().seq == 2
    with pytest.raises(CameraError, match="no more images"):
        cam.read()


def test_missing_sources_raise_camera_error(tmp_path: Path) -> None:
    with pytest.raises(CameraError):
        FolderCamera(str(tmp_path / "nowhere")).open()
    with pytest.raises(CameraError):
        OpenCVCamera(str(tmp_path / "none.mp4")).open()
    with pytest.raises(CameraError, match="picamera2"):
        Picamera2Camera("640x480").open()


def test_video_file_camera(tmp_path: Path) -> None:
    path = tmp_path / "moon.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (320, 240))
    rng = np.random.default_rng(3)
    for k in range(3):
        frame = render(SkyScene(width=320, height=240, u=100.0 + 10 * k, v=120.0), rng)
        writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
    writer.release()
    cam = open_camera_spec(f"video:{path}", model=CameraModel.for_mode("640x480"))
    cam.open()
    dets = [Tracker().process(cam.read().image) for _ in range(3)]
    assert [round(d.u) for d in dets] == [100, 110, 120]
    with pytest.raises(CameraError, match="end of video"):
        cam.read()
    cam.close()


def test_bad_camera_spec() -> None:
    with pytest.raises(ValueError, match="unknown camera"):
        open_camera_spec("webcam", model=CameraModel())


def _ov5647_like_tuning() -> dict[str, Any]:
    """The shape of a libcamera Raspberry Pi tuning file (version 2), abridged."""
    return {
        "version": 2.0,
        "target": "bcm2835",
        "algorithms": [
            {"rpi.black_level": {"black_level": 1024}},
            {"rpi.contrast": {"ce_enable": 1, "gamma_curve": [0, 0, 1024, 5040, 65535, 65535]}},
            {"rpi.sharpen": {}},
        ],
    }


def test_linear_tuning_makes_the_tone_curve_an_identity() -> None:
    tuning = _ov5647_like_tuning()
    changed = linear_tuning(tuning)
    contrast = tuning["algorithms"][1]["rpi.contrast"]
    assert contrast == {"ce_enable": 0, "gamma_curve": [0, 0, 65535, 65535]}
    assert len(changed) == 1 and tuning["algorithms"][0] == {
        "rpi.black_level": {"black_level": 1024}
    }
    assert linear_tuning({"version": 2.0, "algorithms": [{"rpi.agc": {}}]}) == []


class _FakePicamera2:
    """Stands in for picamera2.Picamera2 (the Pi camera cannot run here): records the
    tuning and controls it is given."""

    made: ClassVar[list[_FakePicamera2]] = []
    tuning_files: ClassVar[dict[str, dict[str, Any]]] = {}

    def __init__(self, tuning: dict[str, Any] | None = None) -> None:
        self.tuning = tuning
        self.controls: dict[str, Any] = {}
        _FakePicamera2.made.append(self)

    @staticmethod
    def global_camera_info() -> list[dict[str, Any]]:
        return [{"Model": "ov5647", "Num": 0}]

    @staticmethod
    def load_tuning_file(name: str) -> dict[str, Any]:
        if name not in _FakePicamera2.tuning_files:
            raise RuntimeError(f"Tuning file {name} not found")
        return _FakePicamera2.tuning_files[name]

    def create_video_configuration(self, **kw: Any) -> dict[str, Any]:
        self.controls = dict(kw["controls"])
        return kw

    def configure(self, config: dict[str, Any]) -> None:
        pass

    def start(self) -> None:
        pass


@pytest.fixture
def fake_picamera2(monkeypatch: pytest.MonkeyPatch) -> type[_FakePicamera2]:
    module = types.ModuleType("picamera2")
    module.Picamera2 = _FakePicamera2  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "picamera2", module)
    _FakePicamera2.made = []
    _FakePicamera2.tuning_files = {"ov5647.json": _ov5647_like_tuning()}
    return _FakePicamera2


def test_the_pi_camera_asks_for_a_linear_response_and_no_sharpening(
    fake_picamera2: type[_FakePicamera2],
) -> None:
    Picamera2Camera("640x480", 30.0).open()
    (cam,) = fake_picamera2.made
    assert cam.tuning is not None
    assert cam.tuning["algorithms"][1]["rpi.contrast"]["gamma_curve"] == [0, 0, 65535, 65535]
    assert cam.controls["Sharpness"] == 0.0 and cam.controls["FrameRate"] == 30.0


def test_the_pi_camera_opens_on_the_default_tuning_if_its_file_is_missing(
    fake_picamera2: type[_FakePicamera2], caplog: pytest.LogCaptureFixture
) -> None:
    fake_picamera2.tuning_files = {}
    with caplog.at_level(logging.WARNING):
        Picamera2Camera("640x480").open()
    (cam,) = fake_picamera2.made
    assert cam.tuning is None and cam.controls["Sharpness"] == 0.0
    assert "default ISP tuning (gamma-encoded frames)" in caplog.text
