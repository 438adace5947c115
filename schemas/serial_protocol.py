"""The serial link between the host (bridge) and the STM32: messages, framing and codec.

Specification: ``docs/serial-protocol.md`` (protocol version 2; this module is its
reference implementation on the host, ``firmware/core`` the one on the MCU).

Frame on the wire::

    COBS( version:u8 | msg_id:u8 | seq:u8 | payload | crc32:u32le ) 0x00

* COBS (Consistent Overhead Byte Stuffing) removes every 0x00 from the frame, so 0x00 is
  the delimiter and a receiver resynchronises on the next one after any damage.
* ``crc32`` is CRC-32/ISO-HDLC (``zlib.crc32``: reflected polynomial 0xEDB88320, init and
  final XOR 0xFFFFFFFF; check value of b"123456789" is 0xCBF43926) over version, msg_id,
  seq and payload. Version 1 used CRC-16, which let 2 of 127k corrupted commands through.
* Payloads are fixed-size, little-endian, packed (no padding); each ``msg_id`` has one size.
* ``seq`` counts frames per direction modulo 256; a receiver counts a gap, less the frames
  it rejected since its last good one, as dropped.

Message dataclasses carry SI units (rad, rad/s, s); the codec scales the telemetry to
16-bit fixed point (rounding half away from zero, saturating at +-32767, -32768 meaning
"no value" = NaN) and back. Enumerated fields decode to plain ``int`` (checked against
their tables), which keeps the decoder free of per-frame enum objects; compare them with
the IntEnum/IntFlag constants below as usual.
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from typing import Any, ClassVar, NamedTuple, TypeAlias

from cobs import cobs

PROTOCOL_VERSION = 2
DELIMITER = b"\x00"
HEADER = struct.Struct("<BBB")
CRC = struct.Struct("<I")
#: Longest raw frame (header + payload + CRC) any message can have (bytes).
MAX_RAW_FRAME = 64
#: Longest COBS-encoded frame the decoder accepts before declaring an overrun (bytes).
MAX_ENCODED_FRAME = MAX_RAW_FRAME + MAX_RAW_FRAME // 254 + 1

#: Gyro count (MPU-9150 at +-250 deg/s full scale: 131 LSB per deg/s), in rad/s.
RATE_LSB = math.radians(1.0 / 131.0)
#: Angle count (rad): 0.1 mrad, so +-pi fits an int16.
ANGLE_LSB = 1e-4
#: Tracking-error count (rad): 10 urad, range +-0.327 rad.
TRACK_ERR_LSB = 1e-5
#: Motor duty count: full scale +-1 over +-32767.
DUTY_LSB = 1.0 / 32767.0
#: The int16 count that means "no value" (decoded as NaN).
NO_VALUE = -32768


class Mode(IntEnum):
    """Firmware mode."""

    IDLE = 0  #: motors off
    MANUAL = 1  #: manual position control of psi and theta
    STABILISE = 2  #: rate loops hold the inertial LOS rate at the rate setpoint
    TRACK = 3  #: tracking loops steer the LOS to the camera target
    SAFE = 4  #: host link lost or an inconsistency: hold the inertial LOS (or motors off)


class Fault(IntFlag):
    """Fault and state flags (bits of ``faults``)."""

    NONE = 0
    WATCHDOG = 1 << 0  #: no valid host frame within the watchdog time
    GYRO_CALIBRATING = 1 << 1  #: gyro bias calibration in progress
    GYRO_SATURATED = 1 << 2  #: a gyro axis is at its +-250 deg/s limit
    MOTOR_SATURATED = 1 << 3  #: a motor command is at its output limit
    TARGET_LOST = 1 << 4  #: in TRACK with no valid target within the target timeout
    ANGLE_LIMIT = 1 << 5  #: a gimbal angle is in its braking zone or at its travel limit
    LOOP_OVERRUN = 1 << 6  #: a control tick overran its period
    SENSOR_ERROR = 1 << 7  #: an I2C/ADC read failed or a reading is impossible
    TARGET_REJECTED = 1 << 8  #: the last target was refused by the safety envelope
    RATE_LIMIT = 1 << 9  #: a rate or duty-slew limit is clipping the command


#: Every defined fault bit; the others are reserved and must be 0.
FAULT_MASK = (1 << 10) - 1


class AckResult(IntEnum):
    """Result code of a command or parameter request."""

    OK = 0
    UNKNOWN_COMMAND = 1
    OUT_OF_RANGE = 2
    NOT_FINITE = 3
    BAD_STATE = 4
    UNKNOWN_PARAM = 5
    READ_ONLY = 6
    BUSY = 7
    STORAGE_ERROR = 8  #: the parameter page could not be written


class CommandCode(IntEnum):
    """Command codes of :class:`Command`."""

    SET_MODE = 1  #: ``mode`` field
    SET_POSITION = 2  #: a = yaw psi (rad), b = pitch theta (rad)
    SET_RATE = 3  #: a = yaw rate (rad/s), b = pitch rate (rad/s)
    CALIBRATE_GYRO = 4  #: re-run the gyro bias calibration
    SAVE_PARAMS = 5  #: write the parameter table to the flash page (IDLE only)


class ParamsSource(IntEnum):
    """Where the parameters in force came from at boot (``Status.params_source``)."""

    DEFAULTS = 0  #: no saved page
    SAVED = 1  #: loaded from the saved page
    SAVED_INVALID = 2  #: a saved page exists but failed its CRC or layout check: defaults


class HostState(IntEnum):
    """``Heartbeat.state`` sent by the host."""

    RUNNING = 0
    STOPPING = 1


class MsgId(IntEnum):
    """Message identifiers."""

    TELEMETRY = 0x01
    STATUS = 0x02
    ACK = 0x03
    PARAM_VALUE = 0x04
    TARGET = 0x10
    COMMAND = 0x11
    PARAM_GET = 0x12
    PARAM_SET = 0x13
    HEARTBEAT = 0x20
    TIMESYNC = 0x21


class Side(IntEnum):
    """Which end of the link a decoder receives for (it accepts that end's messages)."""

    HOST = 0  #: the host: accepts MCU -> host messages
    MCU = 1  #: the MCU (or a test standing in for it): accepts host -> MCU messages


@dataclass(frozen=True, slots=True)
class Telemetry:
    """MCU -> host, every control tick divided by ``telemetry_divider`` (500 Hz default).

    Angles in rad, rates in rad/s (inertial, platform gyro axes x_p y_p z_p; base gyro axes
    x_b y_b z_b), motor commands as PWM duty in [-1, 1], tracking errors in rad (NaN when
    the MCU has no valid target). The position command travels in :class:`Status`.
    """

    MSG_ID: ClassVar[MsgId] = MsgId.TELEMETRY
    mcu_time_us: int  #: low 32 bits of the MCU's microsecond clock
    mode: int  #: :class:`Mode`
    faults: int  #: low 8 bits of :class:`Fault`
    psi: float
    theta: float
    rate_px: float
    rate_py: float
    rate_pz: float
    rate_bx: float
    rate_by: float
    rate_bz: float
    rate_cmd_yaw: float
    rate_cmd_pitch: float
    motor_yaw: float
    motor_pitch: float
    track_err_yaw: float
    track_err_pitch: float


@dataclass(frozen=True, slots=True)
class Status:
    """MCU -> host at 10 Hz: identity, full fault word, link counters, setpoints."""

    MSG_ID: ClassVar[MsgId] = MsgId.STATUS
    mcu_time_us: int
    mode: int  #: :class:`Mode`
    protocol_version: int
    firmware_version: int  #: major << 8 | minor
    faults: int  #: :class:`Fault`
    loop_rate_hz: int
    loop_overruns: int
    rx_good: int  #: host frames that passed every check
    rx_bad: int  #: host frames rejected, any cause
    watchdog_ms: int
    pos_cmd_yaw: float  #: position command in force (rad)
    pos_cmd_pitch: float  #: (rad)
    params_source: int  #: :class:`ParamsSource`
    targets_rejected: int  #: targets refused by the safety envelope (count)


@dataclass(frozen=True, slots=True)
class Ack:
    """MCU -> host: the answer to a :class:`Command` with the same ``request_id``."""

    MSG_ID: ClassVar[MsgId] = MsgId.ACK
    request_id: int
    code: int  #: the command's code, echoed (any u8)
    result: int  #: :class:`AckResult`


@dataclass(frozen=True, slots=True)
class ParamValue:
    """MCU -> host: the answer to :class:`ParamGet` or :class:`ParamSet` (value after the set)."""

    MSG_ID: ClassVar[MsgId] = MsgId.PARAM_VALUE
    request_id: int
    param_id: int
    result: int  #: :class:`AckResult`
    value: float
    minimum: float
    maximum: float


@dataclass(frozen=True, slots=True)
class Target:
    """Host -> MCU at the camera rate: the newest target observation.

    ``u``, ``v`` in px (centre of the top-left pixel is (0, 0)); ``age_us`` is the time from
    the frame's capture to this frame's transmission, measured by the host (us).
    """

    MSG_ID: ClassVar[MsgId] = MsgId.TARGET
    seq: int
    u: float
    v: float
    width: int
    height: int
    found: bool
    age_us: int


@dataclass(frozen=True, slots=True)
class Command:
    """Host -> MCU: a mode change or setpoint; answered by an :class:`Ack`.

    ``code`` and ``mode`` are plain bytes on the wire: the MCU, not the codec, judges them
    (an unknown code is answered UNKNOWN_COMMAND, an unknown mode OUT_OF_RANGE).
    """

    MSG_ID: ClassVar[MsgId] = MsgId.COMMAND
    request_id: int
    code: int  #: :class:`CommandCode`
    mode: int  #: :class:`Mode` (SET_MODE only; ignored otherwise)
    a: float
    b: float


@dataclass(frozen=True, slots=True)
class ParamGet:
    """Host -> MCU: read one parameter; answered by :class:`ParamValue`."""

    MSG_ID: ClassVar[MsgId] = MsgId.PARAM_GET
    request_id: int
    param_id: int


@dataclass(frozen=True, slots=True)
class ParamSet:
    """Host -> MCU: write one parameter (bounds checked by the MCU); answered by ParamValue."""

    MSG_ID: ClassVar[MsgId] = MsgId.PARAM_SET
    request_id: int
    param_id: int
    value: float


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Both ways at 4 Hz (host). ``state``: host :class:`HostState`; MCU its :class:`Mode`.

    ``uptime_ms``: the sender's milliseconds since its own start (wraps after 49.7 days).
    """

    MSG_ID: ClassVar[MsgId] = MsgId.HEARTBEAT
    uptime_ms: int
    state: int


@dataclass(frozen=True, slots=True)
class TimeSync:
    """Both ways, like MAVLink TIMESYNC (ns).

    Request (host only): ``tc1 = 0``, ``ts1`` = host clock. Response: ``tc1`` = the MCU's
    64-bit clock since boot (never wraps), ``ts1`` echoed, so the host gets the round-trip
    time and the clock offset.
    """

    MSG_ID: ClassVar[MsgId] = MsgId.TIMESYNC
    tc1: int
    ts1: int


Message: TypeAlias = (
    Telemetry
    | Status
    | Ack
    | ParamValue
    | Target
    | Command
    | ParamGet
    | ParamSet
    | Heartbeat
    | TimeSync
)
MCU_TO_HOST: tuple[type[Message], ...] = (Telemetry, Status, Ack, ParamValue, Heartbeat, TimeSync)
HOST_TO_MCU: tuple[type[Message], ...] = (Target, Command, ParamGet, ParamSet, Heartbeat, TimeSync)


def _f32(x: float) -> float:
    """``x`` rounded to the nearest binary32 (as the MCU holds it)."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def _round_half_away(x: float) -> int:
    return math.floor(x + 0.5) if x >= 0.0 else -math.floor(-x + 0.5)


@dataclass(frozen=True)
class _Field:
    """How one dataclass field goes on the wire.

    ``code``: struct code; ``scale``: SI per count for int16 fixed point (else None);
    ``check``: for an integer field, a predicate a decoded value must satisfy (enums).
    """

    code: str
    scale: float | None = None
    check: Callable[[int], bool] | None = None
    inv_scale_f32: float = 0.0


def _fixed(scale: float) -> _Field:
    return _Field("h", scale, None, _f32(1.0 / scale))


def _in(table: type[IntEnum]) -> Callable[[int], bool]:
    values = frozenset(int(v) for v in table)
    return values.__contains__


_ANGLE, _RATE, _TERR, _DUTY = (
    _fixed(ANGLE_LSB),
    _fixed(RATE_LSB),
    _fixed(TRACK_ERR_LSB),
    _fixed(DUTY_LSB),
)
_F32 = _Field("f")
_U8, _U16, _U32 = _Field("B"), _Field("H"), _Field("I")
_MODE = _Field("B", None, _in(Mode))
_RESULT = _Field("B", None, _in(AckResult))


def _faults_ok(x: int) -> bool:
    return not x & ~FAULT_MASK


_LAYOUTS: dict[type[Message], tuple[_Field, ...]] = {
    Telemetry: (_U32, _MODE, _U8, *(_ANGLE,) * 2, *(_RATE,) * 8, *(_DUTY,) * 2, *(_TERR,) * 2),
    Status: (
        _U32,
        _MODE,
        _U8,
        _U16,
        _Field("I", None, _faults_ok),
        _U16,
        _U32,
        _U32,
        _U32,
        _U16,
        _ANGLE,
        _ANGLE,
        _Field("B", None, _in(ParamsSource)),
        _U32,
    ),
    Ack: (_U16, _U8, _RESULT),
    ParamValue: (_U16, _U16, _RESULT, _F32, _F32, _F32),
    Target: (_U16, _F32, _F32, _U16, _U16, _Field("B", None, lambda x: x <= 1), _U32),
    Command: (_U16, _U8, _U8, _F32, _F32),
    ParamGet: (_U16, _U16),
    ParamSet: (_U16, _U16, _F32),
    Heartbeat: (_U32, _U8),  # state is checked by direction, see _heartbeat_ok
    TimeSync: (_Field("q"), _Field("q")),
}

_INT_LIMITS = {
    "B": (0, 0xFF),
    "H": (0, 0xFFFF),
    "I": (0, 0xFFFFFFFF),
    "q": (-(2**63), 2**63 - 1),
}


@dataclass(frozen=True)
class _Codec:
    msg_type: type[Message]
    layout: tuple[_Field, ...]
    packer: struct.Struct
    names: tuple[str, ...]
    #: indices of fixed-point fields and their scales, of checked fields and checks
    fixed: tuple[tuple[int, float], ...]
    checked: tuple[tuple[int, Callable[[int], bool]], ...]
    bools: tuple[int, ...]


_CODECS: dict[type[Message], _Codec] = {}
_BY_ID: dict[int, _Codec] = {}
for _cls, _layout in _LAYOUTS.items():
    _names = tuple(f.name for f in fields(_cls))
    assert len(_names) == len(_layout), _cls
    _codec = _Codec(
        _cls,
        _layout,
        struct.Struct("<" + "".join(f.code for f in _layout)),
        _names,
        tuple((i, f.scale) for i, f in enumerate(_layout) if f.scale is not None),
        tuple((i, f.check) for i, f in enumerate(_layout) if f.check is not None),
        tuple(i for i, n in enumerate(_names) if n == "found"),
    )
    _CODECS[_cls] = _codec
    _BY_ID[int(_cls.MSG_ID)] = _codec

_ACCEPTS: dict[Side, frozenset[int]] = {
    Side.HOST: frozenset(int(c.MSG_ID) for c in MCU_TO_HOST),
    Side.MCU: frozenset(int(c.MSG_ID) for c in HOST_TO_MCU),
}
_HEARTBEAT_STATES: dict[Side, Callable[[int], bool]] = {
    Side.HOST: _in(Mode),  # the host receives the MCU's mode
    Side.MCU: _in(HostState),
}


#: TELEMETRY payload as plain integers (the fast path): mcu_time_us, mode, faults, then the
#: 14 int16 counts in the order of :class:`Telemetry`'s fields (psi ... track_err_pitch).
TELEMETRY_COUNTS = struct.Struct("<IBB14h")
#: SI value per count of those 14 int16 fields, in order (rad, rad/s, duty, rad).
TELEMETRY_SCALES: tuple[float, ...] = tuple(
    f.scale for f in _LAYOUTS[Telemetry][3:] if f.scale is not None
)
assert TELEMETRY_COUNTS.size == _CODECS[Telemetry].packer.size and len(TELEMETRY_SCALES) == 14


class TelemetryCounts(NamedTuple):
    """A decoded, checked TELEMETRY frame as plain integers (:meth:`FrameDecoder.feed_fast`).

    ``counts``: see :data:`TELEMETRY_COUNTS` (``mode`` already checked against
    :class:`Mode`; -32768 is "no value"); ``rejected_before`` as in :class:`Frame`.
    """

    seq: int
    counts: tuple[int, ...]
    rejected_before: int = 0


def telemetry_from_counts(counts: tuple[int, ...]) -> Telemetry:
    """The :class:`Telemetry` of a fast-path frame (the same values :func:`decode_payload`
    gives: count x scale, -32768 as NaN)."""
    scaled = [
        math.nan if c == NO_VALUE else c * scale
        for c, scale in zip(counts[3:], TELEMETRY_SCALES, strict=True)
    ]
    return Telemetry(counts[0], counts[1], counts[2], *scaled)


def payload_size(msg_type: type[Message]) -> int:
    """Payload bytes of a message type."""
    return _CODECS[msg_type].packer.size


def frame_size(msg_type: type[Message]) -> int:
    """Bytes on the wire for one frame of this type, COBS overhead and delimiter included."""
    raw = HEADER.size + payload_size(msg_type) + CRC.size
    return raw + raw // 254 + 1 + len(DELIMITER)


def to_fixed(value: float, inv_scale_f32: float) -> int:
    """The int16 count of ``value`` exactly as the MCU computes it.

    binary32 value times the binary32 inverse scale (one binary32 product), rounded half
    away from zero, saturated at +-32767; a non-finite value gives :data:`NO_VALUE`.
    """
    if not math.isfinite(value):
        return NO_VALUE
    number = _f32(_f32(value) * inv_scale_f32)
    if not math.isfinite(number):
        return 32767 if number > 0 else -32767
    count = _round_half_away(number)
    return -32767 if count < -32767 else 32767 if count > 32767 else count


def _to_wire(value: Any, spec: _Field) -> int | float:
    if spec.scale is not None:
        return to_fixed(float(value), spec.inv_scale_f32)
    if spec.code == "f":
        return float(value)
    count = int(value)
    lo, hi = _INT_LIMITS[spec.code]
    if not lo <= count <= hi:
        raise ValueError(f"value {value!r} out of range for a {spec.code!r} field")
    return count


def encode_payload(msg: Message) -> bytes:
    """Pack a message's payload (no header, no CRC)."""
    codec = _CODECS[type(msg)]
    values = [_to_wire(getattr(msg, n), f) for n, f in zip(codec.names, codec.layout, strict=True)]
    return codec.packer.pack(*values)


def decode_payload(msg_id: int, payload: bytes) -> Message:
    """Unpack a payload of message ``msg_id``; raises ValueError/KeyError/struct.error if bad.

    The heartbeat's direction-dependent state check is the decoder's (:class:`FrameDecoder`).
    """
    codec = _BY_ID[msg_id]
    values: list[Any] = list(codec.packer.unpack(payload))
    for i, check in codec.checked:
        if not check(values[i]):
            raise ValueError(f"{codec.names[i]}={values[i]} is not a valid value")
    for i, scale in codec.fixed:
        count = values[i]
        values[i] = math.nan if count == NO_VALUE else count * scale
    for i in codec.bools:
        values[i] = bool(values[i])
    return codec.msg_type(*values)


def crc32(data: bytes) -> int:
    """CRC-32/ISO-HDLC, the zlib one (check value of b"123456789" is 0xCBF43926)."""
    return zlib.crc32(data)


def encode_frame(msg: Message, seq: int) -> bytes:
    """One complete wire frame: COBS-encoded header, payload and CRC, then the 0x00 delimiter."""
    body = HEADER.pack(PROTOCOL_VERSION, int(msg.MSG_ID), seq & 0xFF) + encode_payload(msg)
    encoded: bytes = cobs.encode(body + CRC.pack(zlib.crc32(body)))
    return encoded + DELIMITER


class FrameEncoder:
    """Encodes messages with a per-direction sequence number."""

    def __init__(self) -> None:
        self.seq = 0

    def encode(self, msg: Message) -> bytes:
        """The next frame for ``msg``; advances the sequence number."""
        frame = encode_frame(msg, self.seq)
        self.seq = (self.seq + 1) & 0xFF
        return frame


@dataclass(frozen=True, slots=True)
class Frame:
    """A decoded, CRC-checked frame.

    ``rejected_before``: frames the decoder rejected between the previous good frame and
    this one (pass it to :meth:`SequenceTracker.update`, so they are not also dropped).
    """

    seq: int
    message: Message
    rejected_before: int = 0


class DecodeError(IntEnum):
    """Why a frame was rejected (index into :attr:`FrameDecoder.errors`)."""

    COBS = 0  #: invalid COBS stuffing
    SHORT = 1  #: shorter than header + CRC
    CRC = 2  #: CRC mismatch
    VERSION = 3  #: unsupported protocol version
    UNKNOWN_ID = 4  #: message id not in this version, or not for this end of the link
    LENGTH = 5  #: payload size does not match the message id
    FIELD = 6  #: a field holds an invalid value (e.g. an unknown mode)
    OVERRUN = 7  #: no delimiter within :data:`MAX_ENCODED_FRAME` bytes


class FrameDecoder:
    """Incremental decoder for one end of the link: feed bytes, get frames. Never raises.

    ``side`` says which end receives (default: the host, accepting MCU -> host messages).
    Every rejected frame is counted in :attr:`errors` by cause, and in
    :attr:`rejected_since_good`; decoding resumes at the next 0x00 delimiter, so one damaged
    frame costs at most itself and the frame it ran into.
    """

    def __init__(self, side: Side = Side.HOST) -> None:
        self._buffer = bytearray()
        self._discarding = False
        self._accepts = _ACCEPTS[side]
        self._state_ok = _HEARTBEAT_STATES[side]
        self.frames_good = 0
        self.bytes_in = 0
        self.errors = [0] * len(DecodeError)
        #: frames rejected since the last good frame (for :class:`SequenceTracker`)
        self.rejected_since_good = 0
        #: rejected frames, all causes (the running sum of :attr:`errors`)
        self.rejected_total = 0

    @property
    def frames_bad(self) -> int:
        """Rejected frames, all causes."""
        return sum(self.errors)

    def feed(self, data: bytes) -> list[Frame]:
        """Consume ``data``; return the complete, valid frames it finished, in order."""
        return self._feed(data, False)  # type: ignore[return-value]

    def feed_fast(self, data: bytes) -> list[Frame | TelemetryCounts]:
        """Like :meth:`feed`, with the same checks and counting, but a TELEMETRY frame comes
        as a :class:`TelemetryCounts` (plain integers: no message object is built)."""
        return self._feed(data, True)

    def _feed(self, data: bytes, fast: bool) -> list[Frame | TelemetryCounts]:
        if fast and not self._buffer and not self._discarding:
            return self._feed_whole(data)
        self.bytes_in += len(data)
        out: list[Frame | TelemetryCounts] = []
        start = 0
        while True:
            end = data.find(0, start)
            if end < 0:
                self._append(data[start:])
                return out
            self._append(data[start:end])
            if self._discarding:
                self._discarding = False
            elif self._buffer:
                frame = self._decode(bytes(self._buffer), fast)
                if frame is not None:
                    out.append(frame)
            self._buffer.clear()
            start = end + 1

    def _feed_whole(self, data: bytes) -> list[Frame | TelemetryCounts]:
        """:meth:`_feed` when no partial frame is pending (the usual case): split at the
        delimiters at once. The same checks in the same order, so the same counts."""
        self.bytes_in += len(data)
        parts = data.split(b"\x00")
        rest = parts.pop()
        out: list[Frame | TelemetryCounts] = []
        decode = self._decode
        tel_ok = _TELEMETRY_ID in self._accepts
        for part in parts:
            if not part:
                continue  # idle fill
            if len(part) == _TELEMETRY_ENCODED and tel_ok:
                # a TELEMETRY-sized frame: the checks of _decode, inline, in its order
                try:
                    raw = _cobs_decode(part)
                except cobs.DecodeError:
                    raw = b""
                if (
                    len(raw) == _TELEMETRY_RAW
                    and raw[1] == _TELEMETRY_ID
                    and raw[0] == PROTOCOL_VERSION
                    and zlib.crc32(raw[:-4]) == int.from_bytes(raw[-4:], "little")
                ):
                    counts = TELEMETRY_COUNTS.unpack_from(raw, 3)
                    if counts[1] <= _MODE_MAX:
                        self.frames_good += 1
                        rejected, self.rejected_since_good = self.rejected_since_good, 0
                        out.append(TelemetryCounts(raw[2], counts, rejected))
                        continue
            if len(part) > MAX_ENCODED_FRAME:
                self._reject(DecodeError.OVERRUN)
                continue
            frame = decode(part, True)  # anything else, or a bad one: counted by cause
            if frame is not None:
                out.append(frame)
        if rest:
            self._append(rest)
        return out

    def _append(self, chunk: bytes) -> None:
        if self._discarding or not chunk:
            return
        self._buffer += chunk
        if len(self._buffer) > MAX_ENCODED_FRAME:
            self._reject(DecodeError.OVERRUN)
            self._buffer.clear()
            self._discarding = True

    def _reject(self, cause: DecodeError) -> None:
        self.errors[cause] += 1
        self.rejected_since_good += 1
        self.rejected_total += 1

    def _decode(self, encoded: bytes, fast: bool = False) -> Frame | TelemetryCounts | None:
        try:
            raw = cobs.decode(encoded)
        except cobs.DecodeError:
            self._reject(DecodeError.COBS)
            return None
        if len(raw) < HEADER.size + CRC.size:
            self._reject(DecodeError.SHORT)
            return None
        body, (crc,) = raw[: -CRC.size], CRC.unpack(raw[-CRC.size :])
        if zlib.crc32(body) != crc:
            self._reject(DecodeError.CRC)
            return None
        version, msg_id, seq = HEADER.unpack_from(body)
        if version != PROTOCOL_VERSION:
            self._reject(DecodeError.VERSION)
            return None
        codec = _BY_ID.get(msg_id)
        if codec is None or msg_id not in self._accepts:
            self._reject(DecodeError.UNKNOWN_ID)
            return None
        payload = body[HEADER.size :]
        if len(payload) != codec.packer.size:
            self._reject(DecodeError.LENGTH)
            return None
        if fast and msg_id == _TELEMETRY_ID:
            counts = TELEMETRY_COUNTS.unpack(payload)
            if counts[1] > _MODE_MAX:
                self._reject(DecodeError.FIELD)
                return None
            self.frames_good += 1
            rejected, self.rejected_since_good = self.rejected_since_good, 0
            return TelemetryCounts(seq, counts, rejected)
        try:
            message = decode_payload(msg_id, payload)
        except ValueError:
            self._reject(DecodeError.FIELD)
            return None
        if isinstance(message, Heartbeat) and not self._state_ok(message.state):
            self._reject(DecodeError.FIELD)
            return None
        self.frames_good += 1
        rejected, self.rejected_since_good = self.rejected_since_good, 0
        return Frame(seq, message, rejected)


_TELEMETRY_ID = int(MsgId.TELEMETRY)
_MODE_MAX = max(Mode)
assert set(Mode) == set(range(_MODE_MAX + 1))  # the fast path checks mode <= _MODE_MAX
#: raw and COBS-encoded sizes of a TELEMETRY frame (bytes)
_TELEMETRY_RAW = HEADER.size + TELEMETRY_COUNTS.size + CRC.size
_TELEMETRY_ENCODED = _TELEMETRY_RAW + 1
_cobs_decode = cobs.decode


class SequenceTracker:
    """Counts frames lost between received sequence numbers (mod 256).

    A gap covers the frames that were rejected as well as the lost ones; pass the number
    rejected since the previous good frame so that a bad frame is not also counted dropped.
    """

    def __init__(self) -> None:
        self._last: int | None = None
        self.dropped = 0

    def update(self, seq: int, rejected: int = 0) -> int:
        """Record ``seq``; return how many frames were lost (not rejected) just before it."""
        gap = 0 if self._last is None else (seq - self._last - 1) & 0xFF
        missed = max(0, gap - rejected)
        self._last = seq
        self.dropped += missed
        return missed

    def reset(self) -> None:
        """Forget the last sequence number (after a reconnect)."""
        self._last = None


def link_utilisation(msg_type: type[Message], rate_hz: float, baud: int = 921600) -> float:
    """Fraction of an 8N1 link (10 bits per byte) used by ``rate_hz`` frames of one type."""
    return frame_size(msg_type) * 10 * rate_hz / baud
