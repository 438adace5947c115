"""The paper's experiments (Sec. V, Table I) and generic BMI / step experiments.

Metrics come from :mod:`skyhold.metrics` (the same code the supervisor uses on
recordings): BMI per paper eq. (4) as the median per-cycle amplitude ratio, jitter from the
integrated LOS rate, step response of the tracking error.
"""

from __future__ import annotations

import bisect
import cmath
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold import metrics
from skyhold.plant_emulator import design
from skyhold.plant_emulator.base_motion import BaseMotion, sine
from skyhold.plant_emulator.batch import RunConfig, RunResult, run
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.plant_emulator.sim_settings import ABLATIONS, HAND_PIVOT_M, TRACK_SETTLE_S
from skyhold.schemas.profiles import ControlProfile, load_profile
from skyhold.schemas.serial_protocol import Mode

PLATFORM_AXES = {"pitch": "wpy", "yaw": "wpz", "roll": "wpx"}
SETTLE_S = 1.5  # analysis starts this long after the base motion starts (ramp + lock-on)
#: Plot data an experiment fills in when given a ``traces`` dict: plain arrays (s, rad,
#: rad/s) and numbers, keyed by name; never part of the returned results or their JSON.
Traces = dict[str, Any]


def _slot(traces: Traces | None, key: str) -> Traces | None:
    """A new sub-dict ``traces[key]`` (None if no traces are collected)."""
    if traces is None:
        return None
    slot: Traces = {}
    traces[key] = slot
    return slot


@dataclass(frozen=True)
class Row:
    """One line of the paper table."""

    name: str
    unit: str
    paper: float
    skyhold: float
    tolerance: str
    passed: bool | None
    key: str = ""  #: the :data:`REFERENCES` key (stable across wording changes)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pass"] = d.pop("passed")
        return d


def bmi_run(
    base: BaseMotion,
    base_axis: str,
    psi: float = 0.0,
    theta: float = 0.0,
    motion_s: float = 10.0,
    freq_hz: float | None = None,
    seed: int = 0,
    plant: PlantParams | None = None,
    mode: Mode = Mode.TRACK,
    traces: Traces | None = None,
    profile: ControlProfile | None = None,
) -> dict[str, Any]:
    """One isolation test: BMI of every platform axis against ``base_axis``, jitter, and
    the true tracking error (``tracking_error``, :func:`true_tracking_error`; None unless
    in TRACK). ``traces``: filled with :func:`bmi_traces` of the run. ``profile``: the
    control profile (None: the firmware defaults and the preset's camera)."""
    cfg = RunConfig(
        duration_s=2.0 + motion_s,
        mode=mode,
        psi0=psi,
        theta0=theta,
        base=base,
        seed=seed,
        plant=plant,
        profile=profile,
    )
    r = run(cfg)
    out = analyse_bmi(r, base_axis, freq_hz)
    out["tracking_error"] = true_tracking_error(r)
    if traces is not None:
        traces.update(bmi_traces(r, base_axis), result=out)
    return out


def true_tracking_error(r: RunResult, after_s: float = TRACK_SETTLE_S) -> dict[str, float] | None:
    """The true line-of-sight error of a TRACK run (radial, from the truth columns
    ``err_yaw``/``err_pitch``: LOS to the target's inertial direction) from ``after_s``
    after the base motion starts: ``rms_mrad``, ``max_mrad``. None for another mode or
    when no sample is left."""
    if r.config.mode != Mode.TRACK:
        return None
    w = r.window(r.config.motion_start_s + after_s)
    err = np.column_stack([r.col("err_yaw")[w], r.col("err_pitch")[w]])
    try:
        res = metrics.tracking_error(err)
    except ValueError:
        return None
    return {"rms_mrad": res.rms_mrad, "max_mrad": res.max_mrad}


