"""The demo's figures come from the analysis: ``supervisor analyze --settle`` reproduces them.

A real MCAP (written by the recorder) with a known settled error; the demo's figure
function and ``skyhold supervisor analyze`` (a real process) read the same file.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from skyhold.schemas import messages as m
from skyhold.supervisor import demo_summary
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.recorder import McapRecorder

from .factories import sample, telemetry

T0 = 1_700_000_000_000_000_000
TRACK_AT_S = 1.0  #: stabilise before, track from here
SLEW_UNTIL_S = 3.0  #: the true error is 10 mrad (the acquisition) until here, then 0.5


def _truth(seq: int, stamp: int, t: float, err: float) -> m.GroundTruth:
    return m.GroundTruth(
        seq=seq, stamp_ns=stamp, sim_time_s=t, psi=0.0, theta=0.0,
        los_i=(1.0, 0.0, 0.0), target_i=(1.0, 0.0, 0.0), target_p=(1.0, 0.0, 0.0),
        los_error_yaw=0.6 * err, los_error_pitch=-0.8 * err,
        base_attitude_wxyz=(1.0, 0, 0, 0), base_rate_b=(0.0, 0.0, 0.0),
        platform_rate_p=(0.0, 0.0, 0.0),
    )  # fmt: skip


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """6 s at 500 Hz telemetry and 100 Hz truth; 2 Hz platform pitch rate 0.01 rad/s."""
    folder = tmp_path_factory.mktemp("settled")
    rec = McapRecorder(folder, "demo", MessageCatalog())
    for i in range(3000):
        t = i * 0.002
        stamp = T0 + i * 2_000_000
        tm = telemetry(
            i, stamp, mcu_time_us=i * 2000, mode="track" if t >= TRACK_AT_S else "stabilise",
            rate_by=0.2 * math.sin(2 * math.pi * 1.5 * t),
            rate_py=0.01 * math.sin(2 * math.pi * 2.0 * t), rate_pz=0.0,
        )  # fmt: skip
        rec.write(sample("skyhold/t1/bridge/telemetry", tm, stamp + 50_000))
        if i % 5 == 0:
            err = 10e-3 if t < SLEW_UNTIL_S else 0.5e-3
            gt = _truth(i // 5, stamp, t, err)
            rec.write(sample("skyhold/t1/emulator/truth", gt, stamp + 10_000))
    rec.close()
    return folder / "demo.mcap"


def test_settled_figures_start_after_the_slew(recording: Path) -> None:
    """From 2 s after entering track (t = 3 s), only the 0.5 mrad settled error counts."""
    result, plots = demo_summary.analyse_recording(recording, None, SLEW_UNTIL_S - TRACK_AT_S)
    assert plots == []
    fig = demo_summary.figures(result)
    settled = fig["tracking_error_truth_settled_mrad"]
    assert settled["rms"] == pytest.approx(0.5, rel=1e-9)
    assert settled["max"] == pytest.approx(0.5, rel=1e-9)
    assert settled["samples"] == 300  # 100 Hz truth from 3 s to 6 s
    assert settled["yaw_detrended_rms"] == pytest.approx(0.0, abs=1e-9)  # constant error
    # the whole track-mode figure includes the 2 s of slew at 10 mrad
    assert fig["tracking_error_truth_mrad"]["rms"] > 5.0
    # the jitter of a 0.01 rad/s, 2 Hz rate: angle amplitude 0.01 / (2 pi 2) rad
    jit = fig["jitter_settled_mrad"]
    assert jit["pitch"]["max"] == pytest.approx(0.01 / (4 * math.pi) * 1e3, rel=0.05)
    assert jit["yaw"]["max"] == pytest.approx(0.0, abs=1e-9)


def test_supervisor_analyze_reproduces_the_demos_figures(recording: Path) -> None:
    settle = SLEW_UNTIL_S - TRACK_AT_S
    result, _ = demo_summary.analyse_recording(recording, None, settle)
    demo_figures = json.loads(json.dumps(demo_summary.figures(result)))  # as in summary.json
    out = subprocess.run(
        [sys.executable, "-m", "skyhold", "supervisor", "analyze", str(recording),
         "--settle", f"{settle:g}", "--json", "-"],
        capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    analyzed = json.loads(out.stdout)
    assert demo_summary.figures(analyzed) == demo_figures
    assert "tracking_error_truth_settled_mrad" in demo_figures
    assert "jitter_settled_mrad" in demo_figures
    assert "tracking error (truth, from 2 s in track) rms 0.500 mrad" in out.stderr


def test_no_track_mode_means_no_settled_figures(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "idle", MessageCatalog())
    for i in range(100):
        stamp = T0 + i * 2_000_000
        rec.write(sample("skyhold/t1/bridge/telemetry", telemetry(i, stamp, mode="stabilise"),
                         stamp))  # fmt: skip
    rec.close()
    result, _ = demo_summary.analyse_recording(tmp_path / "idle.mcap", None, 2.0)
    assert result["settled"]["truth"] == {
        "available": False,
        "reason": "the run never entered track",
    }
    fig = demo_summary.figures(result)
    assert "tracking_error_truth_settled_mrad" not in fig and "jitter_settled_mrad" not in fig
