"""`skyhold sim compare`: the ``paper`` profile against ``skyhold``, and each element's share.

Cases (:data:`CASES`): the car, the ship and a static base, all in TRACK at the paper's
worst orientation, theta = 45 deg, psi = -45 deg. Configurations: ``paper``, ``skyhold``,
and for each element of skyhold (:func:`skyhold.schemas.profiles.elements`: the
parameters that differ from paper, a yaw/pitch pair taken as one, and the camera)
skyhold with that one element at its paper value ("leave-one-out": how much worse
skyhold gets without it). Figures per run: the true LOS error (radial, RMS and max, mrad,
from :data:`~.sim_settings.TRACK_SETTLE_S` after the motion starts) and the BMI of the
pitch (y_p against y_b) and yaw (z_p against z_b) LOS rates in dB over the same window
(None on the static base, or with less than one disturbance cycle). The target starts
:data:`TARGET_OFFSET_RAD` off the line of sight.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold import metrics
from skyhold.plant_emulator.base_motion import BaseMotion, Ship, Still, car
from skyhold.plant_emulator.batch import RunConfig, RunResult, run
from skyhold.plant_emulator.experiments import true_tracking_error
from skyhold.plant_emulator.plant_params import PlantParams
from skyhold.plant_emulator.sim_settings import (
    COMPARE_DURATION_S,
    COMPARE_PSI_DEG,
    COMPARE_THETA_DEG,
    TRACK_SETTLE_S,
)
from skyhold.schemas.profiles import ControlProfile, Element, elements, load_profile
from skyhold.schemas.serial_protocol import Mode

Array = NDArray[np.float64]
CASES = ("car", "ship", "static")
#: the target's offset from the initial LOS (yaw, pitch; rad): the loop acquires it first,
#: so a static base is a test of how still the loop holds a target it moved to, not a
#: platform that never had to move (an error of exactly 0 from the start)
TARGET_OFFSET_RAD = (3e-3, 2e-3)
#: the columns of a row, in table order
COLUMNS = ("config", "case", "rms_mrad", "max_mrad", "bmi_pitch_db", "bmi_yaw_db")


class _Cached:
    """A base motion whose rates are computed once per time grid: the car's 600 lines
    cost seconds per run, the same for every configuration of a case."""

    def __init__(self, motion: BaseMotion) -> None:
        self.motion = motion
        self._key: tuple[int, float, float] | None = None
        self._val: tuple[Array, Array] | None = None

    def rates(self, t: Array) -> tuple[Array, Array]:
        key = (int(t.shape[0]), float(t[0]), float(t[-1])) if t.shape[0] else (0, 0.0, 0.0)
        if self._key != key or self._val is None:
            self._key, self._val = key, self.motion.rates(t)
        w, dw = self._val
        return w.copy(), dw.copy()


def case_motion(case: str, duration_s: float, seed: int) -> BaseMotion:
    """The base motion of a case (rad/s in base axes)."""
    if case == "car":
        return car(duration_s=duration_s + 2.0, seed=seed)
    if case == "ship":
        return Ship(seed=seed)
    if case == "static":
        return Still()
    raise ValueError(f"unknown case {case!r}; choose from {', '.join(CASES)}")


def without(profile: ControlProfile, reference: ControlProfile, el: Element) -> ControlProfile:
    """``profile`` with element ``el`` at its ``reference`` value."""
    if el.is_camera:
        return replace(profile, name=f"{profile.name} - camera", camera=reference.camera)
    return replace(profile, name=f"{profile.name} - {el.name}", params={**profile.params, **el.off})


def configurations(
    reference: ControlProfile, profile: ControlProfile
) -> list[tuple[str, ControlProfile]]:
    """(label, profile) of every configuration: reference, profile, leave-one-outs."""
    out = [(reference.name, reference), (profile.name, profile)]
    for el in elements(reference, profile):
        p = without(profile, reference, el)
        out.append((p.name, p))
    return out


def _bmi(r: RunResult, start_s: float, axis: str, col: str) -> float | None:
    w = r.window(start_s)
    base = r.col("wb" + axis)[w]
    if float(np.max(np.abs(base), initial=0.0)) == 0.0:
        return None
    try:
        return metrics.bmi_db(r.t[w], base, r.col(col)[w]).bmi_db
    except ValueError:
        return None


def analyse(r: RunResult) -> dict[str, float | None]:
    """The row figures of one run (see the module doc)."""
    start = r.config.motion_start_s + TRACK_SETTLE_S
    te = true_tracking_error(r)
    return {
        "rms_mrad": te["rms_mrad"] if te else None,
        "max_mrad": te["max_mrad"] if te else None,
        "bmi_pitch_db": _bmi(r, start, "y", "wpy"),
        "bmi_yaw_db": _bmi(r, start, "z", "wpz"),
    }


def compare(
    duration_s: float = COMPARE_DURATION_S,
    seed: int = 0,
    plant: PlantParams | None = None,
    cases: Sequence[str] = CASES,
    progress: Callable[[str], None] | None = None,
    reference: ControlProfile | None = None,
    profile: ControlProfile | None = None,
) -> list[dict[str, Any]]:
    """Every configuration on every case; rows with :data:`COLUMNS`. ``progress`` gets a
    line after each run. ``reference``/``profile``: default ``paper``/``skyhold``."""
    ref = reference if reference is not None else load_profile("paper")
    prof = profile if profile is not None else load_profile("skyhold")
    configs = configurations(ref, prof)
    total = len(configs) * len(cases)
    rows: list[dict[str, Any]] = []
    for case in cases:
        motion = _Cached(case_motion(case, duration_s, seed))
        for label, p in configs:
            cfg = RunConfig(
                duration_s=2.0 + duration_s,
                mode=Mode.TRACK,
                psi0=math.radians(COMPARE_PSI_DEG),
                theta0=math.radians(COMPARE_THETA_DEG),
                base=motion,
                target_yaw=TARGET_OFFSET_RAD[0],
                target_pitch=TARGET_OFFSET_RAD[1],
                seed=seed,
                plant=plant,
                profile=p,
            )
            row: dict[str, Any] = {"config": label, "case": case, **analyse(run(cfg))}
            rows.append(row)
            if progress is not None:
                rms = row["rms_mrad"]
                shown = "-" if rms is None else f"{rms:.3f} mrad RMS"
                progress(f"[{len(rows)}/{total}] {case}, {label}: {shown}")
    return rows


def compare_figure(rows: Sequence[dict[str, Any]], path: Path, title: str) -> str:
    """Bar chart of the true LOS error RMS (mrad) per configuration, one group per case,
    the max as a thin marker; returns the file written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    cases = list(dict.fromkeys(r["case"] for r in rows))
    configs = list(dict.fromkeys(r["config"] for r in rows))
    by = {(r["case"], r["config"]): r for r in rows}
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 + 0.5 * len(cases) * len(configs)), 4.2))
    width = 0.8 / max(1, len(configs))
    for i, c in enumerate(configs):
        xs = [k + (i - (len(configs) - 1) / 2) * width for k in range(len(cases))]
        rms = [by[(case, c)]["rms_mrad"] or 0.0 for case in cases]
        mx = [by[(case, c)]["max_mrad"] or 0.0 for case in cases]
        ax.bar(xs, rms, width * 0.9, label=c)
        ax.plot(xs, mx, "k_", markersize=8)
    ax.axhline(0.25, color="0.4", linestyle="--", linewidth=0.8, label="0.25 mrad goal")
    ax.set_xticks(range(len(cases)), cases)
    ax.set_ylabel("true LOS error RMS (mrad); black marks: max")
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.08))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
