"""``skyhold supervisor replay RUN.mcap --speed N`` onto a real Zenoh bus, end to end.

A recording with two topics and an uneven time line (a burst, a 400 ms pause, a burst) is
replayed by a real process; a subscriber on the bus checks every message arrives, in
order, with the pauses divided by the speed.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skyhold import bus
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.recorder import McapRecorder, RawSample

from .factories import sample, telemetry

T0 = 1_700_000_000_000_000_000
UNIT = "t1"
SPEED = 2.0
PAUSE_NS = 400_000_000
STEP_NS = 10_000_000


def _times() -> list[int]:
    """Receive times (ns): 20 samples 10 ms apart, a 400 ms pause, 20 more."""
    first = [T0 + i * STEP_NS for i in range(20)]
    return first + [first[-1] + PAUSE_NS + i * STEP_NS for i in range(20)]


def _heartbeat(seq: int, stamp_ns: int) -> m.Heartbeat:
    return m.Heartbeat(stamp_ns=stamp_ns, seq=seq, service="bridge", unit=UNIT, host="h",
                       pid=1, uptime_s=1.0, state="ok", detail="", version="0")  # fmt: skip


def _record(folder: Path) -> Path:
    rec = McapRecorder(folder, "run", MessageCatalog())
    tel_key, hb_key = keys.BRIDGE_TELEMETRY.key(UNIT), keys.BRIDGE_HEARTBEAT.key(UNIT)
    for i, t in enumerate(_times()):
        rec.write(sample(tel_key, telemetry(i, t, psi=i * 0.01), t))
        if i % 10 == 5:
            rec.write(sample(hb_key, _heartbeat(i // 10, t + 1), t + 1))
    # an invalid sample goes to /_invalid, which replay must skip
    rec.write(RawSample(tel_key, b'{"seq": "x"}', "skyhold.McuTelemetry", _times()[-1] + 1))
    summary = rec.close()
    assert summary.invalid == 1
    return folder / "run.mcap"


def _replay(mcap: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    """``skyhold supervisor replay MCAP --unit t1 EXTRA...`` as a real process."""
    cmd = [sys.executable, "-m", "skyhold", "supervisor", "replay", str(mcap), "--unit", UNIT]
    return subprocess.run([*cmd, *extra], capture_output=True, text=True, timeout=30)


@pytest.mark.timeout(60)
def test_replay_onto_a_real_bus_keeps_order_and_pacing(
    tmp_path: Path, bus_factory: Any, endpoint: str
) -> None:
    mcap = _record(tmp_path)
    role = keys.Role("listener", subscribes=(keys.BRIDGE_TELEMETRY, keys.BRIDGE_HEARTBEAT))
    listener: bus.Bus = bus_factory.open(role, listen=endpoint, unit=UNIT)
    got: list[tuple[float, str, Any]] = []
    lock = threading.Lock()
    done = threading.Event()

    def keep(kind: str) -> Any:
        def cb(msg: Any) -> None:
            with lock:
                got.append((time.monotonic(), kind, msg))
                if len(got) == 44:
                    done.set()

        return cb

    listener.subscribe(keys.BRIDGE_TELEMETRY, keep("tel"))
    listener.subscribe(keys.BRIDGE_HEARTBEAT, keep("hb"))
    proc = _replay(mcap, "--speed", str(SPEED), "--connect", endpoint)
    assert proc.returncode == 0, proc.stderr
    assert "replayed 44 messages" in proc.stdout  # 40 telemetry + 4 heartbeats, no invalid
    done.wait(2.0)
    with lock:
        rows = list(got)
    tel = [(t, msg) for t, kind, msg in rows if kind == "tel"]
    hbs = [msg for _, kind, msg in rows if kind == "hb"]
    assert [msg.seq for _, msg in tel] == list(range(40))
    assert [msg.psi for _, msg in tel] == [i * 0.01 for i in range(40)]
    assert [h.seq for h in hbs] == [0, 1, 2, 3]
    assert [msg.stamp_ns for _, msg in tel] == _times()  # payloads unchanged
    # pacing: recorded receive times / SPEED
    arrivals = np.array([t for t, _ in tel])
    recorded = (np.array(_times()) - T0) / 1e9 / SPEED
    gaps = np.diff(arrivals)
    assert abs(gaps[19] - PAUSE_NS / 1e9 / SPEED) < 0.05, gaps[19]  # the pause, halved
    span = arrivals[-1] - arrivals[0]
    assert abs(span - recorded[-1]) < 0.08, (span, recorded[-1])
    # each arrival within 60 ms of its due time (relative to the first)
    lateness = (arrivals - arrivals[0]) - recorded
    assert np.max(np.abs(lateness)) < 0.06, lateness


@pytest.mark.timeout(60)
def test_replay_with_nobody_on_the_bus_waits_then_warns_and_bad_flags_are_refused(
    tmp_path: Path, endpoint: str
) -> None:
    mcap = _record(tmp_path)
    t0 = time.monotonic()
    alone = _replay(mcap, "--speed", "50", "--connect", endpoint, "--wait-peer", "1")
    waited = time.monotonic() - t0
    assert alone.returncode == 0, alone.stderr
    assert "no peer or router reached in 1 s" in alone.stderr
    assert "replayed 44 messages" in alone.stdout
    assert waited > 1.0  # it did wait for a peer first
    for bad, why in (
        (["--speed", "0"], "must be greater than 0"),
        (["--speed", "nan"], "is not a finite number"),
        (["--wait-peer", "-1"], "must not be negative"),
    ):
        refused = _replay(mcap, *bad)
        assert refused.returncode == 2, (bad, refused.stderr)
        line = refused.stderr.strip()
        assert "\n" not in line and bad[0] in line and why in line, line
        assert "Traceback" not in refused.stderr
