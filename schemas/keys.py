"""Key expressions: ``skyhold/<unit>/<service>/<topic>``, defined once for every service.

``schemas/topology.toml`` lists what each service publishes, subscribes to and serves;
each service declares its :class:`Role` from these topics and the bus refuses a topic the
role does not declare, so the code cannot drift from the file (a test compares them).

Liveliness tokens, one per running service instance, live under
``skyhold/<unit>/<service>/alive/<rank>`` (:func:`liveliness_key`, :class:`AliveToken`).
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Literal

from skyhold.schemas import messages

PREFIX = "skyhold"
DEFAULT_UNIT = "isp1"
_UNIT_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")


@dataclass(frozen=True)
class Topic:
    """A bus topic: who owns it, its name, its message schema and how it is used."""

    service: str
    name: str
    schema: str
    kind: Literal["publish", "query"] = "publish"
    reply_schema: str | None = None
    #: the schema of batches of ``schema`` messages this topic may also carry (one bus
    #: sample, several messages; :data:`messages.BATCH_OF`), or None
    batch_schema: str | None = None

    @property
    def path(self) -> str:
        """``<service>/<topic>``, the topic's name in topology.toml."""
        return f"{self.service}/{self.name}"

    def key(self, unit: str = DEFAULT_UNIT) -> str:
        """The full key expression for ``unit``."""
        return f"{PREFIX}/{check_unit(unit)}/{self.service}/{self.name}"

    @property
    def message_type(self) -> Any:
        """The msgspec type of the payload."""
        return messages.MESSAGE_TYPES[self.schema]


def check_unit(unit: str) -> str:
    """Validate a unit name (letters, digits, '-' and '_'); returns it."""
    if not _UNIT_RE.match(unit):
        raise ValueError(f"invalid unit name {unit!r}: use 1-32 letters, digits, '-' or '_'")
    return unit


def unit_wildcard(unit: str = DEFAULT_UNIT) -> str:
    """Every topic of one unit: ``skyhold/<unit>/**``."""
    return f"{PREFIX}/{check_unit(unit)}/**"


