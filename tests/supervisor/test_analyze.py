"""Analysis of real MCAP files with known BMI, jitter, tracking error and step response."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from skyhold.schemas import messages as m
from skyhold.supervisor import cli, demo_summary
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


def test_nothing_to_analyse_is_no_answer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a valid file without a message the analysis reads: exit 3 (no answer), one line on
    # stderr saying so, and the JSON still written with every figure unavailable
    rec = McapRecorder(tmp_path, "empty", MessageCatalog())
    rec.close()
    out = tmp_path / "e.json"
    capsys.readouterr()
    assert cli.main(["analyze", str(tmp_path / "empty.mcap"), "--json", str(out)]) == 3
    r = json.loads(out.read_text())
    assert r["bmi"]["available"] is False and r["steps"] == []
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"skyhold supervisor analyze: nothing to analyse in {tmp_path / 'empty.mcap'}: "
                   "it holds no message"]  # fmt: skip
    assert cli.main(["analyze", str(tmp_path / "missing.mcap")]) == 1


def test_a_file_of_heartbeats_only_is_no_answer(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = McapRecorder(tmp_path, "hb", MessageCatalog())
    for i in range(3):
        hb = m.Heartbeat(seq=i, stamp_ns=T0 + i, service="vision", unit="t1", host="h", pid=1,
                         uptime_s=float(i), state="ok", detail="", version="0")  # fmt: skip
        rec.write(sample("skyhold/t1/vision/heartbeat", hb, T0 + i))
    rec.close()
    capsys.readouterr()
    assert cli.main(["analyze", str(tmp_path / "hb.mcap")]) == 3
    assert "its 3 messages carry no telemetry, ground truth or target" in capsys.readouterr().err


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


def _write_acquisition(
    folder: Path,
    *,
    host_step_at_s: float | None = None,
    sim_offset_s: float = 0.0,
    mcu_reset_at_s: float | None = None,
) -> Path:
    """4 s at 1 kHz: stabilise to 1 s, then track; the camera's first fix 0.2 s into track.
    The truth (100 Hz) is 10 mrad off before that fix (the acquisition offset) and 0.1 mrad
    after it. ``host_step_at_s``: the wall clock steps +24 s there; the truth's and the
    vision's host stamps take it at once, the telemetry's (time-synced) stamps not at all
    (the worst slew); the recorder's receive times never do. ``sim_offset_s``: the truth's
    sim time on another clock. ``mcu_reset_at_s``: the MCU clock restarts from 0 there."""
    rec = McapRecorder(folder, "run", MessageCatalog())
    step_ns = 24_000_000_000
    vision_seq = 0
    for i in range(4000):
        t = i / 1000
        stepped = host_step_at_s is not None and t >= host_step_at_s
        wall = T0 + i * 1_000_000 + (step_ns if stepped else 0)
        recv = T0 + i * 1_000_000 + 50_000
        fix = t >= 1.2
        mcu_us = (
            i * 1000
            if mcu_reset_at_s is None or t < mcu_reset_at_s
            else ((i - int(mcu_reset_at_s * 1000)) * 1000)
        )
        tm = telemetry(
            i, T0 + i * 1_000_000, mode="track" if t >= 1.0 else "stabilise",
            mcu_time_us=mcu_us, track_err_yaw=1e-4 if fix else math.nan,
            track_err_pitch=0.0 if fix else math.nan,
        )  # fmt: skip
        rec.write(sample(TEL, tm, recv))
        if i % 10 == 0:
            err = 1e-4 if fix else 1e-2
            gt = m.GroundTruth(
                seq=i // 10, stamp_ns=wall, sim_time_s=t + sim_offset_s, psi=0.0, theta=0.0,
                los_i=(1.0, 0.0, 0.0), target_i=(1.0, 0.0, 0.0), target_p=(1.0, 0.0, 0.0),
                los_error_yaw=err, los_error_pitch=0.0, base_attitude_wxyz=(1.0, 0, 0, 0),
                base_rate_b=(0.0, 0.0, 0.0), platform_rate_p=(0.0, 0.0, 0.0),
            )  # fmt: skip
            rec.write(sample(TRUTH, gt, recv + 10_000))
        if i % 33 == 0:  # ~30 fps
            ob = m.TargetObservation(
                seq=vision_seq, stamp_ns=wall, frame_width=640, frame_height=480, found=True,
                reason="ok", u=320.0, v=240.0, radius_px=40.0, blob_area_px=5000.0,
                latency_s=0.01, roi=True,
            )  # fmt: skip
            vision_seq += 1
            rec.write(sample("skyhold/t1/vision/target", ob, recv + 20_000))
    rec.close()
    return folder / "run.mcap"


def _truth_figure(path: Path) -> dict[str, Any]:
    return analyse(collect(TolerantReader(path)), settle_s=0.5)


def test_the_truth_is_scored_over_the_camera_samples(tmp_path: Path, capsys: Any) -> None:
    """Until the camera's first fix in track the telemetry has no camera error; the truth
    there (the acquisition offset) is left out of the truth figure, as the camera figure
    leaves it out, and counted apart, in the JSON, the demo's figures and the text."""
    path = _write_acquisition(tmp_path)
    r = _truth_figure(path)
    truth, cam = r["tracking_error"]["truth"], r["tracking_error"]["camera"]
    assert truth["radial"]["samples"] == 280  # 1.2 .. 4 s at 100 Hz
    assert truth["no_fix_samples"] == 20  # 1.0 .. 1.2 s
    assert truth["radial"]["max_mrad"] == pytest.approx(0.1)
    assert cam["radial"]["rms_mrad"] == pytest.approx(truth["radial"]["rms_mrad"])
    assert demo_summary.figures(r)["tracking_error_truth_mrad"]["no_fix_samples"] == 20
    assert cli.main(["analyze", str(path)]) == 0
    assert "(20 track samples before a camera fix out)" in capsys.readouterr().out


