"""``skyhold supervisor live``: a Foxglove live view of one unit (foxglove-sdk WebSocket server).

Every skyhold topic of the unit is relayed unchanged on a Foxglove channel named by its
key, with the topic's JSON Schema (``jsonschema`` schema encoding, ``json`` messages), so
Foxglove's panels decode every field. The channels of the topology's published topics are
advertised at start, others when their first sample arrives.

The gimbal's pose goes out as ``foxglove.FrameTransforms`` on ``/tf`` (Foxglove's 3D
panel), at most :data:`TF_RATE_HZ`, from the telemetry's measured angles:

* ``base -> gimbal``: yaw psi about z (rad),
* ``gimbal -> platform``: pitch theta about y (rad), so ``platform_to_base = Rz(psi) Ry(theta)``
  as in the emulator; the line of sight is the platform's +x axis,
* ``world -> base``: the base attitude from the emulator's ground truth, when it runs.

Open ``https://app.foxglove.dev`` (or Foxglove desktop), "Open connection",
``ws://127.0.0.1:8765``.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable

import foxglove
import msgspec
from foxglove.channels import FrameTransformsChannel
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

from skyhold import bus
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.supervisor.roles import ROLE

log = logging.getLogger("skyhold.supervisor.live")

DEFAULT_PORT = 8765
TF_TOPIC = "/tf"
TF_RATE_HZ = 50.0  #: highest rate of the gimbal transforms (Hz; telemetry runs at 500)
#: frame names of the transform tree
WORLD, BASE, GIMBAL, PLATFORM = "world", "base", "gimbal", "platform"


def quat_about_z(angle: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation by ``angle`` (rad) about +z."""
    return (0.0, 0.0, math.sin(angle / 2.0), math.cos(angle / 2.0))


def quat_about_y(angle: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a rotation by ``angle`` (rad) about +y."""
    return (0.0, math.sin(angle / 2.0), 0.0, math.cos(angle / 2.0))


def _stamp(stamp_ns: int) -> Timestamp:
    return Timestamp(sec=stamp_ns // 1_000_000_000, nsec=stamp_ns % 1_000_000_000)


def _transform(
    parent: str, child: str, q: tuple[float, float, float, float], stamp_ns: int
) -> FrameTransform:
    return FrameTransform(
        timestamp=_stamp(stamp_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=Vector3(x=0.0, y=0.0, z=0.0),
        rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )


def gimbal_transforms(psi: float, theta: float, stamp_ns: int) -> FrameTransforms:
    """``base -> gimbal`` (yaw psi about z) and ``gimbal -> platform`` (pitch theta about y)."""
    return FrameTransforms(
        transforms=[
            _transform(BASE, GIMBAL, quat_about_z(psi), stamp_ns),
            _transform(GIMBAL, PLATFORM, quat_about_y(theta), stamp_ns),
        ]
    )


def base_transform(wxyz: tuple[float, float, float, float], stamp_ns: int) -> FrameTransforms:
    """``world -> base`` from the emulator's base attitude (quaternion w, x, y, z)."""
    w, x, y, z = wxyz
    return FrameTransforms(transforms=[_transform(WORLD, BASE, (x, y, z, w), stamp_ns)])


class FoxgloveRelay:
    """Bus samples -> Foxglove channels in one :class:`foxglove.Context` (no I/O of its own).

    ``clock`` gives monotonic seconds (for the transform rate limit).
    """

    def __init__(
        self,
        unit: str,
        context: foxglove.Context,
        clock: Callable[[], float] = time.monotonic,
        tf_rate_hz: float = TF_RATE_HZ,
    ) -> None:
        self.unit = unit
        self._ctx = context
        self._clock = clock
        self._tf_period = 1.0 / tf_rate_hz
        self._last_tf = -math.inf
        self._lock = threading.Lock()
        self._channels: dict[str, foxglove.Channel] = {}
        self._tf = FrameTransformsChannel(TF_TOPIC, context=context)
        self._tel = msgspec.json.Decoder(m.McuTelemetry)
        self._truth = msgspec.json.Decoder(m.GroundTruth)
        self.relayed = 0  #: samples relayed (count)
        self.transforms = 0  #: FrameTransforms messages logged (count)
        for topic in keys.TOPICS:
            if topic.kind == "publish":
                self._channel(topic.key(unit), topic.schema)

    @property
    def topics(self) -> list[str]:
        """The relayed channels' topics."""
        with self._lock:
            return sorted(self._channels)

    def _channel(self, key: str, schema: str | None) -> foxglove.Channel:
        with self._lock:
            ch = self._channels.get(key)
            if ch is None:
                if schema in m.MESSAGE_TYPES:
                    data = json.dumps(m.json_schema(schema)).encode()
                    fs = foxglove.Schema(name=schema, encoding="jsonschema", data=data)
                    ch = foxglove.Channel(key, schema=fs, message_encoding="json",
                                          context=self._ctx)  # fmt: skip
                else:  # not a skyhold schema: relay as schemaless JSON
                    ch = foxglove.Channel(key, message_encoding="json", context=self._ctx)
                self._channels[key] = ch
            return ch

    def on_raw(self, raw: bus.RawSample) -> None:
        """Relay one bus sample; telemetry and truth also update the transform tree."""
        self._channel(raw.key, raw.schema).log(raw.payload, log_time=raw.receive_ns)
        self.relayed += 1
        try:
            if raw.schema == "skyhold.McuTelemetry":
                now = self._clock()
                if now - self._last_tf < self._tf_period:
                    return
                self._last_tf = now
                tm = self._tel.decode(raw.payload)
                self._tf.log(gimbal_transforms(tm.psi, tm.theta, tm.stamp_ns),
                             log_time=raw.receive_ns)  # fmt: skip
                self.transforms += 1
            elif raw.schema == "skyhold.GroundTruth":
                gt = self._truth.decode(raw.payload)
                self._tf.log(base_transform(gt.base_attitude_wxyz, gt.stamp_ns),
                             log_time=raw.receive_ns)  # fmt: skip
        except msgspec.DecodeError:
            return  # relayed as is; an invalid sample just moves no frame


def serve(
    options: bus.BusOptions,
    stop: threading.Event,
    *,
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    on_ready: Callable[[int], None] | None = None,
) -> int:
    """Run the live view until ``stop``; ``on_ready(port)`` once the server listens.

    Returns 0, or 1 if the WebSocket server cannot listen.
    """
    ctx = foxglove.Context()
    relay = FoxgloveRelay(options.unit, ctx)
    try:
        server = foxglove.start_server(name=f"skyhold {options.unit}", host=host, port=port,
                                       context=ctx)  # fmt: skip
    except Exception as exc:  # the SDK raises its own error types
        log.error("cannot start the Foxglove server on %s:%d: %s", host, port, exc)
        return 1
    try:
        with bus.Bus.open(options, ROLE) as session:
            session.subscribe_raw(keys.unit_wildcard(options.unit), relay.on_raw)
            if on_ready is not None:
                on_ready(server.port)
            while not stop.wait(1.0):
                pass
    finally:
        server.stop()
    log.info("relayed %d samples, %d transforms", relay.relayed, relay.transforms)
    return 0


def describe(host: str, port: int) -> str:
    """The line telling a user how to connect."""
    return (
        f"Foxglove live view on ws://{host}:{port} (Foxglove: Open connection -> "
        f"Foxglove WebSocket -> ws://{host}:{port}); Ctrl-C to stop"
    )
