"""SIGINT/SIGTERM set a stop event without deadlocking an ``Event.wait`` on the main thread."""

from __future__ import annotations

import signal
import threading

import pytest

from skyhold.stop_signals import stop_on_signals


@pytest.mark.timeout(20)
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_the_main_thread_holds_the_events_lock(sig: signal.Signals) -> None:
    stop = threading.Event()
    seen: list[int] = []
    restore = stop_on_signals(stop, seen.append)
    try:
        # Inside Event.wait() the main thread holds this (non-reentrant) lock; a handler
        # that called stop.set() right here would never return.
        with stop._cond:  # type: ignore[attr-defined]
            signal.raise_signal(sig)
            assert seen == [sig]
        assert stop.wait(5.0)
    finally:
        restore()
    assert signal.getsignal(sig) is not None
    assert signal.getsignal(signal.SIGINT) == signal.default_int_handler
