"""The serial link between the host (bridge) and the STM32: messages, framing and codec.

Specification: ``docs/serial-protocol.md`` (this module is its reference implementation).

Frame on the wire::

    COBS( version:u8 | msg_id:u8 | seq:u8 | payload | crc16:u16le ) 0x00

* COBS (Consistent Overhead Byte Stuffing) removes every 0x00 from the frame, so 0x00 is
  the delimiter and a receiver resynchronises on the next one after any damage.
* ``crc16`` is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0)
  over version, msg_id, seq and payload.
* Payloads are fixed-size, little-endian, packed (no padding); each ``msg_id`` has one size.
* ``seq`` counts frames per direction modulo 256; the receiver counts gaps as drops.

Message dataclasses carry SI units (rad, rad/s, s); the codec scales the telemetry to
16-bit fixed point (saturating at the limits of each field) and back.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import IntEnum, IntFlag
from typing import Any, ClassVar, TypeAlias

from cobs import cobs

PROTOCOL_VERSION = 1
DELIMITER = b"\x00"
HEADER = struct.Struct("<BBB")
CRC = struct.Struct("<H")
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


class Mode(IntEnum):
    """Firmware mode."""

    IDLE = 0  #: motors off
    MANUAL = 1  #: manual position control of psi and theta
    STABILISE = 2  #: rate loops hold the inertial LOS rate at the rate setpoint
    TRACK = 3  #: tracking loops steer the LOS to the camera target
    SAFE = 4  #: host link lost: hold the inertial LOS on the gyros until the host returns


class Fault(IntFlag):
    """Fault and state flags (bits of ``faults``)."""

    NONE = 0
    WATCHDOG = 1 << 0  #: no valid host frame within the watchdog time
    GYRO_CALIBRATING = 1 << 1  #: start-up gyro bias calibration in progress
    GYRO_SATURATED = 1 << 2  #: a gyro axis is at its +-250 deg/s limit
    MOTOR_SATURATED = 1 << 3  #: a motor command is at its output limit
    TARGET_LOST = 1 << 4  #: in TRACK with no valid target within the target timeout
    ANGLE_LIMIT = 1 << 5  #: a gimbal angle is at its travel limit
    LOOP_OVERRUN = 1 << 6  #: a control tick overran its period
    SENSOR_ERROR = 1 << 7  #: an I2C/ADC read failed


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


class CommandCode(IntEnum):
    """Command codes of :class:`Command`."""

    SET_MODE = 1  #: ``mode`` field
    SET_POSITION = 2  #: a = yaw psi (rad), b = pitch theta (rad)
    SET_RATE = 3  #: a = yaw rate (rad/s), b = pitch rate (rad/s)
    CALIBRATE_GYRO = 4  #: re-run the gyro bias calibration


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


@dataclass(frozen=True, slots=True)
class Telemetry:
    """MCU -> host, every control tick divided by ``telemetry_divider`` (500 Hz default).

    Angles in rad, rates in rad/s (inertial, platform gyro axes x_p y_p z_p; base gyro axes
    x_b y_b z_b), motor commands as PWM duty in [-1, 1], tracking errors in rad.
    """

    MSG_ID: ClassVar[MsgId] = MsgId.TELEMETRY
    mcu_time_us: int
    mode: Mode
    faults: Fault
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
    pos_cmd_yaw: float
    pos_cmd_pitch: float
    motor_yaw: float
    motor_pitch: float
    track_err_yaw: float
    track_err_pitch: float


@dataclass(frozen=True, slots=True)
class Status:
    """MCU -> host at 10 Hz: firmware identity, full fault word and link counters."""

    MSG_ID: ClassVar[MsgId] = MsgId.STATUS
    mcu_time_us: int
    mode: Mode
    protocol_version: int
    firmware_version: int  #: major << 8 | minor
    faults: Fault
    loop_rate_hz: int
    loop_overruns: int
    rx_good: int
    rx_bad: int
    watchdog_ms: int


@dataclass(frozen=True, slots=True)
class Ack:
    """MCU -> host: the answer to a :class:`Command` with the same ``request_id``."""

    MSG_ID: ClassVar[MsgId] = MsgId.ACK
    request_id: int
    code: CommandCode
    result: AckResult


@dataclass(frozen=True, slots=True)
class ParamValue:
    """MCU -> host: the answer to :class:`ParamGet` or :class:`ParamSet` (value after the set)."""

    MSG_ID: ClassVar[MsgId] = MsgId.PARAM_VALUE
    request_id: int
    param_id: int
    result: AckResult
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
    """Host -> MCU: a mode change or setpoint; answered by an :class:`Ack`."""

    MSG_ID: ClassVar[MsgId] = MsgId.COMMAND
    request_id: int
    code: CommandCode
    mode: Mode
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
    """Both ways at 2 Hz or more. ``state``: host 0 = running; MCU = its :class:`Mode`."""

    MSG_ID: ClassVar[MsgId] = MsgId.HEARTBEAT
    uptime_ms: int
    state: int


@dataclass(frozen=True, slots=True)
class TimeSync:
    """Both ways, like MAVLink TIMESYNC (ns).

    Request: ``tc1 = 0``, ``ts1`` = sender's clock. Response: ``tc1`` = responder's clock,
    ``ts1`` echoed, so the requester gets the round-trip time and the clock offset.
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


