"""Pure cores: time sync, link statistics, command validation/mapping, target policy."""

from __future__ import annotations

import dataclasses
import itertools
import math
import time

import msgspec
import pytest

from skyhold import bus
from skyhold.mcu_bridge import commands
from skyhold.mcu_bridge.bridge import (
    Bridge,
    BridgeConfig,
    Sinks,
    _Pending,
    fault_names,
    mode_name,
    params_source_name,
    telemetry_message,
    telemetry_message_from_counts,
)
from skyhold.mcu_bridge.linkstats import LinkStats, utilisation
from skyhold.mcu_bridge.targets import TargetForwarder
from skyhold.mcu_bridge.timesync import StampMapper, TimeSyncEstimator
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.schemas.params import load_params
from skyhold.schemas.serial_protocol import (
    Ack,
    AckResult,
    Command,
    CommandCode,
    Fault,
    FrameDecoder,
    FrameEncoder,
    Mode,
    ParamGet,
    ParamSet,
    ParamValue,
    Status,
    Telemetry,
    TimeSync,
    encode_frame,
    frame_size,
    telemetry_from_counts,
)
from skyhold.supervisor import loadgen

PARAMS = load_params()


# ------------------------------------------------------------------ time sync
def _exchange(
    est: TimeSyncEstimator, host_ns: int, offset_ns: int, drift: float, up_ns: int, down_ns: int
) -> None:
    """One request at host_ns; the MCU clock is (host - offset) * (1 + drift)."""
    arrive = host_ns + up_ns
    mcu = round((arrive - offset_ns) * (1.0 + drift))
    assert est.update(TimeSync(tc1=mcu, ts1=host_ns), arrive + down_ns)


def test_timesync_recovers_offset_and_drift() -> None:
    est = TimeSyncEstimator(min_span_s=2.0)
    offset, drift = 1_700_000_000 * 10**9, 50e-6  # MCU 50 ppm fast
    for k in range(40):
        host = offset + 10**9 + k * 500_000_000
        _exchange(est, host, offset, drift, 100_000, 100_000)
    assert est.drift_ppm == pytest.approx(50.0, abs=0.5)
    assert est.rtt_s == pytest.approx(200e-6)
    # mapping an MCU time back to host time: within 1 us
    host = offset + 25 * 10**9
    mcu = round((host - offset) * (1.0 + drift))
    assert est.mcu_to_host_ns(mcu) == pytest.approx(host, abs=1_000)


def test_timesync_ignores_slow_exchanges_and_resets_on_reboot() -> None:
    est = TimeSyncEstimator()
    for k in range(10):
        _exchange(est, 10**9 + k * 10**8, 10**8, 0.0, 50_000, 50_000)
    good = est.offset_s
    # one exchange delayed 20 ms on the way back: its offset is biased by 10 ms
    _exchange(est, 3 * 10**9, 10**8, 0.0, 50_000, 20_000_000)
    assert est.offset_s == pytest.approx(good, abs=1e-6)
    assert not est.update(TimeSync(tc1=5, ts1=10**9), 10**9 + 10**10)  # RTT 10 s: refused
    # the MCU rebooted: its clock restarts near zero
    est.update(TimeSync(tc1=1_000_000, ts1=5 * 10**9), 5 * 10**9 + 100_000)
    assert est.resets == 1
    assert est.offset_s == pytest.approx((5 * 10**9 + 50_000 - 1_000_000) * 1e-9)


def test_timesync_unwraps_32_bit_microsecond_stamps() -> None:
    est = TimeSyncEstimator()
    mcu_ns = (2**32 + 5_000) * 1000  # past the first wrap of the u32 us counter
    est.update(TimeSync(tc1=mcu_ns, ts1=10**12), 10**12 + 2_000)
    assert est.unwrap_us32(5_000 + 300) == 2**32 + 5_300
    assert est.unwrap_us32(2**32 - 100) == 2**32 - 100  # just before the wrap
    assert est.telemetry_host_ns(5_000) == pytest.approx(10**12 + 1_000, abs=1)
    assert TimeSyncEstimator().telemetry_host_ns(5) is None


