"""Discretised controllers and the design tool against python-control."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from skyhold.plant_emulator import design
from skyhold.plant_emulator.controllers import PiLagController, PLagController
from skyhold.plant_emulator.plant_params import load_preset
from skyhold.schemas.params import load_params

T = 1e-3


def _response(ctl: PiLagController | PLagController, u: np.ndarray) -> np.ndarray:
    return np.array([ctl.step(float(x)) for x in u])


def test_pi_lag_matches_control_tustin() -> None:
    kp, wi, wl = 3.0, 25.0, 2 * math.pi * 160
    c = control.tf([kp * wl, kp * wl * wi], [1, wl, 0])
    cd = control.sample_system(c, T, method="tustin")
    u = np.sin(np.arange(300) * 0.05) + (np.arange(300) > 100)
    _, y_ref = control.forced_response(cd, T=np.arange(300) * T, U=u)
    y = _response(PiLagController(kp, wi, wl, T, 1e9, 1e9), u)
    assert np.allclose(y, y_ref, atol=1e-9 * np.max(np.abs(y_ref)) + 1e-9)


def test_p_lag_matches_control_tustin() -> None:
    k, wl = 2.8, 2 * math.pi * 12
    cd = control.sample_system(control.tf([k * wl], [1, wl]), T, method="tustin")
    u = np.cos(np.arange(500) * 0.01)
    _, y_ref = control.forced_response(cd, T=np.arange(500) * T, U=u)
    ctl = PLagController(k, wl, T, 1e9)
    ctl.reset(0.0)
    assert np.allclose(_response(ctl, u), y_ref, atol=1e-9)


def test_design_tustin_coefficients_match_control() -> None:
    d = design.design_all()
    r = d.rate_pitch
    cd = control.sample_system(
        control.tf([r.kp * r.wlag, r.kp * r.wlag * r.wi], [1, r.wlag, 0]), T, "tustin"
    )
    num, den = control.tfdata(cd)
    assert np.allclose(np.asarray(num[0][0]) / den[0][0][0], r.discrete[0])
    assert np.allclose(np.asarray(den[0][0]) / den[0][0][0], r.discrete[1])


def test_design_margins_match_control() -> None:
    p = load_preset()
    d = design.design_all(p)
    r = d.rate_yaw
    # the design's loop with its delay as a 5th-order Pade approximant
    j = p.inertia_g[2] + p.inertia_p[2][2] + p.motor_j
    b = p.fric_v[0] + p.cable_c[0]
    plant = control.tf(
        [p.supply_v * p.motor_kt],
        [p.motor_l * j, p.motor_l * b + p.motor_r * j, p.motor_r * b + p.motor_kt * p.motor_ke],
    )
    dlpf = control.tf([1], [1 / (2 * math.pi * p.gyro_dlpf_hz), 1])
    delay = control.tf(*control.pade(design.sensor_delay_s(p, 1000.0), 5))
    c = control.tf([r.kp * r.wlag, r.kp * r.wlag * r.wi], [1, r.wlag, 0])
    loop = c * plant * dlpf * delay
    _, pm, _, wc = control.margin(loop)
    assert pm == pytest.approx(r.phase_margin_deg, abs=0.5)
    assert wc / (2 * math.pi) == pytest.approx(r.crossover_hz, rel=0.01)
    closed = control.feedback(loop, 1)
    assert control.bandwidth(closed) / (2 * math.pi) == pytest.approx(r.bandwidth_hz, rel=0.03)
    assert r.resonance_db < 3.0 and abs(r.bandwidth_hz - 38.0) < 0.15 * 38.0


def test_params_toml_defaults_are_the_design_output() -> None:
    table = load_params()
    for name, value in design.design_all().firmware_params().items():
        assert table[name].default == pytest.approx(value, rel=1e-4), name


def test_anti_windup_keeps_integrator_bounded() -> None:
    ctl = PiLagController(3.0, 25.0, 1000.0, T, 0.5, 0.8)
    for _ in range(5000):
        y = ctl.step(10.0)
    assert y == 0.5 and abs(ctl.xi) <= 0.8
    # recovers promptly when the error reverses
    for _ in range(20):
        y = ctl.step(-1.0)
    assert y < 0.0
