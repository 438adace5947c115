"""The outside client (docs/serial-protocol.md alone) against the real emulator over TCP.

The first tests are pure (the spec's worked examples, CRC, COBS, fixed point, the
receive rules); the rest start one ``skyhold emulator serve --no-bus`` for the module and
drive it as a third-party host would, each test on a fresh connection. Timeouts are
bounded and generous (a loaded 2-core machine); the whole file takes ~20 s.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import random
import select
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path

import pytest

from skyhold.ports import free_port
from tests.mcu_bridge.procs import Proc
from tests.schemas import outside_client as oc

ROOT = Path(__file__).resolve().parents[2]
EMULATOR = [sys.executable, "-m", "skyhold", "emulator", "serve", "--no-bus", "-q"]
BRIDGE = [sys.executable, "-m", "skyhold", "bridge", "-q", "--unit", "outside"]
BRIDGE += ["--alive-check", "0.2", "--cfg", "scouting/multicast/enabled:false"]

WORKED_TELEMETRY = dict(
    psi=0.5,
    theta=-0.25,
    rate_px=0.01,
    rate_py=-0.02,
    rate_pz=0.03,
    rate_bx=0.1,
    rate_by=-0.2,
    rate_bz=0.3,
    rate_cmd_yaw=0.04,
    rate_cmd_pitch=-0.05,
    motor_yaw=0.25,
    motor_pitch=-0.75,
    track_err_yaw=0.001,
    track_err_pitch=-0.002,
)
TELEMETRY_PAYLOAD = (
    "40 e2 01 00 03 10 88 13 3c f6 4b 00 6a ff e1 00 ef 02 23 fa cc 08 2c 01 89 fe 00 20 01"
    " a0 64 00 38 ff"
)
TELEMETRY_WIRE = (
    "07 02 01 2a 40 e2 01 08 03 10 88 13 3c f6 4b 04 6a ff e1 0b ef 02 23 fa cc 08 2c 01 89"
    " fe 05 20 01 a0 64 07 38 ff 6c 48 6e 22 00"
)
COMMAND_PAYLOAD = "08 00 02 01 cd cc cc 3d cd cc 4c be"
COMMAND_WIRE = "05 02 11 07 08 0f 02 01 cd cc cc 3d cd cc 4c be 28 19 1b 55 00"

# Parameter ids (schemas/params.toml)
P_FIRMWARE_VERSION, P_WATCHDOG_MS, P_TELEMETRY_DIVIDER = 1, 40, 44
P_GYRO_AID, P_POT_COUNTS_PER_RAD, P_SECANT_COMP, P_RATE_CMD_MAX = 88, 60, 72, 32
P_TARGET_TIMEOUT_MS = 42


def h(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


# ---------------------------------------------------------------------------------------
# Pure: the document's own numbers


def test_crc_check_value() -> None:
    assert oc.crc32(b"123456789") == 0xCBF43926


def test_worked_example_telemetry_encodes_and_decodes_byte_for_byte() -> None:
    values = {"mcu_time_us": 123456, "mode": oc.TRACK, "faults": oc.FAULT["TARGET_LOST"]}
    values |= oc.telemetry_counts(WORKED_TELEMETRY)
    payload = oc.encode_payload(oc.TELEMETRY, values)
    assert payload == h(TELEMETRY_PAYLOAD)
    raw = oc.raw_frame(oc.TELEMETRY, 0x2A, payload)
    assert raw[-4:] == h("6c 48 6e 22")
    assert oc.wire_frame(raw) == h(TELEMETRY_WIRE)
    assert len(h(TELEMETRY_WIRE)) == 34 + 9
    (frame,) = oc.Receiver(oc.HOST).feed(h(TELEMETRY_WIRE))
    assert (frame.msg_id, frame.seq) == (oc.TELEMETRY, 0x2A)
    si = oc.telemetry_si(frame.fields)
    for name, x in WORKED_TELEMETRY.items():
        assert abs(si[name] - x) <= oc.TELEMETRY_LSB[name] / 2, name
    # the spec's own arithmetic
    assert frame.fields["psi"] == 5000 and frame.fields["rate_px"] == 75
    assert frame.fields["motor_pitch"] == -24575


def test_worked_example_command_encodes_and_decodes_byte_for_byte() -> None:
    values = {"request_id": 8, "code": oc.SET_POSITION, "mode": 1, "a": 0.1, "b": -0.2}
    assert oc.encode_payload(oc.COMMAND, values) == h(COMMAND_PAYLOAD)
    assert oc.encode(oc.COMMAND, 0x07, values) == h(COMMAND_WIRE)
    (frame,) = oc.Receiver(oc.MCU).feed(h(COMMAND_WIRE))
    assert frame.fields["request_id"] == 8 and frame.fields["code"] == oc.SET_POSITION
    assert frame.fields["a"] == oc.f32(0.1) and frame.fields["b"] == oc.f32(-0.2)


def test_wire_sizes_of_the_message_table() -> None:
    sizes = {a: lay.size for a, lay in oc.LAYOUTS.items()}
    assert sizes == {
        0x01: 34,
        0x02: 37,
        0x03: 4,
        0x04: 17,
        0x10: 19,
        0x11: 12,
        0x12: 4,
        0x13: 8,
        0x20: 5,
        0x21: 16,
    }
    for msg_id, lay in oc.LAYOUTS.items():
        frame = oc.wire_frame(oc.raw_frame(msg_id, 1, bytes(lay.size)))
        assert len(frame) == lay.size + 9
        assert len(frame) - 1 <= oc.MAX_ENCODED_FRAME


def test_fixed_point_rounding_saturation_and_no_value() -> None:
    below_half = struct.unpack("<f", struct.pack("<I", 0x3EFFFFFF))[0]  # 0.49999997
    assert oc.to_count(below_half * oc.ANGLE_LSB, oc.ANGLE_LSB) in (0, 1)  # product rounding
    assert oc.to_count(0.5e-4, oc.ANGLE_LSB) == 1 and oc.to_count(-0.5e-4, oc.ANGLE_LSB) == -1
    assert oc.to_count(1.5e-5, oc.TRACK_LSB) == 2 and oc.to_count(-2.5e-5, oc.TRACK_LSB) == -3
    assert oc.to_count(10.0, oc.ANGLE_LSB) == 32767 and oc.to_count(-10.0, oc.ANGLE_LSB) == -32767
    assert oc.to_count(1.0, oc.DUTY_LSB) == 32767 and oc.to_count(-1.0, oc.DUTY_LSB) == -32767
    for x in (math.nan, math.inf, -math.inf):
        assert oc.to_count(x, oc.RATE_LSB) == oc.NO_VALUE
    assert math.isnan(oc.from_count(-32768, oc.ANGLE_LSB))
    assert oc.from_count(-32767, oc.ANGLE_LSB) == pytest.approx(-3.2767)
    assert oc.f32(1.0 / oc.RATE_LSB) == pytest.approx(7505.747, abs=5e-4)


def test_cobs_round_trip_and_overhead() -> None:
    rng = random.Random(18)
    for n in range(0, 80):
        data = bytes(rng.choice((0, rng.randrange(256))) for _ in range(n))
        enc = oc.cobs_encode(data)
        assert 0 not in enc and len(enc) == n + 1
        assert oc.cobs_decode(enc) == data


def test_receiver_counts_each_cause_once_and_drops_by_seq() -> None:
    rx = oc.Receiver(oc.HOST)
    hb = {"uptime_ms": 1, "state": 0}
    good = [oc.encode(oc.HEARTBEAT, s, hb) for s in range(10)]
    raw = oc.raw_frame(oc.HEARTBEAT, 3, oc.encode_payload(oc.HEARTBEAT, hb))
    bad_crc = oc.wire_frame(raw[:-1] + bytes([raw[-1] ^ 1]))
    assert len(rx.feed(good[0])) == 1
    # seq 1 is lost, seq 2 has a bad CRC: 1 dropped + 1 crc at seq 3
    assert rx.feed(bad_crc) == []
    assert rx.bad["crc"] == 1
    assert len(rx.feed(good[3])) == 1 and rx.dropped == 1  # gap 2, rejected 1
    # an overrun that swallows seq 4 and 5's delimiter: 1 overrun, then seq 6 good
    rx.feed(b"\x01" * 70 + good[5])
    assert rx.bad["overrun"] == 1
    assert len(rx.feed(good[6])) == 1 and rx.dropped == 2  # gap 2 (4, 5) - 1 rejected
    assert rx.feed(b"\x00\x00\x00") == []  # idle fill
    assert rx.feed(b"\x05\x01\x00") == [] and rx.bad["cobs"] == 1
    assert rx.feed(oc.wire_frame(b"\x02\x20\x07")) == [] and rx.bad["short"] == 1
    assert rx.feed(oc.wire_frame(oc.raw_frame(oc.HEARTBEAT, 7, b"\x00" * 5, 1))) == []
    assert rx.bad["version"] == 1
    assert rx.feed(oc.wire_frame(oc.raw_frame(oc.COMMAND, 7, bytes(12)))) == []
    assert rx.bad["unknown_id"] == 1  # a host->MCU id arriving at the host
    assert rx.feed(oc.wire_frame(oc.raw_frame(oc.HEARTBEAT, 7, bytes(6)))) == []
    assert rx.bad["length"] == 1
    assert rx.feed(oc.encode(oc.HEARTBEAT, 7, {"uptime_ms": 0, "state": 5})) == []
    assert rx.bad["field"] == 1
    assert sum(rx.bad.values()) == 8 and rx.good == 3


# ---------------------------------------------------------------------------------------
# Live: the real emulator


class Emulator(Proc):
    """``skyhold emulator serve --no-bus`` on a free TCP port, its output collected (the
    harness is the project's test process helper; only the client is written apart)."""

    def __init__(self) -> None:
        self.port = free_port()
        super().__init__([*EMULATOR, "--port", str(self.port), "--duration", "120"])

    def wait_serving(self, timeout_s: float) -> None:
        self.wait_line("serving tcp", timeout_s)


@pytest.fixture(scope="module")
def emu() -> Iterator[tuple[Emulator, list[oc.Frame]]]:
    """The emulator, and the first 0.4 s it sent to a host that sent nothing yet."""
    em = Emulator()
    try:
        em.wait_serving(60)
        link = oc.HostLink("127.0.0.1", em.port)
        link.pump(0.4)
        boot = list(link.frames)
        link.close()
        yield em, boot
    finally:
        em.stop()


@pytest.fixture
def link(emu: tuple[Emulator, list[oc.Frame]]) -> Iterator[oc.HostLink]:
    """A fresh host connection with 4 Hz heartbeats, the MCU in IDLE with no target held,
    its calibration done."""
    em, _ = emu
    lk = oc.HostLink("127.0.0.1", em.port)
    try:
        lk.heartbeats(0.25)
        lk.status(2.0)
        lk.send(oc.TARGET, seq=0, u=0.0, v=0.0, width=640, height=480, found=0, age_us=0)
        ack = lk.command(oc.SET_MODE, oc.IDLE)
        assert ack.fields["result"] == oc.OK
        lk.status(3.0, lambda f: not faults(f, "GYRO_CALIBRATING"))
        yield lk
        assert lk.rx.dropped == 0 and sum(lk.rx.bad.values()) == 0, (lk.rx.bad, lk.rx.dropped)
    finally:
        lk.close()


def time_steps(frames: list[oc.Frame]) -> set[int]:
    """The set of mcu_time_us steps between successive frames (us)."""
    return {
        int(b.fields["mcu_time_us"]) - int(a.fields["mcu_time_us"])
        for a, b in itertools.pairwise(frames)
    }


def faults(frame: oc.Frame, name: str) -> bool:
    return bool(int(frame.fields["faults"]) & oc.FAULT[name])


def test_boot_stream_before_any_host_frame(emu: tuple[Emulator, list[oc.Frame]]) -> None:
    _, boot = emu
    tel = [f for f in boot if f.msg_id == oc.TELEMETRY]
    sts = [f for f in boot if f.msg_id == oc.STATUS]
    assert len(tel) >= 50 and len(sts) >= 2, (len(tel), len(sts))
    assert {f.msg_id for f in boot} <= {oc.TELEMETRY, oc.STATUS, oc.HEARTBEAT}
    # seq: one counter over every frame, +1 each (TCP loses nothing)
    for a, b in itertools.pairwise(boot):
        assert b.seq == (a.seq + 1) % 256
    # 500 Hz telemetry (divider 2 at 1 kHz), 10 Hz status, both on the tick clock (us)
    steps = time_steps(tel)
    assert steps == {2000}, steps
    ssteps = time_steps(sts)
    assert ssteps == {100000}, ssteps
    s = sts[0].fields
    assert s["protocol_version"] == 2 and s["firmware_version"] == 0x0200
    assert s["loop_rate_hz"] == 1000 and s["watchdog_ms"] == 500 and s["params_source"] == 0
    assert s["mode"] == oc.IDLE and s["rx_good"] == 0 and s["rx_bad"] == 0
    assert s["targets_rejected"] == 0
    assert faults(sts[0], "WATCHDOG"), "WATCHDOG is set until the first valid host frame"
    for f in tel:
        assert f.fields["mode"] == oc.IDLE
        assert f.fields["motor_yaw"] == 0 and f.fields["motor_pitch"] == 0  # motors off
        si = oc.telemetry_si(f.fields)
        assert math.isnan(si["track_err_yaw"]) and math.isnan(si["track_err_pitch"])
        assert abs(si["psi"]) < 0.05 and abs(si["theta"]) < 0.05  # starts at 0 deg
    if sts[0].fields["mcu_time_us"] < 900_000:
        assert faults(sts[0], "GYRO_CALIBRATING")


def test_heartbeats_feed_the_watchdog_and_count_as_good(link: oc.HostLink) -> None:
    first = link.status()
    assert not faults(first, "WATCHDOG")
    link.heartbeats(None)
    link.pump(0.3)  # nothing in flight
    before = link.status()
    for _ in range(4):
        link.send(oc.HEARTBEAT, uptime_ms=1234, state=oc.RUNNING)
    link.send(oc.HEARTBEAT, uptime_ms=1235, state=oc.STOPPING)  # informational only
    link.pump(0.3)
    after = link.status()
    assert after.fields["rx_good"] - before.fields["rx_good"] == 5
    assert after.fields["rx_bad"] == before.fields["rx_bad"]
    assert after.fields["mode"] == oc.IDLE
    # IDLE: a silent host sets WATCHDOG, the mode stays IDLE; the next frame clears it
    s = link.status(2.0, lambda f: faults(f, "WATCHDOG"))
    assert s.fields["mode"] == oc.IDLE
    link.heartbeats(0.25)
    link.status(oc.WAIT_S, lambda f: not faults(f, "WATCHDOG"))


def test_command_checks_in_order(link: oc.HostLink) -> None:
    ack = link.command(99, 0)
    assert (ack.fields["code"], ack.fields["result"]) == (99, oc.UNKNOWN_COMMAND)
    assert link.command(oc.SET_MODE, 9).fields["result"] == oc.OUT_OF_RANGE
    assert link.command(oc.SET_MODE, oc.SAFE).fields["result"] == oc.BAD_STATE
    nan = math.nan
    assert link.command(oc.SET_POSITION, a=nan, b=0.0).fields["result"] == oc.NOT_FINITE
    assert link.command(oc.SET_POSITION, a=2.95, b=0.0).fields["result"] == oc.OUT_OF_RANGE
    assert link.command(oc.SET_POSITION, a=0.0, b=1.45).fields["result"] == oc.OUT_OF_RANGE
    assert link.command(oc.SET_RATE, a=2.5, b=0.0).fields["result"] == oc.OUT_OF_RANGE
    assert link.command(oc.SET_RATE, a=0.0, b=math.inf).fields["result"] == oc.NOT_FINITE
    # unused fields ignored whatever their value
    assert link.command(oc.SET_MODE, oc.IDLE, a=nan, b=nan).fields["result"] == oc.OK
    assert link.command(oc.SET_RATE, mode=200, a=0.0, b=0.0).fields["result"] == oc.OK
    assert link.status().fields["mode"] == oc.IDLE  # rejected commands changed nothing
    # duplicates are executed again, each acked
    rid = 4242
    for _ in range(2):
        link.send(oc.COMMAND, request_id=rid, code=oc.SET_MODE, mode=oc.IDLE, a=0.0, b=0.0)
    acks = [
        link.wait(lambda f: f.msg_id == oc.ACK and f.fields["request_id"] == rid, oc.WAIT_S, "dup")
        for _ in range(2)
    ]
    assert [a.fields["result"] for a in acks] == [oc.OK, oc.OK]


def test_calibration_busy_and_state_table(link: oc.HostLink) -> None:
    ack = link.command(oc.CALIBRATE_GYRO)
    assert ack.fields["result"] == oc.OK
    assert faults(link.status(), "GYRO_CALIBRATING")
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.BUSY
    assert link.command(oc.SET_POSITION, a=0.1, b=0.0).fields["result"] == oc.BUSY
    # the argument checks come before BUSY; SAVE_PARAMS is BUSY too
    assert link.command(oc.SET_MODE, oc.SAFE).fields["result"] == oc.BAD_STATE
    assert link.command(oc.SET_MODE, 9).fields["result"] == oc.OUT_OF_RANGE
    assert link.command(oc.SET_RATE, a=math.nan).fields["result"] == oc.NOT_FINITE
    assert link.command(0).fields["result"] == oc.UNKNOWN_COMMAND
    assert link.command(oc.SAVE_PARAMS).fields["result"] == oc.BUSY
    assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK
    assert link.command(oc.CALIBRATE_GYRO).fields["result"] == oc.OK  # restarts it
    assert link.param(P_WATCHDOG_MS).fields["result"] == oc.OK  # params are no commands
    link.status(3.0, lambda f: not faults(f, "GYRO_CALIBRATING"))
    t0 = time.monotonic()
    assert link.command(oc.SAVE_PARAMS).fields["result"] == oc.OK  # IDLE only
    assert time.monotonic() - t0 < 0.5  # the host's ack timeout
    assert link.status().fields["params_source"] == 0  # read at boot only
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
    assert link.command(oc.CALIBRATE_GYRO).fields["result"] == oc.BAD_STATE
    assert link.command(oc.SAVE_PARAMS).fields["result"] == oc.BAD_STATE
    assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK


def test_manual_position_in_radians(link: oc.HostLink) -> None:
    ack = link.command(oc.SET_POSITION, a=0.05, b=-0.03)
    assert ack.fields["result"] == oc.OK
    s = link.status()
    assert s.fields["mode"] == oc.MANUAL
    assert (s.fields["pos_cmd_yaw"], s.fields["pos_cmd_pitch"]) == (500, -300)
    t = link.telemetry(2.0, lambda f: abs(f.fields["psi"] - 500) < 50)
    link.telemetry(2.0, lambda f: abs(f.fields["theta"] + 300) < 50)
    assert t.fields["mode"] == oc.MANUAL and math.isnan(oc.telemetry_si(t.fields)["track_err_yaw"])
    # entering MANUAL by SET_MODE: the command becomes the current angles
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
    assert link.command(oc.SET_RATE, a=0.3, b=0.0).fields["result"] == oc.OK
    link.telemetry(2.0, lambda f: f.fields["psi"] > 1500)
    assert link.command(oc.SET_MODE, oc.MANUAL).fields["result"] == oc.OK
    now = link.telemetry()
    s = link.status()
    assert s.fields["pos_cmd_yaw"] > 1400 and s.fields["pos_cmd_pitch"] != -300
    assert abs(s.fields["pos_cmd_yaw"] - now.fields["psi"]) < 100  # 0.3 rad/s x ~0.1 s
    assert abs(s.fields["pos_cmd_pitch"] - now.fields["theta"]) < 100
    assert link.command(oc.SET_POSITION, a=0.0, b=0.0).fields["result"] == oc.OK
    link.telemetry(2.0, lambda f: abs(f.fields["psi"]) < 50 and abs(f.fields["theta"]) < 50)
    assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK


def test_stabilise_track_targets_then_watchdog_safe(link: oc.HostLink) -> None:
    assert link.command(oc.SET_RATE, a=0.3, b=0.0).fields["result"] == oc.OK  # stored
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
    t = link.telemetry(oc.WAIT_S, lambda f: f.fields["mode"] == oc.STABILISE)
    link.pump(0.05)
    t = link.telemetry()
    assert abs(t.fields["rate_cmd_yaw"]) <= 2, "SET_RATE is zeroed on entering STABILISE"
    assert link.command(oc.SET_RATE, a=0.05, b=-0.02).fields["result"] == oc.OK
    t = link.telemetry(oc.WAIT_S, lambda f: abs(f.fields["rate_cmd_yaw"] - 375) <= 2)
    assert abs(t.fields["rate_cmd_pitch"] - oc.to_count(-0.02, oc.RATE_LSB)) <= 2
    assert link.command(oc.SET_RATE, a=0.0, b=0.0).fields["result"] == oc.OK

    # TRACK without a target: no value, then TARGET_LOST after target_timeout_ms (500)
    assert link.param(P_GYRO_AID, 0.0).fields["result"] == oc.OK  # the last camera error
    try:
        assert link.command(oc.SET_MODE, oc.TRACK).fields["result"] == oc.OK
        t = link.telemetry(oc.WAIT_S, lambda f: f.fields["mode"] == oc.TRACK)
        assert t.fields["track_err_yaw"] == oc.NO_VALUE
        link.telemetry(1.5, lambda f: faults(f, "TARGET_LOST"))
        # held targets must not time out on a slow machine while the checks below run
        assert link.param(P_TARGET_TIMEOUT_MS, 3000.0).fields["result"] == oc.OK
        # a target 10 px right and 6 px below centre at 640x480
        width, height = 640, 480
        u, v = (width - 1) / 2 + 10, (height - 1) / 2 + 6
        ey, ep = oc.pixel_errors(u, v, width, height)
        seq = [0]

        def send_target(u: float = u, v: float = v, age_us: int = 20000, found: int = 1) -> None:
            seq[0] += 1
            link.send(
                oc.TARGET,
                seq=seq[0],
                u=u,
                v=v,
                width=width,
                height=height,
                found=found,
                age_us=age_us,
            )

        send_target()
        t = link.telemetry(oc.WAIT_S, lambda f: f.fields["track_err_yaw"] != oc.NO_VALUE)
        assert ey < 0 and ep > 0
        assert t.fields["track_err_yaw"] == oc.to_count(ey, oc.TRACK_LSB)
        assert t.fields["track_err_pitch"] == oc.to_count(ep, oc.TRACK_LSB)
        link.every(1 / 30, send_target)  # camera rate
        link.telemetry(oc.WAIT_S, lambda f: not faults(f, "TARGET_LOST"))
        link.pump(0.3)
        # right of and below centre: a negative yaw and a positive pitch rate command
        t = link.telemetry()
        assert int(t.fields["rate_cmd_yaw"]) < 0 < int(t.fields["rate_cmd_pitch"])
        rejected0 = link.status().fields["targets_rejected"]
        assert not faults(link.status(), "TARGET_REJECTED")
        # refused targets: outside the frame, too old, a jump beyond 0.02 rad
        link.stop_periodic()
        for bad in ({"u": 700.0}, {"v": -1.0}, {"age_us": 500_000}, {"u": u + 300}):
            send_target(**bad)
        s = link.status(oc.WAIT_S, lambda f: f.fields["targets_rejected"] >= rejected0 + 4)
        assert s.fields["targets_rejected"] == rejected0 + 4
        assert faults(s, "TARGET_REJECTED")
        t = link.telemetry()
        assert t.fields["track_err_yaw"] == oc.to_count(ey, oc.TRACK_LSB)  # previous kept
        send_target(found=0, u=math.nan, v=math.nan)  # lost, not a rejection
        link.pump(0.25)
        s = link.status()
        assert s.fields["targets_rejected"] == rejected0 + 4
        # watchdog: the host falls silent -> SAFE with WATCHDOG within ~watchdog_ms
        link.heartbeats(None)
        t0 = time.monotonic()
        s = link.status(2.0, lambda f: f.fields["mode"] == oc.SAFE)
        assert faults(s, "WATCHDOG") and time.monotonic() - t0 < 1.5
        t = link.telemetry(0.5, lambda f: f.fields["mode"] == oc.SAFE)
        assert (t.fields["rate_cmd_yaw"], t.fields["rate_cmd_pitch"]) == (0, 0)  # hold the LOS
        link.heartbeats(0.25)
        link.pump(0.3)
        s = link.status()
        assert s.fields["mode"] == oc.SAFE and not faults(s, "WATCHDOG")  # left only by command
        assert link.command(oc.SET_POSITION, a=0.0, b=0.0).fields["result"] == oc.BAD_STATE
        assert link.command(oc.SET_RATE, a=0.0, b=0.0).fields["result"] == oc.BAD_STATE
        assert link.command(oc.SET_MODE, oc.SAFE).fields["result"] == oc.BAD_STATE
        assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
        assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK
    finally:
        link.stop_periodic()
        link.heartbeats(0.25)
        link.command(oc.SET_MODE, oc.IDLE)
        link.param(P_GYRO_AID, 1.0)
        link.param(P_TARGET_TIMEOUT_MS, 500.0)


def test_rate_references_are_clamped_to_rate_cmd_max(link: oc.HostLink) -> None:
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
    assert link.command(oc.SET_RATE, a=1.0, b=0.0).fields["result"] == oc.OK
    try:
        assert link.param(P_RATE_CMD_MAX, 0.5).fields["result"] == oc.OK  # below the setpoint
        link.pump(0.05)
        t = link.telemetry()
        assert t.fields["rate_cmd_yaw"] == oc.to_count(0.5, oc.RATE_LSB)
        assert faults(link.status(), "RATE_LIMIT")
        assert link.command(oc.SET_RATE, a=0.6).fields["result"] == oc.OUT_OF_RANGE
    finally:
        link.param(P_RATE_CMD_MAX, 2.0)
        link.command(oc.SET_RATE, a=-1.0)  # back about where it started
        link.pump(0.1)
        link.command(oc.SET_RATE, a=0.0)
        link.command(oc.SET_MODE, oc.IDLE)


def test_rejected_frames_do_not_feed_the_watchdog(link: oc.HostLink) -> None:
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
    link.heartbeats(None)
    hb = oc.raw_frame(
        oc.HEARTBEAT, 0, oc.encode_payload(oc.HEARTBEAT, {"uptime_ms": 0, "state": 0})
    )
    bad = oc.wire_frame(hb[:-1] + bytes([hb[-1] ^ 0xFF]))
    link.every(0.1, lambda: link.send_bytes(bad))
    s = link.status(2.0, lambda f: f.fields["mode"] == oc.SAFE)
    assert faults(s, "WATCHDOG")
    link.stop_periodic()
    link.heartbeats(0.25)
    assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK


def test_params_get_set_and_refusals(link: oc.HostLink) -> None:
    nan = math.nan
    pv = link.param(P_WATCHDOG_MS)
    f = pv.fields
    assert (f["param_id"], f["result"], f["value"], f["minimum"], f["maximum"]) == (
        P_WATCHDOG_MS,
        oc.OK,
        500.0,
        50.0,
        60000.0,
    )
    for value, result in ((10.0, oc.OUT_OF_RANGE), (500.5, oc.OUT_OF_RANGE), (nan, oc.NOT_FINITE)):
        pv = link.param(P_WATCHDOG_MS, value)
        assert (pv.fields["result"], pv.fields["value"]) == (result, 500.0), value
    pv = link.param(P_WATCHDOG_MS, 700.0)
    assert (pv.fields["result"], pv.fields["value"]) == (oc.OK, 700.0)
    link.status(oc.WAIT_S, lambda s: s.fields["watchdog_ms"] == 700)
    assert link.param(P_WATCHDOG_MS, 500.0).fields["result"] == oc.OK
    pv = link.param(P_SECANT_COMP, 0.5)
    assert pv.fields["result"] == oc.OUT_OF_RANGE and pv.fields["value"] == 0.0
    pv = link.param(P_POT_COUNTS_PER_RAD, nan)  # READ_ONLY comes before NOT_FINITE
    assert pv.fields["result"] == oc.READ_ONLY
    assert pv.fields["value"] == oc.f32(690.2456)
    pv = link.param(P_FIRMWARE_VERSION, 513.0)
    assert (pv.fields["result"], pv.fields["value"]) == (oc.READ_ONLY, 512.0)
    assert link.param(P_RATE_CMD_MAX).fields["value"] == 2.0
    for maybe in (None, 1.0):
        pv = link.param(999, maybe)
        assert pv.fields["result"] == oc.UNKNOWN_PARAM and pv.fields["param_id"] == 999
        assert all(math.isnan(float(pv.fields[k])) for k in ("value", "minimum", "maximum"))
    # telemetry_divider 1 -> 1 kHz telemetry on the tick clock
    assert link.param(P_TELEMETRY_DIVIDER, 1.0).fields["result"] == oc.OK
    try:
        link.pump(0.1)
        start = len(link.frames)
        link.pump(0.2)
        tel = link.since(start, [oc.TELEMETRY])
        steps = time_steps(tel)
        assert steps == {1000}, steps
    finally:
        assert link.param(P_TELEMETRY_DIVIDER, 2.0).fields["result"] == oc.OK


def test_timesync(link: oc.HostLink) -> None:
    ts1 = time.time_ns()
    link.send(oc.TIMESYNC, tc1=0, ts1=ts1)
    answer = link.wait(lambda f: f.msg_id == oc.TIMESYNC, oc.WAIT_S, "TIMESYNC answer")
    assert answer.fields["ts1"] == ts1
    tc1 = int(answer.fields["tc1"])
    assert tc1 > 0 and tc1 % 1000 == 0  # the us counter x 1000
    t = link.telemetry()
    # the next TELEMETRY's low 32 bits of the us clock, unwrapped against tc1
    ref = tc1 // 1000
    full = ref + ((int(t.fields["mcu_time_us"]) - ref + 2**31) % 2**32) - 2**31
    assert 0 <= full - ref <= 50_000, full - ref
    # a TIMESYNC with tc1 != 0 at the MCU: counted good, ignored (no answer)
    link.heartbeats(None)
    link.pump(0.3)
    before = link.status()
    n = len(link.frames)
    link.send(oc.TIMESYNC, tc1=5, ts1=ts1)
    link.pump(0.3)
    assert not link.since(n, [oc.TIMESYNC])
    after = link.status()
    assert after.fields["rx_good"] == before.fields["rx_good"] + 1
    link.heartbeats(0.25)


def test_malformed_frames_counted_once_never_acted_on(link: oc.HostLink) -> None:
    link.heartbeats(None)
    link.pump(0.3)
    before = link.status()

    def cmd_raw(version: int = 2, msg_id: int = oc.COMMAND, payload: bytes | None = None) -> bytes:
        if payload is None:
            payload = oc.encode_payload(
                oc.COMMAND,
                {"request_id": 777, "code": oc.SET_MODE, "mode": oc.STABILISE, "a": 0.0, "b": 0.0},
            )
        return oc.raw_frame(msg_id, link.take_seq(), payload, version)

    good_cmd = cmd_raw()
    target = {"seq": 1, "u": 1.0, "v": 1.0, "width": 640, "height": 480, "age_us": 0}
    bad = [
        oc.wire_frame(good_cmd[:-1] + bytes([good_cmd[-1] ^ 0x10])),  # crc
        oc.wire_frame(cmd_raw(version=1)),  # version
        oc.wire_frame(cmd_raw(msg_id=0x7E)),  # unknown id
        oc.wire_frame(cmd_raw(msg_id=oc.TELEMETRY, payload=bytes(34))),  # wrong direction
        oc.wire_frame(cmd_raw(msg_id=oc.ACK, payload=bytes(4))),  # wrong direction
        oc.wire_frame(cmd_raw(payload=bytes(11))),  # length
        oc.wire_frame(
            cmd_raw(msg_id=oc.TARGET, payload=oc.encode_payload(oc.TARGET, target | {"found": 2}))
        ),
        oc.wire_frame(
            cmd_raw(
                msg_id=oc.HEARTBEAT,
                payload=oc.encode_payload(oc.HEARTBEAT, {"uptime_ms": 0, "state": 2}),
            )
        ),  # field: the host's state is <= 1
        oc.wire_frame(b"\x02\x20\x00\x01"),  # short
        b"\x09\x02\x11\x00",  # cobs: code points past the end
        b"\x01" * 100 + b"\x00",  # overrun
    ]
    for frame in bad:
        link.send_bytes(frame)
    link.pump(0.3)
    after = link.status()
    assert after.fields["rx_bad"] - before.fields["rx_bad"] == len(bad)
    assert after.fields["rx_good"] == before.fields["rx_good"]
    assert after.fields["mode"] == oc.IDLE
    assert after.fields["targets_rejected"] == before.fields["targets_rejected"]
    assert not [f for f in link.frames if f.msg_id == oc.ACK and f.fields["request_id"] == 777]
    # the link still works, and an overrun ignores everything up to the next 0x00
    link.send_bytes(b"\x01" * 70 + oc.encode(oc.PARAM_GET, 0, {"request_id": 1, "param_id": 40}))
    assert link.param(P_WATCHDOG_MS).fields["value"] == 500.0
    link.pump(0.2)
    last = link.status()
    assert last.fields["rx_bad"] == after.fields["rx_bad"] + 1
    assert last.fields["rx_good"] == after.fields["rx_good"] + 1
    link.heartbeats(0.25)


W, H = 640, 480
F_PX = 25.0 * 1000.0 / (1.4 * 4)  # the default camera at 640x480 (binning 4), px per rad


def u_of_yaw(err_rad: float) -> float:
    """The pixel column whose yaw error is ``err_rad`` (v at the centre row)."""
    return (W - 1) / 2 - math.tan(err_rad) * F_PX


def target_sender(link: oc.HostLink) -> Callable[..., None]:
    """A function that sends one TARGET at 640x480 (defaults: centre, found, 1 ms old)."""
    count = [0]

    def send(u: float = (W - 1) / 2, v: float = (H - 1) / 2, **over: int | float) -> None:
        count[0] += 1
        fields = {"seq": count[0], "u": u, "v": v, "width": W, "height": H}
        fields |= {"found": 1, "age_us": 1000} | over
        link.send(oc.TARGET, **fields)

    return send


def rejected(link: oc.HostLink, send: Callable[[], None]) -> int:
    """How many targets the MCU refused for one ``send`` (read from STATUS before/after)."""
    before = link.status().fields["targets_rejected"]
    send()
    link.pump(0.12)
    return int(link.status().fields["targets_rejected"]) - int(before)


def test_target_checks_apply_to_found_targets_only(link: oc.HostLink) -> None:
    send = target_sender(link)
    assert link.param(P_GYRO_AID, 0.0).fields["result"] == oc.OK
    try:
        assert link.command(oc.SET_MODE, oc.TRACK).fields["result"] == oc.OK
        assert faults(link.telemetry(), "TARGET_LOST")  # from the first tick in TRACK
        # found = 0 is never refused, whatever else the frame holds, and clears REJECTED
        assert rejected(link, lambda: send(u=math.nan, width=0, height=0, found=0)) == 0
        assert rejected(link, lambda: send(age_us=10**9, found=0)) == 0
        # the frame's edges are in, just past them is out (each after a loss: no jump check)
        for u, v, expect in ((0.0, 0.0, 0), (W - 1.0, H - 1.0, 0), (W - 0.99, 0.0, 1)):
            send(found=0)
            assert rejected(link, partial(send, u=u, v=v)) == expect, (u, v)
        assert faults(link.status(), "TARGET_REJECTED")
        send(found=0)
        assert rejected(link, lambda: send(age_us=400_000)) == 0  # target_max_age_ms: in
        assert not faults(link.status(), "TARGET_REJECTED")  # an accepted target clears it
        assert rejected(link, lambda: send(age_us=400_001)) == 1
        assert rejected(link, lambda: send(width=15, u=1.0, v=1.0)) == 1
        assert rejected(link, send) == 0
        # the pinhole model at other frame sizes (binning floor(2592 / width), at least 1)
        for w, h, u, v in (
            (16, 16, 15.0, 0.0),
            (8192, 8192, 4000.0, 4100.0),
            (2592, 1944, 9.0, 1900.0),
        ):
            send(found=0)
            send(u=u, v=v, width=w, height=h)
            t = link.telemetry(oc.WAIT_S, lambda f: f.fields["track_err_yaw"] != oc.NO_VALUE)
            ey, ep = oc.pixel_errors(u, v, w, h)
            assert abs(t.fields["track_err_yaw"] - oc.to_count(ey, oc.TRACK_LSB)) <= 1, (w, h)
            assert abs(t.fields["track_err_pitch"] - oc.to_count(ep, oc.TRACK_LSB)) <= 1, (w, h)
        # targets are checked and held in every mode; entering TRACK forgets the target
        assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
        assert link.telemetry().fields["track_err_yaw"] != oc.NO_VALUE
        assert link.command(oc.SET_MODE, oc.TRACK).fields["result"] == oc.OK
        assert link.telemetry().fields["track_err_yaw"] == oc.NO_VALUE
        send()
        link.telemetry(oc.WAIT_S, lambda f: f.fields["track_err_yaw"] != oc.NO_VALUE)
        # SET_MODE to the mode in force changes nothing: the target is kept
        assert link.command(oc.SET_MODE, oc.TRACK).fields["result"] == oc.OK
        assert link.telemetry().fields["track_err_yaw"] != oc.NO_VALUE
    finally:
        link.command(oc.SET_MODE, oc.IDLE)
        link.param(P_GYRO_AID, 1.0)


def test_jump_check_with_and_without_the_gyro_aid(link: oc.HostLink) -> None:
    """Unaided: the allowance grows with the platform rate; aided: the new error must agree
    with the gyro-propagated one within target_max_jump_rad (0.02 rad)."""
    send = target_sender(link)
    wide = (u_of_yaw(-0.06), u_of_yaw(0.06))  # 0.12 rad apart
    assert link.command(oc.SET_MODE, oc.STABILISE).fields["result"] == oc.OK
    assert link.param(P_GYRO_AID, 0.0).fields["result"] == oc.OK
    # a long target_timeout_ms: a slow machine cannot turn a jump into a loss; the losses
    # below are explicit (found = 0), after which the next target is not jump-checked
    assert link.param(P_TARGET_TIMEOUT_MS, 3000.0).fields["result"] == oc.OK
    try:
        # unaided, platform still: 0.12 rad > 0.02 + ~0 x (dt + age)
        assert rejected(link, lambda: send(u=wide[0])) == 0
        assert rejected(link, lambda: send(u=wide[1])) == 1
        # unaided, platform at 0.5 rad/s for >= 0.25 s: 0.12 < 0.02 + 0.5 x 0.25
        assert link.command(oc.SET_RATE, a=0.5).fields["result"] == oc.OK
        link.pump(0.3)
        send(found=0)
        assert rejected(link, lambda: send(u=wide[0])) == 0
        link.pump(0.13)
        assert rejected(link, lambda: send(u=wide[1])) == 0
        # aided, platform at -0.5 rad/s: the same pixel >= 0.2 s later is a target that
        # moved >= 0.1 rad against the gyro estimate: refused (the unaided rule would
        # accept it: 0.5 dt < 0.02 + 0.5 (dt + age))
        assert link.param(P_GYRO_AID, 1.0).fields["result"] == oc.OK
        assert link.command(oc.SET_RATE, a=-0.5).fields["result"] == oc.OK
        link.pump(0.3)
        send(found=0)
        assert rejected(link, send) == 0
        # the estimate is carried with the platform gyro: d(err)/dt = -rate_pz
        t1 = link.telemetry()
        link.pump(0.1)
        t2 = link.telemetry()
        s1, s2 = oc.telemetry_si(t1.fields), oc.telemetry_si(t2.fields)
        dt = (int(t2.fields["mcu_time_us"]) - int(t1.fields["mcu_time_us"])) * 1e-6
        slope = (s2["track_err_yaw"] - s1["track_err_yaw"]) / dt
        rate = (s1["rate_pz"] + s2["rate_pz"]) / 2
        assert rate < -0.4 and slope == pytest.approx(-rate, rel=0.1), (slope, rate)
        assert rejected(link, send) == 1
    finally:
        link.param(P_TARGET_TIMEOUT_MS, 500.0)
        link.command(oc.SET_RATE, a=0.0)
        link.command(oc.SET_MODE, oc.IDLE)
        link.param(P_GYRO_AID, 1.0)


P_PSI_LIMIT = 71


def test_a_latched_limit_fault_refuses_active_modes_until_idle(link: oc.HostLink) -> None:
    """Past psi_limit_rad + limit_zone_rad: latched SENSOR_ERROR | ANGLE_LIMIT; until a
    SET_MODE IDLE clears it, a command that would enter an active mode answers BAD_STATE
    (it could not take effect: the next tick is SAFE with the motors off)."""
    assert link.command(oc.SET_POSITION, a=0.3, b=0.0).fields["result"] == oc.OK
    link.telemetry(3.0, lambda f: abs(f.fields["psi"] - 3000) < 100)
    assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK
    try:
        pv = link.param(P_PSI_LIMIT, 0.1)  # 0.3 rad > 0.1 + 0.15
        assert (pv.fields["result"], pv.fields["maximum"]) == (oc.OK, oc.f32(2.96))
        s = link.status(oc.WAIT_S, lambda f: faults(f, "SENSOR_ERROR"))
        assert faults(s, "ANGLE_LIMIT") and s.fields["mode"] == oc.IDLE
        for code, mode in ((oc.SET_MODE, oc.STABILISE), (oc.SET_MODE, oc.TRACK)):
            assert link.command(code, mode).fields["result"] == oc.BAD_STATE
        assert link.command(oc.SET_POSITION, a=0.0, b=0.0).fields["result"] == oc.BAD_STATE
        assert link.param(P_PSI_LIMIT, 2.9).fields["result"] == oc.OK
        link.pump(0.05)
        # the angle is fine again, the fault stays latched until IDLE
        assert faults(link.status(), "SENSOR_ERROR")
        assert link.command(oc.SET_MODE, oc.MANUAL).fields["result"] == oc.BAD_STATE
        assert link.status().fields["mode"] == oc.IDLE
        assert link.command(oc.SET_MODE, oc.IDLE).fields["result"] == oc.OK
        link.status(oc.WAIT_S, lambda f: not faults(f, "SENSOR_ERROR"))
        assert link.command(oc.SET_POSITION, a=0.0, b=0.0).fields["result"] == oc.OK
        link.telemetry(3.0, lambda f: abs(f.fields["psi"]) < 100)
    finally:
        link.param(P_PSI_LIMIT, 2.9)
        link.command(oc.SET_MODE, oc.IDLE)


# ---------------------------------------------------------------------------------------
# The outside decoder against the host's reference decoder (after the clean room)


def test_host_reference_decoder_agrees_with_the_outside_one() -> None:
    """Random MCU->host frames, valid and damaged, through both receivers: the same frames
    accepted with the same values, the same rejects by cause, the same drop count."""
    from skyhold.schemas import serial_protocol as sp

    rng = random.Random(1818)
    ids = [oc.TELEMETRY, oc.STATUS, oc.ACK, oc.PARAM_VALUE, oc.HEARTBEAT, oc.TIMESYNC]
    stream = bytearray()
    for seq in range(3000):
        msg_id = rng.choice([*ids, oc.COMMAND, 0x7F])
        size = oc.LAYOUTS[msg_id].size if msg_id in oc.LAYOUTS else 6
        payload = bytearray(rng.randbytes(size))
        if msg_id in (oc.TELEMETRY, oc.STATUS):
            payload[4] = rng.choice((0, 1, 2, 3, 4, 4, 5, 255))  # mode
        if msg_id == oc.STATUS:
            payload[8:12] = struct.pack("<I", rng.choice((0, 0x3FF, 1 << 10, 1 << 31)))
            payload[32] = rng.choice((0, 1, 2, 3))
        if msg_id in (oc.ACK, oc.PARAM_VALUE):
            payload[3 if msg_id == oc.ACK else 4] = rng.choice((0, 5, 8, 9))
        if msg_id == oc.HEARTBEAT:
            payload[4] = rng.choice((0, 4, 5))
        raw = bytearray(oc.raw_frame(msg_id, seq, bytes(payload)))
        damage = rng.random()
        if damage < 0.05:
            raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)  # crc (or version...)
        elif damage < 0.08:
            raw = bytearray(oc.raw_frame(msg_id, seq, bytes(payload[:-1])))  # length
        elif damage < 0.10:
            raw = bytearray(oc.raw_frame(msg_id, seq, bytes(payload), version=3))
        frame = oc.wire_frame(bytes(raw))
        if rng.random() < 0.02:
            frame = frame[:-1]  # lost delimiter: runs into the next frame
        elif rng.random() < 0.02:
            continue  # lost frame
        stream += frame + b"\x00" * (rng.random() < 0.05)
    stream += b"\x01" * 80 + b"\x00" + b"\x09\x02\x00" + oc.wire_frame(b"\x02\x01\x05")
    ids_of = {
        sp.Telemetry: oc.TELEMETRY,
        sp.Status: oc.STATUS,
        sp.Ack: oc.ACK,
        sp.ParamValue: oc.PARAM_VALUE,
        sp.Heartbeat: oc.HEARTBEAT,
        sp.TimeSync: oc.TIMESYNC,
    }
    mine = oc.Receiver(oc.HOST)
    ours = mine.feed(bytes(stream))
    ref = sp.FrameDecoder(sp.Side.HOST)
    tracker = sp.SequenceTracker()
    theirs = []
    for i in range(0, len(stream), 97):  # in chunks, as a serial port delivers them
        theirs += ref.feed(bytes(stream[i : i + 97]))
    for f in theirs:
        tracker.update(f.seq, f.rejected_before)
    assert [(f.msg_id, f.seq) for f in ours] == [(ids_of[type(f.message)], f.seq) for f in theirs]
    for a, b in zip(ours, theirs, strict=True):
        values = dict(a.fields)
        if a.msg_id == oc.TELEMETRY:
            values |= oc.telemetry_si(a.fields)
        if a.msg_id == oc.STATUS:
            for k in ("pos_cmd_yaw", "pos_cmd_pitch"):
                values[k] = oc.from_count(int(a.fields[k]), oc.ANGLE_LSB)
        for name, value in values.items():
            other = getattr(b.message, name)
            same = other == value or (math.isnan(other) and math.isnan(value))
            assert same, (name, value, other)
    names = {"overrun", "cobs", "short", "crc", "version", "unknown_id", "length", "field"}
    assert {c.name.lower() for c in sp.DecodeError} == names
    assert {c: ref.errors[sp.DecodeError[c.upper()]] for c in names} == mine.bad
    assert all(mine.bad.values())
    assert tracker.dropped == mine.dropped > 0


