"""systemd notifications (``sd_notify``) over ``$NOTIFY_SOCKET``, with no dependency.

Services call :func:`notify_ready` once they are serving, then feed the watchdog from
their main loop with :class:`Watchdog` (or :func:`notify_watchdog`). Outside systemd
(no ``$NOTIFY_SOCKET``) every call is a cheap no-op that returns ``False``.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping

__all__ = [
    "Watchdog",
    "notify",
    "notify_ready",
    "notify_status",
    "notify_stopping",
    "notify_watchdog",
    "watchdog_interval_s",
]


def _address(raw: str) -> str | bytes:
    """``@name`` is an abstract socket (leading NUL); anything else is a path."""
    return b"\0" + raw[1:].encode() if raw.startswith("@") else raw


def notify(state: str, env: Mapping[str, str] | None = None) -> bool:
    """Send ``state`` (e.g. ``"READY=1"``) to systemd; ``True`` if a datagram was sent."""
    raw = (os.environ if env is None else env).get("NOTIFY_SOCKET", "")
    if not raw or raw[0] not in "/@":
        return False
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.sendto(state.encode(), _address(raw))
    except OSError:
        return False
    return True


def notify_ready(status: str | None = None) -> bool:
    """Tell systemd the service is up (``Type=notify`` units wait for this)."""
    return notify("READY=1" + (f"\nSTATUS={status}" if status else ""))


def notify_watchdog() -> bool:
    """Feed the watchdog (``WatchdogSec=`` in the unit)."""
    return notify("WATCHDOG=1")


def notify_status(status: str) -> bool:
    """Set the one-line status shown by ``systemctl status``."""
    return notify(f"STATUS={status}")


def notify_stopping() -> bool:
    """Tell systemd a clean shutdown has begun."""
    return notify("STOPPING=1")


def watchdog_interval_s(env: Mapping[str, str] | None = None) -> float | None:
    """How often to feed the watchdog: half of ``WatchdogSec``; ``None`` if not enabled.

    Honours ``WATCHDOG_PID``: the watchdog is meant for that process only.
    """
    environ = os.environ if env is None else env
    try:
        usec = int(environ.get("WATCHDOG_USEC", ""))
    except ValueError:
        return None
    pid = environ.get("WATCHDOG_PID", "")
    if usec <= 0 or (pid and pid != str(os.getpid())):
        return None
    return usec / 2e6


class Watchdog:
    """Rate-limited watchdog feeding: call :meth:`kick` as often as you like from a loop."""

    def __init__(
        self,
        interval_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.interval_s = watchdog_interval_s() if interval_s is None else interval_s
        self._clock = clock
        self._last: float | None = None

    @property
    def enabled(self) -> bool:
        """``True`` when systemd asked for a watchdog."""
        return self.interval_s is not None

    def kick(self) -> bool:
        """Send ``WATCHDOG=1`` if an interval has passed since the last one; ``True`` if sent."""
        if self.interval_s is None:
            return False
        now = self._clock()
        if self._last is not None and now - self._last < self.interval_s:
            return False
        self._last = now
        return notify_watchdog()
