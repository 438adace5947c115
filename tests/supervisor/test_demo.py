"""``skyhold demo`` end to end with real processes: emulator, bridge, vision, recorder.

Each test runs the demo as a subprocess (its own process group, killed in a finally) and
then checks that none of its children is left, by the pids it reports and by scanning
/proc for its private bus endpoint.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from skyhold.schemas import messages
from skyhold.supervisor import demo, demo_summary


def _run_demo(
    out: Path, *args: str, timeout: float, interrupt_on: str | None = None
) -> tuple[int, str]:
    """Run ``skyhold demo --out OUT ARGS``; returns (exit code, stdout+stderr).

    ``interrupt_on``: send SIGINT to the demo once this text appears in its output.
    """
    log = out.parent / f"{out.name}.console.txt"
    with open(log, "wb") as console:
        proc = subprocess.Popen(
            [sys.executable, "-m", "skyhold", "demo", "--out", str(out), *args],
            stdout=console,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + timeout
            sent = False
            while proc.poll() is None and time.monotonic() < deadline:
                if interrupt_on and not sent and interrupt_on in log.read_text(errors="replace"):
                    proc.send_signal(signal.SIGINT)
                    sent = True
                time.sleep(0.1)
            if proc.poll() is None:
                raise AssertionError(
                    f"demo still running after {timeout} s:\n{log.read_text(errors='replace')}"
                )
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, log.read_text(errors="replace")


def _processes_with(text: str) -> list[int]:
    """Pids of live processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            status = (entry / "status").read_text()
        except OSError:
            continue
        if text in cmdline and "State:\tZ" not in status:
            found.append(int(entry.name))
    return found


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()


