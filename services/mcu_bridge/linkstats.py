"""Serial link statistics: counters, throughput and utilisation. Pure, no I/O.

The reader thread owns the ``rx_*``/``frames_*`` counters and the writer thread the
``tx`` ones, so no counter has two writers; :meth:`LinkStats.snapshot` only reads them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from skyhold.schemas import messages as m
from skyhold.schemas.serial_protocol import (
    DecodeError,
    Frame,
    FrameDecoder,
    SequenceTracker,
    TelemetryCounts,
)

#: Bits per byte on an 8N1 UART (start + 8 data + stop).
BITS_PER_BYTE = 10


@dataclass
class LinkStats:
    """Cumulative link counters over every connection of one bridge run."""

    port: str
    baud: int
    frames_good: int = 0
    frames_bad: int = 0
    frames_dropped: int = 0
    frames_tx: int = 0
    bytes_rx: int = 0
    bytes_tx: int = 0
    reconnects: int = 0
    connects: int = 0
    errors: list[int] = field(default_factory=lambda: [0] * len(DecodeError))
    _seq: SequenceTracker = field(default_factory=SequenceTracker)
    _last_t: float | None = None
    _last_rx: int = 0
    _last_tx: int = 0
    seq: int = 0
    #: the decoder :meth:`feed_fast` last saw rejections from, and its counts then
    _decoder: FrameDecoder | None = None
    _seen: list[int] = field(default_factory=list)

    def on_connect(self) -> None:
        """A port was (re)opened: forget the sequence (the peer may have restarted)."""
        if self.connects:
            self.reconnects += 1
        self.connects += 1
        self._seq.reset()

    def feed(self, decoder: FrameDecoder, data: bytes) -> list[Frame]:
        """Decode ``data`` with ``decoder``, counting bytes, good, bad and dropped frames.

        A sequence gap counts as dropped only beyond the frames the decoder rejected in it
        (each of those is already counted bad), so no frame is counted twice.

        Returns the valid frames, in order.
        """
        before = list(decoder.errors)
        frames = decoder.feed(data)
        self.bytes_rx += len(data)
        for i, (now, was) in enumerate(zip(decoder.errors, before, strict=True)):
            if now != was:
                self.errors[i] += now - was
                self.frames_bad += now - was
        for frame in frames:
            self.frames_good += 1
            self.frames_dropped += self._seq.update(frame.seq, frame.rejected_before)
        return frames

    def feed_fast(self, decoder: FrameDecoder, data: bytes) -> list[Frame | TelemetryCounts]:
        """:meth:`feed` through :meth:`FrameDecoder.feed_fast` (TELEMETRY as plain counts),
        with the same counting; the per-cause copy is taken only when a frame was rejected."""
        bad = decoder.rejected_total
        frames = decoder.feed_fast(data)
        self.bytes_rx += len(data)
        if decoder.rejected_total != bad:  # rare: copy the per-cause counts only then
            seen = self._seen if decoder is self._decoder else [0] * len(DecodeError)
            for i, (now, was) in enumerate(zip(decoder.errors, seen, strict=True)):
                if now != was:
                    self.errors[i] += now - was
                    self.frames_bad += now - was
            self._decoder, self._seen = decoder, list(decoder.errors)
        update = self._seq.update
        dropped = 0
        for frame in frames:
            dropped += update(frame.seq, frame.rejected_before)
        self.frames_good += len(frames)
        self.frames_dropped += dropped
        return frames

    def on_tx(self, nbytes: int) -> None:
        """One frame of ``nbytes`` bytes was written."""
        self.frames_tx += 1
        self.bytes_tx += nbytes

    def snapshot(
        self,
        now_s: float,
        stamp_ns: int,
        state: str,
        rtt_s: float | None,
        offset_s: float | None,
        drift_ppm: float | None,
        last_error: str,
    ) -> m.LinkStatus:
        """A LinkStatus; rates are over the time since the previous snapshot (``now_s``: s)."""
        rx, tx = self.bytes_rx, self.bytes_tx
        dt = None if self._last_t is None else now_s - self._last_t
        rx_rate = (rx - self._last_rx) / dt if dt and dt > 0 else 0.0
        tx_rate = (tx - self._last_tx) / dt if dt and dt > 0 else 0.0
        self._last_t, self._last_rx, self._last_tx = now_s, rx, tx
        status = m.LinkStatus(
            stamp_ns=stamp_ns,
            seq=self.seq,
            port=self.port,
            state=state,  # type: ignore[arg-type]
            baud=self.baud,
            frames_good=self.frames_good,
            frames_bad=self.frames_bad,
            frames_dropped=self.frames_dropped,
            frames_tx=self.frames_tx,
            bytes_rx=rx,
            bytes_tx=tx,
            rx_bytes_per_s=max(0.0, rx_rate),
            tx_bytes_per_s=max(0.0, tx_rate),
            utilisation=utilisation(rx_rate, self.baud),
            rtt_s=rtt_s,
            clock_offset_s=offset_s,
            clock_drift_ppm=drift_ppm,
            reconnects=self.reconnects,
            last_error=last_error,
        )
        self.seq += 1
        return status


def utilisation(bytes_per_s: float, baud: int) -> float:
    """Share of an 8N1 link of ``baud`` bit/s used by ``bytes_per_s`` (fraction)."""
    return max(0.0, bytes_per_s) * BITS_PER_BYTE / baud if baud > 0 else 0.0
