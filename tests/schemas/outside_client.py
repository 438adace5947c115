"""An outside implementation of the serial protocol, version 2, from docs/serial-protocol.md only.

Written as a third party would: stdlib only (``struct``, ``zlib``, ``socket``), no import
from skyhold. It holds an encoder/decoder of every message, the COBS framing, the CRC-32,
the fixed point of TELEMETRY/STATUS, a direction-aware receiver that counts rejected
frames by cause and dropped frames by ``seq``, and a TCP link to the emulator's serial
endpoint. ``tests/schemas/test_outside_client.py`` runs it against the real emulator.
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

VERSION = 2
MAX_RAW_FRAME = 64
MAX_ENCODED_FRAME = 65
HEADER = 3
CRC_SIZE = 4

TELEMETRY, STATUS, ACK, PARAM_VALUE = 0x01, 0x02, 0x03, 0x04
#: how long a test waits for a frame that is due within 0.1 s (STATUS at 10 Hz, an
#: answer, TELEMETRY): a bound for a stalled link, not a timing claim of the spec; 1 s
#: was missed once while the suite's Docker image was building on both cores
WAIT_S = 3.0
TARGET, COMMAND, PARAM_GET, PARAM_SET = 0x10, 0x11, 0x12, 0x13
HEARTBEAT, TIMESYNC = 0x20, 0x21

MCU, HOST = "mcu", "host"  # the two ends; a message's direction is its (sender, receiver)


@dataclass(frozen=True)
class Layout:
    """One message: name, struct format (packed little-endian), field names, senders."""

    name: str
    fmt: str
    fields: tuple[str, ...]
    senders: frozenset[str]

    @property
    def size(self) -> int:
        """Payload size (bytes)."""
        return struct.calcsize(self.fmt)


_TELEMETRY_I16 = (
    *("psi", "theta", "rate_px", "rate_py", "rate_pz", "rate_bx", "rate_by", "rate_bz"),
    *("rate_cmd_yaw", "rate_cmd_pitch", "motor_yaw", "motor_pitch"),
    *("track_err_yaw", "track_err_pitch"),
)

LAYOUTS: dict[int, Layout] = {
    TELEMETRY: Layout(
        "TELEMETRY", "<IBB14h", ("mcu_time_us", "mode", "faults", *_TELEMETRY_I16), frozenset({MCU})
    ),
    STATUS: Layout(
        "STATUS",
        "<IBBHIHIIIHhhBI",
        (
            "mcu_time_us",
            "mode",
            "protocol_version",
            "firmware_version",
            "faults",
            "loop_rate_hz",
            "loop_overruns",
            "rx_good",
            "rx_bad",
            "watchdog_ms",
            "pos_cmd_yaw",
            "pos_cmd_pitch",
            "params_source",
            "targets_rejected",
        ),
        frozenset({MCU}),
    ),
    ACK: Layout("ACK", "<HBB", ("request_id", "code", "result"), frozenset({MCU})),
    PARAM_VALUE: Layout(
        "PARAM_VALUE",
        "<HHBfff",
        ("request_id", "param_id", "result", "value", "minimum", "maximum"),
        frozenset({MCU}),
    ),
    TARGET: Layout(
        "TARGET",
        "<HffHHBI",
        ("seq", "u", "v", "width", "height", "found", "age_us"),
        frozenset({HOST}),
    ),
    COMMAND: Layout(
        "COMMAND", "<HBBff", ("request_id", "code", "mode", "a", "b"), frozenset({HOST})
    ),
    PARAM_GET: Layout("PARAM_GET", "<HH", ("request_id", "param_id"), frozenset({HOST})),
    PARAM_SET: Layout("PARAM_SET", "<HHf", ("request_id", "param_id", "value"), frozenset({HOST})),
    HEARTBEAT: Layout("HEARTBEAT", "<IB", ("uptime_ms", "state"), frozenset({MCU, HOST})),
    TIMESYNC: Layout("TIMESYNC", "<qq", ("tc1", "ts1"), frozenset({MCU, HOST})),
}

# Tables
IDLE, MANUAL, STABILISE, TRACK, SAFE = 0, 1, 2, 3, 4
SET_MODE, SET_POSITION, SET_RATE, CALIBRATE_GYRO, SAVE_PARAMS = 1, 2, 3, 4, 5
OK, UNKNOWN_COMMAND, OUT_OF_RANGE, NOT_FINITE, BAD_STATE = 0, 1, 2, 3, 4
UNKNOWN_PARAM, READ_ONLY, BUSY, STORAGE_ERROR = 5, 6, 7, 8
FAULT = {
    "WATCHDOG": 1 << 0,
    "GYRO_CALIBRATING": 1 << 1,
    "GYRO_SATURATED": 1 << 2,
    "MOTOR_SATURATED": 1 << 3,
    "TARGET_LOST": 1 << 4,
    "ANGLE_LIMIT": 1 << 5,
    "LOOP_OVERRUN": 1 << 6,
    "SENSOR_ERROR": 1 << 7,
    "TARGET_REJECTED": 1 << 8,
    "RATE_LIMIT": 1 << 9,
}
RESERVED_FAULTS = 0xFFFFFFFF & ~((1 << 10) - 1)
RUNNING, STOPPING = 0, 1

# ---------------------------------------------------------------------------------------
# Fixed point


def f32(x: float) -> float:
    """``x`` rounded to the nearest binary32."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


