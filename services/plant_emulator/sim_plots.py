"""PNG figures of the batch experiments (``skyhold sim bmi|step|paper --plots DIR``).

Fed by plain arrays and dicts: the experiments' ``traces`` (see
:data:`skyhold.plant_emulator.experiments.Traces`, SI units: s, rad, rad/s) and the paper
table's rows as dicts. Style, units, Agg backend and saving are :mod:`skyhold.plot_style`'s
(shared with the supervisor's plots). Shown: time s, angles mrad, rates deg/s, frequency
Hz, gain dB, phase deg. Each batch run is in one firmware mode, so no mode bands here.
"""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import NullFormatter
from numpy.typing import NDArray

from skyhold import plot_style as ps
from skyhold.plot_style import FIGSIZE, GRID_ALPHA, LINE_WIDTH, TALL, save_figure, subplots

Data = Mapping[str, Any]
Array = NDArray[np.float64]
#: the paper's loop design targets (Sec. IV-B): rate loops ~38 Hz, tracking loops ~1 Hz
RATE_TARGET_HZ = 38.0
TRACK_TARGET_HZ = 1.0

_AXIS_COLOURS = {"yaw": "tab:blue", "pitch": "tab:orange"}
_PASS_COLOURS = {True: "tab:green", False: "tab:red", None: "0.55"}


def _a(x: Any) -> Array:
    return np.asarray(x, dtype=np.float64)


def _seconds(x: float | None) -> str:
    return "never" if x is None else f"{x:.2f} s"


def step_figure(trace: Data, path: Path) -> str:
    """A tracking step like the paper's Figs. 9-10 (Ytc command, Yte error): top, command
    and LOS angle with the settling band and the peak; bottom, the tracking error zoomed
    on the settling band with the settling time. ``trace`` as ``step_run`` fills it."""
    res = trace["result"]
    t = _a(trace["t"])
    cmd, y, err = (_a(trace[k]) * 1e3 for k in ("command", "response", "error"))
    y0, yf = res["initial"] * 1e3, res["final"] * 1e3
    size = yf - y0
    band = res["band"] * abs(size)
    band_label = f"±{res['band'] * 100:g} % settling band"
    settle = res["settling_time_s"]
    fig, (top, bot) = subplots(2, 1, sharex=True, figsize=TALL, height_ratios=(3, 2))
    top.axhspan(yf - band, yf + band, color="tab:green", alpha=0.2, lw=0, label=band_label)
    tg, cmd_g, y_g, err_g = ps.with_gaps(t, cmd, y, err)
    top.plot(tg, cmd_g, lw=1.2, color="0.2", ls="--", label="command (target angle)")
    top.plot(tg, y_g, lw=1.2, color="tab:blue", label="LOS angle (command - tracking error)")
    after = np.flatnonzero(t >= 0.0)
    if after.shape[0]:
        k = int(after[np.argmax(np.sign(size) * y[after])])
        top.plot(t[k], y[k], "v", color="tab:red", ms=7, label="peak")
        top.annotate(
            f"overshoot {res['overshoot_pct']:.1f} % ({res['overshoot_mrad']:.2f} mrad)",
            (t[k], y[k]),
            xytext=(10, 0),
            textcoords="offset points",
            va="center",
            color="tab:red",
        )
    top.set_ylabel(ps.angle_label(f"{trace['axis']} angle"))
    axis = trace["axis"]
    rise = _seconds(res["rise_time_s"])
    top.set_title(
        f"{axis} tracking step {size:g} mrad: overshoot {res['overshoot_pct']:.1f} %, "
        f"settling ({res['band'] * 100:g} %) {_seconds(settle)}, rise {rise}"
    )
    bot.axhspan(-band, band, color="tab:green", alpha=0.2, lw=0, label=band_label)
    bot.plot(tg, err_g, lw=LINE_WIDTH, color="tab:orange", label="tracking error (zoomed)")
    peak_err = abs(res["peak"] - res["final"]) * 1e3
    lim = max(3.0 * band, 1.5 * peak_err, 1e-3)
    bot.set_ylim(-lim, lim)
    bot.set_ylabel(ps.angle_label("tracking error"))
    bot.set_xlabel("time from the step (s)")
    for ax in (top, bot):
        if settle is not None:
            ax.axvline(settle, color="tab:green", lw=1.0, ls=":", label=f"settled {settle:.2f} s")
        ax.grid(True, alpha=GRID_ALPHA)
        ax.legend(loc="lower right" if ax is top else "upper right", fontsize="small")
    return save_figure(fig, path)


