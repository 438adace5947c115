"""SIGINT/SIGTERM -> a ``threading.Event``, safely.

A signal handler runs on the main thread between two bytecodes, possibly while that same
thread holds the Event's internal lock inside ``Event.wait()``; calling ``Event.set()``
from the handler then deadlocks on that non-reentrant lock (seen: a router that never
stopped on SIGTERM). The handler here only starts a short thread that sets the event, so
the main thread can release the lock first.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def set_from_handler(event: threading.Event) -> None:
    """Set ``event`` without taking its lock on the calling (signal-handling) thread."""
    threading.Thread(target=event.set, name="stop-signal", daemon=True).start()


def stop_on_signals(
    stop: threading.Event,
    on_signal: Callable[[int], None] | None = None,
) -> Callable[[], None]:
    """SIGINT and SIGTERM set ``stop`` (after calling ``on_signal(signum)``, if given).

    Must be called on the main thread. Returns a function that restores the old handlers.
    """
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def handler(signum: int, _frame: FrameType | None) -> None:
        if on_signal is not None:
            on_signal(signum)
        set_from_handler(stop)

    for s in STOP_SIGNALS:
        signal.signal(s, handler)

    def restore() -> None:
        for s, h in previous.items():
            signal.signal(s, h)

    return restore