#: LSB of each fixed-point quantity (SI units: rad, rad/s, duty).
ANGLE_LSB = 1e-4
RATE_LSB = math.radians(1.0 / 131.0)
DUTY_LSB = 1.0 / 32767.0
TRACK_LSB = 1e-5
NO_VALUE = -32768


def to_count(x: float, lsb: float) -> int:
    """Encode ``x`` (binary32) as an i16 count of ``lsb``: the spec's 4 steps."""
    x = f32(x)
    if not math.isfinite(x):
        return NO_VALUE
    inv = f32(1.0 / lsb)
    p = f32(x * inv)  # the float64 product of two binary32 is exact: one binary32 product
    if p >= 32767.0:
        return 32767
    if p <= -32767.0:
        return -32767
    a = abs(p)
    t = int(a)
    if a - t >= 0.5:
        t += 1
    return -t if p < 0 else t


def from_count(count: int, lsb: float) -> float:
    """Decode an i16 count: -32768 is "no value" (NaN), else count x LSB."""
    return math.nan if count == NO_VALUE else count * lsb


TELEMETRY_LSB: dict[str, float] = {
    "psi": ANGLE_LSB,
    "theta": ANGLE_LSB,
    **{f"rate_{a}": RATE_LSB for a in ("px", "py", "pz", "bx", "by", "bz")},
    "rate_cmd_yaw": RATE_LSB,
    "rate_cmd_pitch": RATE_LSB,
    "motor_yaw": DUTY_LSB,
    "motor_pitch": DUTY_LSB,
    "track_err_yaw": TRACK_LSB,
    "track_err_pitch": TRACK_LSB,
}


def telemetry_si(fields: dict[str, int | float]) -> dict[str, float]:
    """The fixed-point fields of a decoded TELEMETRY in SI units (NaN for "no value")."""
    return {k: from_count(int(fields[k]), lsb) for k, lsb in TELEMETRY_LSB.items()}


def telemetry_counts(values: dict[str, float]) -> dict[str, int]:
    """SI values (rad, rad/s, duty) -> the TELEMETRY's i16 counts."""
    return {k: to_count(values[k], lsb) for k, lsb in TELEMETRY_LSB.items()}