@dataclass(frozen=True)
class _Field:
    """How one dataclass field goes on the wire: struct code, scale (SI per count), type."""

    code: str
    scale: float | None = None
    kind: Callable[[Any], Any] = int


def _fixed(code: str, scale: float) -> _Field:
    return _Field(code, scale, float)


_ANGLE, _RATE, _TERR, _DUTY = (
    _fixed("h", ANGLE_LSB),
    _fixed("h", RATE_LSB),
    _fixed("h", TRACK_ERR_LSB),
    _fixed("h", DUTY_LSB),
)
_F32 = _Field("f", None, float)

_LAYOUTS: dict[type[Message], tuple[_Field, ...]] = {
    Telemetry: (
        _Field("I"),
        _Field("B", None, Mode),
        _Field("B", None, Fault),
        _ANGLE,
        _ANGLE,
        _RATE,
        _RATE,
        _RATE,
        _RATE,
        _RATE,
        _RATE,
        _RATE,
        _RATE,
        _ANGLE,
        _ANGLE,
        _DUTY,
        _DUTY,
        _TERR,
        _TERR,
    ),
    Status: (
        _Field("I"),
        _Field("B", None, Mode),
        _Field("B"),
        _Field("H"),
        _Field("I", None, Fault),
        _Field("H"),
        _Field("I"),
        _Field("I"),
        _Field("I"),
        _Field("H"),
    ),
    Ack: (_Field("H"), _Field("B", None, CommandCode), _Field("B", None, AckResult)),
    ParamValue: (_Field("H"), _Field("H"), _Field("B", None, AckResult), _F32, _F32, _F32),
    Target: (
        _Field("H"),
        _F32,
        _F32,
        _Field("H"),
        _Field("H"),
        _Field("B", None, bool),
        _Field("I"),
    ),
    Command: (_Field("H"), _Field("B", None, CommandCode), _Field("B", None, Mode), _F32, _F32),
    ParamGet: (_Field("H"), _Field("H")),
    ParamSet: (_Field("H"), _Field("H"), _F32),
    Heartbeat: (_Field("I"), _Field("B")),
    TimeSync: (_Field("q"), _Field("q")),
}

_INT_LIMITS = {
    "B": (0, 0xFF),
    "H": (0, 0xFFFF),
    "I": (0, 0xFFFFFFFF),
    "h": (-32767, 32767),
    "q": (-(2**63), 2**63 - 1),
}


@dataclass(frozen=True)
class _Codec:
    msg_type: type[Message]
    layout: tuple[_Field, ...]
    packer: struct.Struct
    names: tuple[str, ...]


_CODECS: dict[type[Message], _Codec] = {}
_BY_ID: dict[int, _Codec] = {}
for _cls, _layout in _LAYOUTS.items():
    _names = tuple(f.name for f in fields(_cls))
    assert len(_names) == len(_layout), _cls
    _codec = _Codec(_cls, _layout, struct.Struct("<" + "".join(f.code for f in _layout)), _names)
    _CODECS[_cls] = _codec
    _BY_ID[int(_cls.MSG_ID)] = _codec


def payload_size(msg_type: type[Message]) -> int:
    """Payload bytes of a message type."""
    return _CODECS[msg_type].packer.size


def frame_size(msg_type: type[Message]) -> int:
    """Bytes on the wire for one frame of this type, COBS overhead and delimiter included."""
    raw = HEADER.size + payload_size(msg_type) + CRC.size
    return raw + raw // 254 + 1 + len(DELIMITER)


