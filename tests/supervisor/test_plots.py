"""The run plots read back: units in the labels, gaps where there is no data, modes shaded,
the acquisition slew left out of the attenuation plot, a Welch spectrum on log axes with
the base frequency marked. The run is a real MCAP file written by the recorder."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib import image
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from skyhold import plot_style as ps
from skyhold.schemas import messages as m
from skyhold.supervisor import plots
from skyhold.supervisor.analyze import analyse, collect
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.mcap_read import TolerantReader
from skyhold.supervisor.recorder import McapRecorder

from .factories import sample, telemetry

T0 = 1_700_000_000_000_000_000
TEL = "skyhold/t1/bridge/telemetry"
TRUTH = "skyhold/t1/emulator/truth"
BASE_HZ = 1.5
RATE_HZ = 500
#: the run's schedule (s): idle, stabilise, track with a slew, no camera target, no data
IDLE_END, TRACK_AT, SLEW_S = 1.0, 4.0, 1.0
NO_TARGET = (9.0, 10.0)  #: vision lost the target (telemetry's camera error is null)
NO_DATA = (12.0, 12.6)  #: no telemetry at all (a dropped link)
END = 16.0


def _slew_error(t: float) -> float:
    """Camera yaw error during acquisition: 40 mrad decaying with a 0.15 s time constant."""
    return 0.04 * math.exp(-(t - TRACK_AT) / 0.15) if t >= TRACK_AT else 0.0


def _write_run(folder: Path, truth_step: tuple[float, float] = (END, 0.0)) -> Path:
    """The run; ``truth_step`` (at s, by s): the emulator host's wall clock steps by that
    much at that time (its truth stamps; not the bridge's, nor the recorder's receive
    times, which are on its steady clock)."""
    rec = McapRecorder(folder, "run", MessageCatalog())
    w = 2 * math.pi * BASE_HZ
    for i in range(int(END * RATE_HZ)):
        t = i / RATE_HZ
        if NO_DATA[0] <= t < NO_DATA[1]:
            continue
        mode = "idle" if t < IDLE_END else ("stabilise" if t < TRACK_AT else "track")
        wb = 0.5 * math.sin(w * t) if t >= IDLE_END else 0.0
        slewing = TRACK_AT <= t < TRACK_AT + SLEW_S
        err_yaw: float | None = _slew_error(t) if slewing else 2e-4 * math.sin(3 * t)
        err_pitch: float | None = 1e-4
        if NO_TARGET[0] <= t < NO_TARGET[1]:
            err_yaw = err_pitch = None
        slew_rate = -_slew_error(t) / 0.15 if slewing else 0.0  # d(err)/dt: the slew rate
        stamp = T0 + int(t * 1e9)
        tm = telemetry(
            i, stamp, mcu_time_us=int(t * 1e6), mode=mode, rate_by=wb, rate_bx=0.0,
            rate_bz=0.0, rate_py=0.5 * 10 ** (-30 / 20) * math.sin(w * t - 0.4),
            rate_pz=0.5 * 10 ** (-26 / 20) * math.cos(w * t) + slew_rate,
            track_err_yaw=err_yaw, track_err_pitch=err_pitch, psi=0.0, theta=0.0,
            pos_cmd_yaw=0.0, pos_cmd_pitch=0.0,
        )  # fmt: skip
        rec.write(sample(TEL, tm, stamp + 50_000))
        if i % 5 == 0:
            t_stamp = stamp + (int(truth_step[1] * 1e9) if t >= truth_step[0] else 0)
            gt = m.GroundTruth(
                seq=i // 5, stamp_ns=t_stamp, sim_time_s=t, psi=0.0, theta=0.0,
                los_i=(1.0, 0.0, 0.0), target_i=(1.0, 0.0, 0.0), target_p=(1.0, 0.0, 0.0),
                los_error_yaw=3e-4, los_error_pitch=-4e-4, base_attitude_wxyz=(1.0, 0, 0, 0),
                base_rate_b=(0.0, wb, 0.0), platform_rate_p=(0.0, 0.0, 0.0),
            )  # fmt: skip
            rec.write(sample(TRUTH, gt, stamp + 10_000))
    rec.close()
    return folder / "run.mcap"


@pytest.fixture(scope="module")
def figures(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """name -> Figure of every plot of the run, kept open after saving (and the files)."""
    folder = tmp_path_factory.mktemp("plots")
    run = collect(TolerantReader(_write_run(folder)))
    result = analyse(run)
    kept: list[Figure] = []
    real_close = plt.close
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plt, "close", kept.append)
        files = plots.write_plots(run, result, folder / "out")
    names = [Path(f).stem for f in files]
    yield {"files": files, "run": run, "result": result, **dict(zip(names, kept, strict=True))}
    for fig in kept:
        real_close(fig)


def _lines(fig: Figure) -> dict[str, Any]:
    return {str(ln.get_label()): ln for ax in fig.axes for ln in ax.get_lines()}


def test_every_plot_is_written_and_readable(figures: dict[str, Any]) -> None:
    assert [Path(f).name for f in figures["files"]] == [
        "base_motion_attenuation.png",
        "attenuation_spectrum.png",
        "tracking_error.png",
    ]
    for f in figures["files"]:
        img = image.imread(f)
        assert img.shape[0] >= 400 and img.shape[1] >= 800
        assert float(np.std(img[..., :3])) > 0.05


def test_rates_in_deg_per_s_and_angles_in_mrad(figures: dict[str, Any]) -> None:
    rates = ps.axis_labels(figures["base_motion_attenuation"])
    assert [x for x in rates if x != "time (s)"] == [
        "base rate (deg/s)",
        "platform LOS rate (deg/s)",
    ]
    assert "deg/s" in figures["attenuation_spectrum"].axes[0].get_ylabel()
    assert ps.axis_labels(figures["tracking_error"]) == ["time (s)", "tracking error (mrad)"]
    base = _lines(figures["base_motion_attenuation"])["base ω_yb"].get_ydata()
    peak = float(np.nanmax(np.abs(base)))
    assert peak == pytest.approx(math.degrees(0.5), rel=0.01)  # 0.5 rad/s shown in deg/s


def test_missing_camera_data_is_a_gap_not_a_zero(figures: dict[str, Any]) -> None:
    line = _lines(figures["tracking_error"])["camera yaw error"]
    t, y = np.asarray(line.get_xdata()), np.asarray(line.get_ydata())
    lost = (t >= NO_TARGET[0]) & (t < NO_TARGET[1])
    assert lost.sum() > 0.9 * RATE_HZ * (NO_TARGET[1] - NO_TARGET[0])
    assert np.all(np.isnan(y[lost]))
    # the dropped link: a NaN break between the last sample before and the first after
    before = np.flatnonzero(t < NO_DATA[0])[-1]
    assert np.isnan(y[before + 1]) and t[before + 2] >= NO_DATA[1]
    assert ps.finite_runs(y) == 3  # before the lost target, between, after the dropout


@pytest.mark.parametrize("step_s", [0.0, 24.0, -24.0])
def test_truth_is_plotted_on_the_telemetry_time_axis(tmp_path: Path, step_s: float) -> None:
    """The emulator host's clock stepping by +-24 s mid-run moves neither truth curve
    against the camera's: truth is placed on the telemetry's axis by the MCU clock."""
    run = collect(TolerantReader(_write_run(tmp_path, truth_step=(8.0, step_s))))
    kept: list[Figure] = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plt, "close", kept.append)
        files = plots.write_plots(run, analyse(run), tmp_path / "out")
    fig = dict(zip((Path(f).stem for f in files), kept, strict=True))["tracking_error"]
    line = _lines(fig)["true yaw error"]
    t = np.asarray(line.get_xdata(), dtype=np.float64)
    t = t[np.isfinite(np.asarray(line.get_ydata(), dtype=np.float64))]  # without the breaks
    sim = run.truth["sim_t"]
    assert t.shape == sim.shape
    # the telemetry's t is its MCU time (= sim time) from the run's origin (which a
    # backward-stepped truth stamp moves earlier)
    np.testing.assert_allclose(t, sim + run.telemetry["t"][0], atol=1e-6)
    for f in kept:
        plt.close(f)


def test_modes_are_shaded(figures: dict[str, Any]) -> None:
    ax = figures["tracking_error"].axes[0]
    bands = {p.get_label(): p for p in ax.patches if str(p.get_label()).startswith("mode: ")}
    assert set(bands) == {"mode: idle", "mode: stabilise", "mode: track"}
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"mode: idle", "mode: stabilise", "mode: track"} <= set(legend)


def test_attenuation_plot_leaves_out_idle_and_the_acquisition_slew(
    figures: dict[str, Any],
) -> None:
    lines = _lines(figures["base_motion_attenuation"])
    yaw = lines["platform ω_zp (yaw)"]
    t, y = np.asarray(yaw.get_xdata()), np.asarray(yaw.get_ydata())
    assert np.all(np.isnan(y[t < IDLE_END]))
    slew = (t >= TRACK_AT) & (t < TRACK_AT + 0.3)  # at least the fast part of the slew
    assert slew.any() and np.all(np.isnan(y[slew]))
    stab = (t > IDLE_END) & (t < TRACK_AT)
    assert np.all(np.isfinite(y[stab]))
    # what is drawn is the attenuated base motion, not the slew's rates (>= 15 deg/s)
    assert float(np.nanmax(np.abs(y))) < math.degrees(0.5 * 10 ** (-26 / 20)) * 1.05
    hatched = [p for p in figures["base_motion_attenuation"].axes[0].patches if p.get_hatch()]
    assert len(hatched) == 1
    assert isinstance(hatched[0], Rectangle)


def test_acquisition_slew_ends_when_the_error_stays_small() -> None:
    t = np.arange(0, 5, 0.01)
    mode = np.where(t < 1.0, ps.MODE_NAMES.index("stabilise"), ps.MODE_NAMES.index("track"))
    err = np.where(t < 2.0, 0.05, 1e-4)
    err[(t > 2.2) & (t < 2.3)] = 0.01  # a glitch inside the hold time restarts it
    slew = plots.acquisition_slew(t, mode, err, np.zeros_like(t))
    assert not slew[t < 1.0].any()
    assert slew[(t >= 1.0) & (t < 2.3)].all()
    assert not slew[t >= 2.31].any()


def test_spectrum_is_welch_on_log_axes_with_the_base_frequency(
    figures: dict[str, Any],
) -> None:
    ax = figures["attenuation_spectrum"].axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    lines = _lines(figures["attenuation_spectrum"])
    marker = lines[f"base motion {BASE_HZ:.2f} Hz"]
    np.testing.assert_allclose(marker.get_xdata(), [BASE_HZ, BASE_HZ], rtol=1e-6)
    f, asd = (np.asarray(v) for v in lines["base ω_yb"].get_data())
    assert f[-1] <= ps.SPECTRUM_MAX_HZ
    assert abs(f[np.argmax(asd)] - BASE_HZ) < 0.3  # the peak is the base motion
    assert "Welch" in ax.get_title()


def test_welch_of_a_sine_gives_its_amplitude() -> None:
    """Parseval: a sine of amplitude A has PSD area A^2/2, whatever the window."""
    t = np.arange(0, 40, 0.002)
    x = 2.0 * np.sin(2 * np.pi * 3.0 * t)
    f, asd = ps.welch_asd(t, x, segment_s=4.0)
    area = float(np.sum(asd**2) * (f[1] - f[0]))
    assert area == pytest.approx(2.0**2 / 2, rel=0.02)
    assert f[np.argmax(asd)] == pytest.approx(3.0, abs=0.25)
    # a gap splits the data: no window straddles it, the area stays
    keep = (t < 15) | (t > 17)
    f2, asd2 = ps.welch_asd(t[keep], x[keep], segment_s=4.0)
    assert float(np.sum(asd2**2) * (f2[1] - f2[0])) == pytest.approx(2.0, rel=0.02)


def test_mode_codes_follow_the_schema() -> None:
    """The analysis codes modes by ModeName's order; the bands must read them alike."""
    from skyhold.schemas.serial_protocol import Mode
    from skyhold.supervisor.analyze import _MODE_CODE

    assert tuple(x.name.lower() for x in Mode) == ps.MODE_NAMES
    assert {name: i for i, name in enumerate(ps.MODE_NAMES)} == _MODE_CODE