# ---------------------------------------------------------------------------------------
# Framing


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC (zlib's)."""
    return zlib.crc32(data) & 0xFFFFFFFF


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data``: the result holds no 0x00 (no delimiter appended)."""
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes) -> bytes | None:
    """Decode one COBS block (no delimiter); ``None`` if a code byte points past the end."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0 or i + code > n:
            return None
        out += data[i + 1 : i + code]
        i += code
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def encode_payload(msg_id: int, values: Mapping[str, float]) -> bytes:
    """Pack a message's fields (plain values, the counts for fixed point)."""
    lay = LAYOUTS[msg_id]
    return struct.pack(lay.fmt, *(values[name] for name in lay.fields))


def raw_frame(msg_id: int, seq: int, payload: bytes, version: int = VERSION) -> bytes:
    """``version | msg_id | seq | payload | crc32`` (little-endian CRC)."""
    body = bytes([version, msg_id, seq & 0xFF]) + payload
    return body + struct.pack("<I", crc32(body))


def wire_frame(raw: bytes) -> bytes:
    """COBS(raw) and the 0x00 delimiter."""
    return cobs_encode(raw) + b"\x00"


def encode(msg_id: int, seq: int, values: Mapping[str, float]) -> bytes:
    """A whole wire frame of one message."""
    return wire_frame(raw_frame(msg_id, seq, encode_payload(msg_id, values)))


# ---------------------------------------------------------------------------------------
# Receiving

CAUSES = ("overrun", "cobs", "short", "crc", "version", "unknown_id", "length", "field")


@dataclass
class Frame:
    """One good frame: id, seq, its fields by name and the local receive time (s)."""

    msg_id: int
    seq: int
    fields: dict[str, int | float]
    t_rx: float = 0.0

    @property
    def name(self) -> str:
        """The message's name."""
        return LAYOUTS[self.msg_id].name


def field_error(receiver: str, msg_id: int, v: dict[str, int | float]) -> bool:
    """True if a field holds a value the spec's field checks refuse at ``receiver``."""
    if msg_id in (TELEMETRY, STATUS) and int(v["mode"]) > SAFE:
        return True
    if msg_id == STATUS and (int(v["faults"]) & RESERVED_FAULTS or int(v["params_source"]) > 2):
        return True
    if msg_id in (ACK, PARAM_VALUE) and int(v["result"]) > STORAGE_ERROR:
        return True
    if msg_id == TARGET and int(v["found"]) not in (0, 1):
        return True
    if msg_id == HEARTBEAT:
        return int(v["state"]) > (SAFE if receiver == HOST else STOPPING)
    return False


@dataclass
class Receiver:
    """The spec's receive path at one end (``receiver`` = HOST or MCU), with its counters."""

    receiver: str
    bad: dict[str, int] = field(default_factory=lambda: dict.fromkeys(CAUSES, 0))
    good: int = 0
    dropped: int = 0
    _buf: bytearray = field(default_factory=bytearray)
    _skipping: bool = False
    _last_seq: int | None = None
    _rejected: int = 0

    def _reject(self, cause: str) -> None:
        self.bad[cause] += 1
        self._rejected += 1

    def feed(self, data: bytes, t_rx: float = 0.0) -> list[Frame]:
        """Take received bytes; return the good frames they complete, in order."""
        out: list[Frame] = []
        for byte in data:
            if byte != 0:
                if self._skipping:
                    continue
                self._buf.append(byte)
                if len(self._buf) > MAX_ENCODED_FRAME:
                    self._reject("overrun")
                    self._buf.clear()
                    self._skipping = True
                continue
            if self._skipping:
                self._skipping = False
                continue
            if not self._buf:
                continue  # idle fill
            frame = self._check(bytes(self._buf), t_rx)
            self._buf.clear()
            if frame is not None:
                out.append(frame)
        return out

    def _check(self, encoded: bytes, t_rx: float) -> Frame | None:
        raw = cobs_decode(encoded)
        if raw is None:
            self._reject("cobs")
            return None
        if len(raw) < HEADER + CRC_SIZE:
            self._reject("short")
            return None
        body, (crc,) = raw[:-CRC_SIZE], struct.unpack("<I", raw[-CRC_SIZE:])
        if crc32(body) != crc:
            self._reject("crc")
            return None
        if body[0] != VERSION:
            self._reject("version")
            return None
        msg_id, seq, payload = body[1], body[2], body[HEADER:]
        lay = LAYOUTS.get(msg_id)
        if lay is None or not (lay.senders - {self.receiver}):
            self._reject("unknown_id")
            return None
        if len(payload) != lay.size:
            self._reject("length")
            return None
        values = dict(zip(lay.fields, struct.unpack(lay.fmt, payload), strict=True))
        if field_error(self.receiver, msg_id, values):
            self._reject("field")
            return None
        self.good += 1
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) % 256
            self.dropped += max(0, gap - self._rejected)
        self._last_seq = seq
        self._rejected = 0
        return Frame(msg_id, seq, values, t_rx)


# ---------------------------------------------------------------------------------------
# A host on the emulator's TCP serial endpoint


