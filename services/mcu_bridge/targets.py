"""Target forwarding policy: the newest observation wins, stale ones are never sent. Pure.

Vision publishes one :class:`~skyhold.schemas.messages.TargetObservation` per camera frame;
the bridge keeps only the newest (by capture stamp), and at transmission computes its age
from the capture stamp (``stamp_ns``). An observation older than ``max_age_s`` is dropped
and counted, never sent: steering on an old target would destabilise the tracking loop.
Host clocks must agree (NTP) when vision runs on another computer.
"""

from __future__ import annotations

import math
import threading

from skyhold.schemas import messages as m
from skyhold.schemas.serial_protocol import Target

_U16 = 0xFFFF
_U32 = 0xFFFFFFFF


class TargetForwarder:
    """One-slot mailbox between the bus subscriber and the serial writer (thread-safe)."""

    def __init__(self, max_age_s: float = 0.2) -> None:
        self.max_age_ns = int(max_age_s * 1e9)
        self._lock = threading.Lock()
        self._slot: m.TargetObservation | None = None
        self._newest_stamp = -1
        self.offered = 0
        self.sent = 0
        self.superseded = 0  #: replaced by a newer one before it could be sent
        self.out_of_order = 0  #: arrived older than one already seen
        self.stale = 0  #: too old at transmission

    def offer(self, obs: m.TargetObservation) -> bool:
        """Keep ``obs`` if it is the newest seen; True if kept."""
        with self._lock:
            self.offered += 1
            if obs.stamp_ns < self._newest_stamp:
                self.out_of_order += 1
                return False
            if self._slot is not None:
                self.superseded += 1
            self._slot = obs
            self._newest_stamp = obs.stamp_ns
            return True

    @property
    def pending(self) -> bool:
        """True if an observation waits to be sent."""
        return self._slot is not None

    def take(self, now_ns: int) -> Target | None:
        """The serial Target to send now (host clock ``now_ns``, ns), or None."""
        with self._lock:
            obs, self._slot = self._slot, None
        if obs is None:
            return None
        age_ns = now_ns - obs.stamp_ns
        if age_ns > self.max_age_ns:
            self.stale += 1
            return None
        self.sent += 1
        return to_target(obs, age_ns)


def to_target(obs: m.TargetObservation, age_ns: int) -> Target:
    """The serial Target of an observation ``age_ns`` (ns) after its capture."""
    found = bool(
        obs.found
        and obs.u is not None
        and obs.v is not None
        and math.isfinite(obs.u)
        and math.isfinite(obs.v)
    )
    return Target(
        seq=obs.seq & _U16,
        u=float(obs.u) if found and obs.u is not None else 0.0,
        v=float(obs.v) if found and obs.v is not None else 0.0,
        width=min(obs.frame_width, _U16),
        height=min(obs.frame_height, _U16),
        found=found,
        age_us=min(max(0, age_ns // 1000), _U32),
    )