def _bmi_label(name: str, result: Data) -> str:
    true, gyro = result["bmi"][name]["bmi_db"], result["bmi_gyro"][name]["bmi_db"]
    return f"BMI {true:.1f} dB (gyros {gyro:.1f} dB)"


def bmi_figure(trace: Data, path: Path, title: str) -> str:
    """Base motion isolation like the paper's Figs. 11-12: base rate (top) and the
    platform's LOS rates (bottom, own scale) vs time, the BMI window shaded, BMI per
    platform axis in the legend and title. ``trace`` as ``bmi_run`` fills it."""
    res = trace["result"]
    deg = ps.RAD_TO_DEG
    t, base, pitch, yaw = ps.with_gaps(
        _a(trace["t"]), _a(trace["base"]) * deg, _a(trace["pitch"]) * deg,
        _a(trace["yaw"]) * deg,
    )  # fmt: skip
    ax_name = trace["base_axis"]
    start, end = float(trace["analysis_start_s"]), float(t[-1])
    fig, (top, bot) = subplots(2, 1, sharex=True, figsize=TALL)
    top.plot(t, base, lw=LINE_WIDTH, color="0.2", label=f"base ω_{ax_name}b")
    bot.plot(t, pitch, lw=LINE_WIDTH, color="tab:blue",
             label="platform ω_yp (pitch): " + _bmi_label("pitch", res))  # fmt: skip
    bot.plot(t, yaw, lw=LINE_WIDTH, color="tab:orange",
             label="platform ω_zp (yaw): " + _bmi_label("yaw", res))  # fmt: skip
    for ax in (top, bot):
        ax.axvspan(start, end, color="0.85", alpha=0.5, lw=0, label="BMI window")
        ax.grid(True, alpha=GRID_ALPHA)
        ps.legend(ax, loc="upper left")
    b = res["bmi"]["pitch"]
    top.set_ylabel(ps.rate_label("base rate"))
    bot.set_ylabel(ps.rate_label("platform LOS rate"))
    bot.set_xlabel("time (s)")
    angles = ""
    if trace.get("psi") or trace.get("theta"):
        angles = f", θ = {math.degrees(trace['theta']):.0f}°, ψ = {math.degrees(trace['psi']):.0f}°"
    top.set_title(
        f"{title}: base {b['base_amplitude'] * deg:.3g} {ps.RATE_UNIT} at "
        f"{b['frequency_hz']:.2f} Hz{angles}\n"
        f"BMI pitch {res['bmi']['pitch']['bmi_db']:.1f} dB, yaw {res['bmi']['yaw']['bmi_db']:.1f}"
        " dB (true rates; median per-cycle amplitude ratio, paper eq. 4)"
    )
    return save_figure(fig, path)


