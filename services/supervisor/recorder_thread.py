"""The recorder's writer thread: a bounded queue between the bus callback and MCAP.

The bus callback only enqueues (never blocks, never touches the file); one thread
validates, writes and flushes. A full queue counts the sample as overflow in the summary.
"""

from __future__ import annotations

import logging
import queue
import threading

from skyhold.supervisor.recorder import McapRecorder, RawSample, Summary

log = logging.getLogger("skyhold.supervisor.recorder")

#: samples held between the bus and the writer: ~100 s of 1 kHz telemetry
DEFAULT_QUEUE = 100_000


class RecorderThread:
    """Runs a :class:`McapRecorder` on its own thread; ``submit`` is thread-safe."""

    def __init__(self, recorder: McapRecorder, max_queue: int = DEFAULT_QUEUE) -> None:
        self._rec = recorder
        self._q: queue.Queue[RawSample | None] = queue.Queue(maxsize=max_queue)
        self._overflow = 0
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    def submit(self, sample: RawSample) -> None:
        """Enqueue one sample; called from the bus's callback thread."""
        try:
            self._q.put_nowait(sample)
        except queue.Full:
            self._overflow += 1

    @property
    def backlog(self) -> int:
        return self._q.qsize()

    @property
    def error(self) -> BaseException | None:
        """The exception that stopped the writer thread, if any."""
        return self._error

    def _run(self) -> None:
        rec = self._rec
        try:
            while True:
                try:
                    item = self._q.get(timeout=0.1)
                except queue.Empty:
                    rec.tick()
                    continue
                if item is None:
                    return
                rec.write(item)
                rec.tick()
        except BaseException as exc:  # keep the reason for stop(); the file stays valid
            self._error = exc
            log.exception("recorder writer thread failed")

    def stop(self, timeout: float = 10.0) -> Summary:
        """Write everything queued, finish the file and return the summary."""
        while self._thread.is_alive():
            try:
                self._q.put(None, timeout=0.1)
                break
            except queue.Full:
                continue
        self._thread.join(timeout)
        self._rec.count_overflow(self._overflow)
        self._overflow = 0
        return self._rec.close()
