"""Behaviour of the C core: calibration, modes, command table, watchdog, params, telemetry.

Ported from tests/plant_emulator/test_firmware.py (the Python firmware) plus the v2 rules
of the plan (check order, BUSY, SAVE_PARAMS, targets, sensor faults).
"""

from __future__ import annotations

import math

import pytest

from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.plant_emulator.io_types import SensorFrame
from skyhold.schemas.serial_protocol import (
    AckResult,
    Command,
    CommandCode,
    Fault,
    FrameDecoder,
    Heartbeat,
    Mode,
    ParamGet,
    ParamSet,
    ParamValue,
    Side,
    Status,
    Target,
    Telemetry,
    TimeSync,
    encode_frame,
)
from tests.firmware.conftest import STILL, cmd, only, ready

C = CommandCode


def _mode(fw: FirmwareCore) -> Mode:
    return fw.mode


def test_boot_state() -> None:
    fw = FirmwareCore()
    fw.step(STILL)
    assert fw.mode == Mode.IDLE and fw.calibrating
    assert fw.faults & Fault.WATCHDOG  # until the first valid host frame
    assert fw.params_source == 0 and fw.param("firmware_version") == 512
    fw.receive(Heartbeat(0, 0))
    assert not fw.faults & Fault.WATCHDOG  # at the frame, not at the next tick
    fw.step(STILL)
    assert not fw.faults & Fault.WATCHDOG


def test_calibration_removes_gyro_bias_and_blocks_modes() -> None:
    fw = FirmwareCore()
    fw.step(STILL)
    assert fw.faults & Fault.GYRO_CALIBRATING
    assert cmd(fw, C.SET_MODE, Mode.STABILISE) == AckResult.BUSY
    assert cmd(fw, C.SET_POSITION, a=0.1) == AckResult.BUSY
    assert cmd(fw, C.SET_RATE, a=0.1) == AckResult.BUSY
    assert cmd(fw, C.SAVE_PARAMS) == AckResult.BUSY
    assert cmd(fw, C.SET_MODE, Mode.IDLE) == AckResult.OK
    for _ in range(998):
        fw.step(STILL)
    assert fw.faults & Fault.GYRO_CALIBRATING  # 1000 samples at 1 kHz
    fw.step(STILL)
    assert not fw.faults & Fault.GYRO_CALIBRATING
    tm = fw.telemetry()
    assert tm.rate_px == 0.0 and tm.rate_pz == 0.0 and tm.rate_bz == 0.0


def test_calibration_is_exact_for_non_integer_bias() -> None:
    fw = FirmwareCore({"gyro_cal_ms": 10})
    for k in range(10):
        fw.step(SensorFrame((k % 3, 0, -7 + (k % 2)), (0, 0, 0), 2048, 2048))
    assert not fw.calibrating
    fw.step(SensorFrame((1, 0, -7), (0, 0, 0), 2048, 2048))
    bias0 = sum(k % 3 for k in range(10)) / 10  # 0.9
    bias2 = sum(-7 + (k % 2) for k in range(10)) / 10  # -6.5
    lsb = math.radians(1 / 131)
    # the core keeps rates in units of 2^-14 LSB (firmware/core fixed point): the bias is
    # exact to half of that, so the rate is within 2^-15 LSB (plus the float32 read-out)
    q = lsb * 2.0**-15
    assert fw.rates_p[0] == pytest.approx((1 - bias0) * lsb, rel=1e-6, abs=q)
    assert fw.rates_p[2] == pytest.approx((-7 - bias2) * lsb, rel=1e-6, abs=q)


