"""Firmware state machine, watchdog, calibration and rejection of bad host input."""

from __future__ import annotations

import math

import pytest

from skyhold.plant_emulator.firmware import Firmware
from skyhold.plant_emulator.io_types import SensorFrame
from skyhold.schemas.serial_protocol import (
    Ack,
    AckResult,
    Command,
    CommandCode,
    Fault,
    Heartbeat,
    Mode,
    ParamGet,
    ParamSet,
    ParamValue,
    Target,
    TimeSync,
)

STILL = SensorFrame((40, -25, 13), (5, 6, 7), 2048, 2048)


def _ready(**params: float) -> Firmware:
    fw = Firmware(params)
    for _ in range(1001):
        fw.step(STILL)
    return fw


def _mode(fw: Firmware) -> Mode:
    """The firmware's mode now: a call, so mypy does not keep a narrowing from before a step."""
    return fw.mode


def _cmd(
    fw: Firmware, code: CommandCode, mode: Mode = Mode.IDLE, a: float = 0.0, b: float = 0.0
) -> AckResult:
    replies = fw.receive(Command(1, code, mode, a, b))
    assert len(replies) == 1 and isinstance(replies[0], Ack)
    return replies[0].result


def test_calibration_removes_gyro_bias_and_blocks_modes() -> None:
    fw = Firmware()
    fw.step(STILL)
    assert fw.faults & Fault.GYRO_CALIBRATING
    assert _cmd(fw, CommandCode.SET_MODE, Mode.STABILISE) == AckResult.BUSY
    for _ in range(1000):
        fw.step(STILL)
    assert not fw.faults & Fault.GYRO_CALIBRATING
    tm = fw.telemetry()
    assert abs(tm.rate_px) < 1e-9 and abs(tm.rate_pz) < 1e-9 and abs(tm.rate_bz) < 1e-9


def test_mode_transitions_and_outputs() -> None:
    fw = _ready()
    assert _mode(fw) == Mode.IDLE and fw.step(STILL).duty_yaw == 0.0
    assert _cmd(fw, CommandCode.SET_MODE, Mode.STABILISE) == AckResult.OK
    assert _cmd(fw, CommandCode.SET_RATE, a=0.1, b=-0.1) == AckResult.OK
    d = fw.step(STILL)
    assert _mode(fw) == Mode.STABILISE and d.duty_yaw > 0 and d.duty_pitch < 0
    assert _cmd(fw, CommandCode.SET_MODE, Mode.MANUAL) == AckResult.OK
    assert _cmd(fw, CommandCode.SET_POSITION, a=0.3, b=0.0) == AckResult.OK
    fw.receive(Heartbeat(0, 0))
    assert fw.step(STILL).duty_yaw > 0 and _mode(fw) == Mode.MANUAL
    assert _cmd(fw, CommandCode.SET_MODE, Mode.TRACK) == AckResult.OK
    fw.step(STILL)
    assert fw.faults & Fault.TARGET_LOST  # no target yet: hold the LOS
    fw.receive(Target(1, 400.0, 240.0, 640, 480, True, 50_000))
    fw.step(STILL)
    tm = fw.telemetry()
    assert not fw.faults & Fault.TARGET_LOST
    assert tm.track_err_yaw < 0  # target right of centre -> negative yaw about z_p
    assert tm.rate_cmd_yaw < 0
    assert _cmd(fw, CommandCode.SET_MODE, Mode.IDLE) == AckResult.OK
    assert fw.step(STILL).duty_pitch == 0.0
    assert _cmd(fw, CommandCode.CALIBRATE_GYRO) == AckResult.OK
    assert fw.faults & Fault.GYRO_CALIBRATING


def test_watchdog_goes_safe_and_host_can_resume() -> None:
    fw = _ready(watchdog_ms=100)
    fw.receive(Heartbeat(0, 0))
    _cmd(fw, CommandCode.SET_MODE, Mode.TRACK)
    for _ in range(99):
        fw.step(STILL)
    assert _mode(fw) == Mode.TRACK
    for _ in range(5):
        fw.step(STILL)
    assert _mode(fw) == Mode.SAFE and fw.faults & Fault.WATCHDOG
    moving = SensorFrame((40, -25, 13 + 131), (5, 6, 7), 2048, 2048)  # 1 deg/s about z_p
    assert fw.step(moving).duty_yaw < 0.0  # still stabilising on the gyros
    fw.receive(Heartbeat(1, 0))
    fw.step(STILL)
    assert not fw.faults & Fault.WATCHDOG and _mode(fw) == Mode.SAFE
    assert _cmd(fw, CommandCode.SET_MODE, Mode.STABILISE) == AckResult.OK


