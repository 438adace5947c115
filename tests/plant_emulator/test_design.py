"""The design tool's profiles (#16): the gyro-aided tracking loop of ``skyhold`` and the
paper's tracking loop of ``paper``, and the robustness margins over the +-20 % corners."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest

from skyhold.plant_emulator import design
from skyhold.plant_emulator.plant_params import load_preset
from skyhold.schemas.params import load_params

PROFILES = Path(__file__).resolve().parents[2] / "schemas" / "profiles.toml"


def test_paper_profile_tracking_gains_are_the_paper_design() -> None:
    paper = tomllib.loads(PROFILES.read_text())["paper"]["params"]
    d = design.design_all().firmware_params("paper")
    for name in ("track_yaw_kp", "track_yaw_wlag", "track_pitch_kp", "track_pitch_wlag"):
        assert paper[name] == pytest.approx(d[name], rel=1e-4), name
    assert "track_yaw_ki" not in d  # the paper's loop has no integral


def test_params_toml_defaults_are_the_skyhold_design() -> None:
    table = load_params()
    d = design.design_all().firmware_params("skyhold")
    for name in ("track_yaw_kp", "track_yaw_ki", "track_pitch_wlag", "rate_pitch_kp"):
        assert table[name].default == pytest.approx(d[name], rel=1e-4), name


def test_unknown_profile_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown profile"):
        design.design_all().firmware_params("fast")


def test_aided_loop_is_much_faster_than_the_papers_and_keeps_its_margins() -> None:
    d = design.design_all()
    assert d.track_yaw_aided.bandwidth_hz > 10 * d.track_yaw.bandwidth_hz
    w = 2 * math.pi * design.FREQS
    for t in (d.track_yaw_aided, d.track_pitch_aided):
        rate = d.rate_yaw if t.axis == "yaw" else d.rate_pitch
        l_open = design.tracking_open_aided(load_preset(), rate, t.kp, t.wlag, t.wi, 1000.0, w)
        gm, pm = design.gain_phase_margins(l_open, design.FREQS)
        assert gm >= 10.0 - 0.05 and pm >= 50.0 - 0.05


def test_robustness_over_the_corners_meets_the_goal() -> None:
    """+-20 % inertia, motor constant and friction: >= 6 dB and >= 40 deg everywhere."""
    d = design.design_all()
    rob = design.robustness(
        load_preset(), (d.rate_yaw, d.rate_pitch), (d.track_yaw_aided, d.track_pitch_aided)
    )
    assert set(rob) == {"rate_yaw", "rate_pitch", "track_yaw_aided", "track_pitch_aided"}
    for name, (gm, pm) in rob.items():
        assert gm >= 6.0 and pm >= 40.0, (name, gm, pm)


def test_gain_phase_margins_agree_with_python_control() -> None:
    """A rational loop with a known answer: K / (s (s + 1) (s + 10)), K = 20."""
    f = design.FREQS
    s = 1j * 2 * math.pi * f
    l_open = 20.0 / (s * (s + 1) * (s + 10))
    gm, pm = design.gain_phase_margins(np.asarray(l_open), f)
    ref_gm, ref_pm, _, _ = control.margin(control.tf([20.0], [1, 11, 10, 0]))
    assert gm == pytest.approx(20 * math.log10(ref_gm), abs=0.05)
    assert pm == pytest.approx(ref_pm, abs=0.2)


def test_perturbed_scales_the_named_quantities() -> None:
    p = load_preset()
    q = design.perturbed(p, 1.2, 0.8, 1.2)
    assert q.inertia_g[2] == pytest.approx(1.2 * p.inertia_g[2])
    assert q.motor_kt == pytest.approx(0.8 * p.motor_kt)
    assert q.motor_ke == pytest.approx(0.8 * p.motor_ke)
    assert q.fric_s[1] == pytest.approx(1.2 * p.fric_s[1])
    assert q.supply_v == p.supply_v
