"""Bus messages: the one definition of every message on the skyhold Zenoh bus.

Each message is a msgspec Struct with a ``schema_version`` and a ``stamp_ns`` time stamp
(ns since the Unix epoch, the time the message describes, not when it was sent), and a
``seq`` counter where it streams. Every numeric field states its unit. The JSON Schema
files in ``schemas/json/`` are generated from these types (``python -m
skyhold.schemas.generate``) and a test keeps them identical. On the bus a message is JSON
and the Zenoh encoding is ``application/json;<schema name>``.

The exception is :class:`CompressedImage`, which follows Foxglove's ``foxglove.CompressedImage``
schema exactly so Foxglove shows the camera preview.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta, Struct

SCHEMA_VERSION = 1
NAMESPACE = "skyhold"


Version = Annotated[int, Meta(description="Schema version of this message type (count)", ge=1)]
StampNs = Annotated[
    int, Meta(description="Time the message describes, since the Unix epoch (ns)", ge=0)
]
Seq = Annotated[int, Meta(description="Per-publisher message counter (count), starts at 0", ge=0)]
Vec3 = Annotated[
    tuple[float, float, float], Meta(description="x, y, z components (unit given per field)")
]

ModeName = Literal["idle", "manual", "stabilise", "track", "safe"]
ObservationReason = Literal[
    "ok",
    "no_candidate",
    "saturated",
    "too_faint",
    "too_small",
    "touching_edge",
    "size_jump",
    "camera_error",
    "unreadable",
]
AckReason = Literal[
    "ok",
    "unknown_command",
    "out_of_range",
    "not_finite",
    "bad_state",
    "unknown_param",
    "read_only",
    "busy",
    "storage_error",
    "invalid",
    "timeout",
    "link_down",
]
#: reason -> reason_code. 0-8 are the MCU's own AckResult codes; 100+ are the bridge's.
ACK_REASON_CODES: dict[str, int] = {
    "ok": 0,
    "unknown_command": 1,
    "out_of_range": 2,
    "not_finite": 3,
    "bad_state": 4,
    "unknown_param": 5,
    "read_only": 6,
    "busy": 7,
    "storage_error": 8,
    "invalid": 100,
    "timeout": 101,
    "link_down": 102,
}


class BusMessage(Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """Base of all skyhold bus messages."""

    schema_version: Version = SCHEMA_VERSION
    stamp_ns: StampNs


class TargetObservation(BusMessage, frozen=True, kw_only=True):
    """One camera frame's target measurement (vision service, every frame)."""

    seq: Seq
    frame_width: Annotated[int, Meta(description="Frame width (px)", ge=1)]
    frame_height: Annotated[int, Meta(description="Frame height (px)", ge=1)]
    found: Annotated[bool, Meta(description="True if a valid target was measured")]
    reason: Annotated[ObservationReason, Meta(description="Why not found ('ok' when found)")]
    u: Annotated[
        float | None,
        Meta(
            description="Target centre, column (px); 0 = centre of "
            "the left pixel column; null if not found"
        ),
    ]
    v: Annotated[float | None, Meta(description="Target centre, row (px), down; null if not found")]
    radius_px: Annotated[
        float, Meta(description="Apparent target radius (px); 0 if not found", ge=0.0)
    ]
    blob_area_px: Annotated[
        float, Meta(description="Area of the detected blob (px^2); 0 if none", ge=0.0)
    ]
    latency_s: Annotated[
        float, Meta(description="Processing latency from capture to publication (s)", ge=0.0)
    ]
    roi: Annotated[bool, Meta(description="True if measured inside the tracking window")]