# ------------------------------------------------------------------ link stats
def _telemetry(t_us: int) -> Telemetry:
    return Telemetry(t_us, Mode.IDLE, Fault.NONE, *([0.0] * 14))


def test_linkstats_counts_good_bad_dropped_and_rates() -> None:
    stats = LinkStats("loop://", 921600)
    enc, dec = FrameEncoder(), FrameDecoder()
    frames = [enc.encode(_telemetry(i)) for i in range(10)]
    damaged = bytearray(frames[3])
    damaged[5] ^= 0x10
    stream = b"".join(frames[:3]) + bytes(damaged) + b"".join(frames[4:6]) + b"".join(frames[7:])
    stats.on_connect()
    got = stats.feed(dec, stream[:50]) + stats.feed(dec, stream[50:])
    times = [f.message.mcu_time_us for f in got if isinstance(f.message, Telemetry)]
    assert len(times) == len(got) and times == [0, 1, 2, 4, 5, 7, 8, 9]
    # frame 3 was rejected (bad, not also dropped), frame 6 never arrived (dropped)
    assert (stats.frames_good, stats.frames_bad, stats.frames_dropped) == (8, 1, 1)
    stats.on_tx(12)
    first = stats.snapshot(0.0, 1, "connected", None, None, None, "")
    assert first.rx_bytes_per_s == 0.0 and first.bytes_rx == len(stream)
    stats.feed(dec, frames[0] * 100)  # same seq again: a full 255-frame gap each time
    later = stats.snapshot(2.0, 2, "connected", 1e-4, 0.0, 0.0, "")
    assert later.rx_bytes_per_s == pytest.approx(len(frames[0]) * 100 / 2.0)
    assert later.utilisation == pytest.approx(utilisation(later.rx_bytes_per_s, 921600))
    assert later.seq == 1 and later.frames_tx == 1 and later.bytes_tx == 12
    stats.on_connect()
    assert stats.reconnects == 1


def test_utilisation_of_1khz_telemetry() -> None:
    assert utilisation(frame_size(Telemetry) * 1000, 921600) == pytest.approx(
        frame_size(Telemetry) * 10 * 1000 / 921600
    )


# ------------------------------------------------------------------ commands
class Ids:
    def __init__(self) -> None:
        self.n = 0

    def __call__(self) -> int:
        self.n += 1
        return self.n


def test_commands_map_to_serial_requests() -> None:
    p = commands.plan(m.SetMode(stamp_ns=0, mode="track"), PARAMS, Ids())
    assert isinstance(p, commands.Plan) and p.tag == "set_mode"
    assert p.requests == (Command(1, CommandCode.SET_MODE, Mode.TRACK, 0.0, 0.0),)
    p = commands.plan(m.SetRate(stamp_ns=0, yaw=0.5, pitch=-0.25), PARAMS, Ids())
    assert isinstance(p, commands.Plan)
    assert p.requests == (Command(1, CommandCode.SET_RATE, Mode.IDLE, 0.5, -0.25),)
    p = commands.plan(m.ParamSetCommand(stamp_ns=0, name="watchdog_ms", value=800), PARAMS, Ids())
    assert isinstance(p, commands.Plan)
    assert p.requests == (ParamSet(1, PARAMS["watchdog_ms"].id, 800.0),)
    p = commands.plan(m.ParamListCommand(stamp_ns=0), PARAMS, Ids())
    assert isinstance(p, commands.Plan) and len(p.requests) == len(PARAMS)
    assert all(isinstance(r, ParamGet) for r in p.requests)