def parse_key(key: str) -> tuple[str, str, str] | None:
    """``(unit, service, topic)`` of a skyhold key, or None if it is not one."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != PREFIX:
        return None
    return parts[1], parts[2], parts[3]


VISION_TARGET = Topic("vision", "target", "skyhold.TargetObservation")
VISION_PREVIEW = Topic("vision", "preview", "foxglove.CompressedImage")
VISION_STATUS = Topic("vision", "status", "skyhold.VisionStatus")
VISION_HEARTBEAT = Topic("vision", "heartbeat", "skyhold.Heartbeat")
BRIDGE_TELEMETRY = Topic(
    "bridge", "telemetry", "skyhold.McuTelemetry", batch_schema="skyhold.McuTelemetryBatch"
)
BRIDGE_MCU_STATUS = Topic("bridge", "mcu_status", "skyhold.McuStatus")
BRIDGE_LINK = Topic("bridge", "link", "skyhold.LinkStatus")
BRIDGE_ACKS = Topic("bridge", "acks", "skyhold.CommandAck")
BRIDGE_HEARTBEAT = Topic("bridge", "heartbeat", "skyhold.Heartbeat")
BRIDGE_COMMAND = Topic("bridge", "command", "skyhold.Command", "query", "skyhold.CommandAck")
EMULATOR_TRUTH = Topic("emulator", "truth", "skyhold.GroundTruth")
EMULATOR_HEARTBEAT = Topic("emulator", "heartbeat", "skyhold.Heartbeat")
SUPERVISOR_HEARTBEAT = Topic("supervisor", "heartbeat", "skyhold.Heartbeat")

TOPICS: tuple[Topic, ...] = (
    VISION_TARGET,
    VISION_PREVIEW,
    VISION_STATUS,
    VISION_HEARTBEAT,
    BRIDGE_TELEMETRY,
    BRIDGE_MCU_STATUS,
    BRIDGE_LINK,
    BRIDGE_ACKS,
    BRIDGE_HEARTBEAT,
    BRIDGE_COMMAND,
    EMULATOR_TRUTH,
    EMULATOR_HEARTBEAT,
    SUPERVISOR_HEARTBEAT,
)
TOPICS_BY_PATH: dict[str, Topic] = {t.path: t for t in TOPICS}


ALIVE_RUNNING = "run"
ALIVE_STARTING = "start"
_ALIVE_RE = re.compile(r"^(run|start)-(\d{20})-([0-9a-f]{1,64})$")


def instance_id(start_ns: int, zid: str) -> str:
    """A service instance: ``<start_ns>-<zid>``, start time zero-padded to 20 digits.

    ``start_ns`` is the wall clock (ns since the epoch) when the session opened; ``zid`` is
    the Zenoh session id (lowercase hex), unique per session, so two instances never tie.
    """
    if not 0 <= start_ns < 10**20 or not re.fullmatch(r"[0-9a-f]{1,64}", zid):
        raise ValueError(f"invalid instance: start_ns {start_ns!r}, zid {zid!r}")
    return f"{start_ns:020d}-{zid}"


def liveliness_key(
    service: str, unit: str = DEFAULT_UNIT, instance: str | None = None, *, starting: bool = False
) -> str:
    """Liveliness token of a service instance: ``skyhold/<unit>/<service>/alive/<rank>``.

    ``<rank>`` is ``run-<instance>`` (running) or ``start-<instance>`` (still checking that
    it is alone; only the bridge uses it), e.g.
    ``skyhold/isp1/bridge/alive/run-01765670400123456789-2f7b8b93ce6dc13b9798921e2e06eff9``.
    Without ``instance``: the bare ``skyhold/<unit>/<service>/alive`` of older versions.
    """
    base = f"{PREFIX}/{check_unit(unit)}/{service}/alive"
    if instance is None:
        return base
    return f"{base}/{ALIVE_STARTING if starting else ALIVE_RUNNING}-{instance}"


def liveliness_wildcard(service: str, unit: str = DEFAULT_UNIT) -> str:
    """Every liveliness token of ``service`` on ``unit``, the bare old key included."""
    return f"{liveliness_key(service, unit)}/**"


@dataclass(frozen=True)
class AliveToken:
    """A liveliness token parsed from its key (see :func:`liveliness_key`).

    A token without a readable rank (the bare ``.../alive`` of an older version) counts as
    running since the epoch, so it ranks before every other token.
    """

    key: str
    running: bool
    start_ns: int
    zid: str

    @property
    def instance(self) -> str:
        """``<start_ns>-<zid>``, or the key itself for an unranked token."""
        return instance_id(self.start_ns, self.zid) if self.zid else self.key

    @property
    def rank(self) -> tuple[int, int, str]:
        """Sort key, lowest first: running before starting, then earlier start, then zid."""
        return (0 if self.running else 1, self.start_ns, self.zid)

    @classmethod
    def parse(cls, key: str) -> AliveToken:
        """Parse a key under :func:`liveliness_wildcard`."""
        match = _ALIVE_RE.match(key.rsplit("/", 1)[-1])
        if match is None:
            return cls(key, running=True, start_ns=0, zid="")
        phase, start, zid = match.groups()
        return cls(key, running=phase == ALIVE_RUNNING, start_ns=int(start), zid=zid)


@dataclass(frozen=True)
class Role:
    """What one service publishes, subscribes to, serves and queries.

    ``wildcards`` are raw subscriptions (the recorder); ``replays`` allows republishing
    recorded samples under their original keys (the supervisor's replay).
    """

    service: str
    publishes: tuple[Topic, ...] = ()
    subscribes: tuple[Topic, ...] = ()
    serves: tuple[Topic, ...] = ()
    queries: tuple[Topic, ...] = ()
    wildcards: tuple[str, ...] = field(default=())
    replays: bool = False


def load_topology() -> dict[str, Any]:
    """The parsed ``schemas/topology.toml``."""
    text = resources.files("skyhold.schemas").joinpath("topology.toml").read_text("utf-8")
    return tomllib.loads(text)