class McuTelemetry(BusMessage, frozen=True, kw_only=True):
    """One MCU telemetry frame; ``stamp_ns`` is the MCU time mapped to host time."""

    seq: Seq
    mcu_time_us: Annotated[int, Meta(description="MCU clock at the sample (us)", ge=0)]
    mode: Annotated[ModeName, Meta(description="Firmware mode")]
    faults: Annotated[
        int, Meta(description="Fault flags (bit field, see docs/serial-protocol.md)", ge=0)
    ]
    psi: Annotated[float, Meta(description="Yaw gimbal angle psi, base to gimbal (rad)")]
    theta: Annotated[float, Meta(description="Pitch gimbal angle theta, gimbal to platform (rad)")]
    rate_px: Annotated[float, Meta(description="Platform inertial rate about x_p (rad/s)")]
    rate_py: Annotated[float, Meta(description="Platform inertial rate about y_p (rad/s)")]
    rate_pz: Annotated[float, Meta(description="Platform inertial rate about z_p (rad/s)")]
    rate_bx: Annotated[float, Meta(description="Base inertial rate about x_b (rad/s)")]
    rate_by: Annotated[float, Meta(description="Base inertial rate about y_b (rad/s)")]
    rate_bz: Annotated[float, Meta(description="Base inertial rate about z_b (rad/s)")]
    rate_cmd_yaw: Annotated[float, Meta(description="Yaw rate-loop command (rad/s)")]
    rate_cmd_pitch: Annotated[float, Meta(description="Pitch rate-loop command (rad/s)")]
    pos_cmd_yaw: Annotated[
        float | None,
        Meta(
            description="Yaw position command in force (rad): from the MCU's status, or "
            "from an accepted set_position when its ack arrives; null until known"
        ),
    ]
    pos_cmd_pitch: Annotated[
        float | None, Meta(description="Pitch position command in force (rad); null until known")
    ]
    motor_yaw: Annotated[
        float, Meta(description="Yaw motor PWM duty (fraction, -1..1)", ge=-1.0, le=1.0)
    ]
    motor_pitch: Annotated[
        float, Meta(description="Pitch motor PWM duty (fraction, -1..1)", ge=-1.0, le=1.0)
    ]
    track_err_yaw: Annotated[
        float | None,
        Meta(description="Yaw tracking error from the camera (rad); null: no valid target"),
    ]
    track_err_pitch: Annotated[
        float | None,
        Meta(description="Pitch tracking error from the camera (rad); null: no valid target"),
    ]


#: most samples in one :class:`McuTelemetryBatch` (the bridge splits a burst after a
#: stall); a bigger one from a rogue peer is refused at decode, not unpacked
MAX_BATCH_SAMPLES = 100


class McuTelemetryBatch(BusMessage, frozen=True, kw_only=True):
    """Consecutive :class:`McuTelemetry` samples in one bus sample (the bridge, about 100 Hz).

    On ``bridge/telemetry`` beside single ``skyhold.McuTelemetry`` samples (replays, tests):
    one Zenoh put per ~10 ms instead of one per frame is what keeps the bridge within its
    CPU budget at 1 kHz (docs/bridge.md). ``skyhold.bus`` hands subscribers one
    McuTelemetry at a time, and the recorder writes one MCAP message per sample, so
    readers never see batches. ``stamp_ns`` is the first sample's.
    """

    seq: Seq
    samples: Annotated[
        list[McuTelemetry],
        Meta(
            description="Samples in MCU order, each with its own stamp_ns and seq",
            min_length=1,
            max_length=MAX_BATCH_SAMPLES,
        ),
    ]


class McuStatus(BusMessage, frozen=True, kw_only=True):
    """The MCU's status frame (10 Hz)."""

    seq: Seq
    mcu_time_us: Annotated[int, Meta(description="MCU clock (us)", ge=0)]
    mode: Annotated[ModeName, Meta(description="Firmware mode")]
    protocol_version: Annotated[int, Meta(description="Serial protocol version (count)", ge=0)]
    firmware_version: Annotated[str, Meta(description="Firmware version, major.minor")]
    faults: Annotated[int, Meta(description="Fault flags (bit field)", ge=0)]
    fault_names: Annotated[list[str], Meta(description="Names of the set fault flags")]
    loop_rate_hz: Annotated[int, Meta(description="Control loop rate (Hz)", ge=0)]
    loop_overruns: Annotated[int, Meta(description="Control ticks that overran (count)", ge=0)]
    rx_good: Annotated[int, Meta(description="Host frames the MCU accepted (count)", ge=0)]
    rx_bad: Annotated[int, Meta(description="Host frames the MCU rejected (count)", ge=0)]
    watchdog_ms: Annotated[int, Meta(description="Host-link watchdog time (ms)", ge=0)]
    # the four fields below are new in protocol v2; their defaults let v1 recordings decode
    pos_cmd_yaw: Annotated[
        float | None, Meta(description="Yaw position command in force (rad); null: none")
    ] = None
    pos_cmd_pitch: Annotated[
        float | None, Meta(description="Pitch position command in force (rad); null: none")
    ] = None
    params_source: Annotated[
        Literal["defaults", "saved", "saved_invalid"],
        Meta(
            description="Where the parameters came from at boot: defaults (no saved page), "
            "saved (the saved page), saved_invalid (a saved page failed its check: defaults)"
        ),
    ] = "defaults"
    targets_rejected: Annotated[
        int, Meta(description="Targets the MCU's safety envelope refused (count)", ge=0)
    ] = 0


