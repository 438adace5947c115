"""The C firmware core against the retired Python firmware, on recorded figures.

``skyhold sim paper`` with the Python firmware (commit e9299c9, the last one that had it)
gave the yaw tracking step below. The core differs from it on purpose in two places: its
pinhole model uses the camera's true pixel pitch (the Python firmware's
cam_sensor_width_mm / width was 1.25 % off at 320x240), and its safety envelope refuses
target jumps (the step test opens that check). With the old camera constant restored and
the jump check open, the core must reproduce the Python firmware's figures. Both run the
``paper`` control profile ([paper.params] of schemas/profiles.toml): the Python firmware
predates the skyhold elements (#16).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from skyhold import metrics
from skyhold.plant_emulator.batch import RunConfig, run
from skyhold.schemas.serial_protocol import Mode

#: recorded with the Python firmware: `skyhold sim paper --json` rows (seed 0)
PYTHON_FIRMWARE = {"overshoot_pct": 8.16, "settling_time_s": 1.251, "overshoot_mrad": 12.24}
#: the Python firmware's pixel pitch at 320x240 (3.6288 mm / 320 px), as the core's
#: cam_pixel_pitch_um x binning (2592 // 320 = 8)
OLD_PITCH_UM = 3.6288e3 / 320 / 8
PAPER = {
    k: float(v)
    for k, v in tomllib.loads(
        (Path(__file__).resolve().parents[2] / "schemas" / "profiles.toml").read_text()
    )["paper"]["params"].items()
}


def _yaw_step(**firmware: float) -> dict[str, float]:
    size, t_step = 0.15, 2.5
    r = run(
        RunConfig(
            duration_s=t_step + 4.0,
            mode=Mode.TRACK,
            step_time_s=t_step,
            step_yaw=size,
            firmware_params={**PAPER, "target_max_jump_rad": 1.0, **firmware},
        )
    )
    w = r.window(t_step - 0.2)
    s = metrics.step_response(
        r.t[w], size - r.col("err_yaw")[w], t_step=t_step, initial=0.0, final=size, band=0.02
    )
    assert s.settling_time_s is not None
    return {
        "overshoot_pct": s.overshoot_pct,
        "settling_time_s": s.settling_time_s,
        "overshoot_mrad": (s.peak - size) * 1e3,
    }


def test_core_reproduces_the_python_firmware_step_with_its_camera_constant() -> None:
    got = _yaw_step(cam_pixel_pitch_um=OLD_PITCH_UM)
    for name, value in PYTHON_FIRMWARE.items():
        assert got[name] == pytest.approx(value, rel=0.02), name


def test_true_pixel_pitch_lowers_the_overshoot_by_the_gain_change_only() -> None:
    got = _yaw_step()  # the camera's own pitch: 1.25 % less tracking gain than before
    assert 0.93 * PYTHON_FIRMWARE["overshoot_pct"] < got["overshoot_pct"]
    assert got["overshoot_pct"] < PYTHON_FIRMWARE["overshoot_pct"]
    assert 4.0 <= got["overshoot_pct"] <= 12.0  # the paper's band still holds