def response_figure(responses: Sequence[Data], target_hz: float, path: Path, title: str) -> str:
    """Measured closed-loop frequency responses (stepped sine): magnitude and phase vs
    frequency, the -3 dB level and the design target marked. Each response: ``freqs_hz``,
    ``gain_db``, ``phase_deg``, ``label``, ``bandwidth_hz``, ``resonance_db``, ``axis``
    (the colour; a second response of the same axis is dashed)."""
    fig, (mag, ph) = subplots(2, 1, sharex=True, figsize=TALL)
    seen: dict[str, int] = {}
    for r in responses:
        f = _a(r["freqs_hz"])
        n = seen[r["axis"]] = seen.get(r["axis"], -1) + 1
        style = {
            "color": _AXIS_COLOURS.get(r["axis"]),
            "ls": ("-", "--", ":")[n % 3],
            "marker": "o",
            "ms": 3,
            "lw": 1.0,
        }
        label = (
            f"{r['label']}: -3 dB at {r['bandwidth_hz']:.3g} Hz, peak {r['resonance_db']:.1f} dB"
        )
        mag.semilogx(f, _a(r["gain_db"]), label=label, **style)
        phase = np.degrees(np.unwrap(np.radians(_a(r["phase_deg"]))))
        ph.semilogx(f, phase, **style)
    mag.axhline(-3.0, color="0.4", lw=0.8, ls=":", label="-3 dB")
    for ax in (mag, ph):
        ax.axvline(
            target_hz,
            color="tab:red",
            lw=1.0,
            ls="--",
            label=f"design target {target_hz:g} Hz" if ax is mag else None,
        )
        ax.grid(True, which="both", alpha=GRID_ALPHA)
    f_all = np.concatenate([_a(r["freqs_hz"]) for r in responses] or [_a([1.0])])
    lo, hi = float(np.min(f_all)) / 1.05, float(np.max(f_all)) * 1.05
    ticks = [m * 10.0**e for e in range(-2, 4) for m in (1, 2, 5) if lo <= m * 10.0**e <= hi]
    ph.set_xticks(ticks, [f"{v:g}" for v in ticks])
    ph.xaxis.set_minor_formatter(NullFormatter())
    mag.set_ylabel("magnitude (dB)")
    ph.set_ylabel("phase (deg)")
    ph.set_xlabel("frequency (Hz)")
    mag.set_title(title)
    ps.legend(mag, loc="lower left")
    return save_figure(fig, path)


def tolerance_band(paper: float, tolerance: str) -> tuple[float, float] | None:
    """A paper-table tolerance as a range of skyhold/paper ratios (None if it is none,
    e.g. 'prediction', or the paper value is 0). ``< X`` ranges start at 0."""
    if paper == 0.0 or not math.isfinite(paper):
        return None
    tol = tolerance.strip()
    if m := re.fullmatch(r"\+-([\d.]+) %", tol):
        d = float(m[1]) / 100.0
        return 1.0 - d, 1.0 + d
    if m := re.fullmatch(r"\+-([\d.]+) \S+", tol):
        lo, hi = sorted(((paper - float(m[1])) / paper, (paper + float(m[1])) / paper))
        return lo, hi
    if m := re.fullmatch(r"factor ([\d.]+)", tol):
        return 1.0 / float(m[1]), float(m[1])
    if m := re.fullmatch(r"([\d.]+)-([\d.]+) \S+", tol):
        lo, hi = sorted((float(m[1]) / paper, float(m[2]) / paper))
        return lo, hi
    if m := re.search(r"< ?([\d.]+)", tol):
        return 0.0, float(m[1]) / paper
    return None


def _row_label(row: Data, width: int = 52) -> str:
    """A metric's full name wrapped to ``width`` characters, then its two values: long
    names are never cut, so no two rows read alike."""
    lines = textwrap.wrap(row["name"], width) or [""]
    lines.append(f"skyhold {row['skyhold']:g} vs paper {row['paper']:g} {row['unit']}")
    return "\n".join(lines)