def test_mode_transitions_and_outputs() -> None:
    fw = ready()
    assert _mode(fw) == Mode.IDLE and fw.step(STILL).duty_yaw == 0.0
    assert cmd(fw, C.SET_MODE, Mode.STABILISE) == AckResult.OK
    assert cmd(fw, C.SET_RATE, a=0.1, b=-0.1) == AckResult.OK
    d = fw.step(STILL)
    assert _mode(fw) == Mode.STABILISE and d.duty_yaw > 0 and d.duty_pitch < 0
    assert cmd(fw, C.SET_MODE, Mode.MANUAL) == AckResult.OK
    assert cmd(fw, C.SET_POSITION, a=0.3, b=0.0) == AckResult.OK
    fw.receive(Heartbeat(0, 0))
    assert fw.step(STILL).duty_yaw > 0 and _mode(fw) == Mode.MANUAL
    assert cmd(fw, C.SET_MODE, Mode.TRACK) == AckResult.OK
    fw.step(STILL)
    assert fw.faults & Fault.TARGET_LOST  # no target yet: hold the LOS
    assert math.isnan(fw.telemetry().track_err_yaw)
    fw.receive(Target(1, 400.0, 240.0, 640, 480, True, 50_000))
    fw.step(STILL)
    tm = fw.telemetry()
    assert not fw.faults & Fault.TARGET_LOST
    assert tm.track_err_yaw < 0  # target right of centre -> negative yaw about z_p
    assert tm.rate_cmd_yaw < 0
    assert cmd(fw, C.SET_MODE, Mode.IDLE) == AckResult.OK
    assert fw.step(STILL).duty_pitch == 0.0
    assert cmd(fw, C.CALIBRATE_GYRO) == AckResult.OK
    assert fw.faults & Fault.GYRO_CALIBRATING


def test_stabilise_zeroes_rate_setpoint_and_set_rate_is_stored_anywhere() -> None:
    fw = ready()
    assert cmd(fw, C.SET_RATE, a=0.2, b=0.1) == AckResult.OK  # stored in IDLE
    assert fw.rate_sp == pytest.approx((0.2, 0.1))
    assert cmd(fw, C.SET_MODE, Mode.STABILISE) == AckResult.OK
    assert fw.rate_sp == (0.0, 0.0)


def test_watchdog_goes_safe_and_host_can_resume() -> None:
    fw = ready(watchdog_ms=100)
    fw.receive(Heartbeat(0, 0))
    cmd(fw, C.SET_MODE, Mode.TRACK)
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
    assert cmd(fw, C.SET_POSITION, a=0.1) == AckResult.BAD_STATE
    assert cmd(fw, C.SET_RATE, a=0.1) == AckResult.BAD_STATE
    assert cmd(fw, C.SET_MODE, Mode.STABILISE) == AckResult.OK


def test_watchdog_in_idle_only_flags() -> None:
    fw = ready(watchdog_ms=50)
    fw.receive(Heartbeat(0, 0))
    for _ in range(100):
        fw.step(STILL)
    assert fw.mode == Mode.IDLE and fw.faults & Fault.WATCHDOG


def test_bad_commands_are_rejected_and_not_applied() -> None:
    fw = ready()
    assert cmd(fw, C.SET_RATE, a=math.nan) == AckResult.NOT_FINITE
    assert cmd(fw, C.SET_RATE, a=100.0) == AckResult.OUT_OF_RANGE
    assert cmd(fw, C.SET_POSITION, b=3.0) == AckResult.OUT_OF_RANGE
    assert cmd(fw, C.SET_POSITION, a=math.inf) == AckResult.NOT_FINITE
    assert fw.rate_sp == (0.0, 0.0) and fw.pos_cmd == (0.0, 0.0)
    assert fw.mode == Mode.IDLE
    assert cmd(fw, 99) == AckResult.UNKNOWN_COMMAND
    assert cmd(fw, 0) == AckResult.UNKNOWN_COMMAND
    assert cmd(fw, C.SET_MODE, 42) == AckResult.OUT_OF_RANGE
    assert cmd(fw, C.SET_MODE, Mode.SAFE) == AckResult.BAD_STATE
    assert cmd(fw, C.SET_MODE, Mode.IDLE, math.nan, math.nan) == AckResult.OK  # a/b unused
    cmd(fw, C.SET_MODE, Mode.STABILISE)
    assert cmd(fw, C.CALIBRATE_GYRO) == AckResult.BAD_STATE
    assert cmd(fw, C.SAVE_PARAMS) == AckResult.BAD_STATE