@pytest.mark.parametrize(
    ("command", "reason"),
    [
        (m.SetPosition(stamp_ns=0, yaw=math.nan, pitch=0.0), "not_finite"),
        (m.SetRate(stamp_ns=0, yaw=math.inf, pitch=0.0), "not_finite"),
        (m.SetRate(stamp_ns=0, yaw=9.0, pitch=0.0), "out_of_range"),
        (m.SetPosition(stamp_ns=0, yaw=0.0, pitch=2.0), "out_of_range"),
        (m.ParamSetCommand(stamp_ns=0, name="watchdog_ms", value=10.0), "out_of_range"),
        (m.ParamSetCommand(stamp_ns=0, name="watchdog_ms", value=math.nan), "not_finite"),
        (m.ParamSetCommand(stamp_ns=0, name="watchdog_ms", value=100.5), "out_of_range"),
        (m.ParamSetCommand(stamp_ns=0, name="loop_rate_hz", value=1000.0), "read_only"),
        (m.ParamGetCommand(stamp_ns=0, name="nope"), "unknown_param"),
        ("set_mode", "invalid"),
    ],
)
def test_bad_commands_are_rejected_before_the_wire(command: object, reason: str) -> None:
    ids = Ids()
    result = commands.plan(command, PARAMS, ids)
    assert isinstance(result, commands.Rejection) and result.reason == reason, result
    assert ids.n == 0  # no request id was even allocated
    ack = commands.bridge_ack(result.tag, result.reason, result.message, 1)
    assert not ack.accepted and ack.reason_code == m.ACK_REASON_CODES[reason]


def test_schema_rejects_wrong_types_and_nan_on_decode() -> None:
    dec = msgspec.json.Decoder(m.Command)
    with pytest.raises(msgspec.ValidationError):
        dec.decode(b'{"command":"set_rate","stamp_ns":0,"yaw":"1","pitch":0}')
    with pytest.raises(msgspec.ValidationError):
        dec.decode(b'{"command":"set_mode","stamp_ns":0,"mode":"safe"}')


def test_acks_carry_the_mcus_own_result() -> None:
    p = commands.plan(m.SetMode(stamp_ns=0, mode="manual"), PARAMS, Ids())
    assert isinstance(p, commands.Plan)
    ok = commands.ack_from_replies(p, [Ack(1, CommandCode.SET_MODE, AckResult.OK)], 5, 0.5)
    assert ok.accepted and ok.reason == "ok" and ok.reason_code == 0 and ok.stamp_ns == 5
    busy = commands.ack_from_replies(p, [Ack(1, CommandCode.SET_MODE, AckResult.BUSY)], 5, 0.5)
    assert not busy.accepted and busy.reason == "busy" and busy.reason_code == 7
    timeout = commands.ack_from_replies(p, [None], 5, 0.5)
    assert timeout.reason == "timeout" and timeout.reason_code == 101
    spec = PARAMS["watchdog_ms"]
    g = commands.plan(m.ParamGetCommand(stamp_ns=0, name="watchdog_ms"), PARAMS, Ids())
    assert isinstance(g, commands.Plan)
    value = ParamValue(1, spec.id, AckResult.OK, 500.0, spec.minimum, spec.maximum)
    got = commands.ack_from_replies(g, [value], 5, 0.5)
    assert got.accepted and got.params == [
        m.ParamInfo(
            name="watchdog_ms", value=500.0, minimum=spec.minimum, maximum=spec.maximum, unit="ms"
        )
    ]


# ------------------------------------------------------------------ targets
def _obs(seq: int, stamp_ns: int, found: bool = True) -> m.TargetObservation:
    return loadgen.target(
        seq,
        stamp_ns,
        found=found,
        reason="ok" if found else "no_candidate",
        u=320.5 if found else None,
        v=240.25 if found else None,
        radius_px=20.0,
        blob_area_px=1200.0,
        latency_s=0.01,
        roi=False,
    )