def summary_figure(rows: Sequence[Data], path: Path) -> str:
    """skyhold vs paper per metric: the ratio skyhold/paper (log scale) as a dot, the
    tolerance as a band, green/red for within/outside it; predictions (not scored) in
    grey; 'info' rows left out. ``rows``: the paper table's rows as dicts."""
    shown = [r for r in rows if r["tolerance"] != "info"]
    lo_x, hi_x = 0.25, 4.0
    ratios: list[float | None] = []
    for r in shown:
        ok = r["paper"] != 0.0 and math.isfinite(r["skyhold"])
        ratios.append(r["skyhold"] / r["paper"] if ok else None)
    finite = [x for x in ratios if x is not None and x > 0.0]
    if finite:
        lo_x, hi_x = min(lo_x, min(finite) / 1.5), max(hi_x, max(finite) * 1.5)
    labels = [_row_label(r) for r in shown]
    n_lines = sum(label.count("\n") + 1 for label in labels)
    fig, ax = subplots(figsize=(FIGSIZE[0] + 3.0, 1.8 + 0.2 * n_lines + 0.12 * len(shown)))
    for i, (r, x) in enumerate(zip(shown, ratios, strict=True)):
        y = len(shown) - 1 - i
        band = tolerance_band(r["paper"], r["tolerance"])
        if band is not None:
            ax.barh(
                y,
                min(band[1], hi_x) - max(band[0], lo_x),
                left=max(band[0], lo_x),
                height=0.6,
                color="0.85",
                lw=0,
            )
        colour = _PASS_COLOURS[r["pass"]]
        if x is None:
            ax.text(
                1.0,
                y,
                f"paper 0: no ratio (tolerance {r['tolerance']})",
                va="center",
                ha="center",
                fontsize="small",
                color=colour,
                bbox={"fc": "white", "ec": "none", "pad": 1.0},
            )
            continue
        marker = "o" if x > lo_x else "<"
        ax.plot(
            max(x, lo_x),
            y,
            marker,
            color=colour,
            ms=7,
            mfc=colour if r["pass"] is not None else "white",
        )
    ax.axvline(1.0, color="0.3", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlim(lo_x, hi_x)
    ticks = [v for v in (0.25, 0.5, 0.8, 1.0, 1.25, 2.0, 4.0) if lo_x <= v <= hi_x]
    ax.set_xticks(ticks, [f"{v:g}" for v in ticks])
    ax.minorticks_off()
    ax.set_yticks(range(len(shown)), labels[::-1], fontsize="small", linespacing=1.1)
    ax.set_ylim(-0.7, len(shown) - 0.3)
    ax.set_xlabel("skyhold / paper (log scale); grey bar: the table's tolerance")
    n_scored = sum(1 for r in shown if r["pass"] is not None)
    n_ok = sum(1 for r in shown if r["pass"] is True)
    ax.set_title(f"skyhold vs paper: {n_ok}/{n_scored} scored metrics within tolerance")
    ax.grid(True, axis="x", alpha=GRID_ALPHA)
    handles = [
        Line2D([], [], ls="", marker="o", color=_PASS_COLOURS[True], label="within tolerance"),
        Line2D([], [], ls="", marker="o", color=_PASS_COLOURS[False], label="outside"),
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            color=_PASS_COLOURS[None],
            mfc="white",
            label="prediction (not scored)",
        ),
        Patch(color="0.85", label="tolerance"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return save_figure(fig, path)


def write_step_plots(trace: Data, folder: Path) -> list[str]:
    """``sim step --plots``: the step response figure."""
    folder.mkdir(parents=True, exist_ok=True)
    return [step_figure(trace, folder / f"step_{trace['axis']}.png")]


def write_bmi_plots(trace: Data, folder: Path, title: str = "Base motion isolation") -> list[str]:
    """``sim bmi --plots``: the base and platform rates figure."""
    folder.mkdir(parents=True, exist_ok=True)
    return [bmi_figure(trace, folder / f"bmi_{trace['base_axis']}b.png", title)]


def write_paper_plots(traces: Data, rows: Sequence[Data], folder: Path) -> list[str]:
    """``sim paper --plots``: the figures of the runs behind the table (as
    ``experiments.paper_table`` fills ``traces``) and the skyhold-vs-paper summary."""
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    bmi = traces.get("bmi", {})
    for key, name, title in (
        ("pitch", "bmi_aligned_pitch.png", "Aligned pitch BMI (hand-held base)"),
        ("yaw", "bmi_aligned_yaw.png", "Aligned yaw BMI (hand-held base)"),
        ("cross", "bmi_cross_coupled.png", "Cross-coupled BMI, Figs. 11-12 (hand-held base)"),
    ):
        if key in bmi:
            files.append(bmi_figure(bmi[key], folder / name, title))
    for key in ("step_yaw", "step_pitch"):
        if key in traces:
            files.append(step_figure(traces[key], folder / f"{key}.png"))
    if traces.get("rate_loop"):
        files.append(
            response_figure(
                traces["rate_loop"],
                RATE_TARGET_HZ,
                folder / "rate_loop_response.png",
                "Rate loop (full model): LOS rate per rate setpoint (stepped sine)",
            )
        )
    if traces.get("track_loop"):
        files.append(
            response_figure(
                traces["track_loop"],
                TRACK_TARGET_HZ,
                folder / "tracking_loop_response.png",
                "Tracking loop: LOS angle per target angle (stepped sine)",
            )
        )
    files.append(summary_figure(rows, folder / "paper_summary.png"))
    return files