def _may_use_sched_fifo() -> bool:
    """Whether this process may make a thread SCHED_FIFO (root, CAP_SYS_NICE or an
    rtprio limit): tried on a throw-away child, which then exits."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def _assert_nothing_left(summary: dict[str, Any]) -> None:
    assert summary["pids"], "the demo reported no child pids"
    alive = {n: p for n, p in summary["pids"].items() if _pid_alive(p)}
    assert not alive, f"children left running: {alive}"
    assert not _processes_with(summary["bus_endpoint"]), "a process still uses the demo bus"


@pytest.mark.timeout(120)
def test_demo_end_to_end(tmp_path: Path) -> None:
    """An 8 s demo on a rough road (the car's motion at the paper's 0.05 rad/s peak, enough
    base motion for a BMI): track reached, MCAP reads back, counts match."""
    out = tmp_path / "demo-out"
    duration = 8.0
    t0 = time.monotonic()
    code, console = _run_demo(
        out, "--duration", str(duration), "--base", "rough", "--progress", "2", timeout=100
    )
    wall = time.monotonic() - t0
    assert (out / "summary.json").is_file(), console
    summary = json.loads((out / "summary.json").read_text())
    # A loaded machine (CI's neighbours) can make the emulator overrun over 10 % of its
    # ticks; the demo then says so and exits 1. That verdict follows the overrun count it
    # reports, and it is the only degradation allowed here: no drops, vision at its rate.
    emu = summary["emulator"]
    assert emu["loop_overruns"] is not None, console
    overloaded = emu["loop_overruns"] > demo_summary.MAX_OVERRUN_SHARE * emu["ticks"]
    degraded = summary.get("degraded") or []
    assert [w.startswith("the emulator overran") for w in degraded] == (
        [True] if overloaded else []
    ), console
    assert code == (1 if overloaded else 0), console
    _assert_nothing_left(summary)

    # the phases: start-up, a full run of --duration, track reached, everything stopped
    assert summary["mode_reached"] == "track"
    assert summary["profile"] == "skyhold"  # the default control profile ran
    # the emulator's loop ran SCHED_FIFO where this user may set it, else normally; the
    # other children normally (each child's policy at the end of the run)
    assert summary["rt_priority"] == demo.DEFAULT_RT_PRIORITY
    emulator_policy = "fifo" if _may_use_sched_fifo() else "normal"
    assert summary["policies"] == {
        "recorder": "normal", "emulator": emulator_policy, "bridge": "normal",
        "vision": "normal",
    }, summary["policies"]  # fmt: skip
    assert ("loop SCHED_FIFO, priority 10" in console) == (emulator_policy == "fifo"), console
    assert "track" in summary["modes_seen"]
    assert summary["errors"] == []
    assert all(c == 0 for c in summary["exit_codes"].values()), summary["exit_codes"]
    assert summary["phases"]["run_s"] >= duration - 0.05
    assert wall < summary["phases"]["startup_s"] + duration + 15.0
    assert "mode track" in console and "=== skyhold demo summary ===" in console

    # the MCAP: official reader, every topic with its JSON Schema, counts = summary.json
    mcap = out / "demo.mcap"
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        assert s is not None
        counts: dict[str, int] = {}
        for schema, channel, _msg in reader.iter_messages():
            assert schema is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        topics = {ch.topic: s.schemas[ch.schema_id] for ch in s.channels.values()}
    recorded = summary["recorded"]["topics"]
    assert set(recorded) == set(counts) == set(topics)
    for topic, schema in topics.items():
        assert schema.encoding == "jsonschema"
        assert schema.name == recorded[topic]["schema"]
        assert json.loads(schema.data)["title"] == schema.name
        assert schema.name in messages.MESSAGE_TYPES
        assert counts[topic] == recorded[topic]["messages"], topic
    assert summary["recorded"]["messages"] == sum(counts.values())
    assert summary["recorded"]["drops"] == 0
    unit = summary["unit"]
    for path in ("bridge/telemetry", "bridge/mcu_status", "bridge/link", "bridge/acks",
                 "emulator/truth", "vision/target", "vision/status"):  # fmt: skip
        assert f"skyhold/{unit}/{path}" in counts, path
    # 500 Hz telemetry over at least the run
    assert counts[f"skyhold/{unit}/bridge/telemetry"] > 400 * duration

    # the figures: finite, physically sane, camera and truth agree
    fig = summary["figures"]
    cam, truth = fig["tracking_error_camera_mrad"], fig["tracking_error_truth_mrad"]
    for r in (cam, truth):
        assert math.isfinite(r["rms"]) and math.isfinite(r["max"])
        assert 0.0 < r["rms"] <= r["max"] < 30.0  # the Moon's radius is ~4.5 mrad
    assert abs(cam["rms"] - truth["rms"]) < 1.0  # vision measures what the truth says
    settled = fig["tracking_error_truth_settled_mrad"]
    assert settled["rms"] < 5.0
    assert set(fig["bmi_db"]) == {"pitch", "yaw"}
    assert all(-60.0 < v < 0.0 for v in fig["bmi_db"].values()), fig["bmi_db"]
    for ax, a in fig["bmi_amplitude_rad_s"].items():  # the ratio's two sides, rad/s
        assert 0.0 < a["platform"] < a["base"] < 0.2, (ax, a)
    assert fig["jitter_mrad"]["pitch"]["rms"] > 0.0
    # settled jitter (gyro-integrated LOS, about a line) and the truth's LOS error about a
    # line see the same motion; they differ by gyro noise and the axes' projection
    jit = fig["jitter_settled_mrad"]
    for ax in ("pitch", "yaw"):
        truth_rms = settled[f"{ax}_detrended_rms"]
        assert 0.7 * truth_rms < jit[ax]["rms"] < 1.4 * truth_rms + 0.05, (ax, jit, settled)
    for f in summary["files"]:
        assert Path(f).is_file(), f
    assert (out / "plots" / "tracking_error.png").stat().st_size > 1000

    # `supervisor analyze` (a real process) reproduces the demo's figures, settled included
    analyzed = subprocess.run(
        [sys.executable, "-m", "skyhold", "supervisor", "analyze", str(mcap), "--json", "-"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert analyzed.returncode == 0, analyzed.stderr
    assert demo_summary.figures(json.loads(analyzed.stdout)) == fig


@pytest.mark.timeout(60)
def test_demo_child_failure(tmp_path: Path) -> None:
    """A child that fails to start: its log tail, a non-zero exit, nothing left running."""
    out = tmp_path / "bad"
    code, console = _run_demo(
        out, "--base", "none", "--duration", "5", "--vision-args", "--camera nosuch", timeout=50
    )
    assert code == 1, console
    assert "vision stopped unexpectedly" in console
    assert "unknown camera" in console  # the tail of its log
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode_reached"] != "track"
    assert summary["errors"]
    _assert_nothing_left(summary)


@pytest.mark.timeout(60)
def test_demo_interrupted(tmp_path: Path) -> None:
    """Ctrl-C during the run: clean stop, exit 130, the recording finished and summarised."""
    out = tmp_path / "int"
    code, console = _run_demo(
        out, "--base", "none", "--duration", "30", timeout=50, interrupt_on="TRACK after"
    )
    assert code == 130, console
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] is True
    assert summary["phases"]["run_s"] < 20.0
    _assert_nothing_left(summary)
    with open(out / "demo.mcap", "rb") as f:
        s = make_reader(f).get_summary()  # finished file: summary section present
    assert s is not None and s.statistics is not None
    assert s.statistics.message_count == summary["recorded"]["messages"]


def test_summary_explains_a_modest_bmi_only_for_small_base_motion() -> None:
    """The BMI line carries the amplitudes; the floor note appears below 0.2 rad/s only."""
    from skyhold.supervisor.demo_summary import SMALL_BASE_RAD_S, summary_text

    def summary(base: float) -> dict[str, Any]:
        amp = {"pitch": {"platform": 0.01, "base": base}, "yaw": {"platform": 0.002, "base": base}}
        return {
            "phases": {"startup_s": 2.0, "run_s": 10.0, "track_at_s": 0.1, "wall_s": 13.0},
            "mode_reached": "track",
            "figures": {
                "bmi_db": {"pitch": -3.9, "yaw": -17.9},
                "bmi_base_axis": "y_b",
                "bmi_amplitude_rad_s": amp,
            },
            "recorded": {"messages": 0, "drops": 0, "invalid": 0, "topics": {}},
            "files": [],
            "errors": [],
        }

    small = summary_text(summary(0.0156))
    assert "pitch -3.9 dB (0.01 of 0.0156 rad/s), yaw -17.9 dB (0.002 of 0.0156 rad/s)" in small
    assert "friction/dead-band residual" in small
    assert "friction/dead-band residual" not in summary_text(summary(SMALL_BASE_RAD_S * 5))


def test_watcher_knows_when_visions_camera_runs() -> None:
    """The acquire timer waits for this: a status in state running or a processed frame;
    not a status while opening, nor a camera_error observation."""
    import msgspec

    from skyhold.bus import RawSample
    from skyhold.supervisor.demo import Watcher

    key = "skyhold/isp1/vision/"

    def sample(k: str, msg: object, recv_ns: int) -> RawSample:
        return RawSample(k, msgspec.json.encode(msg), messages.schema_name(type(msg)), recv_ns)

    def status(state: str) -> messages.VisionStatus:
        return messages.VisionStatus(
            stamp_ns=1, seq=0, camera="synthetic", state=state,  # type: ignore[arg-type]
            width=0, height=0, fps=0.0, frames=0, drops=0, found_ratio=0.0,
            latency_s_median=0.0, last_error="",
        )  # fmt: skip

    def obs(reason: str, found: bool = False) -> messages.TargetObservation:
        return messages.TargetObservation(
            stamp_ns=1, seq=0, frame_width=640, frame_height=480, found=found,
            reason=reason,  # type: ignore[arg-type]
            u=1.0 if found else None, v=1.0 if found else None, radius_px=0.0,
            blob_area_px=0.0, latency_s=0.0, roi=False,
        )  # fmt: skip

    w = Watcher("isp1")
    w.on_raw(sample(key + "status", status("opening"), 1))
    w.on_raw(sample(key + "target", obs("camera_error"), 2))
    w.on_raw(sample(key + "status", status("camera_error"), 3))
    assert not w.vision_running.is_set()
    w.on_raw(sample(key + "status", status("running"), 4))
    assert w.vision_running.is_set() and not w.found.is_set()
    w = Watcher("isp1")
    w.on_raw(sample(key + "target", obs("no_candidate"), 5))
    assert w.vision_running.is_set() and not w.found.is_set()
    w.on_raw(sample(key + "target", obs("ok", found=True), 6))
    assert w.found.is_set()


def test_progress_line_shows_a_dash_while_the_mcu_has_no_target() -> None:
    """v2 telemetry carries no tracking error without a valid target (null on the bus)."""
    d = {
        "mcu": {"mode": "track", "track_err_mrad": [None, None]},
        "truth_err_mrad": [0.3, 0.4],
        "vision": {"found": True, "reason": "ok", "fps": 30.0},
    }
    line = demo.progress_line(1.0, d)
    assert "camera    -   truth  0.500 mrad" in line


def test_degradation_names_each_reason_and_only_past_its_limit() -> None:
    assert demo_summary.degradation(0, 30_000, 30.0, 30.0, 0) == []
    assert demo_summary.degradation(3000, 30_000, 15.0, 30.0, 0) == []  # exactly at both limits
    assert demo_summary.degradation(None, 30_000, None, 30.0, 0) == []  # unknown is not degraded
    why = demo_summary.degradation(27_000, 60_000, 14.0, 30.0, 3)
    assert len(why) == 3
    assert "overran 27000 of 60000" in why[0] and "45.0 %" in why[0]
    assert "14.0 fps" in why[1] and "30 fps" in why[1]
    assert "lost 3 messages" in why[2]


def test_configured_fps_reads_the_vision_arguments() -> None:
    assert demo_summary.configured_fps("") == 30.0
    assert demo_summary.configured_fps("--fps 15 --no-roi") == 15.0
    assert demo_summary.configured_fps("--fps=60") == 60.0


def test_the_profile_goes_to_the_emulator_and_is_named_in_the_summary() -> None:
    """--profile (default skyhold) is one of the packaged profiles; the summary's text
    names the one that ran (summary.json carries it as "profile", end-to-end test)."""
    assert demo.build_parser().parse_args([]).profile == "skyhold"
    assert demo.build_parser().parse_args(["--profile", "paper"]).profile == "paper"
    with pytest.raises(SystemExit) as exc:
        demo.build_parser().parse_args(["--profile", "fast"])
    assert exc.value.code == 2
    summary = {
        "profile": "paper",
        "phases": {"startup_s": 2.0, "run_s": 10.0, "track_at_s": 0.1, "wall_s": 13.0},
        "mode_reached": "track",
        "figures": {},
        "recorded": {"messages": 0, "drops": 0, "invalid": 0, "topics": {}},
        "files": [],
        "errors": [],
    }
    assert "control profile: paper" in demo.summary_text(summary).splitlines()


def test_rt_priority_goes_to_the_emulator_and_the_summary_says_how_it_ran() -> None:
    """--rt-priority N (default 10, 0 = off, 1-99) is the emulator's SCHED_FIFO priority;
    the emulator's summary line says whether it ran so, was refused, or was not asked."""
    parse = demo.build_parser().parse_args
    assert parse([]).rt_priority == demo.DEFAULT_RT_PRIORITY == 10
    assert parse(["--rt-priority", "0"]).rt_priority == 0
    for bad in ("-1", "100", "high"):
        with pytest.raises(SystemExit) as exc:
            parse(["--rt-priority", bad])
        assert exc.value.code == 2
    note = demo_summary.scheduling_note
    assert note({"rt_priority": 10, "policies": {"emulator": "fifo"}}) == (
        " (loop SCHED_FIFO, priority 10)"
    )
    assert "SCHED_FIFO 10 refused" in note({"rt_priority": 10, "policies": {"emulator": "normal"}})
    assert note({"rt_priority": 0, "policies": {"emulator": "normal"}}) == " (normal scheduling)"
    assert note({"rt_priority": 10, "policies": {}}) == ""  # the run ended early: unknown