def test_newest_target_wins_and_stale_ones_are_dropped() -> None:
    fwd = TargetForwarder(max_age_s=0.1)
    fwd.offer(_obs(1, 1_000_000_000), 1_000_000_000)
    fwd.offer(_obs(2, 1_030_000_000), 1_030_000_000)
    assert not fwd.offer(_obs(0, 990_000_000), 1_040_000_000)  # older than the newest: ignored
    t = fwd.take(1_050_000_000)
    assert t is not None and t.seq == 2 and t.age_us == 20_000 and t.found
    assert (t.u, t.v, t.width, t.height) == (320.5, 240.25, 640, 480)
    assert fwd.take(1_060_000_000) is None  # taken once only
    fwd.offer(_obs(3, 1_100_000_000), 1_100_000_000)
    assert fwd.take(1_300_000_000) is None  # 200 ms old: never sent
    assert (fwd.superseded, fwd.out_of_order, fwd.stale, fwd.sent) == (1, 1, 1, 1)
    fwd.offer(_obs(4, 1_400_000_000, found=False), 1_400_000_000)
    lost = fwd.take(1_400_000_000)
    assert lost is not None and not lost.found and lost.u == 0.0


# ------------------------------------------------------------------ bridge dispatch (no I/O)
def _bridge() -> tuple[Bridge, list[m.McuTelemetry], list[m.McuStatus]]:
    tel: list[m.McuTelemetry] = []
    status: list[m.McuStatus] = []
    engine = Bridge(BridgeConfig(port="loop://"), Sinks(tel.append, status.append, lambda a: None))
    return engine, tel, status


def _status(t_us: int, pos: tuple[float, float]) -> Status:
    return Status(t_us, Mode.MANUAL, 2, 0x0200, 0, 1000, 0, 1, 0, 500, *pos, 1, 0)