def test_check_order_arguments_before_state_before_busy() -> None:
    fw = FirmwareCore()
    fw.step(STILL)  # calibrating, IDLE
    assert cmd(fw, C.SET_POSITION, a=math.nan) == AckResult.NOT_FINITE
    assert cmd(fw, C.SET_POSITION, a=5.0) == AckResult.OUT_OF_RANGE
    assert cmd(fw, C.SET_MODE, 9) == AckResult.OUT_OF_RANGE
    assert cmd(fw, C.SET_POSITION, a=0.1) == AckResult.BUSY
    assert cmd(fw, C.CALIBRATE_GYRO) == AckResult.OK  # restarts it


def test_params_get_set_with_bounds() -> None:
    fw = ready()
    pid = fw.table["rate_pitch_kp"].id
    v = only(fw.receive(ParamGet(1, pid)))
    assert isinstance(v, ParamValue) and v.result == AckResult.OK
    assert v.value == fw.param("rate_pitch_kp") and v.maximum == 100.0
    v = only(fw.receive(ParamSet(2, pid, 4.0)))
    assert isinstance(v, ParamValue) and v.result == AckResult.OK
    assert fw.param("rate_pitch_kp") == 4.0
    for value, result in ((1e6, AckResult.OUT_OF_RANGE), (math.inf, AckResult.NOT_FINITE)):
        v = only(fw.receive(ParamSet(3, pid, value)))
        assert isinstance(v, ParamValue) and v.result == result
        assert fw.param("rate_pitch_kp") == 4.0 and v.value == 4.0
    v = only(fw.receive(ParamSet(4, fw.table["loop_rate_hz"].id, 500)))
    assert isinstance(v, ParamValue) and v.result == AckResult.READ_ONLY and v.value == 1000
    v = only(fw.receive(ParamGet(5, 9999)))
    assert isinstance(v, ParamValue) and v.result == AckResult.UNKNOWN_PARAM
    assert math.isnan(v.value) and math.isnan(v.minimum) and math.isnan(v.maximum)


def test_int_and_bool_params_must_be_integral() -> None:
    fw = ready()
    wd, sec = fw.table["watchdog_ms"].id, fw.table["secant_comp"].id
    for pid, value, result in (
        (wd, 250.5, AckResult.OUT_OF_RANGE),
        (wd, 250.0, AckResult.OK),
        (sec, 0.5, AckResult.OUT_OF_RANGE),
        (sec, 1.0, AckResult.OK),
        (sec, 2.0, AckResult.OUT_OF_RANGE),
    ):
        v = only(fw.receive(ParamSet(1, pid, value)))
        assert isinstance(v, ParamValue) and v.result == result, (pid, value)
    assert fw.param("watchdog_ms") == 250 and fw.param("secant_comp") == 1


def test_constructor_overrides_like_firmware_py() -> None:
    with pytest.raises(KeyError):
        FirmwareCore({"no_such": 1.0})
    with pytest.raises(ValueError):
        FirmwareCore({"duty_max": 2.0})
    with pytest.raises(ValueError):
        FirmwareCore({"watchdog_ms": 100.5})
    with pytest.raises(ValueError):
        FirmwareCore(rate_hz=50)
    fw = FirmwareCore(rate_hz=500)
    assert fw.param("loop_rate_hz") == 500 and fw.rate_hz == 500
    for _ in range(3):
        fw.step(STILL)
    assert fw.time_us == 6000


def test_time_base_is_exact_at_odd_rates() -> None:
    fw = FirmwareCore(rate_hz=3000)
    for _ in range(3001):
        fw.step(STILL)
    assert fw.time_us == (3001 * 1_000_000) // 3000