def test_bad_commands_are_rejected_and_not_applied() -> None:
    fw = _ready()
    assert _cmd(fw, CommandCode.SET_RATE, a=math.nan) == AckResult.NOT_FINITE
    assert _cmd(fw, CommandCode.SET_RATE, a=100.0) == AckResult.OUT_OF_RANGE
    assert _cmd(fw, CommandCode.SET_POSITION, b=3.0) == AckResult.OUT_OF_RANGE
    assert fw.rate_sp == [0.0, 0.0] and fw.pos_cmd == [0.0, 0.0]
    r = fw.receive(Command(9, 99, Mode.IDLE, 0, 0))  # type: ignore[arg-type]
    assert isinstance(r[0], Ack) and r[0].result == AckResult.UNKNOWN_COMMAND
    assert _cmd(fw, CommandCode.SET_MODE, 42) == AckResult.OUT_OF_RANGE  # type: ignore[arg-type]
    _cmd(fw, CommandCode.SET_MODE, Mode.STABILISE)
    assert _cmd(fw, CommandCode.CALIBRATE_GYRO) == AckResult.BAD_STATE


def test_params_get_set_with_bounds() -> None:
    fw = _ready()
    pid = fw.table["rate_pitch_kp"].id
    (v,) = fw.receive(ParamGet(1, pid))
    assert (
        isinstance(v, ParamValue)
        and v.result == AckResult.OK
        and v.value == fw.param("rate_pitch_kp")
    )
    (v,) = fw.receive(ParamSet(2, pid, 4.0))
    assert (
        isinstance(v, ParamValue) and v.result == AckResult.OK and fw.param("rate_pitch_kp") == 4.0
    )
    for value, result in ((1e6, AckResult.OUT_OF_RANGE), (math.inf, AckResult.NOT_FINITE)):
        (v,) = fw.receive(ParamSet(3, pid, value))
        assert isinstance(v, ParamValue) and v.result == result and fw.param("rate_pitch_kp") == 4.0
    (v,) = fw.receive(ParamSet(4, fw.table["loop_rate_hz"].id, 500))
    assert isinstance(v, ParamValue) and v.result == AckResult.READ_ONLY
    (v,) = fw.receive(ParamGet(5, 9999))
    assert isinstance(v, ParamValue) and v.result == AckResult.UNKNOWN_PARAM


def test_timesync_and_status() -> None:
    fw = _ready()
    (ts,) = fw.receive(TimeSync(0, 123))
    assert isinstance(ts, TimeSync) and ts.ts1 == 123 and ts.tc1 == fw.time_us * 1000
    st = fw.status()
    assert st.rx_good == 1 and st.loop_rate_hz == 1000 and st.mode == Mode.IDLE


def test_position_setpoint_enters_manual_and_safe_is_watchdog_only() -> None:
    fw = _ready()
    assert _cmd(fw, CommandCode.SET_MODE, Mode.SAFE) == AckResult.BAD_STATE
    assert _mode(fw) == Mode.IDLE
    assert _cmd(fw, CommandCode.SET_MODE, Mode.TRACK) == AckResult.OK
    assert _cmd(fw, CommandCode.SET_POSITION, a=0.2, b=-0.1) == AckResult.OK
    assert _mode(fw) == Mode.MANUAL
    assert fw.telemetry().pos_cmd_yaw == pytest.approx(0.2, abs=1e-4)
    assert fw.telemetry().pos_cmd_pitch == pytest.approx(-0.1, abs=1e-4)
    calibrating = Firmware()
    calibrating.step(STILL)
    assert _cmd(calibrating, CommandCode.SET_POSITION, a=0.1) == AckResult.BUSY
    assert _mode(calibrating) == Mode.IDLE
