"""Analysis core: the messages of a run -> the paper's figures (Table I) as a dict.

Input is an iterable of :class:`~skyhold.supervisor.mcap_read.McapMessage`; only
``skyhold.McuTelemetry``, ``skyhold.GroundTruth`` and ``skyhold.TargetObservation`` are
used. Times come from each message's own ``stamp_ns``, except that the telemetry-only
figures (BMI, jitter, steps) run on the MCU clock that sampled them
(:func:`sample_clock`): a host stamp carries the bus and time-sync delays, and an
emulator that a loaded machine deschedules pauses its world and its MCU clock, which
host stamps would turn into a false gap. The run's duration and the vision rate come from
the recorder's receive times (MCAP ``log_time``), which run on a steady clock: a step of
a host's wall clock (NTP setting a Pi's clock, which has no RTC) would otherwise read as
time that passed.

* BMI (paper eq. 4): the disturbed base axis is the base gyro axis with the largest
  rate RMS; the platform's pitch (``rate_py``, about y_p) and yaw (``rate_pz``, about
  z_p) rates are compared with it over the stabilise/track samples
  (:func:`skyhold.metrics.bmi_by_axis`). ``aligned`` names the platform axis parallel to
  the disturbed base axis at zero gimbal angles (y_b -> pitch, z_b -> yaw).
* Jitter: platform pitch and yaw rates integrated over the same samples.
* Tracking error: the camera error from telemetry in track mode, and the emulator's true
  LOS error when ``emulator/truth`` was recorded, over the same samples: track mode with a
  camera error (the loop closed on the camera; until the first fix after entering track
  the telemetry has none, and the truth there is the acquisition offset, reported
  apart as ``no_fix_samples``). Each truth sample is matched to the telemetry on the
  MCU clock, which the emulator's ``sim_time_s`` shares (:func:`truth_telemetry_index`),
  so a step of the host's wall clock does not move it into another mode.
* Steps: every jump of a position command by more than :data:`STEP_MIN_RAD`; the gimbal
  angle's response until the next jump (at most :data:`STEP_WINDOW_S`).
* Settled figures (:func:`settled`): the true LOS error and the jitter over track mode
  from ``settle_s`` after the run first entered track, without the acquisition slew
  (``skyhold demo`` reports these as its settled figures).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from skyhold import metrics
from skyhold.schemas import messages as m
from skyhold.schemas.serial_protocol import Mode
from skyhold.supervisor.mcap_read import McapMessage

Array = NDArray[np.float64]

BASE_MIN_RATE = 0.01  #: base rate RMS below which there is no disturbance to isolate (rad/s)
STEP_MIN_RAD = 0.005  #: smallest position-command jump treated as a step (rad)
STEP_WINDOW_S = 5.0  #: longest step response window (s)
ACTIVE_MODES = ("stabilise", "track")

_TELEMETRY_FIELDS = (
    "psi", "theta", "rate_px", "rate_py", "rate_pz", "rate_bx", "rate_by", "rate_bz",
    "pos_cmd_yaw", "pos_cmd_pitch", "track_err_yaw", "track_err_pitch",
)  # fmt: skip
#: telemetry mode name -> the firmware's Mode code (the "mode" column holds the code)
_MODE_CODE = {mode.name.lower(): float(mode) for mode in Mode}


@dataclass
class RunData:
    """Column arrays of one run (times in s from the first message)."""

    t0_ns: int = 0
    #: incl. "t", "mode", "mcu_us", "log_t" (receive time, s) and "t_mcu" (:func:`sample_clock`)
    telemetry: dict[str, Array] = field(default_factory=dict)
    truth: dict[str, Array] = field(default_factory=dict)  #: "t", error and rate columns
    target: dict[str, Array] = field(default_factory=dict)  #: "t", "found", "log_t"
    counts: dict[str, int] = field(default_factory=dict)  #: messages per topic
    skipped: int = 0  #: messages of a known type that failed to decode


class _Collector:
    def __init__(self) -> None:
        self.tel: dict[str, list[float]] = {
            k: [] for k in ("t", "mode", "mcu_us", "log_t", *_TELEMETRY_FIELDS)
        }
        self.truth: dict[str, list[float]] = {
            k: [] for k in ("t", "sim_t", "log_t", "err_yaw", "err_pitch", "wb_x", "wb_y",
                            "wb_z", "wp_x", "wp_y", "wp_z")
        }  # fmt: skip
        self.target: dict[str, list[float]] = {"t": [], "found": [], "log_t": []}
        self.counts: dict[str, int] = {}
        self.skipped = 0
        self.dec_tel = msgspec.json.Decoder(m.McuTelemetry)
        self.dec_truth = msgspec.json.Decoder(m.GroundTruth)
        self.dec_target = msgspec.json.Decoder(m.TargetObservation)

    def add(self, msg: McapMessage) -> None:
        self.counts[msg.topic] = self.counts.get(msg.topic, 0) + 1
        try:
            if msg.schema == "skyhold.McuTelemetry":
                tm = self.dec_tel.decode(msg.data)
                self.tel["t"].append(tm.stamp_ns)
                self.tel["mode"].append(_MODE_CODE[tm.mode])
                self.tel["mcu_us"].append(tm.mcu_time_us)
                self.tel["log_t"].append(msg.log_time_ns / 1e9)
                for k in _TELEMETRY_FIELDS:
                    self.tel[k].append(getattr(tm, k))
            elif msg.schema == "skyhold.GroundTruth":
                gt = self.dec_truth.decode(msg.data)
                row = (gt.stamp_ns, gt.sim_time_s, msg.log_time_ns / 1e9, gt.los_error_yaw,
                       gt.los_error_pitch, *gt.base_rate_b, *gt.platform_rate_p)  # fmt: skip
                for k, v in zip(self.truth, row, strict=True):
                    self.truth[k].append(v)
            elif msg.schema == "skyhold.TargetObservation":
                ob = self.dec_target.decode(msg.data)
                self.target["t"].append(ob.stamp_ns)
                self.target["found"].append(1.0 if ob.found else 0.0)
                self.target["log_t"].append(msg.log_time_ns / 1e9)
        except (msgspec.DecodeError, KeyError):
            self.skipped += 1


def _columns(cols: dict[str, list[float]], t0_ns: int) -> dict[str, Array]:
    if not cols["t"]:
        return {}
    t_ns = np.asarray(cols["t"], dtype=np.int64)
    order = np.argsort(t_ns, kind="stable")
    out = {k: np.asarray(v, dtype=np.float64)[order] for k, v in cols.items() if k != "t"}
    out["t"] = (t_ns[order] - t0_ns).astype(np.float64) / 1e9
    return out


_U32 = 1 << 32
#: an MCU interval longer than the host's by more than this is not trusted (s)
MCU_SLACK_S = 0.5


def mcu_steps_us(
    t_host: Array, mcu_us: Array, slack_s: float = MCU_SLACK_S
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """The MCU counter's step between successive samples (us, its 32-bit wraps removed)
    and whether each can be trusted: not longer than the host's interval (``t_host``, s)
    by more than ``slack_s`` (s); a longer one is an MCU reset or a stray counter."""
    d_us = np.mod(np.diff(mcu_us.astype(np.int64)), _U32)
    return d_us, d_us / 1e6 <= np.diff(t_host) + slack_s


def sample_clock(t_host: Array, mcu_us: Array, slack_s: float = MCU_SLACK_S) -> Array:
    """Sample times (s, on ``t_host``'s origin) that advance as the MCU clock does.

    ``mcu_us`` is the 32-bit microsecond counter (it wraps after 71.6 min). Each step
    takes the MCU's own interval unless :func:`mcu_steps_us` does not trust it, where
    the host interval is used.
    """
    if t_host.shape[0] < 2:
        return t_host.copy()
    d_us, trusted = mcu_steps_us(t_host, mcu_us, slack_s)
    d = np.where(trusted, d_us / 1e6, np.diff(t_host))
    out: Array = t_host[0] + np.concatenate([[0.0], np.cumsum(d)])
    return out


def collect(messages: Iterable[McapMessage]) -> RunData:
    """Gather the columns the analysis needs from a stream of recorded messages."""
    c = _Collector()
    for msg in messages:
        c.add(msg)
    starts = [int(min(v["t"])) for v in (c.tel, c.truth, c.target) if v["t"]]
    t0 = min(starts) if starts else 0
    tel = _columns(c.tel, t0)
    if tel:
        tel["t_mcu"] = sample_clock(tel["t"], tel["mcu_us"])
    return RunData(
        t0_ns=t0,
        telemetry=tel,
        truth=_columns(c.truth, t0),
        target=_columns(c.target, t0),
        counts=c.counts,
        skipped=c.skipped,
    )


#: a truth sample is matched on the MCU clock when its sim time is within this of the
#: unwrapped MCU time of the telemetry received with it (s)
MCU_MATCH_S = 1.0
#: sim times at or beyond this (s, ~290 years, near int64 microseconds) are not a clock
SIM_MAX_S = 2.0**63 / 1e6 / 1000


def truth_telemetry_index(tel: dict[str, Array], truth: dict[str, Array]) -> NDArray[np.intp]:
    """For each truth sample, the index of the telemetry sample in effect at its time
    (:func:`truth_on_telemetry`)."""
    return truth_on_telemetry(tel, truth)[0]


def truth_on_telemetry(
    tel: dict[str, Array], truth: dict[str, Array]
) -> tuple[NDArray[np.intp], Array]:
    """For each truth sample, the index of the telemetry sample in effect at its time,
    and its time on the telemetry's axis (s, ``tel["t"]``'s origin: that sample's time
    plus the sim time elapsed since it; the truth's own stamps on the host fallback).

    The emulator's ``sim_time_s`` and the MCU clock count the same ticks, so the match is
    made on the MCU clock (the last telemetry sample at or before the truth's sim time,
    allowing whole wraps of the 32-bit counter). The host stamps are used instead when
    that clock cannot be trusted: a step :func:`mcu_steps_us` does not trust (an MCU
    reset, as in :func:`sample_clock`), or the sim times do not fit the MCU
    clock within :data:`MCU_MATCH_S` when compared at their receive times (a truth source
    on another clock).
    """
    n = tel["t"].shape[0]
    by_host: NDArray[np.intp] = np.clip(np.searchsorted(tel["t"], truth["t"]), 0, n - 1)
    host = (by_host, truth["t"])
    if "sim_t" not in truth or n < 2:
        return host
    d_us, trusted = mcu_steps_us(tel["t"], tel["mcu_us"])
    if not trusted.all() or not np.all(np.abs(truth["sim_t"]) < SIM_MAX_S):
        return host  # (a NaN or a sim time past int64 microseconds fails the test too)
    mcu_us = int(tel["mcu_us"][0]) + np.concatenate([[0], np.cumsum(d_us)])
    sim_us = np.round(truth["sim_t"] * 1e6).astype(np.int64)
    # pair each truth sample with the telemetry received nearest it (receive times are on
    # the recorder's steady clock) to find the counter's wraps and check the clocks agree
    order = np.argsort(tel["log_t"], kind="stable")
    near = order[np.clip(np.searchsorted(tel["log_t"][order], truth["log_t"]), 0, n - 1)]
    lag = sim_us - mcu_us[near]
    wraps = int(np.round(np.median(lag) / _U32)) * _U32
    if np.percentile(np.abs(lag - wraps), 90) > MCU_MATCH_S * 1e6:
        return host
    on_mcu = sim_us - wraps
    idx: NDArray[np.intp] = np.clip(np.searchsorted(mcu_us, on_mcu, side="right") - 1, 0, n - 1)
    return idx, tel["t"][idx] + (on_mcu - mcu_us[idx]) / 1e6


def unique_time(t: Array, *cols: Array) -> tuple[Array, ...]:
    """Drop samples whose time does not increase (duplicates after a resync)."""
    keep = np.concatenate([[True], np.diff(t) > 0])
    return (t[keep], *(c[keep] for c in cols))


def _bmi(tel: dict[str, Array], active: NDArray[np.bool_]) -> dict[str, Any]:
    if np.count_nonzero(active) < 10:
        return {"available": False, "reason": "no stabilise/track samples"}
    t = tel["t_mcu"][active]
    base = {ax: tel[f"rate_b{ax}"][active] for ax in "xyz"}
    rms = {ax: float(np.std(v)) for ax, v in base.items()}
    axis = max(rms, key=lambda a: rms[a])
    if rms[axis] < BASE_MIN_RATE:
        return {
            "available": False,
            "reason": f"base motion {rms[axis]:.4f} rad/s RMS at most, under "
            f"{BASE_MIN_RATE:g}: the gyros' noise would set the figure (a demo: --base rough)",
        }
    t, wb, wpy, wpz = unique_time(t, base[axis], tel["rate_py"][active], tel["rate_pz"][active])
    try:
        res = metrics.bmi_by_axis(t, wb, {"pitch": wpy, "yaw": wpz})
    except ValueError as exc:
        return {"available": False, "reason": str(exc)}
    aligned = {"y": "pitch", "z": "yaw"}.get(axis)
    return {
        "available": True,
        "base_axis": f"{axis}_b",
        "base_rms_rad_s": rms[axis],
        "aligned_axis": aligned,
        "axes": {name: r.to_dict() for name, r in res.items()},
    }


def _jitter(tel: dict[str, Array], active: NDArray[np.bool_]) -> dict[str, Any]:
    if np.count_nonzero(active) < 10:
        return {"available": False, "reason": "no stabilise/track samples"}
    t, wpy, wpz = unique_time(tel["t_mcu"][active], tel["rate_py"][active], tel["rate_pz"][active])
    return {
        "available": True,
        "pitch": metrics.jitter(t, wpy).to_dict(),
        "yaw": metrics.jitter(t, wpz).to_dict(),
    }


def _tracking(yaw: Array, pitch: Array) -> dict[str, Any]:
    if yaw.shape[0] == 0:
        return {"available": False, "reason": "no samples"}
    return {
        "available": True,
        "yaw": metrics.tracking_error(yaw).to_dict(),
        "pitch": metrics.tracking_error(pitch).to_dict(),
        "radial": metrics.tracking_error(np.column_stack([yaw, pitch])).to_dict(),
    }


def _steps(tel: dict[str, Array]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    t = tel["t_mcu"]  # the response on the MCU clock; reported at its host time
    for axis, cmd_key, angle_key in (("yaw", "pos_cmd_yaw", "psi"), ("pitch", "pos_cmd_pitch",
                                                                     "theta")):  # fmt: skip
        cmd, angle = tel[cmd_key], tel[angle_key]
        jumps = np.flatnonzero(np.abs(np.diff(cmd)) > STEP_MIN_RAD) + 1
        for n, i in enumerate(jumps):
            end_t = t[i] + STEP_WINDOW_S
            if n + 1 < jumps.shape[0]:
                end_t = min(end_t, t[jumps[n + 1]])
            sel = (t >= t[i - 1]) & (t < end_t)
            ts, ys = unique_time(t[sel], angle[sel])
            if ts.shape[0] < 10:
                continue
            try:
                r = metrics.step_response(
                    ts, ys, t_step=float(t[i]), initial=float(angle[i - 1]), final=float(cmd[i])
                )
            except ValueError:
                continue
            size = float(cmd[i] - cmd[i - 1])
            d = r.to_dict()
            d.update(
                axis=axis,
                t_s=float(tel["t"][i]),
                step_rad=size,
                overshoot_mrad=r.overshoot_pct / 100.0 * abs(r.final - r.initial) * 1e3,
            )
            out.append(d)
    return out


MRAD = 1e3  #: mrad per rad


def settled_start(run: RunData, after_s: float) -> float | None:
    """Telemetry time (s) ``after_s`` (s) after the run first entered track, or None."""
    tel = run.telemetry
    if not tel:
        return None
    in_track = tel["mode"] == float(Mode.TRACK)
    if not in_track.any():
        return None
    return float(tel["t"][np.argmax(in_track)]) + after_s


def _detrended_rms(t: Array, y: Array) -> float:
    """RMS of ``y`` about its least-squares line over ``t``."""
    fit = np.polyval(np.polyfit(t - t[0], y, 1), t - t[0])
    return float(np.sqrt(np.mean((y - fit) ** 2)))


def settled_truth(run: RunData, after_s: float) -> dict[str, Any] | None:
    """True LOS error over track mode from ``after_s`` (s) after entering track, mrad.

    The radial RMS and max, and each axis's RMS about a fitted line (its fluctuation,
    measured as the jitter is); None without track mode or ground truth.
    """
    tel, tr = run.telemetry, run.truth
    start = settled_start(run, after_s)
    if start is None or not tr:
        return None
    idx = truth_telemetry_index(tel, tr)
    sel = (tel["mode"][idx] == float(Mode.TRACK)) & (tel["t"][idx] >= start)
    if sel.sum() < 2:
        return None
    r = np.hypot(tr["err_yaw"][sel], tr["err_pitch"][sel]) * MRAD
    t_sel = tel["t_mcu"][idx][sel]  # the matched telemetry's MCU-clock times: steady
    return {
        "after_s": after_s,
        "rms": float(np.sqrt(np.mean(r**2))),
        "max": float(np.max(r)),
        "yaw_detrended_rms": _detrended_rms(t_sel, tr["err_yaw"][sel]) * MRAD,
        "pitch_detrended_rms": _detrended_rms(t_sel, tr["err_pitch"][sel]) * MRAD,
        "samples": int(sel.sum()),
    }


def settled_jitter(run: RunData, after_s: float) -> dict[str, Any] | None:
    """Jitter (mrad) of the LOS integrated from the platform gyros over track mode from
    ``after_s`` (s) after entering track: the paper's dynamic jitter, without the
    acquisition slew that the whole-run figure includes; on the MCU clock, as
    :func:`_jitter`. None with fewer than 10 such samples."""
    tel = run.telemetry
    start = settled_start(run, after_s)
    if start is None:
        return None
    sel = (tel["mode"] == float(Mode.TRACK)) & (tel["t"] >= start)
    if sel.sum() < 10:
        return None
    t, wpy, wpz = unique_time(tel["t_mcu"][sel], tel["rate_py"][sel], tel["rate_pz"][sel])
    pitch, yaw = metrics.jitter(t, wpy), metrics.jitter(t, wpz)
    return {
        "after_s": after_s,
        "pitch": {"max": pitch.max_mrad, "rms": pitch.rms_mrad},
        "yaw": {"max": yaw.max_mrad, "rms": yaw.rms_mrad},
    }


def settled(run: RunData, after_s: float) -> dict[str, Any]:
    """The settled figures: ``truth`` (:func:`settled_truth`) and ``jitter``
    (:func:`settled_jitter`) from ``after_s`` (s) after entering track, each
    ``{"available": false, "reason": ...}`` when there is nothing to score."""
    out: dict[str, Any] = {"after_s": after_s}
    never = settled_start(run, after_s) is None
    for name, value in (
        ("truth", settled_truth(run, after_s)),
        ("jitter", settled_jitter(run, after_s)),
    ):
        if value is not None:
            out[name] = {"available": True, **value}
            continue
        if never:
            reason = "the run never entered track"
        elif name == "truth" and not run.truth:
            reason = "no emulator/truth recorded"
        else:
            reason = f"too few track-mode samples from {after_s:g} s after entering track"
        out[name] = {"available": False, "reason": reason}
    return out


def analyse(run: RunData, settle_s: float | None = None) -> dict[str, Any]:
    """All figures of a run (see the module docstring). Missing inputs give
    ``{"available": false, "reason": ...}`` rather than an exception. ``settle_s``: also
    the settled figures (:func:`settled`) from that long (s) after entering track."""
    tel = run.telemetry
    result: dict[str, Any] = {
        "messages": dict(sorted(run.counts.items())),
        "undecodable": run.skipped,
    }
    if not tel:
        reason = {"available": False, "reason": "no telemetry recorded"}
        result.update(duration_s=0.0, bmi=reason, jitter=reason, steps=[])
    else:
        mode = tel["mode"]
        active = np.isin(mode, [_MODE_CODE[x] for x in ACTIVE_MODES])
        # on the recorder's receive clock, which a step of the wall clock does not move
        result["duration_s"] = float(np.max(tel["log_t"]) - np.min(tel["log_t"]))
        result["bmi"] = _bmi(tel, active)
        result["jitter"] = _jitter(tel, active)
        result["steps"] = _steps(tel)
    track = {}
    if tel:
        in_track = tel["mode"] == float(Mode.TRACK)
        track["camera"] = _tracking(
            tel["track_err_yaw"][in_track], tel["track_err_pitch"][in_track]
        )
    if run.truth:
        tr = run.truth
        no_fix = 0
        if tel:  # the camera's samples: track mode, with a camera error
            idx = truth_telemetry_index(tel, tr)
            in_track = tel["mode"][idx] == float(Mode.TRACK)
            fix = np.isfinite(tel["track_err_yaw"][idx]) & np.isfinite(tel["track_err_pitch"][idx])
            sel = in_track & fix
            no_fix = int(np.count_nonzero(in_track & ~fix))
        else:
            sel = np.ones(tr["t"].shape[0], dtype=bool)
        track["truth"] = _tracking(tr["err_yaw"][sel], tr["err_pitch"][sel])
        if track["truth"]["available"]:
            track["truth"]["no_fix_samples"] = no_fix
    result["tracking_error"] = track
    if run.target:
        found = run.target["found"]
        tt = np.sort(run.target["log_t"])  # receive times: a steady clock (the recorder's)
        dur = float(tt[-1] - tt[0]) if tt.shape[0] > 1 else 0.0
        result["vision"] = {
            "observations": int(found.shape[0]),
            "found_ratio": float(np.mean(found)),
            "rate_hz": (found.shape[0] - 1) / dur if dur > 0 else 0.0,
        }
    if settle_s is not None:
        result["settled"] = settled(run, settle_s)
    cleaned: dict[str, Any] = _finite(result)
    return cleaned


def _finite(x: Any) -> Any:
    """Replace NaN/inf by None so the result is strict JSON."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x