def test_timesync_and_status() -> None:
    fw = ready()
    ts = only(fw.receive(TimeSync(0, 123)))
    assert isinstance(ts, TimeSync) and ts.ts1 == 123 and ts.tc1 == fw.time_us * 1000
    st = fw.status()
    assert st.rx_good == 1 and st.loop_rate_hz == 1000 and st.mode == Mode.IDLE
    assert st.firmware_version == 0x0200


def test_position_setpoint_enters_manual() -> None:
    fw = ready()
    assert cmd(fw, C.SET_MODE, Mode.TRACK) == AckResult.OK
    assert cmd(fw, C.SET_POSITION, a=0.2, b=-0.1) == AckResult.OK
    assert _mode(fw) == Mode.MANUAL
    assert fw.status().pos_cmd_yaw == pytest.approx(0.2, abs=1e-6)
    assert fw.status().pos_cmd_pitch == pytest.approx(-0.1, abs=1e-6)


def test_telemetry_and_status_stream_scaling() -> None:
    fw = ready()
    fw.drain()
    cmd(fw, C.SET_MODE, Mode.STABILISE)
    cmd(fw, C.SET_RATE, a=0.05, b=-0.02)
    pots = SensorFrame((40 + 131, -25, 13), (5, 6, 7 - 262), 2048 + 69, 2048 - 138)
    dec = FrameDecoder(Side.HOST)
    frames = []
    for _ in range(100):
        fw.step(pots)
        frames += dec.feed(fw.drain())
    tms = [f.message for f in frames if isinstance(f.message, Telemetry)]
    sts = [f.message for f in frames if isinstance(f.message, Status)]
    assert len(tms) == 50 and len(sts) == 1
    tm, st = tms[-1], sts[-1]
    assert tm.mcu_time_us == fw.time_us - 1000 and tm.mode == Mode.STABILISE  # even ticks
    assert tm.psi == pytest.approx(69 / 690.2456, abs=1e-4)
    assert tm.theta == pytest.approx(-138 / 690.2456, abs=1e-4)
    assert tm.rate_px == pytest.approx(math.radians(1.0), abs=1.4e-4)
    assert tm.rate_bz == pytest.approx(-math.radians(2.0), abs=1.4e-4)
    assert tm.rate_cmd_yaw == pytest.approx(0.05, abs=1.4e-4)
    assert tm.motor_yaw == pytest.approx(0.95, abs=1 / 32767)  # saturated: 1 deg/s off
    assert math.isnan(tm.track_err_yaw)
    assert st.rx_good == 2 and st.protocol_version == 2 and st.params_source == 0


def test_targets_checked_by_the_envelope() -> None:
    fw = ready()
    fw.receive(Heartbeat(0, 0))
    cmd(fw, C.SET_MODE, Mode.TRACK)
    bad = [
        Target(1, math.nan, 10.0, 640, 480, True, 0),
        Target(1, 640.0, 10.0, 640, 480, True, 0),  # u > width - 1
        Target(1, 10.0, -0.5, 640, 480, True, 0),
        Target(1, 10.0, 10.0, 8, 480, True, 0),  # width < 16
        Target(1, 10.0, 10.0, 640, 9000, True, 0),
        Target(1, 320.0, 240.0, 640, 480, True, 401_000),  # older than target_max_age_ms
    ]
    for n, t in enumerate(bad, start=1):
        assert fw.receive(t) == []
        assert fw.targets_rejected == n and fw.faults & Fault.TARGET_REJECTED
    fw.receive(Target(2, 320.0, 240.0, 640, 480, True, 0))
    assert fw.targets_rejected == len(bad) and not fw.faults & Fault.TARGET_REJECTED
    fw.step(STILL)
    # a jump of 100 px (~22 mrad at 4x binning) with a still platform is refused ...
    fw.receive(Target(3, 420.0, 240.0, 640, 480, True, 0))
    assert fw.targets_rejected == len(bad) + 1
    before = fw.track_err
    # ... and the previous target is kept; a small step is accepted
    fw.receive(Target(4, 330.0, 240.0, 640, 480, True, 0))
    assert fw.targets_rejected == len(bad) + 1 and fw.track_err != before
    # found = 0 is a loss, not a rejection; the next target is not jump-checked
    fw.receive(Target(5, 0.0, 0.0, 0, 0, False, 0))
    assert math.isnan(fw.track_err[0])
    fw.receive(Target(6, 600.0, 400.0, 640, 480, True, 0))
    assert fw.targets_rejected == len(bad) + 1 and not math.isnan(fw.track_err[0])
    assert fw.status().targets_rejected == len(bad) + 1


