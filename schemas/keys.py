"""Key expressions: ``skyhold/<unit>/<service>/<topic>``, defined once for every service.

``schemas/topology.toml`` lists what each service publishes, subscribes to and serves;
each service declares its :class:`Role` from these topics and the bus refuses a topic the
role does not declare, so the code cannot drift from the file (a test compares them).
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
BRIDGE_TELEMETRY = Topic("bridge", "telemetry", "skyhold.McuTelemetry")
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


def liveliness_key(service: str, unit: str = DEFAULT_UNIT) -> str:
    """Liveliness token of a running service: ``skyhold/<unit>/<service>/alive``."""
    return f"{PREFIX}/{check_unit(unit)}/{service}/alive"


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
