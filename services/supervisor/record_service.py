"""Recorder shell: subscribe to ``skyhold/<unit>/**`` and feed the MCAP writer thread."""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from skyhold import __version__, bus
from skyhold.schemas import keys
from skyhold.stop_signals import stop_on_signals
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.recorder import McapRecorder, RawSample, Summary
from skyhold.supervisor.recorder_thread import DEFAULT_QUEUE, RecorderThread
from skyhold.supervisor.roles import ROLE

log = logging.getLogger("skyhold.supervisor.recorder")


def default_name(unit: str) -> str:
    """``skyhold-<unit>-YYYYmmdd-HHMMSS`` (UTC)."""
    return f"skyhold-{unit}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}"


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop`` (main thread only) so the file is finished cleanly."""

    stop_on_signals(stop, lambda signum: log.info("signal %d: finishing the recording", signum))


def record(
    options: bus.BusOptions,
    folder: Path,
    name: str,
    stop: threading.Event,
    *,
    duration_s: float | None = None,
    split_bytes: int = 0,
    split_s: float = 0.0,
    max_queue: int = DEFAULT_QUEUE,
    ready: threading.Event | None = None,
) -> Summary:
    """Record every topic of ``options.unit`` until ``stop`` is set or ``duration_s`` passes.

    Raises :class:`~skyhold.supervisor.recorder.RecorderError` before touching the bus if
    ``folder`` is not writable.
    """
    recorder = McapRecorder(
        folder,
        name,
        MessageCatalog(),
        split_bytes=split_bytes,
        split_s=split_s,
        metadata={"unit": options.unit, "skyhold_version": __version__},
    )
    writer = RecorderThread(recorder, max_queue=max_queue)
    session = bus.Bus.open(options, ROLE)
    try:

        def on_raw(raw: bus.RawSample) -> None:
            writer.submit(RawSample(raw.key, raw.payload, raw.schema, raw.receive_ns))

        # batches stay whole up to the writer thread (one queue item each), which records
        # one MCAP message per sample
        session.subscribe_raw(keys.unit_wildcard(options.unit), on_raw, unbatch=False)
        log.info("recording skyhold/%s/** to %s", options.unit, folder)
        if ready is not None:
            ready.set()
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set():
            if deadline is not None and time.monotonic() >= deadline:
                break
            if writer.error is not None:
                raise RuntimeError(f"recorder failed: {writer.error}") from writer.error
            stop.wait(0.1)
    finally:
        session.close()  # no more samples after this
        summary = writer.stop()
    return summary
