"""Analysis of real MCAP files with known BMI, jitter, tracking error and step response."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skyhold.schemas import messages as m
from skyhold.supervisor import cli
from skyhold.supervisor.analyze import analyse, collect, sample_clock
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.mcap_read import TolerantReader
from skyhold.supervisor.recorder import McapRecorder

from .factories import sample, telemetry

T0 = 1_700_000_000_000_000_000
TEL = "skyhold/t1/bridge/telemetry"
TRUTH = "skyhold/t1/emulator/truth"


def _step(t: float, zeta: float = 0.63, wn: float = 4.0) -> float:
    if t < 0:
        return 0.0
    wd = wn * math.sqrt(1 - zeta**2)
    return 1 - math.exp(-zeta * wn * t) / math.sqrt(1 - zeta**2) * math.sin(
        wd * t + math.acos(zeta)
    )


def _write_run(folder: Path, seconds: float = 8.0) -> Path:
    """1 kHz telemetry: 0.5 rad/s 1.5 Hz base motion about y_b, platform pitch -30 dB and yaw
    -26.3 dB (the paper's cross-coupled case), a 20 mrad yaw step at 2 s, truth at 100 Hz."""
    rec = McapRecorder(folder, "run", MessageCatalog())
    w = 2 * math.pi * 1.5
    for i in range(int(seconds * 1000)):
        t = i / 1000
        wb = 0.5 * math.sin(w * t)
        cmd = 0.02 if t >= 2.0 else 0.0
        stamp = T0 + i * 1_000_000
        tm = telemetry(
            i, stamp, mode="track", rate_by=wb, rate_bx=0.0, rate_bz=0.0,
            rate_py=0.5 * 10 ** (-30 / 20) * math.sin(w * t - 0.4),
            rate_pz=0.5 * 10 ** (-26.3 / 20) * math.cos(w * t),
            pos_cmd_yaw=cmd, psi=0.02 * _step(t - 2.0), track_err_yaw=1e-3,
            track_err_pitch=0.0,
        )  # fmt: skip
        rec.write(sample(TEL, tm, stamp + 50_000))
        if i % 10 == 0:
            gt = m.GroundTruth(
                seq=i // 10, stamp_ns=stamp, sim_time_s=t, psi=0.0, theta=0.0,
                los_i=(1.0, 0.0, 0.0), target_i=(1.0, 0.0, 0.0), target_p=(1.0, 0.0, 0.0),
                los_error_yaw=3e-4, los_error_pitch=-4e-4, base_attitude_wxyz=(1.0, 0, 0, 0),
                base_rate_b=(0.0, wb, 0.0), platform_rate_p=(0.0, 0.0, 0.0),
            )  # fmt: skip
            rec.write(sample(TRUTH, gt, stamp + 10_000))
    rec.close()
    return folder / "run.mcap"


@pytest.fixture(scope="module")
def run_file(tmp_path_factory: Any) -> Path:
    return _write_run(tmp_path_factory.mktemp("run"))


def test_analyze_gives_known_figures_and_plots(run_file: Path, tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "out.json"
    rc = cli.main(["analyze", str(run_file), "--json", str(out), "--plots", str(tmp_path / "p")])
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["damage"] is None
    bmi = r["bmi"]
    assert bmi["base_axis"] == "y_b" and bmi["aligned_axis"] == "pitch"
    assert bmi["axes"]["pitch"]["bmi_db"] == pytest.approx(-30.0, abs=0.05)
    assert bmi["axes"]["yaw"]["bmi_db"] == pytest.approx(-26.3, abs=0.05)
    assert bmi["axes"]["pitch"]["frequency_hz"] == pytest.approx(1.5, rel=1e-3)
    # jitter of the pitch rate A sin(wt - 0.4): angle amplitude A / w
    amp_mrad = 0.5 * 10 ** (-30 / 20) / (2 * math.pi * 1.5) * 1e3
    assert r["jitter"]["pitch"]["max_mrad"] == pytest.approx(amp_mrad, rel=0.05)
    cam = r["tracking_error"]["camera"]
    assert cam["yaw"]["rms_mrad"] == pytest.approx(1.0) and cam["radial"][
        "max_mrad"
    ] == pytest.approx(1.0)
    truth = r["tracking_error"]["truth"]
    assert truth["radial"]["rms_mrad"] == pytest.approx(0.5)
    assert truth["radial"]["samples"] == 800
    (step,) = r["steps"]
    assert step["axis"] == "yaw" and step["t_s"] == pytest.approx(2.0, abs=2e-3)
    expected_os = 100 * math.exp(-0.63 * math.pi / math.sqrt(1 - 0.63**2))
    assert step["overshoot_pct"] == pytest.approx(expected_os, abs=0.3)
    assert step["overshoot_mrad"] == pytest.approx(0.2 * expected_os, abs=0.1)
    names = sorted(Path(p).name for p in r["plots"])
    assert names == ["attenuation_spectrum.png", "base_motion_attenuation.png",
                     "step_response.png", "tracking_error.png"]  # fmt: skip
    for p in r["plots"]:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = capsys.readouterr().out
    assert "BMI pitch" in text and "-30.0 dB" in text
    assert text.split("plots:\n", 1)[1].split() == r["plots"]  # the files, after the figures


def test_truncated_file_is_analysed_up_to_the_damage(run_file: Path, tmp_path: Path,
                                                     capsys: Any) -> None:  # fmt: skip
    cut = tmp_path / "cut.mcap"
    data = run_file.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "cut.json"
    rc = cli.main(["analyze", str(cut), "--json", str(out)])
    assert rc == 0
    assert "warning" in capsys.readouterr().err
    r = json.loads(out.read_text())
    assert r["damage"]
    n = r["messages"][TEL]
    assert 0 < n < 8000
    if r["bmi"]["available"]:
        assert r["bmi"]["axes"]["pitch"]["bmi_db"] == pytest.approx(-30.0, abs=0.1)


def test_no_telemetry_reports_unavailable(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path, "empty", MessageCatalog())
    rec.close()
    out = tmp_path / "e.json"
    assert cli.main(["analyze", str(tmp_path / "empty.mcap"), "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["bmi"]["available"] is False and r["steps"] == []
    assert cli.main(["analyze", str(tmp_path / "missing.mcap")]) == 1


def test_replay_pacing_follows_log_time() -> None:
    import threading

    from skyhold.supervisor.mcap_read import McapMessage
    from skyhold.supervisor.replay import pace

    now = [0.0]
    msgs = [McapMessage("k", "s", T0 + int(i * 0.1e9), 0, b"{}") for i in range(5)]
    puts: list[float] = []
    n = pace(msgs, 2.0, lambda _m: puts.append(now[0]), threading.Event(),
             clock=lambda: now[0], sleep=lambda d: now.__setitem__(0, now[0] + d))  # fmt: skip
    assert n == 5
    np.testing.assert_allclose(puts, [0.0, 0.05, 0.1, 0.15, 0.2])


def test_the_sample_clock_follows_the_mcu_through_stalls_wraps_and_resets() -> None:
    # a 0.4 s host gap the MCU did not see (a paused emulator), then an MCU reset at 5 s
    host = np.array([0.0, 0.001, 0.002, 0.402, 0.403, 5.0, 5.001])
    mcu = np.array([0.0, 1000.0, 2000.0, 3000.0, 4000.0, 100.0, 1100.0])
    np.testing.assert_allclose(
        np.diff(sample_clock(host, mcu)), [0.001, 0.001, 0.001, 0.001, 5.0 - 0.403, 0.001]
    )
    # the 32-bit microsecond counter wraps: still 1 ms steps
    wrap = sample_clock(np.array([0.0, 0.001, 0.002]), np.array([2**32 - 500.0, 500.0, 1500.0]))
    np.testing.assert_allclose(np.diff(wrap), 0.001, atol=1e-12)
    assert sample_clock(np.array([3.0]), np.array([7.0])).tolist() == [3.0]


def test_a_stall_in_the_host_stamps_does_not_change_jitter_or_bmi(tmp_path: Path) -> None:
    """The same 1 kHz samples, once with a 0.3 s host-stamp gap (an emulator paused by
    the scheduler: its MCU clock paused too) and once without, give the same figures."""
    results = []
    for stall_ns in (0, 300_000_000):
        folder = tmp_path / f"stall{stall_ns}"
        rec = McapRecorder(folder, "run", MessageCatalog())
        w = 2 * math.pi * 2.0
        for i in range(4000):
            t = i / 1000
            stamp = T0 + i * 1_000_000 + (stall_ns if i >= 2000 else 0)
            tm = telemetry(
                i, stamp, mode="track", rate_by=0.5 * math.sin(w * t),
                rate_py=0.01 * math.sin(w * t - 0.3), rate_pz=0.004 * math.cos(w * t),
            )  # fmt: skip
            rec.write(sample(TEL, tm, stamp + 50_000))
        rec.close()
        results.append(analyse(collect(TolerantReader(folder / "run.mcap"))))
    still, stalled = results
    for ax in ("pitch", "yaw"):
        assert stalled["jitter"][ax]["rms_mrad"] == pytest.approx(
            still["jitter"][ax]["rms_mrad"], rel=1e-9
        )
        assert stalled["bmi"]["axes"][ax]["bmi_db"] == pytest.approx(
            still["bmi"]["axes"][ax]["bmi_db"], abs=1e-9
        )
    assert stalled["duration_s"] == pytest.approx(still["duration_s"] + 0.3)
