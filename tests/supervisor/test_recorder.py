"""Recorder core: real MCAP files read back with the official mcap reader."""

from __future__ import annotations

import json
import os
from pathlib import Path

import msgspec
import pytest
from mcap.reader import make_reader

from skyhold.supervisor import loadgen
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.mcap_read import TolerantReader
from skyhold.supervisor.recorder import (
    INVALID_TOPIC,
    McapRecorder,
    RawSample,
    RecorderError,
    check_writable,
)

from .factories import TELEMETRY, sample, telemetry

KEY = "skyhold/u1/mcu/telemetry"
T0 = 1_700_000_000_000_000_000


def _read(path: Path) -> list[tuple[str, str, str, int, int, bytes]]:
    with open(path, "rb") as f:
        r = make_reader(f)
        return [
            (
                ch.topic,
                sc.name if sc else "",
                sc.encoding if sc else "",
                m.log_time,
                m.publish_time,
                m.data,
            )
            for sc, ch, m in r.iter_messages(log_time_order=False)
        ]


def test_records_json_schema_channels_with_times(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "run", MessageCatalog())
    for i in range(50):
        rec.write(sample(KEY, telemetry(i, T0 + i * 1_000_000), T0 + i * 1_000_000 + 123))
    summary = rec.close()
    rows = _read(tmp_path / "run.mcap")
    assert len(rows) == 50 == summary.messages == summary.topics[KEY].messages
    topic, schema, enc, log_t, pub_t, data = rows[7]
    assert (topic, schema, enc) == (KEY, TELEMETRY, "jsonschema")
    assert pub_t == T0 + 7_000_000 and log_t == pub_t + 123
    assert json.loads(data)["seq"] == 7
    with open(tmp_path / "run.mcap", "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s is not None
        (ch,) = [c for c in s.channels.values() if c.topic == KEY]
        assert ch.message_encoding == "json"
        sch = s.schemas[ch.schema_id]
        assert json.loads(sch.data)["title"] == TELEMETRY
        # chunks are zstd compressed
        assert {ci.compression for ci in s.chunk_indexes} == {"zstd"}
        meta = {m.name: m.metadata for m in r.iter_metadata()}
        assert json.loads(meta["skyhold.summary"]["messages"]) == 50


def test_sequence_gaps_counted_as_drops(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "gaps", MessageCatalog())
    for i in [0, 1, 2, 5, 6, 10]:  # 3,4 and 7,8,9 missing
        rec.write(sample(KEY, telemetry(i, T0 + i), T0 + i))
    rec.write(sample(KEY, telemetry(0, T0 + 20), T0 + 20))  # publisher restart: no drop
    rec.write(sample(KEY, telemetry(1, T0 + 21), T0 + 21))
    s = rec.close()
    assert s.topics[KEY].drops == 5 and s.drops == 5 and s.messages == 8


def test_wrong_schema_message_is_counted_and_kept_apart(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "bad", MessageCatalog())
    rec.write(sample(KEY, telemetry(0, T0), T0))
    bad = RawSample(KEY, b'{"seq": 1, "stamp_ns": 5, "psi": "north"}', TELEMETRY, T0 + 1)
    rec.write(bad)
    rec.write(RawSample(KEY, b"not json", TELEMETRY, T0 + 2))
    rec.write(RawSample("skyhold/u1/x/y", b"{}", "skyhold.NoSuchType", T0 + 3))
    s = rec.close()
    assert s.invalid == 3 and s.topics[KEY].invalid == 2 and s.topics[KEY].messages == 1
    rows = _read(tmp_path / "bad.mcap")
    valid = [r for r in rows if r[0] == KEY]
    invalid = [json.loads(r[5]) for r in rows if r[0] == INVALID_TOPIC]
    assert len(valid) == 1 and len(invalid) == 3
    assert invalid[0]["key"] == KEY and invalid[0]["schema"] == TELEMETRY
    assert "psi" in invalid[0]["error"] or "Expected" in invalid[0]["error"]
    assert invalid[2]["error"].startswith("unknown schema")


def test_topic_that_changes_type_is_refused(tmp_path: Path) -> None:
    from skyhold.schemas import messages as m

    rec = McapRecorder(tmp_path, "types", MessageCatalog())
    rec.write(sample(KEY, telemetry(0, T0), T0))
    hb = m.Heartbeat(
        seq=0,
        stamp_ns=T0,
        service="bridge",
        unit="u1",
        host="h",
        pid=1,
        uptime_s=1.0,
        state="ok",
        detail="",
        version="0",
    )
    rec.write(sample(KEY, hb, T0 + 1))
    s = rec.close()
    assert s.wrong_type == 1 and s.topics[KEY].messages == 1
    assert [r[1] for r in _read(tmp_path / "types.mcap")] == [TELEMETRY]


def test_split_by_size_and_duration(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "sz", MessageCatalog(), split_bytes=20_000, chunk_size=4_000)
    for i in range(2000):
        rec.write(sample(KEY, telemetry(i, T0 + i * 10**6), T0 + i * 10**6))
    s = rec.close()
    assert len(s.files) >= 3
    assert all(Path(f).name.startswith("sz_") for f in s.files)
    total = sum(len(_read(Path(f))) for f in s.files)
    assert total == 2000 == s.messages
    # duration split: 2 s of data, 0.5 s per file
    rec = McapRecorder(tmp_path / "d", "dur", MessageCatalog(), split_s=0.5)
    for i in range(2000):
        rec.write(sample(KEY, telemetry(i, T0 + i * 10**6), T0 + i * 10**6))
    s = rec.close()
    assert len(s.files) == 4
    assert [len(_read(Path(f))) for f in s.files] == [500, 500, 500, 500]


def test_flush_interval_makes_data_readable_before_close(tmp_path: Path) -> None:
    now = [0]
    rec = McapRecorder(
        tmp_path, "fl", MessageCatalog(), flush_interval_s=0.5, clock_ns=lambda: now[0]
    )
    for i in range(100):
        rec.write(sample(KEY, telemetry(i, T0 + i), T0 + i))
    rec.tick()  # not yet due: nothing but the header on disk
    assert sum(1 for _ in TolerantReader(tmp_path / "fl.mcap")) == 0
    now[0] = 600_000_000
    rec.tick()
    reader = TolerantReader(tmp_path / "fl.mcap")
    assert sum(1 for _ in reader) == 100
    assert reader.damage is not None  # still open: no footer yet
    rec.close()


def test_unwritable_folder_fails_before_start(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecorderError, match="cannot write"):
        check_writable(blocker / "sub")  # a path below a regular file
    with pytest.raises(RecorderError):
        McapRecorder(Path("/proc/skyhold-no-such-dir"), "x", MessageCatalog())  # even as root
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        if not os.access(ro, os.W_OK):  # permissions only bind a non-root user
            with pytest.raises(RecorderError, match="cannot write"):
                check_writable(ro)
    finally:
        os.chmod(ro, 0o700)


def test_a_telemetry_batch_is_recorded_as_one_message_per_sample(tmp_path: Path) -> None:
    """The bridge's McuTelemetryBatch: the MCAP holds the same per-sample McuTelemetry
    channel as without batching (Foxglove and analyze read it unchanged); a bad sample in a
    batch goes to /_invalid and its neighbours are kept; gaps still count as drops."""
    batch_schema = "skyhold.McuTelemetryBatch"

    def batch(seqs: list[int], *extra: bytes) -> RawSample:
        parts = [msgspec.json.encode(telemetry(i, T0 + i * 1_000_000)) for i in seqs]
        body = b",".join([*parts, *extra])
        payload = b'{"stamp_ns":%d,"seq":0,"samples":[%s]}' % (T0, body)
        return RawSample(KEY, payload, batch_schema, T0 + seqs[-1] * 1_000_000 + 500)

    rec = McapRecorder(tmp_path, "batch", MessageCatalog())
    rec.write(batch(list(range(10))))
    rec.write(sample(KEY, telemetry(10, T0 + 10_000_000), T0 + 10_000_100))  # a single one
    rec.write(batch([11, 12], b'{"seq": "not a number"}'))
    rec.write(batch([15, 16]))  # 13, 14 missing
    rec.write(RawSample(KEY, b"[1, 2", batch_schema, T0 + 20_000_000))  # not even a batch
    s = rec.close()
    rows = _read(tmp_path / "batch.mcap")
    tel = [r for r in rows if r[0] == KEY]
    assert {(r[1], r[2]) for r in tel} == {(TELEMETRY, "jsonschema")}
    assert [json.loads(r[5])["seq"] for r in tel] == [*range(13), 15, 16]
    assert [r[4] for r in tel] == [T0 + i * 1_000_000 for i in [*range(13), 15, 16]]
    assert tel[0][5] == msgspec.json.encode(telemetry(0, T0))  # the sample's own JSON
    invalid = [json.loads(r[5]) for r in rows if r[0] == INVALID_TOPIC]
    assert [i["schema"] for i in invalid] == [TELEMETRY, TELEMETRY]
    t = s.topics[KEY]
    assert (t.messages, t.invalid, t.drops, t.wrong_type, t.schema) == (15, 2, 2, 0, TELEMETRY)


def test_a_batch_on_a_key_of_another_type_is_refused_sample_by_sample(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "wt", MessageCatalog())
    rec.write(sample(KEY, loadgen.target(0, T0), T0))  # the key is a target key now
    parts = b",".join(msgspec.json.encode(telemetry(i, T0 + i)) for i in range(3))
    payload = b'{"stamp_ns":%d,"seq":0,"samples":[%s]}' % (T0, parts)
    rec.write(RawSample(KEY, payload, "skyhold.McuTelemetryBatch", T0 + 5))
    s = rec.close()
    assert (s.topics[KEY].messages, s.topics[KEY].wrong_type, s.wrong_type) == (1, 3, 3)


def test_an_oversized_batch_is_kept_whole_as_invalid_not_unpacked(tmp_path: Path) -> None:
    """A rogue peer's batch of more than MAX_BATCH_SAMPLES samples: the typed decode refuses
    it, split_batch does not split it, and the recorder keeps its bytes on /_invalid."""
    from skyhold.schemas.messages import MAX_BATCH_SAMPLES, McuTelemetryBatch, split_batch

    def payload(n: int) -> bytes:
        parts = b",".join(msgspec.json.encode(telemetry(i, T0 + i)) for i in range(n))
        return b'{"stamp_ns":%d,"seq":0,"samples":[%s]}' % (T0, parts)

    full, over = payload(MAX_BATCH_SAMPLES), payload(MAX_BATCH_SAMPLES + 1)
    assert len(msgspec.json.decode(full, type=McuTelemetryBatch).samples) == MAX_BATCH_SAMPLES
    assert split_batch(full) is not None and split_batch(over) is None
    with pytest.raises(msgspec.ValidationError):
        msgspec.json.decode(over, type=McuTelemetryBatch)
    rec = McapRecorder(tmp_path, "big", MessageCatalog())
    rec.write(RawSample(KEY, over, "skyhold.McuTelemetryBatch", T0 + 5))
    s = rec.close()
    rows = _read(tmp_path / "big.mcap")
    assert not [r for r in rows if r[0] == KEY]  # nothing unpacked onto the channel
    kept = [json.loads(r[5]) for r in rows if r[0] == INVALID_TOPIC]
    assert len(kept) == 1 and s.topics[KEY].invalid == 1