def bmi_traces(r: RunResult, base_axis: str) -> Traces:
    """Plot data of a BMI run: time ``t`` (s), the disturbed ``base`` rate and the true
    platform LOS rates ``pitch`` (w_yp) and ``yaw`` (w_zp) in rad/s, the initial gimbal
    angles (rad), and the times (s) the base motion and the BMI analysis window start.
    (:func:`bmi_run` adds its analysis as ``result``.)"""
    return {
        "t": r.t,
        "base": r.col("wb" + base_axis),
        "pitch": r.col("wpy"),
        "yaw": r.col("wpz"),
        "base_axis": base_axis,
        "psi": r.config.psi0,
        "theta": r.config.theta0,
        "motion_start_s": r.config.motion_start_s,
        "analysis_start_s": r.config.motion_start_s + SETTLE_S,
    }


def analyse_bmi(r: RunResult, base_axis: str, freq_hz: float | None = None) -> dict[str, Any]:
    """BMI (dB) per platform axis and jitter (mrad) of a run's analysis window.

    ``bmi`` and ``jitter`` use the true rates (the paper table). ``bmi_gyro`` uses the
    firmware's bias-corrected gyro rates, the signals telemetry carries and
    ``skyhold supervisor analyze`` reads from a recording: the gyros' 1 % cross-axis
    sensitivity (MPU-9150 spec +-2 %) is inside the loop, which nulls the *measured* z_p
    rate, so at theta = 45 deg the true yaw residual is larger than the measured one.
    """
    w = r.window(r.config.motion_start_s + SETTLE_S)
    t = r.t[w]
    base = r.col("wb" + base_axis)[w]
    base_gyro = r.col("gb" + base_axis)[w]
    out: dict[str, Any] = {"bmi": {}, "jitter": {}, "bmi_gyro": {}}
    for name, col in PLATFORM_AXES.items():
        if name == "roll":
            continue
        res = metrics.bmi_db(t, base, r.col(col)[w], freq_hz)
        out["bmi"][name] = res.to_dict()
        out["jitter"][name] = metrics.jitter(t, r.col(col)[w]).to_dict()
        gyro = metrics.bmi_db(t, base_gyro, r.col("g" + col[1:])[w], freq_hz)
        out["bmi_gyro"][name] = gyro.to_dict()
    return out


def jitter_run(
    seconds: float = 8.0,
    seed: int = 0,
    plant: PlantParams | None = None,
    mode: Mode = Mode.TRACK,
    profile: ControlProfile | None = None,
) -> dict[str, Any]:
    """Stationary base: jitter (mrad) per axis while tracking, and the true tracking
    error (LOS to target, radial; ``tracking``: RMS and max in mrad)."""
    cfg = RunConfig(duration_s=2.0 + seconds, mode=mode, seed=seed, plant=plant, profile=profile)
    r = run(cfg)
    w = r.window(2.0 + 1.0)
    out: dict[str, Any] = {
        n: metrics.jitter(r.t[w], r.col(c)[w]).to_dict()
        for n, c in (("pitch", "wpy"), ("yaw", "wpz"))
    }
    err = np.column_stack([r.col("err_yaw")[w], r.col("err_pitch")[w]])
    out["tracking"] = asdict(metrics.tracking_error(err))
    return out


def step_run(
    axis: str = "yaw",
    size_rad: float = 0.06,
    seconds: float = 4.0,
    seed: int = 0,
    plant: PlantParams | None = None,
    traces: Traces | None = None,
    profile: ControlProfile | None = None,
) -> dict[str, Any]:
    """Tracking step: the target jumps by ``size_rad``; step response of the tracking error
    (it jumps to the step size and decays to zero, like the paper's Figs. 9-10). The
    core's target jump check is opened for it (``target_max_jump_rad`` 1 rad).
    ``traces``: filled with the time ``t`` from the step (s), the target ``command``, the
    LOS angle ``response`` (command - tracking error) and the tracking ``error`` (rad),
    from 0.5 s before the step, the ``axis`` and the returned figures as ``result``."""
    t_step = 2.5
    cfg = RunConfig(
        duration_s=t_step + seconds,
        mode=Mode.TRACK,
        step_time_s=t_step,
        step_yaw=size_rad if axis == "yaw" else 0.0,
        step_pitch=size_rad if axis == "pitch" else 0.0,
        seed=seed,
        plant=plant,
        profile=profile,
        # The step is the test: the core's safety envelope refuses a target that jumps
        # by more than target_max_jump_rad (0.02 rad) and would only take the stepped
        # target after target_timeout_ms, as the paper's loop never did.
        firmware_params={"target_max_jump_rad": 1.0},
    )
    r = run(cfg)
    err = r.col("err_" + axis)
    w = r.window(t_step - 0.2)
    s = metrics.step_response(
        r.t[w], size_rad - err[w], t_step=t_step, initial=0.0, final=size_rad, band=0.02
    )
    d = s.to_dict()
    d["overshoot_mrad"] = (s.peak - size_rad) * 1e3
    d["size_rad"] = size_rad
    if traces is not None:
        wp = r.window(t_step - 0.5)
        cmd = np.where(r.t[wp] >= t_step, size_rad, 0.0)
        traces.update(
            t=r.t[wp] - t_step,
            command=cmd,
            response=cmd - err[wp],
            error=err[wp],
            axis=axis,
            result=d,
        )
    return d


