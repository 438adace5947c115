"""The firmware core's discretised controllers and the design tool against python-control."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from skyhold.plant_emulator import design
from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.plant_emulator.io_types import SensorFrame
from skyhold.plant_emulator.plant_params import load_preset
from skyhold.schemas.params import load_params
from skyhold.schemas.serial_protocol import (
    Ack,
    AckResult,
    Command,
    CommandCode,
    Fault,
    Heartbeat,
    Mode,
    Target,
)
from tests.conftest import ELEMENTS_OFF

T = 1e-3


STILL = SensorFrame((0, 0, 0), (0, 0, 0), 2048, 2048)
RAD_PER_LSB = math.radians(1.0 / 131.0)


def _core_in(mode: Mode, params: dict[str, float] | None = None) -> FirmwareCore:
    """The C core, calibrated on zero gyro counts (bias 0), link up, in ``mode``; the
    linear laws alone unless ``params`` says otherwise."""
    fw = FirmwareCore({**ELEMENTS_OFF, "gyro_cal_ms": 10, **(params or {})}, 1000.0)
    for _ in range(20):
        fw.step(STILL)
    fw.receive(Heartbeat(0, 0))
    (ack,) = fw.receive(Command(1, CommandCode.SET_MODE, mode, 0.0, 0.0))
    assert isinstance(ack, Ack) and ack.result == AckResult.OK
    return fw


def test_core_pi_lag_rate_loop_matches_control_tustin() -> None:
    """The core's yaw rate loop (STABILISE, setpoint 0) against python-control's Tustin
    image of ``Kp (1 + wi/s) wl/(s + wl)`` on the same error, within float32."""
    fw = _core_in(Mode.STABILISE)
    kp, wi, wl = (fw.param(f"rate_yaw_{n}") for n in ("kp", "wi", "wlag"))
    c = control.tf([kp * wl, kp * wl * wi], [1, wl, 0])
    cd = control.sample_system(c, T, method="tustin")
    counts = np.round(60 * np.sin(np.arange(300) * 0.05)).astype(int)
    e = -counts * float(np.float32(RAD_PER_LSB))
    _, y_ref = control.forced_response(cd, T=np.arange(300) * T, U=e)
    y = np.array(
        [fw.step(SensorFrame((0, 0, int(n)), (0, 0, 0), 2048, 2048)).duty_yaw for n in counts]
    )
    assert np.max(np.abs(y_ref)) > 0.05
    assert np.allclose(y, y_ref, atol=2e-5 * np.max(np.abs(y_ref)))


def test_core_p_lag_tracking_loop_matches_control_tustin() -> None:
    """The core's yaw tracking loop (TRACK, a target every tick) against python-control's
    Tustin image of ``K wl/(s + wl)`` on the core's own pixel -> angle errors."""
    fw = _core_in(Mode.TRACK)
    k, wl = fw.param("track_yaw_kp"), fw.param("track_yaw_wlag")
    cd = control.sample_system(control.tf([k * wl], [1, wl]), T, method="tustin")
    n, cx, cy = 400, (640 - 1) / 2, (480 - 1) / 2
    us = cx + 30 * np.sin(np.arange(n) * 0.02)  # first target at the centre: no bump
    err, ref = [], []
    for i, u in enumerate(us):
        fw.receive(Target(i, float(u), cy, 640, 480, True, 20_000))
        fw.step(STILL)
        err.append(fw.track_err[0])
        ref.append(fw.rate_cmd[0])
    assert fw.targets_rejected == 0
    _, y_ref = control.forced_response(cd, T=np.arange(n) * T, U=np.array(err))
    assert np.max(np.abs(y_ref)) > 0.01
    assert np.allclose(ref, y_ref, atol=2e-5 * np.max(np.abs(y_ref)))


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


def test_core_anti_windup_keeps_the_duty_at_its_limit_and_recovers() -> None:
    fw = _core_in(Mode.STABILISE)
    big = SensorFrame((0, 0, -1000), (0, 0, 0), 2048, 2048)  # 7.6 deg/s about -z_p
    for i in range(3000):
        if i % 100 == 0:
            fw.receive(Heartbeat(i, 0))  # keep the link watchdog fed
        d = fw.step(big)
    assert fw.mode == Mode.STABILISE
    assert d.duty_yaw == pytest.approx(fw.param("duty_max"))
    # recovers promptly when the error reverses (the integrator did not wind up)
    for _ in range(20):
        d = fw.step(SensorFrame((0, 0, 200), (0, 0, 0), 2048, 2048))
    assert d.duty_yaw < 0.0


def test_core_tracking_integral_ramps_clamps_and_holds_at_saturation() -> None:
    """track_yaw_ki on a constant error (no aid; the gyros read still, so the rate loop's
    duty winds up): an error within track_i_limit_rad_s / kp gives the P + lag output plus
    ki x error x time, up to track_i_limit_rad_s; a large one saturates the motors and the
    integral is held."""
    ki, lim = 50.0, 1e-2
    fw = _core_in(Mode.TRACK, {"track_yaw_ki": ki, "track_i_limit_rad_s": lim})
    k = fw.param("track_yaw_kp")
    cy = (480 - 1) / 2
    out = []
    for i in range(3000):
        fw.receive(Target(i, 318.5, cy, 640, 480, True, 20_000))
        fw.step(STILL)
        out.append(fw.rate_cmd[0])
        assert not fw.faults & Fault.MOTOR_SATURATED
    e = fw.track_err[0]
    assert 1e-5 < k * e < lim  # within the integrating zone
    t = 500 * T  # the lag has settled, the ramp is below the clamp
    assert out[499] == pytest.approx(k * e + ki * e * t, rel=0.01)
    assert ki * e * 3.0 > lim  # the ramp alone would pass the clamp by 3 s ...
    assert out[-1] == pytest.approx(k * e + lim, rel=1e-3)  # ... it stops there
    big = _core_in(Mode.TRACK, {"track_yaw_ki": ki})
    for i in range(1000):
        big.receive(Target(i, 300.0, cy, 640, 480, True, 20_000))
        big.step(STILL)
    assert big.faults & Fault.MOTOR_SATURATED
    assert big.rate_cmd[0] == pytest.approx(k * big.track_err[0], rel=1e-3)


def test_core_tracking_integral_is_held_beyond_its_clamp_over_kp() -> None:
    """Integrator separation: where kp |e| alone exceeds track_i_limit_rad_s (the whole
    range of the integral) the integral is held, so a step's transient error does not
    wind it up; the same error with a larger clamp is integrated."""
    ki, cy = 50.0, (480 - 1) / 2
    k = 32.214
    for lim, integrates in ((1e-3, False), (1e-2, True)):
        fw = _core_in(Mode.TRACK, {"track_yaw_ki": ki, "track_i_limit_rad_s": lim})
        for i in range(1000):
            fw.receive(Target(i, 318.5, cy, 640, 480, True, 20_000))
            fw.step(STILL)
            assert not fw.faults & Fault.MOTOR_SATURATED
        e = fw.track_err[0]
        assert (k * e <= lim) == integrates
        p_only = fw.param("track_yaw_kp") * e
        if integrates:
            assert fw.rate_cmd[0] == pytest.approx(p_only + lim, rel=1e-3)
        else:
            assert fw.rate_cmd[0] == pytest.approx(p_only, rel=1e-3)