def test_target_timeout_is_a_loss() -> None:
    fw = ready(watchdog_ms=5000)
    fw.receive(Heartbeat(0, 0))
    cmd(fw, C.SET_MODE, Mode.TRACK)
    fw.receive(Target(1, 320.0, 240.0, 640, 480, True, 0))
    for _ in range(501):
        fw.step(STILL)
    assert fw.faults & Fault.TARGET_LOST and math.isnan(fw.track_err[0])


def test_sensor_errors_go_safe_with_motors_off() -> None:
    for bad, ok in (
        (SensorFrame((40, -25, 13), (5, 6, 7), 0, 2048), 7),
        (SensorFrame((40, -25, 13), (5, 6, 7), 2048, 4095), 7),
        (STILL, 0b110),  # platform gyro read failed
        (STILL, 0b011),  # ADC failed
    ):
        fw = ready()
        cmd(fw, C.SET_MODE, Mode.STABILISE)
        cmd(fw, C.SET_RATE, a=0.5)
        assert fw.step(STILL).duty_yaw > 0
        d = fw.step(bad, ok)
        assert _mode(fw) == Mode.SAFE and fw.faults & Fault.SENSOR_ERROR
        assert d.duty_yaw == 0.0 and d.duty_pitch == 0.0
        assert fw.step(STILL).duty_yaw == 0.0  # latched
        assert cmd(fw, C.SET_MODE, Mode.IDLE) == AckResult.OK
        fw.step(STILL)
        assert not fw.faults & Fault.SENSOR_ERROR and _mode(fw) == Mode.IDLE


def test_a_latched_fault_refuses_the_active_modes_until_idle() -> None:
    # A sensor/limit fault is latched until SET_MODE IDLE; meanwhile a command that would
    # leave SAFE (or IDLE) for an active mode cannot take effect (the next tick is SAFE with
    # the motors off again), so it answers BAD_STATE instead of an OK the host would trust.
    fw = ready()
    cmd(fw, C.SET_MODE, Mode.STABILISE)
    fw.step(SensorFrame((40, -25, 13), (5, 6, 7), 0, 2048))  # pot at 0 counts
    assert _mode(fw) == Mode.SAFE and fw.faults & Fault.SENSOR_ERROR
    fw.step(STILL)  # the sensor is back: the fault stays latched
    for code, mode in (
        (C.SET_MODE, Mode.MANUAL),
        (C.SET_MODE, Mode.STABILISE),
        (C.SET_MODE, Mode.TRACK),
        (C.SET_POSITION, 0),
    ):
        assert cmd(fw, code, mode) == AckResult.BAD_STATE, (code, mode)
        assert fw.step(STILL) == type(fw.step(STILL))(0.0, 0.0)
        assert _mode(fw) == Mode.SAFE
    # in IDLE with the fault still present (latched again at each tick): the same
    assert cmd(fw, C.SET_MODE, Mode.IDLE) == AckResult.OK
    fw.step(SensorFrame((40, -25, 13), (5, 6, 7), 0, 2048))
    assert _mode(fw) == Mode.IDLE and fw.faults & Fault.SENSOR_ERROR
    assert cmd(fw, C.SET_MODE, Mode.STABILISE) == AckResult.BAD_STATE
    assert cmd(fw, C.SET_POSITION, a=0.1) == AckResult.BAD_STATE
    assert cmd(fw, C.SET_RATE, a=0.1) == AckResult.OK  # stored only: no mode change
    # cleared by IDLE once the sensor is good: the modes work again
    fw.step(STILL)
    assert cmd(fw, C.SET_MODE, Mode.IDLE) == AckResult.OK
    fw.step(STILL)
    assert not fw.faults & Fault.SENSOR_ERROR
    assert cmd(fw, C.SET_MODE, Mode.STABILISE) == AckResult.OK
    fw.step(STILL)
    assert _mode(fw) == Mode.STABILISE


