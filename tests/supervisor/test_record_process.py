"""The recorder as a real process on a real Zenoh session: SIGTERM, SIGKILL, bad folder."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from skyhold.schemas import keys
from skyhold.supervisor import loadgen
from skyhold.supervisor.mcap_read import TolerantReader

UNIT = "t1"


def _start_recorder(out: Path, endpoint: str, *extra: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "skyhold", "supervisor", "record", "--out", str(out),
           "--name", "run", "--unit", UNIT, "--connect", endpoint, *extra]  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_until_recording(session: Any, path: Path, timeout: float = 20.0) -> None:
    """Publish heartbeats until the recorder has flushed one to disk (the route is up).

    ``timeout`` covers the recorder's start-up (Python, Zenoh), seconds on a loaded host.
    """
    pub = session.publisher(keys.BRIDGE_HEARTBEAT, reliable_block=True)
    from skyhold import bus

    deadline = time.monotonic() + timeout
    seq = 0
    while time.monotonic() < deadline:
        pub.put(bus.heartbeat(loadgen.ROLE, UNIT, seq, time.monotonic()))
        seq += 1
        time.sleep(0.05)
        if path.exists() and any(True for _ in TolerantReader(path)):
            return
    raise AssertionError("recorder did not start recording")


def _seqs(path: Path, topic: str) -> list[int]:
    return [json.loads(msg.data)["seq"] for msg in TolerantReader(path) if msg.topic == topic]


def test_sigterm_finishes_cleanly_with_no_loss_at_nominal_load(
    bus_factory: Any, endpoint: str, tmp_path: Path
) -> None:
    proc = _start_recorder(tmp_path, endpoint, "--json", str(tmp_path / "s.json"))
    try:
        session = bus_factory.open(loadgen.ROLE, listen=endpoint, unit=UNIT)
        _wait_until_recording(session, tmp_path / "run.mcap")
        sent = loadgen.publish_nominal(session, duration_s=3.0)
        # SIGTERM once the last message of each topic is on disk (flushed every 0.5 s): a
        # fixed pause could stop a recorder still behind on a loaded host, in the middle of
        # samples in flight, which are then rightly not recorded
        path = tmp_path / "run.mcap"
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            if all(n - 1 in _seqs(path, key) for key, n in sent.sent.items()):
                break
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert proc.returncode == 0, err.decode()
    summary = json.loads((tmp_path / "s.json").read_text())
    with open(tmp_path / "run.mcap", "rb") as f:  # a finished file: summary and index
        reader = make_reader(f)
        info = reader.get_summary()
        assert info is not None and info.statistics is not None
        counts: dict[str, int] = {}
        for ch_id, n in info.statistics.channel_message_counts.items():
            counts[info.channels[ch_id].topic] = n
        schemas = {info.channels[c].topic: info.schemas[info.channels[c].schema_id].name
                   for c in info.channels}  # fmt: skip
    for key, n in sent.sent.items():
        assert counts[key] == n, (key, counts[key], n)  # every message, none lost
        assert summary["topics"][key]["messages"] == n
        assert summary["topics"][key]["drops"] == 0
        assert _seqs(tmp_path / "run.mcap", key) == list(range(n))
    assert schemas[session.key(keys.BRIDGE_TELEMETRY)] == "skyhold.McuTelemetry"
    assert summary["queue_overflow"] == 0 and summary["invalid"] == 0
    assert b"recorded" in out


def test_sigkill_loses_at_most_the_last_second(
    bus_factory: Any, endpoint: str, tmp_path: Path
) -> None:
    proc = _start_recorder(tmp_path, endpoint)
    try:
        session = bus_factory.open(loadgen.ROLE, listen=endpoint, unit=UNIT)
        path = tmp_path / "run.mcap"
        _wait_until_recording(session, path)
        pub = session.publisher(keys.BRIDGE_TELEMETRY, reliable_block=True)
        stamps: list[int] = []
        t0 = time.monotonic()
        seq = 0
        while time.monotonic() - t0 < 2.5:  # ~1 kHz for 2.5 s
            stamps.append(time.time_ns())
            pub.put(loadgen.telemetry(seq, stamps[-1]))
            seq += 1
            time.sleep(0.001)
        kill_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    finally:
        proc.kill()
    reader = TolerantReader(path)
    got = [json.loads(msg.data)["seq"] for msg in reader if msg.topic.endswith("/telemetry")]
    assert reader.damage is not None  # no footer: it really was killed mid-file
    older = [i for i, s in enumerate(stamps) if s < kill_ns - 1_000_000_000]
    assert len(older) > 500
    assert got[: len(older)] == older  # everything older than 1 s is on disk, in order
    # and the official reader reads the same prefix record by record
    from mcap.stream_reader import StreamReader

    n_official = 0
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f).records:
                n_official += type(rec).__name__ == "Message"
    except Exception:
        pass
    assert n_official >= len(older)


def test_unwritable_folder_fails_before_start(tmp_path: Path) -> None:
    blocker = tmp_path / "f"
    blocker.write_text("")
    t0 = time.monotonic()
    r = subprocess.run(
        [sys.executable, "-m", "skyhold", "supervisor", "record", "--out", str(blocker / "x"),
         "--connect", "tcp/127.0.0.1:9"],
        capture_output=True, timeout=20,
    )  # fmt: skip
    assert r.returncode == 1
    assert b"cannot write recordings" in r.stderr
    assert time.monotonic() - t0 < 10