class LinkStatus(BusMessage, frozen=True, kw_only=True):
    """The bridge's serial link statistics (1 Hz or more)."""

    seq: Seq
    port: Annotated[str, Meta(description="Serial port URL")]
    state: Annotated[
        Literal["connected", "connecting", "disconnected"], Meta(description="Link state")
    ]
    baud: Annotated[int, Meta(description="Configured baud rate (bit/s)", ge=0)]
    frames_good: Annotated[int, Meta(description="Valid frames received (count)", ge=0)]
    frames_bad: Annotated[
        int, Meta(description="Rejected frames: CRC, COBS, length, version... (count)", ge=0)
    ]
    frames_dropped: Annotated[
        int, Meta(description="Frames missing from sequence gaps (count)", ge=0)
    ]
    frames_tx: Annotated[int, Meta(description="Frames sent (count)", ge=0)]
    bytes_rx: Annotated[int, Meta(description="Bytes received (byte)", ge=0)]
    bytes_tx: Annotated[int, Meta(description="Bytes sent (byte)", ge=0)]
    rx_bytes_per_s: Annotated[
        float, Meta(description="Receive throughput over the last interval (byte/s)", ge=0.0)
    ]
    tx_bytes_per_s: Annotated[
        float, Meta(description="Transmit throughput over the last interval (byte/s)", ge=0.0)
    ]
    utilisation: Annotated[
        float, Meta(description="Receive share of the link capacity at 8N1 (fraction)", ge=0.0)
    ]
    rtt_s: Annotated[float | None, Meta(description="Time-sync round-trip time (s)")]
    clock_offset_s: Annotated[float | None, Meta(description="Host minus MCU clock (s)")]
    clock_drift_ppm: Annotated[float | None, Meta(description="MCU clock drift (ppm)")]
    reconnects: Annotated[int, Meta(description="Times the port was reopened (count)", ge=0)]
    last_error: Annotated[str, Meta(description="Last port error, empty if none")]
    rejected: Annotated[
        dict[str, int],
        Meta(
            description="Inputs refused or not published by the bridge, by 'source.reason' "
            "(e.g. target.out_of_frame, command.rate_limited, telemetry.no_value; received "
            "frames rejected by the decoder, by cause: frame.crc, frame.overrun...) (count)"
        ),
    ] = {}


class SetMode(BusMessage, frozen=True, kw_only=True, tag="set_mode", tag_field="command"):
    """Change the firmware mode. SAFE is entered by the watchdog only."""

    mode: Annotated[
        Literal["idle", "manual", "stabilise", "track"], Meta(description="Requested mode")
    ]


class SetPosition(BusMessage, frozen=True, kw_only=True, tag="set_position", tag_field="command"):
    """Manual position setpoint (switches the MCU to manual position control)."""

    yaw: Annotated[
        float, Meta(description="Yaw gimbal angle psi setpoint (rad)", ge=-math.pi, le=math.pi)
    ]
    pitch: Annotated[
        float,
        Meta(
            description="Pitch gimbal angle theta setpoint (rad)", ge=-math.pi / 2, le=math.pi / 2
        ),
    ]


class SetRate(BusMessage, frozen=True, kw_only=True, tag="set_rate", tag_field="command"):
    """Inertial LOS rate setpoint for STABILISE mode."""

    yaw: Annotated[float, Meta(description="Yaw LOS rate setpoint (rad/s)", ge=-4.0, le=4.0)]
    pitch: Annotated[float, Meta(description="Pitch LOS rate setpoint (rad/s)", ge=-4.0, le=4.0)]


class CalibrateGyro(
    BusMessage, frozen=True, kw_only=True, tag="calibrate_gyro", tag_field="command"
):
    """Re-run the gyro bias calibration (keep the platform still)."""


class ParamGetCommand(BusMessage, frozen=True, kw_only=True, tag="param_get", tag_field="command"):
    """Read one firmware parameter by name."""

    name: Annotated[str, Meta(description="Parameter name (see schemas/params.toml)")]


class ParamSetCommand(BusMessage, frozen=True, kw_only=True, tag="param_set", tag_field="command"):
    """Write one firmware parameter; the MCU checks its bounds."""

    name: Annotated[str, Meta(description="Parameter name (see schemas/params.toml)")]
    value: Annotated[float, Meta(description="New value (in the unit of the parameter)")]


class SaveParams(BusMessage, frozen=True, kw_only=True, tag="save_params", tag_field="command"):
    """Write the parameter table in force to the MCU's flash page (accepted in IDLE only)."""