def test_past_the_limit_by_more_than_the_zone_goes_safe() -> None:
    fw = ready()
    cmd(fw, C.SET_MODE, Mode.STABILISE)
    counts = round((1.4 + 0.15 + 0.01) * 690.2456) + 2048
    d = fw.step(SensorFrame((40, -25, 13), (5, 6, 7), 2048, counts))
    assert fw.mode == Mode.SAFE and d == type(d)(0.0, 0.0)
    assert fw.faults & Fault.ANGLE_LIMIT and fw.faults & Fault.SENSOR_ERROR


def test_save_params_and_boot_from_the_page() -> None:
    fw = ready()
    fw.receive(ParamSet(1, fw.table["rate_yaw_kp"].id, 5.5))
    fw.receive(ParamSet(2, fw.table["secant_comp"].id, 1.0))
    assert fw.receive(TimeSync(0, 1)) != []
    fw.drain()
    fw.feed(
        encode_frame(
            Command(33, C.SAVE_PARAMS, 0, 0.0, 0.0),
            9,
        )
    )
    assert fw.drain() == b"" and fw.save_pending  # no ACK until the page is written
    assert cmd(fw, C.SAVE_PARAMS) == AckResult.BUSY
    page = fw.page_image()
    fw.save_done(True)
    acks = [f.message for f in FrameDecoder(Side.HOST).feed(fw.drain())]
    assert len(acks) == 1 and getattr(acks[0], "request_id", None) == 33
    assert getattr(acks[0], "result", None) == AckResult.OK and not fw.save_pending
    assert len(page) <= 1024 and page[:4] == b"SKYP"
    booted = FirmwareCore(saved_page=page)
    assert booted.params_source == 1 and booted.status().params_source == 1
    assert booted.param("rate_yaw_kp") == 5.5 and booted.param("secant_comp") == 1.0
    assert booted.param("duty_max") == pytest.approx(0.95)
    # a failed write is reported
    fw.feed(
        encode_frame(
            Command(34, C.SAVE_PARAMS, 0, 0.0, 0.0),
            10,
        )
    )
    fw.save_done(False)
    (ack,) = [f.message for f in FrameDecoder(Side.HOST).feed(fw.drain())]
    assert getattr(ack, "result", None) == AckResult.STORAGE_ERROR


def test_corrupted_or_foreign_pages_fall_back_to_defaults() -> None:
    fw = ready(rate_yaw_kp=6.0)
    page = fw.page_image()
    assert FirmwareCore(saved_page=page).param("rate_yaw_kp") == 6.0
    for i in range(len(page)):
        damaged = bytearray(page)
        damaged[i] ^= 0x10
        other = FirmwareCore(saved_page=bytes(damaged))
        assert other.params_source == 2, i
        assert other.param("rate_yaw_kp") == pytest.approx(7.7087)
    assert FirmwareCore(saved_page=page[:-1]).params_source == 2
    assert FirmwareCore(saved_page=b"\xff" * 1024).params_source == 0  # erased flash
    assert FirmwareCore(saved_page=b"").params_source == 0