def _to_wire(value: Any, spec: _Field) -> int | float:
    scale = spec.scale
    if scale is not None:  # int16 fixed point: round, saturate at +-32767
        number = value / scale
        if not math.isfinite(number):
            raise ValueError(f"cannot encode non-finite value {value!r}")
        count = round(number)
        return -32767 if count < -32767 else 32767 if count > 32767 else count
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
    """Unpack a payload of message ``msg_id``; raises ValueError/KeyError/struct.error if bad."""
    codec = _BY_ID[msg_id]
    raw = codec.packer.unpack(payload)
    values = []
    for value, spec in zip(raw, codec.layout, strict=True):
        if spec.scale is not None:
            values.append(value * spec.scale)
        elif spec.kind is bool:
            if value > 1:
                raise ValueError("boolean field is not 0 or 1")
            values.append(bool(value))
        else:
            values.append(spec.kind(value))
    return codec.msg_type(*values)


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (check value of b"123456789" is 0x29B1)."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(msg: Message, seq: int) -> bytes:
    """One complete wire frame: COBS-encoded header, payload and CRC, then the 0x00 delimiter."""
    body = HEADER.pack(PROTOCOL_VERSION, int(msg.MSG_ID), seq & 0xFF) + encode_payload(msg)
    encoded: bytes = cobs.encode(body + CRC.pack(crc16(body)))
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
    """A decoded, CRC-checked frame."""

    seq: int
    message: Message


class DecodeError(IntEnum):
    """Why a frame was rejected (index into :attr:`FrameDecoder.errors`)."""

    COBS = 0  #: invalid COBS stuffing
    SHORT = 1  #: shorter than header + CRC
    CRC = 2  #: CRC mismatch
    VERSION = 3  #: unsupported protocol version
    UNKNOWN_ID = 4  #: message id not in this protocol version
    LENGTH = 5  #: payload size does not match the message id
    FIELD = 6  #: a field holds an invalid value (e.g. an unknown mode)
    OVERRUN = 7  #: no delimiter within :data:`MAX_ENCODED_FRAME` bytes


class FrameDecoder:
    """Incremental decoder: feed bytes, get frames. Never raises on bad input.

    Every rejected frame is counted in :attr:`errors` by cause; decoding resumes at the next
    0x00 delimiter, so one damaged frame costs at most itself and the frame it ran into.
    """

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._discarding = False
        self.frames_good = 0
        self.bytes_in = 0
        self.errors = [0] * len(DecodeError)

    @property
    def frames_bad(self) -> int:
        """Rejected frames, all causes."""
        return sum(self.errors)

    def feed(self, data: bytes) -> list[Frame]:
        """Consume ``data``; return the complete, valid frames it finished, in order."""
        self.bytes_in += len(data)
        out: list[Frame] = []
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
                frame = self._decode(bytes(self._buffer))
                if frame is not None:
                    out.append(frame)
            self._buffer.clear()
            start = end + 1

    def _append(self, chunk: bytes) -> None:
        if self._discarding or not chunk:
            return
        self._buffer += chunk
        if len(self._buffer) > MAX_ENCODED_FRAME:
            self.errors[DecodeError.OVERRUN] += 1
            self._buffer.clear()
            self._discarding = True

    def _reject(self, cause: DecodeError) -> None:
        self.errors[cause] += 1

    def _decode(self, encoded: bytes) -> Frame | None:
        try:
            raw = cobs.decode(encoded)
        except cobs.DecodeError:
            self._reject(DecodeError.COBS)
            return None
        if len(raw) < HEADER.size + CRC.size:
            self._reject(DecodeError.SHORT)
            return None
        body, (crc,) = raw[: -CRC.size], CRC.unpack(raw[-CRC.size :])
        if crc16(body) != crc:
            self._reject(DecodeError.CRC)
            return None
        version, msg_id, seq = HEADER.unpack_from(body)
        if version != PROTOCOL_VERSION:
            self._reject(DecodeError.VERSION)
            return None
        codec = _BY_ID.get(msg_id)
        if codec is None:
            self._reject(DecodeError.UNKNOWN_ID)
            return None
        payload = body[HEADER.size :]
        if len(payload) != codec.packer.size:
            self._reject(DecodeError.LENGTH)
            return None
        try:
            message = decode_payload(msg_id, payload)
        except ValueError:
            self._reject(DecodeError.FIELD)
            return None
        self.frames_good += 1
        return Frame(seq, message)


class SequenceTracker:
    """Counts frames lost between received sequence numbers (mod 256)."""

    def __init__(self) -> None:
        self._last: int | None = None
        self.dropped = 0

    def update(self, seq: int) -> int:
        """Record ``seq``; return how many frames were missed just before it."""
        missed = 0 if self._last is None else (seq - self._last - 1) & 0xFF
        self._last = seq
        self.dropped += missed
        return missed

    def reset(self) -> None:
        """Forget the last sequence number (after a reconnect)."""
        self._last = None


def link_utilisation(msg_type: type[Message], rate_hz: float, baud: int = 921600) -> float:
    """Fraction of an 8N1 link (10 bits per byte) used by ``rate_hz`` frames of one type."""
    return frame_size(msg_type) * 10 * rate_hz / baud