@pytest.mark.parametrize("step_at", [0.5, 1.1, 2.0])
def test_a_wall_clock_step_changes_no_figure(tmp_path: Path, step_at: float) -> None:
    """NTP stepping the host clock +24 s mid-run: the truth is matched to the telemetry on
    the MCU clock (the emulator's sim time), and the duration and the vision rate come from
    the recorder's steady receive times, so every figure is the unstepped run's."""
    still = _truth_figure(_write_acquisition(tmp_path / "still"))
    stepped = _truth_figure(_write_acquisition(tmp_path / "step", host_step_at_s=step_at))
    for key in ("truth", "camera"):
        assert stepped["tracking_error"][key] == still["tracking_error"][key]
    assert stepped["settled"] == still["settled"]
    assert still["settled"]["truth"]["samples"] == 250  # 1.5 .. 4 s
    assert stepped["duration_s"] == pytest.approx(still["duration_s"]) == pytest.approx(3.999)
    assert stepped["vision"]["rate_hz"] == pytest.approx(still["vision"]["rate_hz"])
    assert stepped["vision"]["rate_hz"] == pytest.approx(1000 / 33, rel=1e-6)


def test_a_truth_on_another_clock_is_matched_on_host_stamps(tmp_path: Path) -> None:
    """Sim times that do not fit the MCU clock (another source, here 1000 s apart), or an
    MCU clock that restarts (a reset): the host stamps match truth to telemetry."""
    for name, kw in (("offset", {"sim_offset_s": 1000.0}), ("reset", {"mcu_reset_at_s": 2.5})):
        r = _truth_figure(_write_acquisition(tmp_path / name, **kw))
        truth = r["tracking_error"]["truth"]
        assert truth["radial"]["samples"] == 280, name
        assert truth["no_fix_samples"] == 20, name


def test_the_mcu_clock_match_survives_a_counter_wrap(tmp_path: Path) -> None:
    """A run recorded 2 h after the emulator started: the 32-bit microsecond counter has
    wrapped once (71.6 min), the truth's sim time has not."""
    r = _truth_figure(_write_acquisition(tmp_path, sim_offset_s=2.0**32 / 1e6))
    assert r["tracking_error"]["truth"]["radial"]["samples"] == 280


def test_a_sim_time_out_of_any_clock_falls_back_to_host_stamps() -> None:
    """A recorded truth with an absurd sim time (1e300 s, NaN: a hostile or broken
    source) does not break the match: host stamps are used, without a warning."""
    import warnings

    from skyhold.supervisor.analyze import truth_telemetry_index

    n = 100
    ms = np.arange(n, dtype=np.float64)
    tel = {"t": ms * 1e-3, "mcu_us": ms * 1000.0, "log_t": ms * 1e-3}
    for bad in (1e300, math.nan, -math.inf):
        t = ms[:10] * 1e-2
        truth = {"t": t, "sim_t": np.where(ms[:10] < 9, t, bad), "log_t": t}
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            idx = truth_telemetry_index(tel, truth)
        np.testing.assert_array_equal(idx, np.arange(10) * 10)