def test_note_overrun_sets_the_fault_and_counts() -> None:
    fw = ready()
    fw.note_overrun()
    assert fw.loop_overruns == 1 and fw.faults & Fault.LOOP_OVERRUN
    assert fw.status().loop_overruns == 1


def test_duty_slew_limit_bounds_each_tick_and_flags() -> None:
    fw = ready(duty_slew_per_s=100.0)
    fw.receive(Heartbeat(0, 0))
    cmd(fw, C.SET_MODE, Mode.STABILISE)
    cmd(fw, C.SET_RATE, a=1.0, b=-1.0)
    last = (0.0, 0.0)
    flagged = 0
    for _ in range(20):
        d = fw.step(STILL)
        flagged += bool(fw.faults & Fault.RATE_LIMIT)
        assert abs(d.duty_yaw - last[0]) <= 0.1 + 1e-6
        assert abs(d.duty_pitch - last[1]) <= 0.1 + 1e-6
        last = (d.duty_yaw, d.duty_pitch)
    assert flagged == 9 and last[0] == pytest.approx(0.95)  # 0.1 per tick up to duty_max
    assert fw.param("duty_slew_per_s") == 100.0
    assert FirmwareCore().param("duty_slew_per_s") == 1000.0


def test_generated_table_matches_params_toml() -> None:
    """firmware/tools/gen_params.py: every parameter with its binary32 default and bounds."""
    import struct

    def f32(x: float) -> float:
        return float(struct.unpack("<f", struct.pack("<f", x))[0])

    fw = FirmwareCore()
    assert "cam_sensor_width_mm" not in fw.table
    for spec in fw.table.values():
        assert fw.param(spec.name) == f32(spec.default), spec.name
        v = only(fw.receive(ParamGet(1, spec.id)))
        assert isinstance(v, ParamValue) and v.result == AckResult.OK
        assert (v.minimum, v.maximum) == (f32(spec.minimum), f32(spec.maximum)), spec.name
        r = only(fw.receive(ParamSet(2, spec.id, v.value)))
        assert isinstance(r, ParamValue)
        assert r.result == (AckResult.READ_ONLY if spec.read_only else AckResult.OK), spec.name


def test_note_bad_frame_for_a_decoding_shell() -> None:
    fw = FirmwareCore()
    fw.note_bad_frame()
    assert fw.rx_bad == 1 and fw.status().rx_bad == 1


@pytest.mark.parametrize(
    ("w", "h", "focal_mm"),
    [(640, 480, 25.0), (2592, 1944, 25.0), (1296, 972, 8.0), (640, 480, 2.0), (320, 240, 1.0)],
)
def test_target_fixed_point_path_matches_the_camera_model(w: int, h: int, focal_mm: float) -> None:
    """The usual geometry runs in fixed point (Q30 atan and 1/sqrt), a wide field (the last
    two: atan arguments beyond tan(pi/8)) in float32; both within 2e-7 rad of the model
    (float32 read-out of the E counts included), corners and centre included."""
    import random

    from skyhold.camera_model import CameraModel

    rnd = random.Random(w + h)
    b = max(1, 2592 // w)
    cam = CameraModel(width=w, height=h, pixel_pitch_m=1.4e-6 * b, focal_length_m=focal_mm * 1e-3)
    pts = [(0.0, 0.0), (w - 1.0, h - 1.0), ((w - 1) / 2, (h - 1) / 2), (0.0, h - 1.0)]
    pts += [(rnd.uniform(0, w - 1), rnd.uniform(0, h - 1)) for _ in range(40)]
    for u, v in pts:
        fw = FirmwareCore({"cam_focal_length_mm": focal_mm})
        assert fw.receive(Target(1, u, v, w, h, True, 1000)) == [] and fw.targets_rejected == 0
        yaw, pitch = cam.pixel_to_errors(u, v)
        got = fw.track_err
        assert abs(got[0] - yaw) < 2e-7 and abs(got[1] - pitch) < 2e-7, (u, v, got, yaw, pitch)
