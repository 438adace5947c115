"""BMI from a recording of the real-time emulator = the batch BMI within 1 dB (issue 5).

The paper's cross-coupled test: theta = 45 deg, psi = -45 deg, 28.93 deg/s (0.5049 rad/s)
at 1.5 Hz about y_b, STABILISE. Real processes: the emulator (real time, serial over
TCP), the bridge and the recorder on a real bus. The emulator starts at the test angles
(``--psi/--theta``) and its sine starts once the MCU's gyro calibration is done
(``--base-start calibrated --base-delay 1``, as the batch runner), after STABILISE.
The recording is analysed with
``skyhold supervisor analyze`` (telemetry: the firmware's gyro rates) and compared with
``skyhold sim bmi`` for the same test, on the same signals (its ``bmi_gyro``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from skyhold import bus
from skyhold.schemas import keys
from skyhold.schemas import messages as m

from .conftest import free_port

AMP = math.radians(28.93)  #: rad/s
FREQ = 1.5  #: Hz
PSI_DEG, THETA_DEG = -45.0, 45.0
SHAKE_S = 9.0  #: this long of the sine after the calibration (s), as the batch --duration
UNIT = "bmi"


def _start(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as f:
        return subprocess.Popen(
            [sys.executable, "-m", "skyhold", *args],
            stdout=f,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def _wait_line(log: Path, prefix: str, proc: subprocess.Popen[bytes], timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith(prefix):
                return line
        assert proc.poll() is None, log.read_text()
        time.sleep(0.05)
    raise AssertionError(f"no {prefix!r} in {log}:\n{log.read_text()}")


def _command(session: bus.Bus, cmd: m.BusMessage) -> None:
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        ack = session.query(keys.BRIDGE_COMMAND, cmd, timeout_s=1.0)
        if ack is not None:
            assert ack.accepted, ack
            return
        time.sleep(0.05)
    raise AssertionError(f"no ack for {cmd}")


@pytest.mark.timeout(90)
def test_bmi_of_a_realtime_recording_matches_the_batch_run(tmp_path: Path) -> None:
    from skyhold.supervisor.roles import ROLE

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus_args = ["--connect", endpoint, "--unit", UNIT]
    session = bus.Bus.open(bus.BusOptions(listen=[endpoint], unit=UNIT), ROLE)
    procs: list[subprocess.Popen[bytes]] = []
    latest: dict[str, Any] = {}
    lock = threading.Lock()

    def on_raw(raw: bus.RawSample) -> None:
        if raw.schema in ("skyhold.McuStatus", "skyhold.GroundTruth", "skyhold.Heartbeat"):
            msg = bus.codec_for(keys.TOPICS_BY_PATH[raw.key.split("/", 2)[2]]).decode(raw.payload)
            with lock:
                latest[raw.schema] = msg

    def get(schema: str) -> Any:
        with lock:
            return latest.get(schema)

    emu_log = tmp_path / "emulator.log"
    try:
        recorder = _start(
            ["supervisor", "record", "--out", str(tmp_path), "--name", "bmi", *bus_args],
            tmp_path / "recorder.log",
        )
        procs.append(recorder)
        time.sleep(1.0)  # the recorder joins the bus before the emulator publishes
        emu = _start(
            [
                "emulator",
                "serve",
                "--port",
                "0",
                "--psi",
                str(PSI_DEG),
                "--theta",
                str(THETA_DEG),
                "--profile",
                "paper",  # the paper's loops: a BMI well above the gyros' noise floor
                "--base",
                f"sine:y:{FREQ}:{AMP!r}",
                "--base-start",
                "calibrated",
                "--base-delay",
                "1.0",  # as the batch: motion 1 s after the calibration, in STABILISE
                *bus_args,
            ],
            emu_log,
        )
        procs.append(emu)
        port = int(_wait_line(emu_log, "serving tcp ", emu, 30).rsplit(":", 1)[1])
        procs.append(
            _start(
                ["bridge", "--port", f"socket://127.0.0.1:{port}", *bus_args],
                tmp_path / "bridge.log",
            )
        )
        session.subscribe_raw(keys.unit_wildcard(UNIT), on_raw)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            st = get("skyhold.McuStatus")
            if st is not None and not st.faults & 2:  # gyro calibration done
                break
            time.sleep(0.02)
        else:
            raise AssertionError("the MCU never finished its gyro calibration")
        _command(session, m.SetMode(stamp_ns=m.now_ns(), mode="stabilise"))
        gt = get("skyhold.GroundTruth")
        assert gt is not None
        t_start = gt.sim_time_s
        assert max(abs(w) for w in gt.base_rate_b) == 0.0, "base moved before STABILISE"
        assert abs(math.degrees(gt.theta) - THETA_DEG) < 0.5, gt
        assert abs(math.degrees(gt.psi) - PSI_DEG) < 0.5, gt
        deadline = time.monotonic() + SHAKE_S + 15
        while time.monotonic() < deadline:
            gt = get("skyhold.GroundTruth")
            if gt.sim_time_s >= t_start + 1.0 + SHAKE_S:
                break
            assert all(p.poll() is None for p in procs), "a process died"
            time.sleep(0.1)
        else:
            raise AssertionError(f"the emulator fell behind real time: {gt.sim_time_s}")
    finally:
        for p in reversed(procs):  # recorder last
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        session.close()
    timing = [ln for ln in emu_log.read_text().splitlines() if "tick lateness" in ln]
    print("emulator:", timing[-1] if timing else "no timing line")

    out = tmp_path / "analysis.json"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "skyhold",
            "supervisor",
            "analyze",
            str(tmp_path / "bmi.mcap"),
            "--json",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    recorded = json.loads(out.read_text())["bmi"]
    assert recorded["available"], recorded
    assert recorded["base_axis"] == "y_b"

    batch_json = tmp_path / "batch.json"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "skyhold",
            "sim",
            "bmi",
            "--axis",
            "y",
            "--amp",
            str(AMP),
            "--freq",
            str(FREQ),
            "--psi",
            str(PSI_DEG),
            "--theta",
            str(THETA_DEG),
            "--fw-mode",
            "stabilise",
            "--profile",
            "paper",
            "--duration",
            str(SHAKE_S),
            "--json",
            str(batch_json),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stderr
    batch = json.loads(batch_json.read_text())
    print("recorded:", json.dumps(recorded["axes"]), "\nbatch:", json.dumps(batch))
    for axis in ("pitch", "yaw"):
        rec_db = recorded["axes"][axis]["bmi_db"]
        rec_amp = recorded["axes"][axis]["base_amplitude"]
        assert abs(rec_amp - AMP) / AMP < 0.05, (axis, rec_amp)
        # the recording's BMI is from telemetry (the gyros): compare with the batch's
        # gyro BMI; its true-rate BMI differs by the gyro cross-axis error (yaw ~2.6 dB)
        batch_db = batch["bmi_gyro"][axis]["bmi_db"]
        assert abs(rec_db - batch_db) <= 1.0, (axis, rec_db, batch_db)
