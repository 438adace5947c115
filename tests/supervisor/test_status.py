"""Live status: the pure core (state -> text/dict) and ``status --once --json`` on a real bus."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.supervisor import loadgen
from skyhold.supervisor.status import STALE_S, UnitStatus, render

from .factories import telemetry

NOW = 1_700_000_000_000_000_000


def test_render_shows_link_mode_angles_errors_vision_and_faults() -> None:
    st = UnitStatus("isp1")
    st.update(loadgen.link(1, NOW), NOW)
    st.update(telemetry(5, NOW, psi=math.radians(-45), theta=math.radians(45), faults=3), NOW)
    st.update(
        m.McuStatus(seq=1, stamp_ns=NOW, mcu_time_us=1, mode="track", protocol_version=1,
                    firmware_version="1.0", faults=3, fault_names=["gyro_range", "motor_limit"],
                    loop_rate_hz=2000, loop_overruns=0, rx_good=1, rx_bad=0, watchdog_ms=500),
        NOW,
    )  # fmt: skip
    for i in range(31):  # 30 frames/s for one second
        st.update(loadgen.target(i, NOW), NOW - 1_000_000_000 + i * 1_000_000_000 // 30)
    text = render(st, NOW)
    assert "link connected" in text and "mode track" in text
    assert "-45.000" in text and "45.000" in text
    assert "0.100" in text and "-0.200" in text  # track errors 1e-4 / -2e-4 rad in mrad
    assert "FOUND" in text and "30.0 frames/s" in text
    assert "gyro_range, motor_limit" in text
    d = st.to_dict(NOW)
    assert d["mcu"]["stale"] is False and d["faults"]["bits"] == 3
    later = NOW + int((STALE_S + 1) * 1e9)
    assert st.to_dict(later)["mcu"]["stale"] is True
    assert "STALE" in render(st, later)


def test_lost_target_and_empty_state() -> None:
    st = UnitStatus("u")
    assert "no observation" in render(st, NOW) and "link unknown" in render(st, NOW)
    lost = loadgen.target(
        0, NOW, found=False, reason="no_candidate", u=None, v=None, radius_px=0.0,
        blob_area_px=0.0, latency_s=0.0, roi=False,
    )  # fmt: skip
    st.update(lost, NOW)
    assert "LOST (no_candidate)" in render(st, NOW)


@pytest.mark.parametrize("to_file", [False, True], ids=["stdout", "file"])
def test_status_once_json_on_a_real_bus(
    bus_factory: Any, endpoint: str, tmp_path: Path, to_file: bool
) -> None:
    """``--json -``: the JSON alone on stdout; ``--json FILE``: the file, the view on stdout."""
    session = bus_factory.open(loadgen.ROLE, listen=endpoint, unit="t1")
    target = tmp_path / "status.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "skyhold", "supervisor", "status", "--once", "--json",
         str(target) if to_file else "-", "--wait", "2.5", "--unit", "t1",
         "--connect", endpoint],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        tel = session.publisher(keys.BRIDGE_TELEMETRY)
        # publish until it answers: on a loaded host its start-up (Python, Zenoh) can take
        # longer than a fixed 2 s of publishing, and it would then see nothing
        t_end = time.monotonic() + 15.0
        seq = 0
        while proc.poll() is None and time.monotonic() < t_end:
            tel.put(telemetry(seq, time.time_ns()))
            seq += 1
            time.sleep(0.01)
        out, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert proc.returncode == 0, err.decode()
    if to_file:
        assert b"t1" in out and not out.lstrip().startswith(b"{")  # the text view
        d = json.loads(target.read_text())
    else:
        d = json.loads(out)
    assert d["unit"] == "t1" and d["mcu"]["mode"] == "track"
    assert d["mcu"]["psi"] == 0.1


def test_status_once_for_absent_unit_exits_3(endpoint: str) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "skyhold", "supervisor", "status", "--once", "--wait", "0.5",
         "--unit", "ghost", "--connect", endpoint],
        capture_output=True, timeout=20,
    )  # fmt: skip
    assert r.returncode == 3 and b"ghost" in r.stderr
