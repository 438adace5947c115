"""Which paper metric identifies which plant parameter: ``skyhold sim sensitivity``.

Every parameter the emulator calls *identified* must come from a metric that moves with
it. Each parameter below is varied by -25 % / +25 % around its preset value, the paper
table's measured metrics are re-run (same seed), and each change is expressed in units
of that row's tolerance half-width (``abs``: +- a; ``range``: half the range; ``factor``:
log ratio over log factor). A parameter is identified by the metric with the largest
normalised sensitivity if that metric moves by at least :data:`SENSITIVE` tolerance
half-widths over the +-25 % span; otherwise no metric pins it and it is *assumed*. When
another parameter moves that metric as much (``confounded with``), the metric identifies
one of them only given the other.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from skyhold.plant_emulator import experiments
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.plant_emulator.sim_settings import HAND_PIVOT_M
from skyhold.schemas.profiles import load_profile

#: metrics re-run per variant (keys of :data:`experiments.REF`)
METRICS = (
    "bmi_pitch",
    "bmi_yaw",
    "bmi_cross_yp",
    "bmi_cross_zp",
    "step_overshoot",
    "dyn_jitter_pitch",
    "dyn_jitter_yaw",
)
SPAN = 0.25  #: relative change of each parameter, each way
#: a metric that moves by less than this many tolerance half-widths over the +-25 % span
#: does not identify the parameter
SENSITIVE = 0.5


def _scale_pair(v: tuple[float, float], f: float) -> tuple[float, float]:
    return v[0] * f, v[1] * f


@dataclass(frozen=True)
class Parameter:
    """A plant parameter the paper table leans on, and how to scale it."""

    name: str
    nominal: str  #: its preset value, for the table
    claimed: str  #: what the docs said it was identified from
    apply: Callable[[PlantParams, float], PlantParams]  #: plant with the parameter x f


def _pivot(p: PlantParams, f: float) -> PlantParams:
    r = HAND_PIVOT_M
    return p.with_(base_pivot_m=(r[0] * f, r[1] * f, r[2] * f))


PARAMETERS: tuple[Parameter, ...] = (
    Parameter(
        "H-bridge dead time",
        "2.0 us",
        "aligned pitch BMI",
        lambda p, f: p.with_(dead_time_s=p.dead_time_s * f),
    ),
    Parameter(
        "camera latency",
        "165 ms",
        "yaw step overshoot",
        lambda p, f: p.with_(cam_latency_s=p.cam_latency_s * f),
    ),
    Parameter("hand-held pivot offset", "0.30 m", "aligned yaw BMI", _pivot),
    Parameter(
        "joint friction (Coulomb and static, both joints)",
        "yaw 20/26, pitch 12/16 mN m",
        "assumed",
        lambda p, f: p.with_(fric_c=_scale_pair(p.fric_c, f), fric_s=_scale_pair(p.fric_s, f)),
    ),
)


def _metrics(p_hand: PlantParams, p: PlantParams, seed: int, motion_s: float) -> dict[str, float]:
    paper = load_profile("paper")  # the paper's metrics, on the paper's loops
    pitch, yaw, cross = experiments.paper_bmi_runs(p_hand, motion_s, seed, profile=paper)
    st = experiments.step_run("yaw", 0.15, 4.0, seed=seed, plant=p, profile=paper)
    return {
        "bmi_pitch": pitch["bmi_gyro"]["pitch"]["bmi_db"],
        "bmi_yaw": yaw["bmi_gyro"]["yaw"]["bmi_db"],
        "bmi_cross_yp": cross["bmi_gyro"]["pitch"]["bmi_db"],
        "bmi_cross_zp": cross["bmi_gyro"]["yaw"]["bmi_db"],
        "step_overshoot": st["overshoot_pct"],
        "dyn_jitter_pitch": pitch["jitter"]["pitch"]["max_mrad"],
        "dyn_jitter_yaw": yaw["jitter"]["yaw"]["max_mrad"],
    }


def normalised(key: str, lo: float, hi: float) -> float:
    """|hi - lo| in tolerance half-widths of row ``key``."""
    ref = experiments.REF[key]
    if ref.kind == "abs":
        return abs(hi - lo) / ref.a
    if ref.kind == "range":
        return abs(hi - lo) / (0.5 * (ref.b - ref.a))
    if lo <= 0 or hi <= 0:
        return math.inf
    return abs(math.log(hi / lo)) / math.log(ref.a)


def sensitivity(
    seed: int = 0,
    motion_s: float = 8.0,
    plant: PlantParams | None = None,
    names: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Per parameter: the metrics at -25 % / preset / +25 %, each metric's normalised
    sensitivity, the metric that identifies it (or None: assumed)."""
    base = plant or load_preset()
    nominal = _metrics(experiments.hand_held(base), base, seed, motion_s)
    out: list[dict[str, Any]] = []
    for par in PARAMETERS:
        if names is not None and par.name not in names:
            continue
        lo_p = par.apply(base, 1.0 - SPAN)
        hi_p = par.apply(base, 1.0 + SPAN)
        if par.apply is _pivot:
            lo_h, hi_h = _pivot(base, 1.0 - SPAN), _pivot(base, 1.0 + SPAN)
        else:
            lo_h, hi_h = experiments.hand_held(lo_p), experiments.hand_held(hi_p)
        lo = _metrics(lo_h, lo_p, seed, motion_s)
        hi = _metrics(hi_h, hi_p, seed, motion_s)
        sens = {k: normalised(k, lo[k], hi[k]) for k in METRICS}
        best = max(sens, key=lambda k: sens[k])
        out.append(
            {
                "parameter": par.name,
                "preset": par.nominal,
                "claimed from": par.claimed,
                "low": lo,
                "preset value": nominal,
                "high": hi,
                "sensitivity": sens,
                "identified by": best if sens[best] >= SENSITIVE else None,
            }
        )
    # a metric that two parameters both move identifies neither alone
    for r in out:
        best = r["identified by"]
        r["confounded with"] = [
            o["parameter"]
            for o in out
            if best is not None and o is not r and o["sensitivity"][best] >= SENSITIVE
        ]
    return out
