"""What the deploy tests assert about a run, read from the supervisor's MCAP recording."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from skyhold.schemas.serial_protocol import Fault


@dataclass
class Run:
    """Messages of one recording, by topic suffix (``bridge/telemetry`` ...), time-ordered."""

    topics: dict[str, list[tuple[float, dict[str, Any]]]] = field(default_factory=dict)

    def of(self, path: str) -> list[tuple[float, dict[str, Any]]]:
        """``(log time s, message)`` of a topic ``<service>/<name>``."""
        return self.topics.get(path, [])


def read_run(mcap: Path) -> Run:
    """Decode every JSON message of the recording (a truncated tail is tolerated)."""
    run = Run()
    with mcap.open("rb") as f:
        reader = make_reader(f)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                path = "/".join(channel.topic.split("/")[-2:])
                try:
                    body = json.loads(message.data)
                except ValueError:
                    continue
                run.topics.setdefault(path, []).append((message.log_time / 1e9, body))
        except Exception:  # a recording cut by a kill: keep what was read
            if not run.topics:
                raise
    for msgs in run.topics.values():
        msgs.sort(key=lambda tm: tm[0])
    return run


def rate_hz(msgs: list[tuple[float, dict[str, Any]]]) -> float:
    """Messages per second over their span."""
    if len(msgs) < 2:
        return 0.0
    return (len(msgs) - 1) / (msgs[-1][0] - msgs[0][0])


def window(
    msgs: list[tuple[float, dict[str, Any]]], t0: float, t1: float = math.inf
) -> list[tuple[float, dict[str, Any]]]:
    """The messages with ``t0 <= t < t1``."""
    return [(t, m) for t, m in msgs if t0 <= t < t1]


def track_start(run: Run) -> float | None:
    """Time of the first telemetry in mode track."""
    return next((t for t, m in run.of("bridge/telemetry") if m["mode"] == "track"), None)


def radial_rms_mrad(msgs: list[tuple[float, dict[str, Any]]]) -> float:
    """RMS of the camera tracking error in telemetry (mrad)."""
    sq = [m["track_err_yaw"] ** 2 + m["track_err_pitch"] ** 2 for _, m in msgs]
    return 1e3 * math.sqrt(sum(sq) / len(sq)) if sq else math.inf


TARGET_LOST_BIT = int(Fault.TARGET_LOST)