def hand_held(p: PlantParams) -> PlantParams:
    """The plant under the paper's hand-applied base motion (rotation centre
    :data:`HAND_PIVOT_M` off the yaw axis)."""
    return p.with_(base_pivot_m=HAND_PIVOT_M)


def linear_part(p: PlantParams) -> PlantParams:
    """The plant without its non-smooth elements: H-bridge dead band, Coulomb and static
    friction set to zero; motor R/L/back-EMF, inertias and their coupling, viscous and
    cable terms, sensors, delays and the firmware unchanged. The emulator's counterpart of
    the linear models the paper designed and quoted its loop bandwidths on (Sec. IV-B)."""
    return p.with_(dead_time_s=0.0, fric_c=(0.0, 0.0), fric_s=(0.0, 0.0))


def paper_bmi_runs(
    plant: PlantParams,
    motion_s: float,
    seed: int,
    traces: Traces | None = None,
    profile: ControlProfile | None = None,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """The paper's three BMI tests (Table I, Fig. 11): aligned pitch, aligned yaw, and the
    cross-coupled test at theta = 45 deg, psi = -45 deg; returns their analyses.
    ``traces``: their :func:`bmi_traces` under ``pitch``, ``yaw`` and ``cross``."""
    pitch = bmi_run(
        sine("y", 1.1, 2.0),
        "y",
        motion_s=motion_s,
        freq_hz=2.0,
        seed=seed,
        plant=plant,
        traces=_slot(traces, "pitch"),
        profile=profile,
    )
    yaw = bmi_run(
        sine("z", 1.2, 2.5),
        "z",
        motion_s=motion_s,
        freq_hz=2.5,
        seed=seed,
        plant=plant,
        traces=_slot(traces, "yaw"),
        profile=profile,
    )
    cross = bmi_run(
        sine("y", math.radians(28.93), 1.5),
        "y",
        psi=math.radians(-45),
        theta=math.radians(45),
        motion_s=motion_s,
        freq_hz=1.5,
        seed=seed,
        plant=plant,
        traces=_slot(traces, "cross"),
        profile=profile,
    )
    return pitch, yaw, cross


def _response_trace(fr: FrequencyResponse, label: str) -> Traces:
    d = asdict(fr)
    d.update(label=label, bandwidth_hz=fr.bandwidth_hz, resonance_db=fr.resonance_db)
    return d


#: stepped-sine frequencies (Hz) and amplitudes: rate loop (rad/s), tracking loop (rad)
RATE_FREQS_HZ = (2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 60.0)
TRACK_FREQS_HZ = (0.1, 0.2, 0.3, 0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0, 2.5)
RATE_AMPLITUDE = 0.03  # rad/s: within the motor torque limit up to 60 Hz on both axes
TRACK_AMPLITUDE = 0.01  # rad: 7 px of the paper-rig camera
#: constant-torque drives tried for the linear-range rate sweep (fraction of stall torque)
RATE_DUTY_FRACTIONS = (0.9, 0.8, 0.7, 0.5, 0.35)
RATE_AMPLITUDE_CAP = 1.0  # rad/s: low-frequency cap of the constant-torque sweep


@dataclass(frozen=True)
class Ref:
    """One reference of the paper table: the paper's value, where it comes from, and the
    tolerance, which generates both the row's tolerance text and its check.

    ``kind``: ``abs`` (paper +- ``a`` in the row's unit), ``range`` (``a``-``b``),
    ``factor`` (paper / ``a`` .. paper x ``a``), or ``info`` (reported beside the paper's
    figure, not scored: a design value, a prediction, a figure that is not independent).
    """

    key: str
    name: str
    unit: str
    paper: float
    source: str
    kind: str
    a: float = 0.0
    b: float = 0.0

    @property
    def scored(self) -> bool:
        return self.kind != "info"

    def tolerance(self) -> str:
        if self.kind == "abs":
            return f"+-{self.a:g} {self.unit}"
        if self.kind == "range":
            return f"{self.a:g}-{self.b:g} {self.unit}"
        if self.kind == "factor":
            return f"factor {self.a:g}"
        if self.kind == "info":
            return "info"
        raise ValueError(f"{self.key}: unknown tolerance kind {self.kind!r}")

    def check(self, value: float) -> bool | None:
        if not self.scored:
            return None
        if not math.isfinite(value):
            return False
        if self.kind == "abs":
            return abs(value - self.paper) <= self.a
        if self.kind == "range":
            return self.a <= value <= self.b
        return self.paper / self.a <= value <= self.paper * self.a

    def row(self, value: float, digits: int = 2) -> Row:
        v = round(value, digits) if math.isfinite(value) else value
        return Row(
            self.name, self.unit, self.paper, v, self.tolerance(), self.check(value), self.key
        )


_T1 = "Table I"
_DESIGN = "Sec. IV-B (controller design: the loops 'were modelled as shown')"
#: Every reference of the paper table, in table order. Scored: what the paper MEASURED on
#: its rig (Table I, Sec. V, the Conclusion's achieved tracking error). Information: the
#: design values of Sec. IV-B (its linear models' figures, reported beside the design
#: tool's and the twin's), and the yaw track overshoot, which is not independent.
REFERENCES: tuple[Ref, ...] = (
    Ref(
        "bmi_pitch", "BMI aligned pitch (1.1 rad/s, 2 Hz, y_b -> y_p)", "dB", -34.4, _T1, "abs", 3.0
    ),
    Ref("bmi_yaw", "BMI aligned yaw (1.2 rad/s, 2.5 Hz, z_b -> z_p)", "dB", -31.5, _T1, "abs", 3.0),
    Ref(
        "bmi_cross_yp",
        "BMI cross-coupled y_p (28.93 deg/s, 1.5 Hz about y_b, th=45, psi=-45)",
        "dB",
        -30.0,
        _T1 + ", Fig. 11",
        "abs",
        3.0,
    ),
    Ref("bmi_cross_zp", "BMI cross-axis z_p (same test)", "dB", -26.3, _T1, "abs", 3.0),
    Ref(
        "step_overshoot",
        "yaw tracking step overshoot",
        "%",
        8.0,
        "Sec. V, Figs. 9-10",
        "range",
        4.0,
        12.0,
    ),
    Ref(
        "step_settling",
        "yaw tracking step settling (2 % band)",
        "s",
        1.5,
        "Sec. V, Figs. 9-10",
        "range",
        1.0,
        2.0,
    ),
    Ref(
        "track_overshoot_pitch",
        "pitch max track overshoot (150 mrad step, the size inferred from yaw)",
        "mrad",
        11.6,
        _T1,
        "factor",
        2.0,
    ),
    Ref("still_jitter_pitch", "stationary jitter pitch (max)", "mrad", 1.0, _T1, "factor", 2.0),
    Ref("still_jitter_yaw", "stationary jitter yaw (max)", "mrad", 0.5, _T1, "factor", 2.0),
    Ref(
        "dyn_jitter_pitch",
        "dynamic jitter pitch (max, aligned pitch test)",
        "mrad",
        2.35,
        _T1,
        "factor",
        2.0,
    ),
    Ref(
        "dyn_jitter_yaw",
        "dynamic jitter yaw (max, aligned yaw test)",
        "mrad",
        2.52,
        _T1,
        "factor",
        2.0,
    ),
    Ref(
        "tracking_error",
        "tracking error (RMS radial, stationary base, tracking)",
        "mrad",
        0.5,
        "Sec. VI (achieved tracking error)",
        "factor",
        2.0,
    ),
    Ref(
        "track_overshoot_yaw",
        "yaw max track overshoot (not independent: the 150 mrad step was inferred from "
        "12.3 mrad at the 8 % overshoot)",
        "mrad",
        12.3,
        _T1,
        "info",
    ),
    *(
        Ref(
            f"rate_{what}_{axis}_{basis}",
            f"rate loop {what} {axis}, {label}",
            "Hz" if what == "bandwidth" else "dB",
            38.0 if what == "bandwidth" else 3.0,
            _DESIGN,
            "info",
        )
        for what in ("bandwidth", "resonance")
        for axis in ("yaw", "pitch")
        for basis, label in (
            ("design", "design tool (its linear model, designed to meet the target)"),
            (
                "full_torque",
                "twin full model, linear range (largest unsaturated constant-torque stepped sine)",
            ),
            ("full_0p05", "twin full model, stepped sine 0.05 rad/s (the paper's disturbance)"),
        )
    ),
    *(
        Ref(
            f"track_{what}_{axis}_{basis}",
            f"tracking loop {what} {axis}, {label}",
            "Hz" if what == "bandwidth" else "dB",
            1.0 if what == "bandwidth" else 0.0,
            "Sec. IV-B (tracking controllers: ~1 Hz, no resonance)",
            "info",
        )
        for what in ("bandwidth", "resonance")
        for axis in ("yaw", "pitch")
        for basis, label in (
            ("design", "design tool (its linear model, designed to meet the target)"),
            ("full", f"twin full model, stepped sine {TRACK_AMPLITUDE * 1e3:g} mrad"),
        )
    ),
)
REF = {r.key: r for r in REFERENCES}
#: the paper's stated disturbance amplitude (Sec. IV-B: < 0.05 rad/s below 5 Hz), rad/s
PAPER_DISTURBANCE = 0.05


def paper_table(
    seed: int = 0,
    short: bool = False,
    plant: PlantParams | None = None,
    traces: Traces | None = None,
    profile: ControlProfile | None = None,
) -> list[Row]:
    """Run the paper's tests and compare with its values (:data:`REFERENCES`), on the
    ``paper`` control profile (``profile``: another one, e.g. to see skyhold's loops on
    the paper's tests).

    ``traces``: filled with the plot data of the runs (the numbers do not change):
    ``bmi`` (:func:`paper_bmi_runs`), ``step_yaw`` and ``step_pitch`` (:func:`step_run`),
    and the measured frequency responses as lists of dicts (a :class:`FrequencyResponse`'s
    fields plus ``label``, ``bandwidth_hz``, ``resonance_db``): ``rate_loop`` (full model,
    per axis and drive) and ``track_loop`` (per axis)."""
    p = plant or load_preset()
    prof = profile if profile is not None else load_profile("paper")
    motion = 5.0 if short else 12.0
    values: dict[str, float] = {}
    pitch, yaw, cross = paper_bmi_runs(hand_held(p), motion, seed, _slot(traces, "bmi"), prof)
    # The paper measured BMI with MPU-9150 gyros on the base and the platform, so the table
    # compares the emulated gyros' rates (bias-corrected, with their cross-axis sensitivity).
    values["bmi_pitch"] = pitch["bmi_gyro"]["pitch"]["bmi_db"]
    values["bmi_yaw"] = yaw["bmi_gyro"]["yaw"]["bmi_db"]
    values["bmi_cross_yp"] = cross["bmi_gyro"]["pitch"]["bmi_db"]
    values["bmi_cross_zp"] = cross["bmi_gyro"]["yaw"]["bmi_db"]
    secs = 3.0 if short else 4.0
    st = step_run(
        "yaw", 0.15, secs, seed=seed, plant=p, traces=_slot(traces, "step_yaw"), profile=prof
    )
    values["step_overshoot"] = st["overshoot_pct"]
    settle = st["settling_time_s"]
    values["step_settling"] = settle if settle is not None else math.inf
    values["track_overshoot_yaw"] = st["overshoot_mrad"]
    stp = step_run(
        "pitch", 0.15, secs, seed=seed, plant=p, traces=_slot(traces, "step_pitch"), profile=prof
    )
    values["track_overshoot_pitch"] = stp["overshoot_mrad"]
    still = jitter_run(4.0 if short else 8.0, seed=seed, plant=p, profile=prof)
    values["still_jitter_pitch"] = still["pitch"]["max_mrad"]
    values["still_jitter_yaw"] = still["yaw"]["max_mrad"]
    values["tracking_error"] = still["tracking"]["rms_mrad"]
    values["dyn_jitter_pitch"] = pitch["jitter"]["pitch"]["max_mrad"]
    values["dyn_jitter_yaw"] = yaw["jitter"]["yaw"]["max_mrad"]
    rate_tr: list[Traces] = []
    track_tr: list[Traces] = []
    if traces is not None:
        traces["rate_loop"], traces["track_loop"] = rate_tr, track_tr
    d = design.design_all(p)
    for axis in ("yaw", "pitch"):
        lp = d.rate_yaw if axis == "yaw" else d.rate_pitch
        tl = d.track_yaw if axis == "yaw" else d.track_pitch
        values[f"rate_bandwidth_{axis}_design"] = lp.bandwidth_hz
        values[f"rate_resonance_{axis}_design"] = lp.resonance_db
        values[f"track_bandwidth_{axis}_design"] = tl.bandwidth_hz
        values[f"track_resonance_{axis}_design"] = tl.resonance_db
        fr, _ = rate_response_linear(axis, seed=seed, plant=p, profile=prof)
        rate_tr.append(_response_trace(fr, f"{axis}, full model (linear range)"))
        values[f"rate_bandwidth_{axis}_full_torque"] = fr.bandwidth_hz
        values[f"rate_resonance_{axis}_full_torque"] = fr.resonance_db
        fr = frequency_response(
            "rate", axis, seed=seed, plant=p, amplitude=PAPER_DISTURBANCE, profile=prof
        )
        rate_tr.append(_response_trace(fr, f"{axis}, full model, {PAPER_DISTURBANCE:g} rad/s"))
        values[f"rate_bandwidth_{axis}_full_0p05"] = fr.bandwidth_hz
        values[f"rate_resonance_{axis}_full_0p05"] = fr.resonance_db
        fr = frequency_response("track", axis, seed=seed, plant=p, profile=prof)
        track_tr.append(_response_trace(fr, axis))
        values[f"track_bandwidth_{axis}_full"] = fr.bandwidth_hz
        values[f"track_resonance_{axis}_full"] = fr.resonance_db
    missing = [r.key for r in REFERENCES if r.key not in values]
    assert not missing, missing
    return [r.row(values[r.key], 3 if r.unit == "mrad" and r.paper < 2 else 2) for r in REFERENCES]


def ablation_table(
    seed: int = 0, motion_s: float = 8.0, causes: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """The BMI, jitter, step and rate-loop bandwidth metrics with each cause switched off
    (same seed; bandwidth as the full-model row of the paper table). ``causes``: a subset of
    :data:`ABLATIONS` by name (default all), in the table's order. Runs the ``paper``
    control profile (the causes are the paper rig's)."""
    base = hand_held(load_preset())
    prof = load_profile("paper")
    rows = []
    unknown = sorted(set(causes or ()) - set(ABLATIONS))
    if unknown:
        raise ValueError(
            f"unknown cause(s) {', '.join(unknown)}; choose from {', '.join(ABLATIONS)}"
        )
    for name, change in ABLATIONS.items():
        if causes is not None and name not in causes:
            continue
        p = replace(
            base, **{k: getattr(base, v) if isinstance(v, str) else v for k, v in change.items()}
        )
        pitch, yaw, cross = paper_bmi_runs(p, motion_s, seed, profile=prof)
        still = jitter_run(6.0, seed=seed, plant=p, profile=prof)
        st = step_run("yaw", 0.15, 4.0, seed=seed, plant=p, profile=prof)
        rows.append(
            {
                "cause off": name,
                "BMI pitch dB": pitch["bmi"]["pitch"]["bmi_db"],
                "BMI yaw dB": yaw["bmi"]["yaw"]["bmi_db"],
                "BMI cross y_p dB": cross["bmi"]["pitch"]["bmi_db"],
                "BMI cross z_p dB": cross["bmi"]["yaw"]["bmi_db"],
                "still jitter pitch mrad": still["pitch"]["max_mrad"],
                "still jitter yaw mrad": still["yaw"]["max_mrad"],
                "dyn jitter pitch mrad": pitch["jitter"]["pitch"]["max_mrad"],
                "dyn jitter yaw mrad": yaw["jitter"]["yaw"]["max_mrad"],
                "step overshoot %": st["overshoot_pct"],
                "rate BW yaw Hz": rate_response_linear("yaw", seed, p, prof)[0].bandwidth_hz,
                "rate BW pitch Hz": rate_response_linear("pitch", seed, p, prof)[0].bandwidth_hz,
            }
        )
    return rows


# ----------------------------------------------------------------------------------------
# Measured closed-loop frequency response (stepped sine on the batch simulator)


@dataclass(frozen=True)
class FrequencyResponse:
    """Measured closed-loop response: per frequency (Hz) gain (dB) and phase (deg)."""

    loop: str
    axis: str
    freqs_hz: tuple[float, ...]
    gain_db: tuple[float, ...]
    phase_deg: tuple[float, ...]
    amplitude: float = 0.0  #: drive amplitude (rad/s for the rate loop, rad for tracking)
    #: per frequency: peak |duty| of the driven axis over the analysed window (1 = supply)
    duty_peak: tuple[float, ...] = ()

    @property
    def bandwidth_hz(self) -> float:
        """First -3 dB crossing (log-interpolated), or the last frequency if none."""
        g = self.gain_db
        for i in range(1, len(g)):
            if g[i] < -3.0 <= g[i - 1]:
                f0, f1 = math.log(self.freqs_hz[i - 1]), math.log(self.freqs_hz[i])
                a = (-3.0 - g[i - 1]) / (g[i] - g[i - 1])
                return math.exp(f0 + a * (f1 - f0))
        return self.freqs_hz[-1] if g[-1] >= -3.0 else self.freqs_hz[0]

    @property
    def resonance_db(self) -> float:
        """Peak gain above 0 dB (0 if none)."""
        return max(0.0, max(self.gain_db))


def _segments(freqs: tuple[float, ...], min_s: float, cycles: float) -> list[tuple[float, float]]:
    """(start, length) of each stepped-sine segment (s, relative to the first)."""
    out, t = [], 0.0
    for f in freqs:
        n = max(cycles, math.ceil(min_s * f))
        out.append((t, n / f))
        t += n / f
    return out


def _stepped(
    freqs: tuple[float, ...],
    segs: list[tuple[float, float]],
    amp: float | tuple[float, ...],
    t0: float,
) -> Callable[[float], float]:
    starts = [s for s, _ in segs]
    amps = amp if isinstance(amp, tuple) else (amp,) * len(freqs)

    def u(t: float) -> float:
        tt = t - t0
        if tt < 0.0 or tt >= segs[-1][0] + segs[-1][1]:
            return 0.0
        i = bisect.bisect_right(starts, tt) - 1
        return amps[i] * math.sin(2 * math.pi * freqs[i] * (tt - starts[i]))

    return u


def _fit(t: NDArray[np.float64], x: NDArray[np.float64], f: float) -> complex:
    w = 2 * math.pi * f
    a = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t), t])
    c, *_ = np.linalg.lstsq(a, x, rcond=None)
    return complex(c[0], c[1])


