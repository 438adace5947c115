"""The safety envelope under hostile host input, through the real codec.

Random sequences of TARGET / COMMAND / PARAM_SET / HEARTBEAT frames and garbage bytes are
fed while a simple integrating plant (joint rate = gain x duty) moves the angles. Whatever
arrives: |duty| <= duty_max, the duty never drives further into a travel limit, the rate
references stay within rate_cmd_max, and the plant's angles never pass a limit by more than
a tick's motion plus the pot quantisation. Nothing crashes. It runs with both control
profiles: ``skyhold`` (the params.toml defaults: friction, dead-time and base-rate
feed-forward, gyro-aided tracking with its integral) and ``paper`` (all of them off), with
random base-gyro readings up to saturation feeding the feed-forwards.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.schemas.params import load_params
from skyhold.schemas.serial_protocol import (
    AckResult,
    Command,
    FrameDecoder,
    Heartbeat,
    ParamSet,
    ParamValue,
    Target,
    encode_frame,
)

K = math.radians(1 / 131)
CPR = 690.2456
GAIN = 2.0  # rad/s per unit duty
DT = 1e-3
TABLE = load_params()
#: The envelope a host cannot move: the angle calibration is read-only on the link, and a
#: host may set the travel limits only within their bounds in params.toml. Every id is
#: fair game for a hostile PARAM_SET (a read-only one must be refused).
PLIM, TLIM = TABLE["psi_limit_rad"].maximum, TABLE["theta_limit_rad"].maximum
SETTABLE = [s.id for s in TABLE.values()]
#: [paper.params] of schemas/profiles.toml (every skyhold element off)
PAPER = {
    k: float(v)
    for k, v in tomllib.loads(
        (Path(__file__).resolve().parents[2] / "schemas" / "profiles.toml").read_text()
    )["paper"]["params"].items()
}
PROFILES = {"skyhold": {}, "paper": PAPER}

f32 = st.one_of(
    st.floats(-5.0, 5.0, width=32),
    st.sampled_from([math.nan, math.inf, -math.inf, 2.9, -2.9, 1.4, -1.4, 2.0, -2.0]),
)
command = st.builds(
    Command,
    st.integers(0, 0xFFFF),
    st.sampled_from([1, 1, 1, 2, 2, 3, 3, 4, 5]) | st.integers(0, 255),
    st.sampled_from([1, 2, 3]) | st.integers(0, 6),
    f32,
    f32,
)
target = st.builds(
    Target,
    st.integers(0, 0xFFFF),
    st.floats(-50, 700, width=32) | st.just(math.nan),
    st.floats(-50, 500, width=32),
    st.sampled_from([640, 1296, 2592, 8, 9000]),
    st.sampled_from([480, 972, 1944]),
    st.booleans(),
    st.integers(0, 1_000_000),
)
param_set = st.builds(
    ParamSet,
    st.integers(0, 0xFFFF),
    st.sampled_from(SETTABLE) | st.integers(0, 0xFFFF),
    st.floats(-1e4, 1e5, width=32) | st.sampled_from([0.0, 1.0, math.nan]),
)
heartbeat = st.builds(Heartbeat, st.integers(0, 2**32 - 1), st.integers(0, 1))
frame = st.one_of(command, target, param_set, heartbeat).map(lambda m: encode_frame(m, 0))
garbage = st.binary(min_size=1, max_size=80)
action = st.tuples(st.one_of(frame, frame, frame, garbage), st.integers(1, 400))


def _frame(
    psi: float, theta: float, wz: float, wy: float, base: tuple[int, int, int] = (0, 0, 0)
) -> tuple[int, ...]:
    pot_y = max(1, min(4094, 2048 + round(psi * CPR)))
    pot_p = max(1, min(4094, 2048 + round(theta * CPR)))
    return (0, round(wy / K), round(wz / K), *base, pot_y, pot_p, 7)


base_gyro = st.tuples(*(st.integers(-32768, 32767) | st.sampled_from([0, 32767, -32768]),) * 3)


@given(
    st.lists(action, min_size=1, max_size=40),
    st.floats(-2.95, 2.95) | st.sampled_from([2.85, -2.85, 2.9, -2.92, 2.95]),
    st.floats(-1.45, 1.45) | st.sampled_from([1.35, -1.35, 1.4, -1.42, 1.45]),
    st.sampled_from([1, 2, 3]),
    st.floats(-2.0, 2.0, width=32),
    st.floats(-2.0, 2.0, width=32),
    st.booleans(),
    st.sampled_from(sorted(PROFILES)),
    base_gyro,
)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@example(  # found by this test: a hostile pot scale made the MCU read 2.4x too small angles
    actions=[(encode_frame(ParamSet(0, TABLE["pot_counts_per_rad"].id, 1658.0), 0), 38)],
    psi0=-2.875, theta0=0.0, mode=1, a=-1.0, b=0.0, alive=False, profile="paper",
    base=(0, 0, 0),
)  # fmt: skip
def test_hostile_host_cannot_break_the_envelope(
    actions: list[tuple[bytes, int]],
    psi0: float,
    theta0: float,
    mode: int,
    a: float,
    b: float,
    alive: bool,
    profile: str,
    base: tuple[int, int, int],
) -> None:
    fw = FirmwareCore({**PROFILES[profile], "gyro_cal_ms": 10})
    for _ in range(11):  # calibrated, still, at (psi0, theta0)
        fw.step_counts(*_frame(psi0, theta0, 0.0, 0.0))
    # an active mode heading for a limit, then the hostile traffic
    fw.feed(encode_frame(Command(1, 1, mode, 0.0, 0.0), 0))
    fw.feed(encode_frame(Command(2, 2 if mode == 1 else 3, 0, a * 1.45, b * 0.7), 1))
    beat = encode_frame(Heartbeat(0, 0), 2)
    margin = GAIN * 1.0 * DT + 2.0 / CPR
    psi, theta = psi0, theta0
    wz = wy = 0.0
    moved = at_limit = 0
    for data, ticks in actions:
        fw.feed(data)
        for k in range(ticks):
            if alive and k % 50 == 0:
                fw.feed(beat)
            counts = _frame(psi, theta, wz, wy, base)
            dy, dp = fw.step_counts(*counts)
            fw.drain()
            dmax = fw.param("duty_max")
            assert abs(dy) <= dmax + 1e-7 and abs(dp) <= dmax + 1e-7
            mpsi, mtheta = fw.psi, fw.theta
            plim, tlim = fw.param("psi_limit_rad"), fw.param("theta_limit_rad")
            assert plim <= PLIM and tlim <= TLIM
            if mpsi >= plim:
                assert dy <= 0.0
            if mpsi <= -plim:
                assert dy >= 0.0
            if mtheta >= tlim:
                assert dp <= 0.0
            if mtheta <= -tlim:
                assert dp >= 0.0
            rmax = fw.param("rate_cmd_max")
            rc = fw.rate_cmd
            assert abs(rc[0]) <= rmax + 1e-6 and abs(rc[1]) <= rmax + 1e-6
            # the plant: joint rate = gain x duty (platform rate = joint rate, still base)
            moved += dy != 0.0 or dp != 0.0
            at_limit += abs(mpsi) >= plim or abs(mtheta) >= tlim
            wz, wy = GAIN * dy, GAIN * dp
            psi += wz * DT
            theta += wy * DT
            assert abs(psi) <= max(PLIM, abs(psi0)) + margin
            assert abs(theta) <= max(TLIM, abs(theta0)) + margin
    event(f"motors driven: {'yes' if moved else 'no'}")
    event(f"reached a travel limit: {'yes' if at_limit else 'no'}")


def test_braking_zone_stops_at_the_limit_in_stabilise() -> None:
    """Full rate toward +psi and -theta on a plant with inertia: a controlled stop."""
    fw = FirmwareCore({"gyro_cal_ms": 10})
    psi = theta = 0.0
    for _ in range(11):
        fw.step_counts(*_frame(psi, theta, 0.0, 0.0))
    fw.feed(encode_frame(Command(1, 1, 2, 0.0, 0.0), 0))  # STABILISE
    fw.feed(encode_frame(Command(2, 3, 0, 2.0, -2.0), 1))  # full rate toward +psi, -theta
    beat = encode_frame(Heartbeat(0, 0), 2)
    wz = wy = 0.0
    flagged = False
    for k in range(5000):
        if k % 100 == 0:
            fw.feed(beat)
        dy, dp = fw.step_counts(*_frame(psi, theta, wz, wy))
        flagged = flagged or bool(fw.faults & 0x20)
        wz += (40.0 * dy - 8.0 * wz) * DT  # torque -> rate with friction
        wy += (60.0 * dp - 8.0 * wy) * DT
        psi += wz * DT
        theta += wy * DT
        assert psi <= 2.9 + 0.005 and theta >= -1.4 - 0.005
    assert psi > 2.9 - 0.01 and theta < -1.4 + 0.01  # it got there, and stopped
    assert abs(wz) < 0.01 and abs(wy) < 0.01
    assert flagged and fw.mode == 2


def test_negative_zero_limits_still_clamp() -> None:
    """PARAM_SET duty_max = -0.0 passes the bounds check (-0 >= 0): it must act as 0."""
    fw = FirmwareCore({"gyro_cal_ms": 10})
    for _ in range(11):
        fw.step_counts(*_frame(0.0, 0.0, 0.0, 0.0))
    fw.feed(encode_frame(Command(1, 1, 2, 0.0, 0.0), 0))
    fw.feed(encode_frame(Command(2, 3, 0, 1.0, 1.0), 1))
    fw.feed(encode_frame(ParamSet(3, TABLE["duty_max"].id, -0.0), 2))
    for _ in range(50):
        dy, dp = fw.step_counts(*_frame(0.0, 0.0, 0.0, 0.0))
        assert dy == 0.0 and dp == 0.0
    assert math.copysign(1.0, fw.param("duty_max")) == 1.0


@pytest.mark.parametrize(
    "name", ["pot_counts_per_rad", "pot_yaw_zero_counts", "pot_pitch_zero_counts"]
)
def test_the_angle_calibration_is_read_only_on_the_link(name: str) -> None:
    """The travel limits act on the angle the calibration gives: no host may change it."""
    fw = FirmwareCore({"gyro_cal_ms": 10})
    spec = TABLE[name]
    before = fw.param(name)
    fw.feed(encode_frame(ParamSet(7, spec.id, before * 2.0 + 1.0), 0))
    replies = FrameDecoder().feed(fw.drain())
    (value,) = [f.message for f in replies if isinstance(f.message, ParamValue)]
    assert value.result == AckResult.READ_ONLY and value.value == pytest.approx(before)
    assert fw.param(name) == before


def _stabilise(params: dict[str, float]) -> FirmwareCore:
    fw = FirmwareCore({**params, "gyro_cal_ms": 10})
    for _ in range(11):
        fw.step_counts(*_frame(0.5, 0.7, 0.0, 0.0))
    fw.feed(encode_frame(Command(1, 1, 2, 0.0, 0.0), 0))  # STABILISE
    return fw


@pytest.mark.parametrize("reading", [32767, -32768, 32000, -20000])
def test_a_huge_base_gyro_reading_gives_a_bounded_feed_forward(reading: int) -> None:
    """The feed-forwards read the base gyro: saturated, it contributes nothing (the
    GYRO_SATURATED flag is set); just below saturation (4.3 rad/s), the duty differs from
    a still base's by no more than the feed-forward bounds (0.1 base FF per axis plus the
    friction and dead-time terms, each within its parameter)."""
    ref, fw = _stabilise({}), _stabilise({})
    base = (reading, reading, reading)
    for k in range(200):
        if k % 50 == 0:
            ref.feed(encode_frame(Heartbeat(0, 0), 2))
            fw.feed(encode_frame(Heartbeat(0, 0), 2))
        d0 = ref.step_counts(*_frame(0.5, 0.7, 0.0, 0.0))
        d1 = fw.step_counts(*_frame(0.5, 0.7, 0.0, 0.0, base))
        if abs(reading) >= 32767:
            assert fw.faults & 0x04  # GYRO_SATURATED
            assert d1 == d0
        for i, axis in enumerate(("yaw", "pitch")):
            bound = (
                0.1 + 2 * fw.param(f"fric_comp_{axis}_duty") + 2 * fw.param("deadtime_comp_duty")
            )
            assert abs(d1[i] - d0[i]) <= bound + 1e-6
            assert abs(d1[i]) <= fw.param("duty_max") + 1e-7
