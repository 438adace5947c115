"""sim compare's core (compare.py): configurations from the profile tables, leave-one-out,
the figures of a run, the shared base motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.plant_emulator import compare as cmp
from skyhold.schemas.profiles import CameraSpec, ControlProfile

PAPER = ControlProfile("paper", "reference", {"track_yaw_kp": 2.63, "track_pitch_kp": 2.63})
SKY = ControlProfile(
    "skyhold",
    "test",
    {"track_yaw_kp": 4.0, "track_pitch_kp": 3.5, "duty_slew_per_s": 500.0},
    CameraSpec("2592x1944", 1, 25.0, 15.0, 0.1, 0.0, False),
)


def test_configurations_are_reference_profile_and_one_leave_one_out_per_element() -> None:
    configs = dict(cmp.configurations(PAPER, SKY))
    assert list(configs) == [
        "paper",
        "skyhold",
        "skyhold - track_kp",
        "skyhold - duty_slew_per_s",
        "skyhold - camera",
    ]
    kp = configs["skyhold - track_kp"]
    assert kp.params == {"track_yaw_kp": 2.63, "track_pitch_kp": 2.63, "duty_slew_per_s": 500.0}
    assert kp.camera == SKY.camera
    slew = configs["skyhold - duty_slew_per_s"]
    assert slew.params["duty_slew_per_s"] == 1000.0  # paper names none: the default
    assert configs["skyhold - camera"].camera is None
    assert configs["skyhold - camera"].params == SKY.params


def test_leaving_out_the_only_element_gives_the_reference_run() -> None:
    """Seeded runs: skyhold without its one element is the paper run, figure for figure;
    with it, the figures differ."""
    sky = ControlProfile("skyhold", "test", {"track_yaw_kp": 4.0, "track_pitch_kp": 4.0})
    rows = cmp.compare(3.0, seed=1, cases=("static",), reference=PAPER, profile=sky)
    by = {r["config"]: r for r in rows}
    assert list(by) == ["paper", "skyhold", "skyhold - track_kp"]
    assert by["skyhold - track_kp"] == {**by["paper"], "config": "skyhold - track_kp"}
    assert by["skyhold"]["rms_mrad"] != by["paper"]["rms_mrad"]
    for r in rows:
        assert math.isfinite(r["rms_mrad"]) and 0.0 < r["rms_mrad"] <= r["max_mrad"]
        # the target starts 3.6 mrad off; 2 s after the motion starts it is acquired
        assert r["max_mrad"] < math.hypot(*cmp.TARGET_OFFSET_RAD) * 1e3
        assert r["bmi_pitch_db"] is None and r["bmi_yaw_db"] is None  # no base motion


def test_a_moving_case_gives_bmi_and_the_base_motion_is_computed_once() -> None:
    calls = []

    class Counting:
        def rates(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            calls.append(t.shape[0])
            return cmp.case_motion("car", 4.0, 0).rates(t)

    cached = cmp._Cached(Counting())
    t = np.linspace(0.0, 1.0, 11)
    w1, _ = cached.rates(t)
    w1[:] = 0.0  # the runner zeroes rows before the motion starts: not in the cache
    w2, _ = cached.rates(t)
    assert len(calls) == 1 and np.any(w2 != 0.0)
    cached.rates(np.linspace(0.0, 2.0, 11))
    assert len(calls) == 2
    rows = cmp.compare(4.0, cases=("ship",), reference=PAPER, profile=PAPER)
    assert [r["config"] for r in rows] == ["paper", "paper"]  # no elements
    assert rows[0]["bmi_pitch_db"] is None  # 2 s of a 5.5 s pitch period: no cycle
    rows = cmp.compare(6.0, cases=("car",), reference=PAPER, profile=PAPER)
    assert rows[0]["bmi_pitch_db"] is not None and rows[0]["bmi_yaw_db"] is not None
    assert -60.0 < rows[0]["bmi_pitch_db"] < 20.0


def test_an_unknown_case_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown case 'bus'"):
        cmp.case_motion("bus", 1.0, 0)