class HostLink:
    """The host end over TCP: TX seq from 0 per connect, optional 4 Hz HEARTBEAT."""

    def __init__(self, host: str, port: int, connect_timeout_s: float = 10.0) -> None:
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                self.sock = socket.create_connection((host, port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.rx = Receiver(HOST)
        self.frames: list[Frame] = []
        self._pending: deque[Frame] = deque()  # decoded, not yet offered to a ``pump``
        self.seq = 0
        self.t0 = time.monotonic()
        self.heartbeat_period_s: float | None = None
        self._next_hb = 0.0
        self.periodic: list[tuple[float, Callable[[], None]]] = []
        self._next_periodic: list[float] = []
        self.next_request_id = 1

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()

    def send_bytes(self, data: bytes) -> None:
        """Write bytes as they are (for malformed frames)."""
        self.sock.setblocking(True)
        try:
            self.sock.sendall(data)
        finally:
            self.sock.setblocking(False)

    def send(self, msg_id: int, **values: int | float) -> int:
        """Send one message with the next TX seq; returns the seq used."""
        seq = self.seq
        self.send_bytes(encode(msg_id, seq, values))
        self.seq = (self.seq + 1) & 0xFF
        return seq

    def take_seq(self) -> int:
        """Consume one TX seq (for a hand-built frame)."""
        seq = self.seq
        self.seq = (self.seq + 1) & 0xFF
        return seq

    def heartbeats(self, period_s: float | None = 0.25) -> None:
        """Send HEARTBEAT RUNNING every ``period_s`` while pumping (None: stop)."""
        self.heartbeat_period_s = period_s
        self._next_hb = time.monotonic()

    def every(self, period_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` every ``period_s`` while pumping."""
        self.periodic.append((period_s, action))
        self._next_periodic.append(time.monotonic())

    def stop_periodic(self) -> None:
        """Forget every ``every`` action."""
        self.periodic.clear()
        self._next_periodic.clear()

    def _due(self, now: float) -> float:
        nxt = now + 0.05
        if self.heartbeat_period_s is not None:
            if now >= self._next_hb:
                uptime = int((now - self.t0) * 1000) & 0xFFFFFFFF
                self.send(HEARTBEAT, uptime_ms=uptime, state=RUNNING)
                self._next_hb = now + self.heartbeat_period_s
            nxt = min(nxt, self._next_hb)
        for i, (period, action) in enumerate(self.periodic):
            if now >= self._next_periodic[i]:
                action()
                self._next_periodic[i] = now + period
            nxt = min(nxt, self._next_periodic[i])
        return nxt

    def pump(self, duration_s: float, until: Callable[[Frame], bool] | None = None) -> Frame | None:
        """Receive (and send what is due) for ``duration_s``, or until a frame matches."""
        deadline = time.monotonic() + duration_s
        while True:
            while self._pending:
                frame = self._pending.popleft()
                self.frames.append(frame)
                if until is not None and until(frame):
                    return frame
            now = time.monotonic()
            nxt = self._due(now)
            if now >= deadline:
                return None
            ready, _, _ = select.select([self.sock], [], [], max(0.0, min(nxt, deadline) - now))
            if not ready:
                continue
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                continue
            if not data:
                raise ConnectionError("emulator closed the link")
            self._pending.extend(self.rx.feed(data, time.monotonic()))

    def wait(self, pred: Callable[[Frame], bool], timeout_s: float, why: str) -> Frame:
        """The first frame from now on that matches ``pred`` (AssertionError after timeout)."""
        frame = self.pump(timeout_s, pred)
        if frame is None:
            raise AssertionError(f"no frame within {timeout_s} s: {why}")
        return frame

    def status(
        self, timeout_s: float = WAIT_S, pred: Callable[[Frame], bool] | None = None
    ) -> Frame:
        """The next STATUS (matching ``pred``)."""
        return self.wait(
            lambda f: f.msg_id == STATUS and (pred is None or pred(f)), timeout_s, "STATUS"
        )

    def telemetry(
        self, timeout_s: float = WAIT_S, pred: Callable[[Frame], bool] | None = None
    ) -> Frame:
        """The next TELEMETRY (matching ``pred``)."""
        return self.wait(
            lambda f: f.msg_id == TELEMETRY and (pred is None or pred(f)), timeout_s, "TELEMETRY"
        )

    def _rid(self) -> int:
        rid = self.next_request_id
        self.next_request_id = (rid % 0xFFFF) + 1
        return rid

    def command(
        self, code: int, mode: int = 0, a: float = 0.0, b: float = 0.0, timeout_s: float = 1.0
    ) -> Frame:
        """Send one COMMAND and wait for its ACK (matched by request_id)."""
        rid = self._rid()
        self.send(COMMAND, request_id=rid, code=code, mode=mode, a=a, b=b)
        return self.wait(
            lambda f: f.msg_id == ACK and f.fields["request_id"] == rid, timeout_s, f"ACK {rid}"
        )

    def param(self, param_id: int, value: float | None = None, timeout_s: float = 1.0) -> Frame:
        """PARAM_GET (``value`` None) or PARAM_SET, and its PARAM_VALUE."""
        rid = self._rid()
        if value is None:
            self.send(PARAM_GET, request_id=rid, param_id=param_id)
        else:
            self.send(PARAM_SET, request_id=rid, param_id=param_id, value=value)
        return self.wait(
            lambda f: f.msg_id == PARAM_VALUE and f.fields["request_id"] == rid,
            timeout_s,
            f"PARAM_VALUE {rid}",
        )

    def since(self, index: int, msg_ids: Iterable[int]) -> list[Frame]:
        """Frames received after ``self.frames[index]`` with one of ``msg_ids``."""
        ids = set(msg_ids)
        return [f for f in self.frames[index:] if f.msg_id in ids]


# ---------------------------------------------------------------------------------------
# The pinhole model of the Targets section


def pixel_errors(
    u: float,
    v: float,
    width: int,
    height: int,
    full_width_px: int = 2592,
    pixel_pitch_um: float = 1.4,
    focal_length_mm: float = 25.0,
) -> tuple[float, float]:
    """(yaw, pitch) error (rad) of a target at pixel (u, v), as the spec's Targets gives."""
    binning = max(1, full_width_px // width)
    f_px = focal_length_mm * 1000.0 / (pixel_pitch_um * binning)
    x = (u - (width - 1) / 2) / f_px
    y = (v - (height - 1) / 2) / f_px
    return math.atan(-x), math.atan2(y, math.sqrt(1 + x * x))
