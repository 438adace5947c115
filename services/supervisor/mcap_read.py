"""Read skyhold MCAP files, also truncated ones (a recorder killed mid-write).

Built on the official ``mcap`` ``StreamReader``: records are read in file order; when the
file ends early or a record is damaged, reading stops there and :attr:`TolerantReader.damage`
says why. Everything before the damage is returned.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk


@dataclass(frozen=True, slots=True)
class McapMessage:
    """One message with its channel's topic and schema name."""

    topic: str
    schema: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


class TolerantReader:
    """Iterate the messages of one MCAP file in file order, stopping at damage.

    ``progress(done_bytes, total_bytes)`` is called after every chunk.
    """

    def __init__(self, path: Path, progress: Callable[[int, int], None] | None = None) -> None:
        self.path = path
        self.damage: str | None = None  #: why reading stopped early, None if the file is whole
        self.total_bytes = os.path.getsize(path)
        self._progress = progress

    def __iter__(self) -> Iterator[McapMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        footer_seen = False

        def emit(rec: object) -> McapMessage | None:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    return None
                sc = schemas.get(ch.schema_id)
                return McapMessage(
                    ch.topic, sc.name if sc else "", rec.log_time, rec.publish_time, rec.data
                )
            return None

        with open(self.path, "rb") as f:
            reader = StreamReader(f, emit_chunks=True, validate_crcs=True)
            try:
                for rec in reader.records:
                    if isinstance(rec, Chunk):
                        for inner in breakup_chunk(rec, validate_crc=True):
                            m = emit(inner)
                            if m is not None:
                                yield m
                        if self._progress is not None:
                            self._progress(f.tell(), self.total_bytes)
                    else:
                        footer_seen = footer_seen or isinstance(rec, Footer)
                        m = emit(rec)
                        if m is not None:
                            yield m
            except Exception as exc:  # EndOfFile, CRC mismatch, bad record...
                self.damage = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                return
        if not footer_seen:
            self.damage = "no footer (file not finished)"
        if self._progress is not None:
            self._progress(self.total_bytes, self.total_bytes)