# ---------------------------------------------------------------------------------------
# The outside MCU end against the real bridge


def test_bridge_speaks_the_host_side_of_the_spec() -> None:
    """A fake MCU from the doc (TCP server, STATUS 10 Hz, TELEMETRY 100 Hz, TIMESYNC answers)
    and the real ``skyhold bridge``: what the bridge sends on a connect and after it."""
    with socket.socket() as srv:
        srv.bind(("127.0.0.1", free_port()))
        srv.listen(1)
        srv.settimeout(30)
        zenoh = f"tcp/127.0.0.1:{free_port()}"
        bridge = subprocess.Popen(
            [*BRIDGE, "--port", f"socket://127.0.0.1:{srv.getsockname()[1]}", "--listen", zenoh],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            conn, _ = srv.accept()
            log = _fake_mcu(conn, bridge, run_s=2.2)
        finally:
            if bridge.poll() is None:
                bridge.kill()
            bridge.wait(5)
    rx, frames = log
    assert sum(rx.bad.values()) == 0 and rx.dropped == 0, rx.bad
    assert [f.seq for f in frames] == list(range(len(frames)))  # from 0 at the connect
    t0 = frames[0].t_rx
    burst = [f for f in frames if f.t_rx - t0 < 0.2]
    gets = [f.fields["param_id"] for f in burst if f.msg_id == oc.PARAM_GET]
    assert sorted(gets) == [32, 70, 71]  # the limits: rate_cmd_max, theta/psi_limit_rad
    syncs = [f for f in frames if f.msg_id == oc.TIMESYNC]
    assert all(f.fields["tc1"] == 0 for f in syncs)
    first5 = [f.t_rx for f in syncs[:5]]
    assert first5[-1] - first5[0] < 0.2 and first5[0] - t0 < 0.1  # 5 at 20 ms
    later = [b - a for a, b in itertools.pairwise(f.t_rx for f in syncs[4:])]
    assert later and all(0.3 < d < 0.7 for d in later), later  # then 2 Hz
    beats = [f for f in frames if f.msg_id == oc.HEARTBEAT]
    assert [f.fields["state"] for f in beats[:-1]] == [oc.RUNNING] * (len(beats) - 1)
    assert beats[-1].fields["state"] == oc.STOPPING  # once, at a clean exit
    gaps = [b.t_rx - a.t_rx for a, b in itertools.pairwise(beats[:-1])]
    assert len(gaps) >= 6 and 0.2 < sum(gaps) / len(gaps) < 0.3, gaps  # 4 Hz
    ups = [int(f.fields["uptime_ms"]) for f in beats]
    assert ups == sorted(ups) and 200 < (ups[-2] - ups[0]) / len(gaps) < 300


def _fake_mcu(
    conn: socket.socket, bridge: subprocess.Popen[bytes], run_s: float
) -> tuple[oc.Receiver, list[oc.Frame]]:
    """Serve ``conn`` as an MCU for ``run_s``, then SIGTERM the bridge and read its last
    frames; returns the MCU-side receiver and the good frames it got."""
    conn.settimeout(2.0)  # blocking sends; reads only when select says so
    rx = oc.Receiver(oc.MCU)
    frames: list[oc.Frame] = []
    seq = 0
    t0 = time.monotonic()
    next_tel = next_status = t0
    stop_at = t0 + run_s
    status = dict.fromkeys(oc.LAYOUTS[oc.STATUS].fields, 0)
    status |= {"protocol_version": 2, "firmware_version": 0x0200, "loop_rate_hz": 1000}
    status["watchdog_ms"] = 500
    tel = dict.fromkeys(oc.LAYOUTS[oc.TELEMETRY].fields, 0)

    def send(msg_id: int, values: dict[str, int]) -> None:
        nonlocal seq
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            conn.sendall(oc.encode(msg_id, seq, values))
        seq = (seq + 1) & 0xFF

    while time.monotonic() < stop_at + 3.0:
        now = time.monotonic()
        us = int((now - t0) * 1e6)
        if now >= next_tel:
            send(oc.TELEMETRY, tel | {"mcu_time_us": us & 0xFFFFFFFF})
            next_tel += 0.01
        if now >= next_status:
            send(oc.STATUS, status | {"mcu_time_us": us & 0xFFFFFFFF, "rx_good": rx.good})
            next_status += 0.1
        if now >= stop_at and bridge.poll() is None and bridge.args:
            bridge.terminate()
            stop_at = now
        ready, _, _ = select.select([conn], [], [], 0.002)
        if not ready:
            continue
        try:
            data = conn.recv(4096)
        except ConnectionResetError:
            break
        if not data:
            break  # the bridge closed the link
        for f in rx.feed(data, now):
            frames.append(f)
            if f.msg_id == oc.TIMESYNC and f.fields["tc1"] == 0:
                send(oc.TIMESYNC, {"tc1": us * 1000, "ts1": int(f.fields["ts1"])})
            if f.msg_id == oc.PARAM_GET:
                value = {70: 1.4, 71: 2.9, 32: 2.0}.get(int(f.fields["param_id"]), 0.0)
                reply = {"request_id": f.fields["request_id"], "param_id": f.fields["param_id"]}
                reply |= {"result": oc.OK, "value": value, "minimum": 0.0, "maximum": 4.3}
                send(oc.PARAM_VALUE, reply)  # type: ignore[arg-type]
    return rx, frames


def test_firmware_core_receiver_agrees_with_the_outside_one() -> None:
    """Random host->MCU frames, valid and damaged, into the C core (in process) and into the
    outside MCU-side receiver: the same rx_good, and the same rejects by cause."""
    from skyhold.plant_emulator.fwcore import FirmwareCore

    fw = FirmwareCore()
    rng = random.Random(1819)
    mine = oc.Receiver(oc.MCU)
    stream = bytearray()
    ids = [oc.TARGET, oc.COMMAND, oc.PARAM_GET, oc.PARAM_SET, oc.HEARTBEAT, oc.TIMESYNC]
    for seq in range(3000):
        msg_id = rng.choice([*ids, oc.TELEMETRY, oc.ACK, 0x7F])
        size = oc.LAYOUTS[msg_id].size if msg_id in oc.LAYOUTS else 6
        payload = bytearray(rng.randbytes(size))
        if msg_id == oc.TARGET:
            payload[14] = rng.choice((0, 1, 1, 2, 255))  # found
        if msg_id == oc.HEARTBEAT:
            payload[4] = rng.choice((0, 1, 2, 5))  # state: the host's is <= 1
        if msg_id == oc.COMMAND:
            payload[2] = rng.choice((0, 9, 200))  # codes the MCU answers UNKNOWN_COMMAND
        if msg_id in (oc.PARAM_GET, oc.PARAM_SET):
            payload[2:4] = struct.pack("<H", 999)  # unknown: nothing changes
        raw = bytearray(oc.raw_frame(msg_id, seq, bytes(payload)))
        damage = rng.random()
        if damage < 0.05:
            raw[rng.randrange(len(raw))] ^= 1 << rng.randrange(8)
        elif damage < 0.08:
            raw = bytearray(oc.raw_frame(msg_id, seq, bytes(payload[:-1])))
        elif damage < 0.10:
            raw = bytearray(oc.raw_frame(msg_id, seq, bytes(payload), version=1))
        frame = oc.wire_frame(bytes(raw))
        if rng.random() < 0.02:
            frame = frame[:-1]  # lost delimiter
        stream += frame
    stream += b"\x01" * 80 + b"\x00" + b"\x09\x02\x00" + oc.wire_frame(b"\x02\x12\x05")
    mine.feed(bytes(stream))
    for i in range(0, len(stream), 61):
        fw.feed(bytes(stream[i : i + 61]))
        fw.drain()
    assert fw.rx_good == mine.good and fw.rx_bad == sum(mine.bad.values())
    assert fw.rx_errors == mine.bad and all(mine.bad.values())