def test_telemetry_stamps_stay_increasing_when_the_time_sync_estimate_moves_back() -> None:
    """A real exchange sequence: the first replies are slow on the way back (RTT 5 ms, the
    offset estimate 2 ms late); then fast ones arrive, the slow ones are filtered out and
    the estimate steps 2 ms back. 1 kHz telemetry must keep strictly increasing stamps
    (a raw mapping would step back 2 ms) and converge to the new estimate (1000 ppm slew)."""
    engine, tel, _ = _bridge()
    offset = 1_765_000_000 * 10**9  # host minus MCU (ns)
    raw: list[int] = []
    for k in range(6000):  # 6 s of telemetry, one per ms of MCU time
        mcu_ns = 10**9 + k * 1_000_000
        host = mcu_ns + offset
        if k % 500 == 0:  # a 2 Hz exchange, answered at the MCU at mcu_ns
            up, down = (500_000, 4_500_000) if k < 2000 else (50_000, 50_000)
            engine._dispatch(TimeSync(tc1=mcu_ns, ts1=host - up), host + down)
        rx = host + 300_000  # the frame takes 0.3 ms to arrive
        engine._dispatch(_telemetry(mcu_ns // 1000 & 0xFFFFFFFF), rx)
        raw.append(engine.timesync.telemetry_host_ns(mcu_ns // 1000) or rx)
    stamps = [t.stamp_ns for t in tel]
    assert len(stamps) == 6000
    assert min(b - a for a, b in itertools.pairwise(raw)) < -900_000  # the raw map steps back
    steps = [b - a for a, b in itertools.pairwise(stamps)]
    assert min(steps) > 0
    assert min(steps) >= 999_000 - 1  # slewed at <= 1000 ppm: >= 999 us per 1 ms sample
    truth = [10**9 + k * 1_000_000 + offset for k in range(6000)]
    assert abs(stamps[1999] - truth[1999] - 2_000_000) < 50_000  # on the (late) estimate
    assert all(abs(s - t) < 5_000 for s, t in zip(stamps[4500:], truth[4500:], strict=True))


@pytest.mark.parametrize("step_s", [24.0, 0.2])
def test_a_host_clock_step_moves_the_telemetry_stamps_once(step_s: float) -> None:
    """NTP steps the host clock forward 10 s into a run (a Pi has no RTC). Two fast
    exchanges after it restart the time sync, and the stamps step once by the same
    amount, then advance 2 ms per 2 ms sample again: no half-minute slew across the step,
    no stamp out of order."""
    engine, tel, _ = _bridge()
    offset = 1_765_000_000 * 10**9  # host minus MCU before the step (ns)
    step_ns = int(step_s * 1e9)
    for k in range(10_000):  # 20 s of telemetry, one per 2 ms of MCU time
        mcu_ns = 10**9 + k * 2_000_000
        host = mcu_ns + offset + (step_ns if k >= 5000 else 0)
        if k % 250 == 0:  # a 2 Hz exchange
            engine._dispatch(TimeSync(tc1=mcu_ns, ts1=host - 100_000), host + 100_000)
        engine._dispatch(_telemetry(mcu_ns // 1000 & 0xFFFFFFFF), host + 300_000)
    stamps = [t.stamp_ns for t in tel]
    truth = [10**9 + k * 2_000_000 + offset + (step_ns if k >= 5000 else 0) for k in range(10_000)]
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert min(gaps) > 0
    assert engine.timesync.host_steps == 1
    # once the second exchange after the step is in (0.5 s), every stamp is on the new clock
    assert all(abs(s - t) < 1_000_000 for s, t in zip(stamps[5300:], truth[5300:], strict=True))
    assert all(abs(s - t) < 1_000_000 for s, t in zip(stamps[:5000], truth[:5000], strict=True))
    assert sum(g > 10_000_000 for g in gaps) == 1  # one jump, the step


def test_the_round_trip_is_reported_through_a_host_clock_step() -> None:
    """The exchange that confirms a step of the host clock restarts the fit, and its own
    round trip stays the one reported (the link status's RTT was None after a step of
    this machine's clock: the integration test's RTT check failed on it)."""
    est = TimeSyncEstimator()
    for k in range(6):
        _exchange(est, 10**9 + k * 5 * 10**8, 10**8, 0.0, 50_000, 50_000)
    step = 10**9  # the host clock jumps 1 s forward
    for k in range(6, 8):  # two fast exchanges on the new clock: held, then the step
        mcu = 10**9 + k * 5 * 10**8
        est.update(TimeSync(tc1=mcu, ts1=mcu + 10**8 + step - 60_000), mcu + 10**8 + step + 60_000)
    assert est.host_steps == 1
    assert est.rtt_s == pytest.approx(120e-6, abs=1e-9)
    assert est.offset_s == pytest.approx((10**8 + step) * 1e-9, abs=1e-6)


def test_one_stray_exchange_off_the_fit_is_held_and_dropped() -> None:
    """A single fast exchange that misses the fit by 80 ms (a clock glitch) is not used;
    the next one on the fit clears it, and the estimate never moved."""
    est = TimeSyncEstimator()
    for k in range(10):
        _exchange(est, 10**9 + k * 5 * 10**8, 10**8, 0.0, 50_000, 50_000)
    good = est.offset_s
    assert not est.update(TimeSync(tc1=6 * 10**9 - 10**8 - 80_000_000 + 50_000,
                                   ts1=6 * 10**9), 6 * 10**9 + 100_000)  # fmt: skip
    assert est.offset_s == good
    _exchange(est, 65 * 10**8, 10**8, 0.0, 50_000, 50_000)
    assert est.offset_s == pytest.approx(good, abs=1e-9) and est.host_steps == 0


def test_stamp_mapper_steps_forward_and_restarts_without_going_back() -> None:
    mapper = StampMapper(slew_ppm=1000.0, step_ns=50_000_000)
    assert mapper.stamp(1_000_000, 5_000_000_000) == 5_000_000_000
    # 10 ms later with a target 100 ms later than the mapping: stepped forward at once
    assert mapper.stamp(11_000_000, 5_110_000_000) == 5_110_000_000 and mapper.steps == 1
    # a small forward correction is slewed (10 us per 10 ms)
    assert mapper.stamp(21_000_000, 5_120_000_000 + 1_000_000) == 5_120_000_000 + 10_000
    # the MCU clock went back (a reboot): restart at the target, but after the last stamp
    got = mapper.stamp(500_000, 5_000_000_000)
    assert got == 5_120_010_001 and mapper.restarts == 1


def test_pos_cmd_comes_from_the_acked_set_position_or_the_latest_status() -> None:
    engine, tel, status = _bridge()
    engine._dispatch(_telemetry(1000), 10**18)
    assert tel[-1].pos_cmd_yaw is None and tel[-1].pos_cmd_pitch is None  # nothing known yet
    engine._dispatch(_status(2000, (0.3, -0.4)), 10**18 + 1)
    assert status[-1].pos_cmd_yaw == pytest.approx(0.3) and status[-1].params_source == "saved"
    engine._dispatch(_telemetry(3000), 10**18 + 2)
    assert (tel[-1].pos_cmd_yaw, tel[-1].pos_cmd_pitch) == pytest.approx((0.3, -0.4))
    ok = Command(5, CommandCode.SET_POSITION, 0, 0.125, -0.25)
    refused = Command(6, CommandCode.SET_POSITION, 0, 1.0, 1.0)
    engine._pending[5], engine._pending[6] = _Pending(ok), _Pending(refused)
    engine._dispatch(Ack(6, CommandCode.SET_POSITION, AckResult.BAD_STATE), 10**18 + 3)
    engine._dispatch(_telemetry(4000), 10**18 + 4)
    assert (tel[-1].pos_cmd_yaw, tel[-1].pos_cmd_pitch) == pytest.approx((0.3, -0.4))
    engine._dispatch(Ack(5, CommandCode.SET_POSITION, AckResult.OK), 10**18 + 5)
    engine._dispatch(_telemetry(5000), 10**18 + 6)
    last = tel[-1]
    assert (last.pos_cmd_yaw, last.pos_cmd_pitch) == (0.125, -0.25)  # exact, not rounded
    assert engine._pending[5].reply is not None


def test_no_value_is_null_on_the_bus_and_required_values_are_never_invented() -> None:
    engine, tel, _ = _bridge()
    no_target = dataclasses.replace(
        _telemetry(1000), track_err_yaw=math.nan, track_err_pitch=math.nan
    )
    engine._dispatch(no_target, 10**18)
    assert tel[-1].track_err_yaw is None and tel[-1].track_err_pitch is None
    codec = bus.codec_for(keys.BRIDGE_TELEMETRY)
    data = codec.encode(tel[-1])
    assert b'"track_err_yaw":null' in data
    assert codec.decode(data, codec.schema) == tel[-1]  # recorder/Foxglove readers accept it
    engine._dispatch(dataclasses.replace(_telemetry(2000), psi=math.nan), 10**18 + 1)
    assert len(tel) == 1 and engine.telemetry_no_value == 1  # counted, not published


def test_unexpected_enum_values_never_raise() -> None:
    assert mode_name(9) == "safe" and mode_name(Mode.TRACK) == "track"
    assert params_source_name(7) == "saved_invalid"
    assert fault_names(int(Fault.TARGET_REJECTED) | 1 << 20) == ["target_rejected"]
    assert commands.reason_of(200) == "invalid" and commands.command_name(99) == "code 99"
    p = commands.plan(m.SaveParams(stamp_ns=0), PARAMS, Ids())
    assert isinstance(p, commands.Plan)
    assert p.requests == (Command(1, CommandCode.SAVE_PARAMS, Mode.IDLE, 0.0, 0.0),)
    rejected = commands.ack_from_replies(p, [Ack(1, 99, AckResult.STORAGE_ERROR)], 5, 0.5)
    assert rejected.reason == "storage_error" and rejected.reason_code == 8
    assert "code 99: storage_error" in rejected.message


# ------------------------------------------------------------------ telemetry fast path, batches
@pytest.mark.parametrize("count", [-32768, -32767, -1, 0, 1, 12345, 32767])
def test_the_fast_path_gives_the_same_bus_message(count: int) -> None:
    counts = (123, 3, 0x21, *([count] * 14))
    if count == -32768:  # only the tracking errors may be "no value"
        counts = (*counts[:3], *([7] * 12), count, count)
    fast = telemetry_message_from_counts(counts, 5, 6, (0.25, math.nan))
    slow = telemetry_message(telemetry_from_counts(counts), 5, 6, (0.25, math.nan))
    assert fast == slow
    assert msgspec.json.encode(fast) == msgspec.json.encode(slow)


class ScriptedPort:
    """Returns one telemetry frame per 1 ms of a fake clock, then idles; stops the engine."""

    def __init__(self, engine: Bridge, clock: list[float], frames: int) -> None:
        self.engine, self.clock = engine, clock
        self.frames = [encode_frame(_telemetry(1000 * (k + 1)), k & 0xFF) for k in range(frames)]
        self.waits: list[float] = []

    def read_some(self, timeout_s: float) -> bytes:
        if self.frames:
            self.clock[0] += 0.001
            return self.frames.pop(0)
        self.waits.append(timeout_s)
        self.clock[0] += timeout_s
        if len(self.waits) >= 3:
            self.engine._running = False
        return b""

    def write(self, data: bytes) -> None:
        pass

    def close(self) -> None:
        pass


def test_telemetry_batches_span_at_most_the_batch_time_and_lose_nothing() -> None:
    clock = [100.0]
    batches: list[list[m.McuTelemetry]] = []
    single: list[m.McuTelemetry] = []
    engine = Bridge(
        BridgeConfig(port="loop://", telemetry_batch_s=0.01, silence_timeout_s=60.0),
        Sinks(single.append, lambda s: None, lambda a: None, telemetry_batch=batches.append),
        monotonic=lambda: clock[0],
    )
    port = ScriptedPort(engine, clock, 95)
    engine._running = True
    assert engine._read_until_failure(port) == ""
    assert not single
    flat = [t for b in batches for t in b]
    assert [t.seq for t in flat] == list(range(95))  # in order, none lost
    assert [t.mcu_time_us for t in flat] == [1000 * (k + 1) for k in range(95)]
    spans = [b[-1].mcu_time_us - b[0].mcu_time_us for b in batches]
    assert max(spans) <= 10_000 and len(batches) >= 9  # 1 kHz: ~10 per batch
    # the last, partial batch went out when it was due, not at the next frame or timeout
    assert port.waits[0] <= 0.01 + 1e-9 and len(batches[-1]) == 95 - sum(map(len, batches[:-1]))


def test_without_a_batch_sink_telemetry_goes_out_one_by_one() -> None:
    clock = [100.0]
    single: list[m.McuTelemetry] = []
    engine = Bridge(
        BridgeConfig(port="loop://", telemetry_batch_s=0.01, silence_timeout_s=60.0),
        Sinks(single.append, lambda s: None, lambda a: None),
        monotonic=lambda: clock[0],
    )
    engine._running = True
    engine._read_until_failure(ScriptedPort(engine, clock, 20))
    assert [t.seq for t in single] == list(range(20))


def test_the_read_pause_is_skipped_while_an_answer_is_due() -> None:
    """With batches the reader pauses between reads, except after a TimeSync or command
    request (its answer's receive time counts), and never past an open batch's due time."""
    engine = Bridge(
        BridgeConfig(port="loop://", read_coalesce_s=0.5),
        Sinks(lambda t: None, lambda s: None, lambda a: None, telemetry_batch=lambda b: None),
    )
    t = time.monotonic()
    engine._coalesce()
    assert time.monotonic() - t >= 0.45  # nothing due: the pause
    engine._send(ScriptedPort(engine, [0.0], 0), [TimeSync(tc1=0, ts1=1)])
    t = time.monotonic()
    engine._coalesce()
    assert time.monotonic() - t < 0.25  # a TimeSync answer is due: read at once
    engine._reply_due = 0.0
    engine._batch, engine._batch_due = [loadgen.telemetry(0, 1)], time.monotonic() + 0.05
    t = time.monotonic()
    engine._coalesce()
    assert time.monotonic() - t < 0.3  # the open batch is due in 50 ms, not in 0.5 s
