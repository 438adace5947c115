"""Recorder core: raw bus samples -> MCAP files with JSON Schema channels (no bus I/O).

Every sample carries the Zenoh key, the payload bytes, the schema name (from the Zenoh
encoding) and the receive time. The recorder:

* validates the payload against its schema through a :class:`SchemaCatalog`; a sample
  that fails (bad JSON, wrong fields, unknown schema name) is counted, logged once per
  topic and written to the ``/_invalid`` channel (schema :data:`INVALID_SCHEMA_NAME`,
  the original payload base64-encoded) so it is never mistaken for a valid message;
* registers a schema and a channel (topic = the Zenoh key) the first time a topic
  appears, and refuses (counts, drops) a sample whose schema differs from the one its
  topic was first seen with;
* writes with zstd chunks; ``log_time`` = receive time, ``publish_time`` = the message's
  own ``stamp_ns`` (receive time if it has none);
* finishes the open chunk and flushes the file at least every ``flush_interval_s``
  (default 0.5 s), so a crash loses at most that much;
* splits files by size and/or duration; counts sequence gaps per topic as drops.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any, NamedTuple, Protocol

from mcap.writer import CompressionType, Writer

from skyhold.schemas.messages import BATCH_OF, split_batch

log = logging.getLogger("skyhold.supervisor.recorder")

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
INVALID_TOPIC = "/_invalid"
INVALID_SCHEMA_NAME = "skyhold.InvalidMessage"
INVALID_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": INVALID_SCHEMA_NAME,
    "description": "A bus sample that failed validation against its declared schema.",
    "type": "object",
    "properties": {
        "key": {"type": "string", "description": "Zenoh key the sample arrived on"},
        "schema": {"type": "string", "description": "schema name it claimed ('' if none)"},
        "error": {"type": "string", "description": "why it was rejected"},
        "payload_b64": {"type": "string", "description": "original payload, base64"},
    },
    "required": ["key", "schema", "error", "payload_b64"],
}


class RecorderError(RuntimeError):
    """The recorder cannot start or write (e.g. unwritable folder)."""


@dataclass(frozen=True, slots=True)
class RawSample:
    """One sample as received from the bus."""

    key: str  #: Zenoh key expression, e.g. ``skyhold/u1/mcu/telemetry``
    payload: bytes  #: payload bytes as on the bus
    schema: str | None  #: schema name carried by the Zenoh encoding, None if absent
    recv_ns: int  #: receive time, ns since the Unix epoch


class Decoded(NamedTuple):
    """A validated message, ready for MCAP (a tuple: built once per recorded message)."""

    json_bytes: bytes  #: the message as JSON (MCAP message encoding ``json``)
    stamp_ns: int | None  #: the message's own time, ns since the Unix epoch
    seq: int | None  #: sequence number, if the message streams


class SchemaCatalog(Protocol):
    """What the recorder needs to know about bus message types."""

    def json_schema(self, name: str) -> bytes | None:
        """JSON Schema text for a schema name, None if the name is unknown."""

    def decode(self, name: str, payload: bytes) -> Decoded:
        """Validate a payload of that schema; raise ``ValueError`` if it does not conform."""

    def decode_struct(self, name: str, payload: bytes) -> Any:
        """The typed message of a payload of that schema; ``ValueError`` as :meth:`decode`.
        (The recorder's fast path: it reads ``stamp_ns`` and ``seq`` itself.)"""

    def decoder(self, name: str) -> Callable[[bytes], Any]:
        """:meth:`decode_struct` for one known schema, as a function (raises ValueError)."""


#: A forward sequence jump above this many messages (more than 10 s of the 1 kHz
#: telemetry) counts as a sequence reset, not as that many drops.
MAX_SEQ_GAP = 10_000


@dataclass
class TopicStats:
    """Per-topic counters of one recording."""

    schema: str
    messages: int = 0  #: valid messages written
    drops: int = 0  #: messages missing according to sequence-number gaps
    invalid: int = 0  #: samples that failed their schema
    wrong_type: int = 0  #: samples refused because the topic changed schema
    #: forward jumps beyond MAX_SEQ_GAP: a restarted or foreign publisher, not drops
    seq_resets: int = 0
    first_ns: int = 0
    last_ns: int = 0
    last_seq: int | None = None


@dataclass
class Summary:
    """End-of-recording summary (also written as MCAP metadata ``skyhold.summary``)."""

    files: list[str] = field(default_factory=list)
    topics: dict[str, TopicStats] = field(default_factory=dict)
    invalid: int = 0  #: samples that failed validation (all topics)
    wrong_type: int = 0  #: samples refused for a changed type
    queue_overflow: int = 0  #: samples lost because the recorder's queue was full
    first_ns: int = 0
    last_ns: int = 0

    @property
    def messages(self) -> int:
        return sum(t.messages for t in self.topics.values())

    @property
    def drops(self) -> int:
        return sum(t.drops for t in self.topics.values())

    @property
    def duration_s(self) -> float:
        return (self.last_ns - self.first_ns) / 1e9 if self.last_ns > self.first_ns else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "files": list(self.files),
            "duration_s": self.duration_s,
            "messages": self.messages,
            "drops": self.drops,
            "invalid": self.invalid,
            "wrong_type": self.wrong_type,
            "queue_overflow": self.queue_overflow,
            "topics": {
                k: {f: v for f, v in asdict(t).items() if f not in ("last_seq",)}
                for k, t in sorted(self.topics.items())
            },
        }

    def to_text(self) -> str:
        lines = [
            f"recorded {self.messages} messages in {self.duration_s:.1f} s "
            f"to {len(self.files)} file(s): {', '.join(self.files)}",
            f"drops (sequence gaps) {self.drops}, invalid {self.invalid}, "
            f"wrong type {self.wrong_type}, queue overflow {self.queue_overflow}",
        ]
        width = max((len(k) for k in self.topics), default=5)
        for key, t in sorted(self.topics.items()):
            lines.append(
                f"  {key:<{width}}  {t.messages:>8} msgs  {t.drops:>5} drops  "
                f"{t.invalid:>4} invalid  [{t.schema}]"
            )
        return "\n".join(lines)


