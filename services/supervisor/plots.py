"""PNG plots of a run in the style of the paper's Figs. 9-12 (matplotlib, Agg backend)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from skyhold.supervisor.analyze import RunData

DEG = 180.0 / math.pi


#: the project's plot style (also used by :mod:`skyhold.plant_emulator.sim_plots`)
FIGSIZE = (9.0, 4.5)  #: inches, one panel
DPI = 110
LINE_WIDTH = 0.8
GRID_ALPHA = 0.3


def subplots(nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Any, Any]:
    """``plt.subplots`` on the Agg backend this module selects (no display needed)."""
    return plt.subplots(nrows, ncols, **kw)


def save_figure(fig: Any, path: Path) -> str:
    """Lay out, write as PNG and close ``fig``; returns the path as a string."""
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return str(path)


def _amplitude_spectrum(t: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum after resampling to a uniform grid (Hann window)."""
    n = t.shape[0]
    tu = np.linspace(t[0], t[-1], n)
    xu = np.interp(tu, t, x) - np.mean(x)
    w = np.hanning(n)
    spec = np.abs(np.fft.rfft(xu * w)) * 2.0 / np.sum(w)
    return np.fft.rfftfreq(n, (tu[-1] - tu[0]) / (n - 1)), spec


def write_plots(run: RunData, result: dict[str, Any], folder: Path) -> list[str]:
    """Write the plots that the run's data allow; returns the file names."""
    folder.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    tel = run.telemetry
    bmi = result.get("bmi", {})
    if tel and bmi.get("available"):
        ax_name = bmi["base_axis"][0]
        t, wb = tel["t"], tel[f"rate_b{ax_name}"]
        fig, ax = plt.subplots(figsize=FIGSIZE)
        ax.plot(t, wb * DEG, lw=0.8, label=f"base ω_{ax_name}b")
        ax.plot(t, tel["rate_py"] * DEG, lw=0.8, label="platform ω_yp (pitch)")
        ax.plot(t, tel["rate_pz"] * DEG, lw=0.8, label="platform ω_zp (yaw)")
        axes = bmi["axes"]
        ax.set_title(
            f"Base motion attenuation: BMI pitch {axes['pitch']['bmi_db']:.1f} dB, "
            f"yaw {axes['yaw']['bmi_db']:.1f} dB at {axes['pitch']['frequency_hz']:.2f} Hz"
        )
        ax.set_xlabel("time (s)")
        ax.set_ylabel("inertial rate (°/s)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
        files.append(save_figure(fig, folder / "base_motion_attenuation.png"))

        fig, ax = plt.subplots(figsize=FIGSIZE)
        for label, x in ((f"base ω_{ax_name}b", wb), ("platform ω_yp", tel["rate_py"]),
                         ("platform ω_zp", tel["rate_pz"])):  # fmt: skip
            f, a = _amplitude_spectrum(t, x)
            ax.semilogx(f[1:], 20 * np.log10(np.maximum(a[1:], 1e-9)), lw=0.8, label=label)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("amplitude (dB re 1 rad/s)")
        ax.set_title("Attenuation: amplitude spectra of base and platform rates")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        files.append(save_figure(fig, folder / "attenuation_spectrum.png"))
    if tel:
        fig, ax = plt.subplots(figsize=FIGSIZE)
        ax.plot(tel["t"], tel["track_err_yaw"] * 1e3, lw=0.8, label="camera yaw error")
        ax.plot(tel["t"], tel["track_err_pitch"] * 1e3, lw=0.8, label="camera pitch error")
        if run.truth:
            ax.plot(run.truth["t"], run.truth["err_yaw"] * 1e3, lw=0.8, ls="--",
                    label="true yaw error")  # fmt: skip
            ax.plot(run.truth["t"], run.truth["err_pitch"] * 1e3, lw=0.8, ls="--",
                    label="true pitch error")  # fmt: skip
        ax.set_xlabel("time (s)")
        ax.set_ylabel("tracking error (mrad)")
        ax.set_title("Tracking error")
        ax.grid(True, alpha=0.3)
        ax.legend()
        files.append(save_figure(fig, folder / "tracking_error.png"))
    steps = result.get("steps") or []
    if tel and steps:
        fig, axs = plt.subplots(len(steps[:6]), 1, figsize=(9, 2.6 * len(steps[:6])), squeeze=False)
        for ax, st in zip(axs[:, 0], steps[:6], strict=False):
            key = "psi" if st["axis"] == "yaw" else "theta"
            cmd = "pos_cmd_yaw" if st["axis"] == "yaw" else "pos_cmd_pitch"
            sel = (tel["t"] >= st["t_s"] - 0.2) & (tel["t"] <= st["t_s"] + 5.0)
            ax.plot(tel["t"][sel], tel[cmd][sel] * 1e3, lw=0.8, label="command")
            ax.plot(tel["t"][sel], tel[key][sel] * 1e3, lw=0.8, label="angle")
            ax.set_ylabel(f"{st['axis']} (mrad)")
            ax.set_title(
                f"{st['axis']} step {st['step_rad'] * 1e3:.1f} mrad: overshoot "
                f"{st['overshoot_pct']:.1f} %, settling "
                + (f"{st['settling_time_s']:.2f} s" if st["settling_time_s"] is not None else "-")
            )
            ax.grid(True, alpha=0.3)
            ax.legend(loc="lower right")
        axs[-1, 0].set_xlabel("time (s)")
        files.append(save_figure(fig, folder / "step_response.png"))
    return files
