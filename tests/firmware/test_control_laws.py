"""The skyhold control elements of the core (#16), law by law, on the C core.

Each test drives the core with plain sensor counts (no plant) and compares against the law
written in firmware/core/README.md: gyro-aided tracking (the camera error carried from its
capture to now with the integrated platform rate, and the jump check on the aided error),
Coulomb friction feed-forward by the joint-rate reference with its ramp, the H-bridge
dead-time compensation by the duty's sign with its ramp, and the tracking loop's braking
curve.
"""

from __future__ import annotations

import math

import pytest

from skyhold.camera_model import CameraModel
from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.schemas.serial_protocol import (
    Command,
    CommandCode,
    Heartbeat,
    Mode,
    Target,
    encode_frame,
)
from tests.conftest import ELEMENTS_OFF

K = math.radians(1 / 131)  # rad/s per gyro LSB
W, H = 2592, 1944


def _core(params: dict[str, float], mode: Mode) -> FirmwareCore:
    fw = FirmwareCore({**ELEMENTS_OFF, "gyro_cal_ms": 10, **params}, 1000.0)
    for _ in range(11):
        fw.step_counts(0, 0, 0, 0, 0, 0, 2048, 2048)
    fw.feed(encode_frame(Heartbeat(0, 0), 0))
    fw.feed(encode_frame(Command(1, CommandCode.SET_MODE, mode, 0.0, 0.0), 1))
    return fw


def _yaw_error(u: float) -> float:
    """The camera's yaw error (rad) of a target at column ``u`` of the full-res frame."""
    cam = CameraModel.for_mode("2592x1944", focal_length_m=25e-3)
    x = (u - (W - 1) / 2) * cam.pixel_pitch_m / cam.focal_length_m
    return math.atan(-x)


def test_gyro_aid_carries_the_camera_error_from_its_capture_to_now() -> None:
    """Platform turning at w about z_p: a TARGET captured age_us ago becomes
    e_cam - w age, and between frames the error keeps falling by w per second."""
    fw = _core({"gyro_aid": 1}, Mode.TRACK)
    lsb = 100
    w = lsb * K
    for _ in range(300):  # the ring fills with the rotation
        fw.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    u, age_s = W / 2 - 40.5, 0.060
    fw.feed(encode_frame(Target(1, u, (H - 1) / 2, W, H, True, round(age_s * 1e6)), 2))
    e_cam = _yaw_error(u)
    assert fw.track_err[0] == pytest.approx(e_cam - w * age_s, abs=2e-7)
    for _ in range(25):
        fw.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    assert fw.track_err[0] == pytest.approx(e_cam - w * (age_s + 0.025), abs=2e-7)
    # without the aid the core keeps the stale camera error
    plain = _core({}, Mode.TRACK)
    for _ in range(300):
        plain.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    plain.feed(encode_frame(Target(1, u, (H - 1) / 2, W, H, True, round(age_s * 1e6)), 2))
    for _ in range(25):
        plain.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    assert plain.track_err[0] == pytest.approx(e_cam, abs=2e-7)


def test_gyro_aid_jump_check_refuses_a_jump_the_rotation_does_not_explain() -> None:
    """With the aid the platform's motion is in both errors: a target consistent with the
    rotation is taken however fast the platform turned; one that jumps by more than
    target_max_jump_rad against the carried error is refused."""
    fw = _core({"gyro_aid": 1, "target_max_jump_rad": 0.002}, Mode.TRACK)
    lsb = 2000  # 0.27 rad/s: 9 mrad per 33 ms frame, far above the 2 mrad allowance
    cy = (H - 1) / 2
    rpp = 1.4e-6 / 25e-3
    for _ in range(200):
        fw.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    u = W / 2 - 0.5
    fw.feed(encode_frame(Target(1, u, cy, W, H, True, 30_000), 2))
    for _ in range(33):
        fw.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    # the next frame, the same age: the target moved right by the rotation in the image
    u2 = u + lsb * K * 0.033 / rpp
    fw.feed(encode_frame(Target(2, u2, cy, W, H, True, 30_000), 3))
    assert fw.targets_rejected == 0
    for _ in range(33):
        fw.step_counts(0, 0, lsb, 0, 0, 0, 2048, 2048)
    u3 = u2 + lsb * K * 0.033 / rpp + 0.004 / rpp  # plus a 4 mrad jump
    fw.feed(encode_frame(Target(3, u3, cy, W, H, True, 30_000), 4))
    assert fw.targets_rejected == 1