def check_writable(folder: Path) -> None:
    """Create ``folder`` if needed and prove a file can be written there; else raise
    :class:`RecorderError` (call before subscribing to anything)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".skyhold-probe-{os.getpid()}"
        with open(probe, "wb") as f:
            f.write(b"x")
        probe.unlink()
    except OSError as exc:
        raise RecorderError(f"cannot write recordings to {folder}: {exc.strerror or exc}") from exc


@dataclass
class _OpenFile:
    path: Path
    stream: IO[bytes]
    writer: Writer
    opened_ns: int
    schema_ids: dict[str, int] = field(default_factory=dict)
    channel_ids: dict[str, int] = field(default_factory=dict)


class McapRecorder:
    """Writes :class:`RawSample` s to MCAP; single-threaded (call from one writer thread).

    ``split_bytes`` / ``split_s``: start a new file once the current one exceeds that many
    bytes on disk or seconds of receive time (0 = never). Files are ``NAME.mcap`` without
    splitting, ``NAME_000.mcap``, ``NAME_001.mcap``... with it.
    """

    def __init__(
        self,
        folder: Path,
        name: str,
        catalog: SchemaCatalog,
        *,
        split_bytes: int = 0,
        split_s: float = 0.0,
        flush_interval_s: float = 0.5,
        chunk_size: int = 1 << 20,
        metadata: dict[str, str] | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        check_writable(folder)
        self._folder = folder
        self._name = name
        self._catalog = catalog
        self._split_bytes = split_bytes
        self._split_ns = int(split_s * 1e9)
        self._flush_ns = int(flush_interval_s * 1e9)
        self._chunk_size = chunk_size
        self._metadata = dict(metadata or {})
        self._clock = clock_ns
        self._file: _OpenFile | None = None
        self._index = 0
        self._last_flush = clock_ns()
        self._warned: set[str] = set()
        #: key -> (schema, decode, channel id, stats) of topics seen valid in this file
        self._hot: dict[str, tuple[str, Callable[[bytes], Any], int, TopicStats]] = {}
        self.summary = Summary()
        self._open_next(first_ns=0)

    # ---- file management -------------------------------------------------------------
    def _path_for(self, index: int) -> Path:
        split = self._split_bytes > 0 or self._split_ns > 0
        return self._folder / (f"{self._name}_{index:03d}.mcap" if split else f"{self._name}.mcap")

    def _open_next(self, first_ns: int) -> None:
        path = self._path_for(self._index)
        self._index += 1
        try:
            stream = open(path, "wb")  # noqa: SIM115 - closed in _close_file
        except OSError as exc:
            raise RecorderError(f"cannot create {path}: {exc.strerror or exc}") from exc
        writer = Writer(stream, chunk_size=self._chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="", library="skyhold-supervisor")
        if self._metadata:
            writer.add_metadata("skyhold", self._metadata)
        self._file = _OpenFile(path, stream, writer, opened_ns=first_ns)
        self._hot.clear()  # channel ids are per file
        self.summary.files.append(str(path))

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        f.writer.add_metadata(
            "skyhold.summary", {k: json.dumps(v) for k, v in self.summary.to_dict().items()}
        )
        f.writer.finish()  # type: ignore[no-untyped-call]
        f.stream.close()
        self._file = None

    def _channel(self, f: _OpenFile, topic: str, schema: str, schema_text: bytes) -> int:
        cid = f.channel_ids.get(topic)
        if cid is None:
            sid = f.schema_ids.get(schema)
            if sid is None:
                sid = f.writer.register_schema(schema, SCHEMA_ENCODING, schema_text)
                f.schema_ids[schema] = sid
            cid = f.writer.register_channel(topic, MESSAGE_ENCODING, sid)
            f.channel_ids[topic] = cid
        return cid

    def _maybe_split(self, recv_ns: int) -> None:
        f = self._file
        assert f is not None
        if f.opened_ns == 0:
            f.opened_ns = recv_ns
        too_big = self._split_bytes > 0 and f.stream.tell() >= self._split_bytes
        too_long = self._split_ns > 0 and recv_ns - f.opened_ns >= self._split_ns
        if too_big or too_long:
            self._close_file()
            self._open_next(first_ns=recv_ns)

    # ---- samples ---------------------------------------------------------------------
    def _warn_once(self, tag: str, msg: str, *args: object) -> None:
        if tag not in self._warned:
            self._warned.add(tag)
            log.warning(msg, *args)

    def _write_invalid(self, s: RawSample, error: str) -> None:
        f = self._file
        assert f is not None
        cid = self._channel(
            f, INVALID_TOPIC, INVALID_SCHEMA_NAME, json.dumps(INVALID_SCHEMA).encode()
        )
        body = {
            "key": s.key,
            "schema": s.schema or "",
            "error": error,
            "payload_b64": base64.b64encode(s.payload).decode("ascii"),
        }
        f.writer.add_message(cid, s.recv_ns, json.dumps(body).encode(), s.recv_ns)

    def write(self, s: RawSample) -> None:
        """Validate and record one sample (or count it as invalid / wrong type).

        A batch (a schema in :data:`~skyhold.schemas.messages.BATCH_OF`, e.g. the bridge's
        ``skyhold.McuTelemetryBatch``) is recorded as one MCAP message per sample on its
        key, with the samples' schema, exactly as if they had come one by one; a batch that
        cannot be split is recorded as one invalid sample of that schema.
        """
        if self._split_bytes or self._split_ns:
            self._maybe_split(s.recv_ns)
        hot = self._hot.get(s.key)
        if hot is not None and hot[0] == s.schema:  # a known topic: the short way
            _, decode, cid, stats = hot
            try:
                msg = decode(s.payload)
            except ValueError:
                pass  # the long way counts and keeps it
            else:
                self._add(cid, stats, s.payload, s.recv_ns, msg.stamp_ns, msg.seq)
                return
        name = s.schema or ""
        sample_schema = BATCH_OF.get(name)
        if sample_schema is None:
            self._write_one(s.key, s.payload, name, s.recv_ns)
            return
        parts = split_batch(s.payload)
        if parts is None:
            self._write_one(s.key, s.payload, sample_schema, s.recv_ns, "not a batch of samples")
            return
        self._write_batch(s.key, sample_schema, parts, s.recv_ns)

    def _write_batch(self, key: str, name: str, parts: list[bytes], recv_ns: int) -> None:
        """Record the samples of one batch (their JSON, ``name``: their schema), in order:
        each validated on its own and written unchanged, as if they had come one by one."""
        for part in parts:
            hot = self._hot.get(key)
            if hot is not None and hot[0] == name:
                _, decode, cid, stats = hot
                try:
                    msg = decode(part)
                except ValueError:
                    pass
                else:
                    self._add(cid, stats, part, recv_ns, msg.stamp_ns, msg.seq)
                    continue
            self._write_one(key, part, name, recv_ns)  # the first, or a bad one

    def _write_one(
        self,
        key: str,
        payload: bytes,
        name: str,
        recv_ns: int,
        error: str = "",
    ) -> None:
        """Record one message."""
        f = self._file
        assert f is not None
        summ = self.summary
        if summ.first_ns == 0:
            summ.first_ns = recv_ns
        if recv_ns > summ.last_ns:
            summ.last_ns = recv_ns
        stats = summ.topics.get(key)
        if stats is not None and stats.schema != name:
            stats.wrong_type += 1
            summ.wrong_type += 1
            self._warn_once(
                f"type:{key}",
                "refusing %s: topic changed type from %s to %s",
                key,
                stats.schema,
                name,
            )
            return
        if stats is None:
            stats = summ.topics[key] = TopicStats(schema=name, first_ns=recv_ns)
        cid = f.channel_ids.get(key) if not error else None
        try:
            if error or not name:
                raise ValueError(error or "no schema name")
            obj = self._catalog.decode_struct(name, payload)
            stamp = getattr(obj, "stamp_ns", None)
            seq = getattr(obj, "seq", None)
            if stamp is None:  # not a skyhold message (foxglove.CompressedImage): its stamp
                msg = self._catalog.decode(name, payload)
                stamp, seq = msg.stamp_ns, msg.seq
            if cid is None:
                schema_text = self._catalog.json_schema(name) if name else None
                if schema_text is None:
                    raise ValueError(f"unknown schema {name!r}" if name else "no schema name")
                cid = self._channel(f, key, name, schema_text)
        except ValueError as exc:
            stats.invalid += 1
            summ.invalid += 1
            self._warn_once(f"invalid:{key}", "invalid message on %s: %s", key, exc)
            self._write_invalid(RawSample(key, payload, name or None, recv_ns), str(exc))
            return
        if isinstance(getattr(obj, "stamp_ns", None), int) and hasattr(obj, "seq"):
            # a streaming skyhold message: the next ones on this key take the short way
            self._hot[key] = (name, self._catalog.decoder(name), cid, stats)
        if stamp is None or stamp < 0:
            stamp = recv_ns
        self._add(cid, stats, payload, recv_ns, stamp, seq)

    def _add(
        self,
        cid: int,
        stats: TopicStats,
        payload: bytes,
        recv_ns: int,
        stamp: int,
        seq: int | None,
    ) -> None:
        """Write one valid message unchanged and count it (gaps in ``seq`` are drops)."""
        assert self._file is not None
        self._file.writer.add_message(cid, recv_ns, payload, stamp, stats.messages)
        stats.messages += 1
        stats.last_ns = recv_ns
        summ = self.summary
        if summ.first_ns == 0:
            summ.first_ns = recv_ns
        if recv_ns > summ.last_ns:
            summ.last_ns = recv_ns
        if seq is not None:
            last = stats.last_seq
            if last is not None and seq > last + 1:
                gap = seq - last - 1
                if gap > MAX_SEQ_GAP:  # one injected or restarted seq is not 65 M drops
                    stats.seq_resets += 1
                else:
                    stats.drops += gap
            stats.last_seq = seq  # a lower number (publisher restart) just resyncs

    def count_overflow(self, n: int = 1) -> None:
        """Account samples the caller lost before they reached the recorder."""
        self.summary.queue_overflow += n

    def tick(self) -> None:
        """Flush the open chunk to disk if the flush interval has passed."""
        now = self._clock()
        if now - self._last_flush >= self._flush_ns and self._file is not None:
            self._file.writer.flush()  # type: ignore[no-untyped-call]
            self._last_flush = now

    def close(self) -> Summary:
        """Finish the file (summary, indexes, footer) and return the summary."""
        self._close_file()
        return self.summary