def frequency_response(
    loop: str,
    axis: str,
    seed: int = 0,
    plant: PlantParams | None = None,
    amplitude: float | None = None,
    duty_fraction: float | None = None,
    profile: ControlProfile | None = None,
) -> FrequencyResponse:
    """Closed-loop response of the ``rate`` loop (true LOS rate per host rate setpoint,
    STABILISE mode) or the ``track`` loop (LOS angle per target angle, TRACK mode), one
    ``axis`` (yaw or pitch) at a time, base still, by a stepped sine. The first 40 % of
    every segment is discarded (transient); a sine + offset + drift is fitted to the rest.
    ``amplitude`` (rad/s or rad) overrides the default drive amplitude. ``duty_fraction``
    (rate loop only) schedules the amplitude per frequency so that the inertial torque
    J 2 pi f A needs that fraction of the supply at stall (``A = min(amplitude, d Vs kt /
    (R J 2 pi f))``): a constant-torque sweep, the usual way to keep a torque-limited
    loop out of saturation at high frequency without burying low frequencies in the
    dead band."""
    t0 = 3.0
    freqs: tuple[float, ...]
    if loop == "rate":
        freqs, amp = RATE_FREQS_HZ, RATE_AMPLITUDE
        segs = _segments(freqs, 0.3, 8)
    elif loop == "track":
        freqs, amp = TRACK_FREQS_HZ, TRACK_AMPLITUDE
        segs = _segments(freqs, 2.0, 3)
    else:
        raise ValueError(f"loop must be 'rate' or 'track', not {loop!r}")
    if amplitude is not None:
        amp = amplitude
    amps: float | tuple[float, ...] = amp
    if duty_fraction is not None:
        pp = plant or load_preset()
        j = design._axis_inertia(pp, axis)
        tau = duty_fraction * pp.supply_v * pp.motor_kt / pp.motor_r
        amps = tuple(min(amp, tau / (j * 2 * math.pi * f)) for f in freqs)
    u = _stepped(freqs, segs, amps, t0)
    yaw = axis == "yaw"

    def pair(t: float) -> tuple[float, float]:
        v = u(t)
        return (v, 0.0) if yaw else (0.0, v)

    total = t0 + segs[-1][0] + segs[-1][1] + 0.1
    cfg = RunConfig(
        duration_s=total,
        mode=Mode.STABILISE if loop == "rate" else Mode.TRACK,
        seed=seed,
        plant=plant,
        rate_setpoint=pair if loop == "rate" else None,
        target_motion=pair if loop == "track" else None,
        profile=profile,
    )
    r = run(cfg)
    names = {"rate": ("wpz", "wpy"), "track": ("psi", "theta")}[loop]
    y = r.col(names[0] if yaw else names[1])
    duty = r.col("duty_yaw" if yaw else "duty_pitch")
    gains, phases, dpk = [], [], []
    for f, (s, n) in zip(freqs, segs, strict=True):
        a, b = t0 + s + 0.4 * n, t0 + s + n
        sel = (r.t >= a) & (r.t < b)
        tt = r.t[sel] - t0 - s
        ref = np.array([u(t) for t in r.t[sel]])
        h = _fit(tt, y[sel], f) / _fit(tt, ref, f)
        # a joint held by friction for a whole segment gives exactly no motion: -240 dB
        gains.append(round(20 * math.log10(max(abs(h), 1e-12)), 3))
        phases.append(round(math.degrees(cmath.phase(h)), 2))
        dpk.append(round(float(np.max(np.abs(duty[sel]))), 3))
    return FrequencyResponse(
        loop,
        axis,
        freqs,
        tuple(gains),
        tuple(phases),
        amps if isinstance(amps, float) else 0.0,
        tuple(dpk),
    )


def rate_response_linear(
    axis: str,
    seed: int = 0,
    plant: PlantParams | None = None,
    profile: ControlProfile | None = None,
) -> tuple[FrequencyResponse, float]:
    """The rate loop's response in its linear range: the constant-torque sweep at the
    largest fraction of :data:`RATE_DUTY_FRACTIONS` whose peak duty stays below the
    firmware's duty limit (no saturation at any frequency), with that fraction."""
    from skyhold.plant_emulator.fwcore import FirmwareCore

    dmax = FirmwareCore(profile.params if profile is not None else {}, 1000.0).param("duty_max")
    fr = None
    for frac in RATE_DUTY_FRACTIONS:
        fr = frequency_response(
            "rate",
            axis,
            seed,
            plant,
            amplitude=RATE_AMPLITUDE_CAP,
            duty_fraction=frac,
            profile=profile,
        )
        if max(fr.duty_peak) < dmax - 1e-3:
            return fr, frac
    assert fr is not None
    return fr, RATE_DUTY_FRACTIONS[-1]