@pytest.mark.parametrize("rate", [0.3, 0.001, -0.0015])
def test_friction_feed_forward_follows_the_joint_rate_reference_with_its_ramp(
    rate: float,
) -> None:
    """STABILISE at a pitch rate setpoint on a still base: the first tick's duty is the
    PI's plus fric_comp_pitch_duty x sat(rate / band)."""
    fc, band = 0.0205, 0.003
    on = _core({"fric_comp_pitch_duty": fc, "fric_comp_band_rad_s": band}, Mode.STABILISE)
    off = _core({}, Mode.STABILISE)
    for fw in (on, off):
        fw.feed(encode_frame(Command(2, CommandCode.SET_RATE, 0, 0.0, rate), 3))
    d_on = on.step_counts(0, 0, 0, 0, 0, 0, 2048, 2048)[1]
    d_off = off.step_counts(0, 0, 0, 0, 0, 0, 2048, 2048)[1]
    want = fc * max(-1.0, min(1.0, rate / band))
    assert d_on - d_off == pytest.approx(want, abs=2e-6)


def test_friction_feed_forward_uses_the_base_rate_through_the_gimbal() -> None:
    """A still LOS reference on a base turning about y_b at psi = 0: the pitch joint must
    turn against the base, so the feed-forward has the sign of -w_by."""
    fc = 0.0205
    on = _core({"fric_comp_pitch_duty": fc, "fric_comp_band_rad_s": 0.003}, Mode.STABILISE)
    off = _core({}, Mode.STABILISE)
    base = round(0.05 / K)  # 0.05 rad/s about y_b
    d_on = on.step_counts(0, 0, 0, 0, base, 0, 2048, 2048)[1]
    d_off = off.step_counts(0, 0, 0, 0, base, 0, 2048, 2048)[1]
    assert d_on - d_off == pytest.approx(-fc, abs=2e-6)


@pytest.mark.parametrize("rate", [0.05, 0.001, -0.05])
def test_dead_time_compensation_by_the_duty_sign_with_its_ramp(rate: float) -> None:
    """The first STABILISE tick: duty = u + deadtime_comp_duty x sat(u / band), u the PI's."""
    dt, band = 0.08, 0.027
    on = _core({"deadtime_comp_duty": dt, "deadtime_band_duty": band}, Mode.STABILISE)
    off = _core({}, Mode.STABILISE)
    for fw in (on, off):
        fw.feed(encode_frame(Command(2, CommandCode.SET_RATE, 0, rate, 0.0), 3))
    u = off.step_counts(0, 0, 0, 0, 0, 0, 2048, 2048)[0]
    d = on.step_counts(0, 0, 0, 0, 0, 0, 2048, 2048)[0]
    assert abs(u) > 1e-4
    assert d == pytest.approx(u + dt * max(-1.0, min(1.0, u / band)), abs=2e-6)


def _track_rate(
    params: dict[str, float], e: float, pot_theta: int = 2048
) -> tuple[float, float, float]:
    """TRACK on still gyros with one TARGET at yaw error ``e`` (rad, no aid), 300 ticks (the
    lag settled), the pitch pot at ``pot_theta``: the yaw rate command (rad/s), the core's
    tracking error and its theta (rad)."""
    fw = _core(params, Mode.TRACK)
    cam = CameraModel.for_mode("2592x1944", focal_length_m=25e-3)
    u = (W - 1) / 2 - math.tan(e) * cam.focal_length_m / cam.pixel_pitch_m
    fw.feed(encode_frame(Target(1, u, (H - 1) / 2, W, H, True, 0), 2))
    for _ in range(300):
        fw.step_counts(0, 0, 0, 0, 0, 0, 2048, pot_theta)
    return fw.rate_cmd[0], fw.track_err[0], fw.theta


@pytest.mark.parametrize(
    ("e", "pot_theta"),
    [
        (0.002, 2048),
        (0.0075, 2048),
        (0.02, 2048),
        (0.043, 2048),
        (-0.057, 2048),
        (0.0075, 2048 + 300),
        (0.043, 2048 - 300),
    ],
)
def test_tracking_rate_command_stays_within_the_braking_curve(e: float, pot_theta: int) -> None:
    """track_yaw_decel_rad_s2 = a: the rate command is kp e up to |e| = a / kp^2, beyond it
    sqrt(2 a (|e| - a / 2 kp^2)) by the error's sign (the rate the motor can still stop
    from in the error left); with a = 0 it is kp e at every error (the paper's loop). At
    a pitch angle theta the yaw LOS turns at psi_dot cos(theta): a becomes a cos(theta)."""
    a0 = 8.3622
    on, e_core, theta = _track_rate({"track_yaw_decel_rad_s2": a0}, e, pot_theta)
    off, _, _ = _track_rate({}, e, pot_theta)
    kp = 32.214
    a = a0 * math.cos(theta)
    assert (abs(theta) > 0.3) == (pot_theta != 2048)
    assert e_core == pytest.approx(e, rel=1e-4)
    assert off == pytest.approx(kp * e_core, rel=1e-4)
    el = a / kp**2
    if abs(e_core) <= el:
        want = kp * e_core
    else:
        want = math.copysign(math.sqrt(2 * a * (abs(e_core) - el / 2)), e_core)
    assert on == pytest.approx(want, rel=1e-3, abs=2e-4)
    assert abs(on) <= abs(off) + 1e-6
