"""Synthetic nominal bus load (1 kHz telemetry, 30 Hz vision, 1 Hz link status) for the
recorder's tests and benchmark. Every message is valid for its schema."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

from skyhold import bus
from skyhold.schemas import keys
from skyhold.schemas import messages as m

ROLE = keys.Role(
    service="loadgen",
    publishes=(keys.BRIDGE_TELEMETRY, keys.VISION_TARGET, keys.BRIDGE_LINK, keys.BRIDGE_HEARTBEAT),
)


def telemetry(seq: int, stamp_ns: int) -> m.McuTelemetry:
    """A plausible telemetry frame: 1.5 Hz base motion about y_b, attenuated on the platform."""
    t = seq * 1e-3
    wb = 0.5 * math.sin(2 * math.pi * 1.5 * t)
    return m.McuTelemetry(
        seq=seq, stamp_ns=stamp_ns, mcu_time_us=seq * 1000, mode="track", faults=0,
        psi=-0.785, theta=0.785, rate_px=0.0, rate_py=wb * 0.0316, rate_pz=wb * 0.048,
        rate_bx=0.0, rate_by=wb, rate_bz=0.0, rate_cmd_yaw=0.0, rate_cmd_pitch=0.0,
        pos_cmd_yaw=0.0, pos_cmd_pitch=0.0, motor_yaw=0.1, motor_pitch=-0.1,
        track_err_yaw=2e-4 * math.sin(t), track_err_pitch=-1e-4,
    )  # fmt: skip


def target(seq: int, stamp_ns: int, **over: Any) -> m.TargetObservation:
    """A found Moon near the centre of a 640x480 frame; ``over`` replaces any field (the
    one definition of a test observation: tests and benchmarks use it too)."""
    fields: dict[str, Any] = dict(
        seq=seq, stamp_ns=stamp_ns, frame_width=640, frame_height=480, found=True,
        reason="ok", u=320.5, v=240.25, radius_px=30.0, blob_area_px=2827.0,
        latency_s=0.004, roi=True,
    )  # fmt: skip
    fields.update(over)
    return m.TargetObservation(**fields)


def link(seq: int, stamp_ns: int) -> m.LinkStatus:
    return m.LinkStatus(
        seq=seq, stamp_ns=stamp_ns, port="socket://emulator:5760", state="connected",
        baud=921600, frames_good=seq * 1000, frames_bad=0, frames_dropped=0,
        frames_tx=seq * 30, bytes_rx=seq * 64000, bytes_tx=seq * 900, rx_bytes_per_s=64000.0,
        tx_bytes_per_s=900.0, utilisation=0.69, rtt_s=0.0004, clock_offset_s=0.0,
        clock_drift_ppm=1.0, reconnects=0, last_error="",
    )  # fmt: skip


@dataclass
class LoadCounts:
    """Messages published per key."""

    sent: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.sent.values())


def publish_nominal(
    session: bus.Bus, duration_s: float, telemetry_hz: float = 1000.0, speedup: float = 1.0
) -> LoadCounts:
    """Publish the nominal load for ``duration_s`` of wall time (``speedup`` x the rates).

    Uses congestion control BLOCK, so nothing is dropped on the way to a local subscriber.
    """
    tel = session.publisher(keys.BRIDGE_TELEMETRY, reliable_block=True)
    vis = session.publisher(keys.VISION_TARGET, reliable_block=True)
    lnk = session.publisher(keys.BRIDGE_LINK, reliable_block=True)
    counts = {session.key(t): 0 for t in (keys.BRIDGE_TELEMETRY, keys.VISION_TARGET,
                                          keys.BRIDGE_LINK)}  # fmt: skip
    dt = 1.0 / (telemetry_hz * speedup)
    per_vision = max(1, round(telemetry_hz / 30.0))
    per_link = max(1, round(telemetry_hz))
    start = time.monotonic()
    n = 0
    while True:
        due = start + n * dt
        now = time.monotonic()
        if due - start >= duration_s:
            break
        if due > now:
            time.sleep(due - now)
        stamp = time.time_ns()
        tel.put(telemetry(n, stamp))
        if n % per_vision == 0:
            vis.put(target(n // per_vision, stamp))
        if n % per_link == 0:
            lnk.put(link(n // per_link, stamp))
        n += 1
    counts[session.key(keys.BRIDGE_TELEMETRY)] = n
    counts[session.key(keys.VISION_TARGET)] = (n + per_vision - 1) // per_vision
    counts[session.key(keys.BRIDGE_LINK)] = (n + per_link - 1) // per_link
    return LoadCounts(counts)