class ParamListCommand(
    BusMessage, frozen=True, kw_only=True, tag="param_list", tag_field="command"
):
    """Read every firmware parameter."""


Command = (
    SetMode
    | SetPosition
    | SetRate
    | CalibrateGyro
    | ParamGetCommand
    | ParamSetCommand
    | ParamListCommand
    | SaveParams
)
COMMAND_TYPES: tuple[type[BusMessage], ...] = (
    SetMode,
    SetPosition,
    SetRate,
    CalibrateGyro,
    ParamGetCommand,
    ParamSetCommand,
    ParamListCommand,
    SaveParams,
)


class ParamInfo(Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """A parameter's value and bounds as the MCU reported them."""

    name: Annotated[str, Meta(description="Parameter name")]
    value: Annotated[float, Meta(description="Value (in the unit of the parameter)")]
    minimum: Annotated[float, Meta(description="Lower bound (in the unit of the parameter)")]
    maximum: Annotated[float, Meta(description="Upper bound (in the unit of the parameter)")]
    unit: Annotated[str, Meta(description="Unit of the parameter")]


class CommandAck(BusMessage, frozen=True, kw_only=True):
    """The answer to a command: the MCU's own accept/reject, or the bridge's reject."""

    command: Annotated[str, Meta(description="The command's tag, e.g. 'set_mode'")]
    accepted: Annotated[bool, Meta(description="True if the MCU accepted the command")]
    reason: Annotated[AckReason, Meta(description="'ok' or why it was rejected")]
    reason_code: Annotated[
        int,
        Meta(
            description=(
                "Result code (code): 0-8 the MCU result, 100 invalid, 101 timeout, 102 link down"
            )
        ),
    ]
    message: Annotated[str, Meta(description="Human-readable explanation")]
    params: Annotated[list[ParamInfo], Meta(description="Parameter values (param commands)")] = []


class Heartbeat(BusMessage, frozen=True, kw_only=True):
    """Every service says it is alive at 1 Hz."""

    seq: Seq
    service: Annotated[str, Meta(description="Service name: vision, bridge, emulator, supervisor")]
    unit: Annotated[str, Meta(description="Unit name, e.g. isp1")]
    host: Annotated[str, Meta(description="Host name")]
    pid: Annotated[int, Meta(description="Process id (count)", ge=0)]
    uptime_s: Annotated[float, Meta(description="Time since the service started (s)", ge=0.0)]
    state: Annotated[
        Literal["ok", "degraded", "error", "failed"],
        Meta(description="Health; failed: a worker thread died, the service exits non-zero"),
    ]
    detail: Annotated[str, Meta(description="What is wrong when not ok, else empty")]
    version: Annotated[str, Meta(description="skyhold version")]
    instance: Annotated[
        str, Meta(description="Bus instance <start_ns>-<zid> of the sender, empty if unknown")
    ] = ""


class GroundTruth(BusMessage, frozen=True, kw_only=True):
    """The emulator's exact state, for the synthetic camera and for scoring (real time only)."""

    seq: Seq
    sim_time_s: Annotated[float, Meta(description="Emulator time since start (s)", ge=0.0)]
    psi: Annotated[float, Meta(description="True yaw gimbal angle (rad)")]
    theta: Annotated[float, Meta(description="True pitch gimbal angle (rad)")]
    los_i: Annotated[Vec3, Meta(description="Line of sight (+x_p) in inertial axes (unit vector)")]
    target_i: Annotated[Vec3, Meta(description="Target direction in inertial axes (unit vector)")]
    target_p: Annotated[Vec3, Meta(description="Target direction in platform axes (unit vector)")]
    los_error_yaw: Annotated[
        float, Meta(description="True yaw tracking error (rad), camera convention")
    ]
    los_error_pitch: Annotated[
        float, Meta(description="True pitch tracking error (rad), camera convention")
    ]
    base_attitude_wxyz: Annotated[
        tuple[float, float, float, float],
        Meta(description="Base attitude, inertial to base, quaternion w x y z (unitless)"),
    ]
    base_rate_b: Annotated[Vec3, Meta(description="True base inertial rate, base axes (rad/s)")]
    platform_rate_p: Annotated[
        Vec3, Meta(description="True platform inertial rate, platform axes (rad/s)")
    ]


class VisionStatus(BusMessage, frozen=True, kw_only=True):
    """The vision service's camera and detector statistics (1 Hz)."""

    seq: Seq
    camera: Annotated[str, Meta(description="Camera back-end and source")]
    state: Annotated[
        Literal["opening", "running", "camera_error"],
        Meta(description="Camera state: opening (first open pending, no error yet)"),
    ]
    width: Annotated[int, Meta(description="Frame width (px)", ge=0)]
    height: Annotated[int, Meta(description="Frame height (px)", ge=0)]
    fps: Annotated[
        float, Meta(description="Frames processed per second over the last interval (Hz)", ge=0.0)
    ]
    frames: Annotated[int, Meta(description="Frames processed (count)", ge=0)]
    drops: Annotated[int, Meta(description="Frames lost or skipped (count)", ge=0)]
    found_ratio: Annotated[
        float,
        Meta(
            description="Share of frames with a target over the last interval (fraction)",
            ge=0.0,
            le=1.0,
        ),
    ]
    latency_s_median: Annotated[
        float, Meta(description="Median processing latency over the last interval (s)", ge=0.0)
    ]
    last_error: Annotated[str, Meta(description="Last camera error, empty if none")]


class Time(Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """Foxglove time: seconds and nanoseconds."""

    sec: Annotated[int, Meta(description="Seconds since the Unix epoch (s)", ge=0)]
    nsec: Annotated[int, Meta(description="Nanoseconds (ns)", ge=0, le=999_999_999)]


class CompressedImage(Struct, kw_only=True, frozen=True, forbid_unknown_fields=True):
    """Foxglove ``foxglove.CompressedImage``: the vision service's low-rate preview."""

    timestamp: Annotated[Time, Meta(description="Capture time of the image")]
    frame_id: Annotated[str, Meta(description="Frame of reference of the image")]
    data: Annotated[bytes, Meta(description="Compressed image data (base64 in JSON)")]
    format: Annotated[str, Meta(description="Image format: jpeg, png, webp")]


#: Every bus message type by its schema name (the name in the Zenoh encoding and in MCAP).
MESSAGE_TYPES: dict[str, Any] = {
    "skyhold.TargetObservation": TargetObservation,
    "skyhold.McuTelemetry": McuTelemetry,
    "skyhold.McuTelemetryBatch": McuTelemetryBatch,
    "skyhold.McuStatus": McuStatus,
    "skyhold.LinkStatus": LinkStatus,
    "skyhold.Command": Command,
    "skyhold.CommandAck": CommandAck,
    "skyhold.Heartbeat": Heartbeat,
    "skyhold.GroundTruth": GroundTruth,
    "skyhold.VisionStatus": VisionStatus,
    "foxglove.CompressedImage": CompressedImage,
}
#: Batch schema -> the schema of its samples (a batch carries them in ``samples``).
BATCH_OF: dict[str, str] = {"skyhold.McuTelemetryBatch": "skyhold.McuTelemetry"}


class _RawBatch(Struct):
    """A batch's samples as their JSON text, unparsed (to split a batch cheaply)."""

    samples: Annotated[list[msgspec.Raw], Meta(max_length=MAX_BATCH_SAMPLES)]


_RAW_BATCH = msgspec.json.Decoder(_RawBatch)


def split_batch(payload: bytes) -> list[bytes] | None:
    """The JSON of each sample of a batch payload (a schema in :data:`BATCH_OF`), not yet
    validated, or None if it is not even a JSON object with a ``samples`` list, or holds
    more than :data:`MAX_BATCH_SAMPLES` of them."""
    try:
        return [bytes(raw) for raw in _RAW_BATCH.decode(payload).samples]
    except msgspec.DecodeError:
        return None


_NAMES: dict[Any, str] = {t: n for n, t in MESSAGE_TYPES.items()}
for _cmd in COMMAND_TYPES:
    _NAMES[_cmd] = "skyhold.Command"


def schema_name(message_type: Any) -> str:
    """The schema name of a message type (a command variant maps to ``skyhold.Command``)."""
    return _NAMES[message_type]


def json_schema(name: str) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a message type, as written to schemas/json/."""
    schema: dict[str, Any] = msgspec.json.schema(MESSAGE_TYPES[name])
    ref = schema.get("$ref", "")
    if ref.startswith("#/$defs/"):  # inline the root type so simple readers need no $ref
        defs = schema.pop("$defs")
        root = defs.pop(ref.removeprefix("#/$defs/"))
        schema = {**root, **({"$defs": defs} if defs else {})}
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["$id"] = f"https://skyhold.dev/schemas/{name}.schema.json"
    schema["title"] = name
    return schema


def schema_file_name(name: str) -> str:
    """File name of a schema inside ``schemas/json``."""
    return f"{name}.schema.json"


def now_ns() -> int:
    """The host clock (ns since the Unix epoch)."""
    import time

    return time.time_ns()
