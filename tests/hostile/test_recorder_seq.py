"""Issue #12 item 9: one injected large seq inflated the recorder's drop counter to 65 M."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path
from typing import Any

from skyhold.schemas import keys
from skyhold.supervisor import loadgen
from skyhold.supervisor.recorder import MAX_SEQ_GAP
from tests.supervisor.test_record_process import UNIT, _seqs, _start_recorder, _wait_until_recording


def test_an_injected_large_seq_is_a_reset_not_millions_of_drops(
    bus_factory: Any, endpoint: str, tmp_path: Path
) -> None:
    proc = _start_recorder(tmp_path, endpoint, "--json", str(tmp_path / "s.json"))
    try:
        session = bus_factory.open(loadgen.ROLE, listen=endpoint, unit=UNIT)
        _wait_until_recording(session, tmp_path / "run.mcap")
        pub = session.publisher(keys.BRIDGE_TELEMETRY, reliable_block=True)
        seqs = [*range(10), 12, 65_000_000, *range(13, 20)]  # 1 real gap of 2, 1 injection
        for seq in seqs:
            pub.put(loadgen.telemetry(seq, time.time_ns()))
            time.sleep(0.01)
        key = session.key(keys.BRIDGE_TELEMETRY)
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and 19 not in _seqs(tmp_path / "run.mcap", key):
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert proc.returncode == 0, err.decode()
    topic = json.loads((tmp_path / "s.json").read_text())["topics"][key]
    assert topic["messages"] == len(seqs)
    assert topic["drops"] == 2, topic  # 10 and 11; the jump is not counted as drops
    assert topic["seq_resets"] == 1, topic
    assert MAX_SEQ_GAP < 65_000_000 - 12
