"""PNG plots of a run in the style of the paper's Figs. 9-12 (``skyhold supervisor analyze
--plots``, the demo). Style, units and helpers are :mod:`skyhold.plot_style`'s: rates in
deg/s, angles in mrad, firmware modes shaded, gaps where there is no data.

* ``base_motion_attenuation.png``: base and platform inertial rates over the stabilise
  and track samples, without the acquisition slew (:func:`acquisition_slew`), whose
  large platform rates are the tracking loop's, not the base motion's.
* ``attenuation_spectrum.png``: their amplitude spectral densities (Welch, log axes) up
  to :data:`~skyhold.plot_style.SPECTRUM_MAX_HZ`, the base frequency marked.
* ``tracking_error.png``: camera (telemetry) and true (emulator) LOS errors; no camera
  data (no valid target) is a gap, not a zero.
* ``step_response.png``: position-command steps and the gimbal angle's response.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold import plot_style as ps
from skyhold.plot_style import DPI, FIGSIZE, GRID_ALPHA, LINE_WIDTH, save_figure, subplots
from skyhold.supervisor.analyze import RunData, truth_on_telemetry

__all__ = [
    "DPI",
    "FIGSIZE",
    "GRID_ALPHA",
    "LINE_WIDTH",
    "acquisition_slew",
    "save_figure",
    "subplots",
    "write_plots",
]

Array = NDArray[np.float64]

#: the camera error within which the target counts as acquired (rad): a few times the
#: settled tracking error (about 0.8 mrad RMS in the compose test), far below a slew's
ACQUIRED_RAD = 2e-3
#: how long the error must stay within ACQUIRED_RAD for the slew to be over (s)
ACQUIRED_HOLD_S = 0.5
TRACK = ps.MODE_NAMES.index("track")
ACTIVE = (ps.MODE_NAMES.index("stabilise"), TRACK)


def acquisition_slew(t: Array, mode: Array, err_yaw: Array, err_pitch: Array) -> NDArray[np.bool_]:
    """``True`` for the samples of each acquisition slew: from an entry into track mode
    until the camera's radial error first stays within :data:`ACQUIRED_RAD` for
    :data:`ACQUIRED_HOLD_S` (to the end of that track stretch if it never does).
    Missing camera data (NaN) counts as not acquired."""
    t = np.asarray(t, dtype=np.float64)
    radial = np.hypot(err_yaw, err_pitch)
    near = np.isfinite(radial) & (radial <= ACQUIRED_RAD)
    out = np.zeros(t.shape[0], dtype=bool)
    for start, end, name in ps.mode_spans(t, mode):
        if name != "track":
            continue
        idx = np.flatnonzero((t >= start) & (t <= end) & (mode == TRACK))
        done = int(idx[-1]) + 1
        run_start: int | None = None
        for i in (int(k) for k in idx):
            if not near[i]:
                run_start = None
                continue
            run_start = i if run_start is None else run_start
            if t[i] - t[run_start] >= ACQUIRED_HOLD_S:
                done = run_start
                break
        out[idx[idx < done]] = True
    return out


def _rates_figure(
    tel: dict[str, Array], bmi: dict[str, Any], keep: NDArray[np.bool_],
    slew: NDArray[np.bool_], path: Path,
) -> str:  # fmt: skip
    ax_name = bmi["base_axis"][0]
    t, mode = tel["t"], tel["mode"]
    base, pitch, yaw = (
        ps.mask(tel[k] * ps.RAD_TO_DEG, keep) for k in (f"rate_b{ax_name}", "rate_py", "rate_pz")
    )
    tg, base, pitch, yaw = ps.with_gaps(t, base, pitch, yaw)
    fig, (top, bot) = subplots(2, 1, sharex=True, figsize=ps.TALL)
    top.plot(tg, base, lw=LINE_WIDTH, color="0.2", label=f"base ω_{ax_name}b")
    bot.plot(tg, pitch, lw=LINE_WIDTH, color="tab:blue", label="platform ω_yp (pitch)")
    bot.plot(tg, yaw, lw=LINE_WIDTH, color="tab:orange", label="platform ω_zp (yaw)")
    for ax in (top, bot):
        ps.shade_modes(ax, t, mode, legend=ax is top)
        for i, (start, end) in enumerate(ps.flag_spans(t, slew)):
            label = "acquisition slew (left out)" if ax is top and i == 0 else None
            ax.axvspan(start, end, facecolor="none", edgecolor="0.5", hatch="//", lw=0,
                       label=label)  # fmt: skip
        ax.grid(True, alpha=GRID_ALPHA)
        ps.legend(ax, loc="upper right")
    top.set_ylabel(ps.rate_label("base rate"))
    bot.set_ylabel(ps.rate_label("platform LOS rate"))
    bot.set_xlabel("time (s)")
    axes = bmi["axes"]
    top.set_title(
        f"Base motion attenuation: BMI pitch {axes['pitch']['bmi_db']:.1f} dB, "
        f"yaw {axes['yaw']['bmi_db']:.1f} dB at {axes['pitch']['frequency_hz']:.2f} Hz "
        "(stabilise and track, without the acquisition slew)"
    )
    return save_figure(fig, path)


def _spectrum_figure(
    tel: dict[str, Array], bmi: dict[str, Any], keep: NDArray[np.bool_], path: Path
) -> str:
    ax_name = bmi["base_axis"][0]
    f0 = float(bmi["axes"]["pitch"]["frequency_hz"])
    t = tel["t"]
    pieces = ps.segments(t, ps.mask(t, keep))
    longest = max((float(tp[-1] - tp[0]) for tp, _ in pieces), default=0.0)
    segment_s = min(max(8.0 / f0 if f0 > 0 else 8.0, 4.0), longest)
    fig, ax = subplots(figsize=FIGSIZE)
    for label, key, colour in (
        (f"base ω_{ax_name}b", f"rate_b{ax_name}", "0.2"),
        ("platform ω_yp (pitch)", "rate_py", "tab:blue"),
        ("platform ω_zp (yaw)", "rate_pz", "tab:orange"),
    ):
        f, asd = ps.welch_asd(t, ps.mask(tel[key] * ps.RAD_TO_DEG, keep), segment_s)
        if f.shape[0]:
            ax.loglog(f, asd, lw=LINE_WIDTH, color=colour, label=label)
    if f0 > 0:
        ps.mark_frequency(ax, f0, f"base motion {f0:.2f} Hz")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel(f"amplitude spectral density ({ps.RATE_UNIT}/√Hz)")
    ax.set_title(
        f"Base and platform rate spectra (Welch, {segment_s:.1f} s Hann windows; "
        "stabilise and track, without the acquisition slew)"
    )
    ax.grid(True, which="both", alpha=GRID_ALPHA)
    ps.legend(ax, loc="lower left")
    return save_figure(fig, path)


def _tracking_figure(run: RunData, path: Path) -> str:
    tel = run.telemetry
    fig, ax = subplots(figsize=FIGSIZE)
    ps.shade_modes(ax, tel["t"], tel["mode"])
    t, ey, ep = ps.with_gaps(
        tel["t"], tel["track_err_yaw"] * ps.RAD_TO_MRAD, tel["track_err_pitch"] * ps.RAD_TO_MRAD
    )
    ax.plot(t, ey, lw=LINE_WIDTH, color="tab:blue", label="camera yaw error")
    ax.plot(t, ep, lw=LINE_WIDTH, color="tab:orange", label="camera pitch error")
    if run.truth:
        # on the telemetry's time axis (matched on the MCU clock): a host clock step
        # between the emulator and the bridge does not shift one curve against the other
        _, t_truth = truth_on_telemetry(tel, run.truth)
        tt, ty, tp = ps.with_gaps(
            t_truth, run.truth["err_yaw"] * ps.RAD_TO_MRAD,
            run.truth["err_pitch"] * ps.RAD_TO_MRAD,
        )  # fmt: skip
        ax.plot(tt, ty, lw=LINE_WIDTH, ls="--", color="tab:blue", label="true yaw error")
        ax.plot(tt, tp, lw=LINE_WIDTH, ls="--", color="tab:orange", label="true pitch error")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ps.angle_label("tracking error"))
    ax.set_title("Tracking error (gaps: no valid camera target or no data)")
    ax.grid(True, alpha=GRID_ALPHA)
    ps.legend(ax, loc="upper right", ncols=2)
    return save_figure(fig, path)


def _steps_figure(tel: dict[str, Array], steps: list[dict[str, Any]], path: Path) -> str:
    shown = steps[:6]
    fig, axs = subplots(len(shown), 1, figsize=(9, 2.6 * len(shown)), squeeze=False)
    for ax, st in zip(axs[:, 0], shown, strict=False):
        key = "psi" if st["axis"] == "yaw" else "theta"
        cmd = "pos_cmd_yaw" if st["axis"] == "yaw" else "pos_cmd_pitch"
        sel = (tel["t"] >= st["t_s"] - 0.2) & (tel["t"] <= st["t_s"] + 5.0)
        t, c, y = ps.with_gaps(
            tel["t"][sel], tel[cmd][sel] * ps.RAD_TO_MRAD, tel[key][sel] * ps.RAD_TO_MRAD
        )
        ax.plot(t, c, lw=LINE_WIDTH, color="0.2", ls="--", label="command")
        ax.plot(t, y, lw=LINE_WIDTH, color="tab:blue", label="angle")
        ax.set_ylabel(ps.angle_label(st["axis"]))
        settle = st["settling_time_s"]
        ax.set_title(
            f"{st['axis']} step {st['step_rad'] * ps.RAD_TO_MRAD:.1f} mrad: overshoot "
            f"{st['overshoot_pct']:.1f} %, settling "
            + (f"{settle:.2f} s" if settle is not None else "-")
        )
        ax.grid(True, alpha=GRID_ALPHA)
        ps.legend(ax, loc="lower right")
    axs[-1, 0].set_xlabel("time (s)")
    return save_figure(fig, path)


def write_plots(run: RunData, result: dict[str, Any], folder: Path) -> list[str]:
    """Write the plots that the run's data allow; returns the file names."""
    folder.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    tel = run.telemetry
    bmi = result.get("bmi", {})
    if tel and bmi.get("available"):
        slew = acquisition_slew(tel["t"], tel["mode"], tel["track_err_yaw"],
                                tel["track_err_pitch"])  # fmt: skip
        keep = np.isin(tel["mode"], ACTIVE) & ~slew
        files.append(_rates_figure(tel, bmi, keep, slew, folder / "base_motion_attenuation.png"))
        files.append(_spectrum_figure(tel, bmi, keep, folder / "attenuation_spectrum.png"))
    if tel:
        files.append(_tracking_figure(run, folder / "tracking_error.png"))
    steps = result.get("steps") or []
    if tel and steps:
        files.append(_steps_figure(tel, steps, folder / "step_response.png"))
    return files
