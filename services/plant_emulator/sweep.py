"""``skyhold sim sweep``: base-motion isolation (BMI) against frequency, beside a linear model.

Each frequency is one batch run (sine about a chosen base axis, chosen amplitude and gimbal
orientation) on the ``paper`` control profile (the loops the linear model describes),
analysed like ``sim bmi`` (true rates, median per-cycle amplitude ratio, paper eq. 4),
then repeated at half the plant step: the two must agree if the integration
has converged.

The linear model (python-control) is the design tool's loop (:mod:`.design`: its plant,
PI + lag gains, gyro filter and delays, and in TRACK mode the P + lag tracking loop with
the camera delay) closed around the joint, with the joint's non-smooth parts replaced by
their linear equivalents: Coulomb friction by its describing function on the joint's
relative rate (an equivalent viscous ``4 Fc / (pi |dq/dt|)``, iterated on the model's own
joint-rate amplitude) and the H-bridge dead band by its small-signal resistance (the
dead-time loss ``V_dt`` over the ripple band ``I_b``: ``g = V_dt / I_b`` in series with the
winding). Per joint, with the relative-rate impedance ``Z(s) = kt ke / (L s + R + g) + b +
b_df + k_c / s`` and the drive ``G(s) = Vs kt / (L s + R + g)``:

* pitch (``y_p`` is the joint axis): ``J s w_yp = G u - Z (w_yp - w_yg)``,
* yaw (``z_g`` is the joint axis): ``s (M11 w_zg + m_x w_xg) = G u - Z (w_zg - w_zb)``, with
  ``m_x = (Izz - Ixx) sin(th) cos(th) + Ixz cos(2 th)`` the platform's product of inertia
  in gimbal axes (paper eq. 3, second line), and ``w_zp = sin(th) w_xg + cos(th) w_zg``,

with ``u = -C(s) (D(s) + T(s)) w`` of the measured axis (C the PI + lag, D the gyro filter
and delay, T the tracking loop's rate command per LOS rate). Gyroscopic products of rates
are second order and left out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np

from skyhold.plant_emulator import design
from skyhold.plant_emulator.base_motion import sine
from skyhold.plant_emulator.batch import RunConfig, run
from skyhold.plant_emulator.experiments import analyse_bmi
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.plant_emulator.rig import SUBSTEPS
from skyhold.plant_emulator.sim_settings import SWEEP_CYCLES, SWEEP_MIN_ANALYSIS_S
from skyhold.schemas.profiles import ControlProfile, load_profile
from skyhold.schemas.serial_protocol import Mode

#: default frequencies (Hz): 0.2-60 Hz, log-spaced
DEFAULT_FREQS = tuple(round(float(f), 3) for f in np.geomspace(0.2, 60.0, 12))
SETTLE_S = 1.5  # as experiments.SETTLE_S: ramp + lock-on before the analysis window


@dataclass(frozen=True)
class SweepRow:
    """One frequency of the sweep. BMIs in dB (None: no measurable platform rate)."""

    freq_hz: float
    amp_rad_s: float
    bmi_pitch_db: float | None
    bmi_yaw_db: float | None
    bmi_pitch_db_half_step: float | None
    bmi_yaw_db_half_step: float | None
    linear_pitch_db: float | None
    linear_yaw_db: float | None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _db(x: float) -> float | None:
    return round(x, 3) if math.isfinite(x) and x > -300.0 else None


def bmi_point(
    base_axis: str,
    amp: float,
    freq_hz: float,
    psi: float = 0.0,
    theta: float = 0.0,
    substeps: int = SUBSTEPS,
    seed: int = 0,
    plant: PlantParams | None = None,
    mode: Mode = Mode.TRACK,
    cycles: float = SWEEP_CYCLES,
    min_s: float = SWEEP_MIN_ANALYSIS_S,
    profile: ControlProfile | None = None,
) -> tuple[float, float]:
    """(pitch, yaw) BMI in dB of one sine run with ``substeps`` plant steps per tick, on
    ``profile`` (default ``paper``: the loops the linear model describes)."""
    motion = SETTLE_S + max(min_s, cycles / freq_hz)
    cfg = RunConfig(
        duration_s=2.0 + motion,
        mode=mode,
        psi0=psi,
        theta0=theta,
        base=sine(base_axis, amp, freq_hz),
        seed=seed,
        plant=plant,
        substeps=substeps,
        profile=profile if profile is not None else load_profile("paper"),
    )
    res = analyse_bmi(run(cfg), base_axis, freq_hz)["bmi"]
    return float(res["pitch"]["bmi_db"]), float(res["yaw"]["bmi_db"])


def _projections(base_axis: str, psi: float) -> tuple[float, float, float]:
    """Base rate of unit amplitude about ``base_axis`` in gimbal axes (x_g, y_g, z_g)."""
    e = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}[base_axis]
    cp, sp = math.cos(psi), math.sin(psi)
    return e[0] * cp + e[1] * sp, -e[0] * sp + e[1] * cp, e[2]


def _controller(
    p: PlantParams, d: design.Design, axis: str, mode: Mode, s: complex, rate_hz: float
) -> complex:
    """``C(s) (D(s) + T(s))``: duty per rad/s of the platform LOS rate of ``axis``."""
    rate = d.rate_yaw if axis == "yaw" else d.rate_pitch
    pi_lag = control.tf([rate.kp * rate.wlag, rate.kp * rate.wlag * rate.wi], [1.0, rate.wlag, 0])
    dlpf = control.tf([1.0], [1.0 / (2 * math.pi * p.gyro_dlpf_hz), 1.0])
    meas = complex(dlpf(s)) * np.exp(-s * design.sensor_delay_s(p, rate_hz))
    if mode == Mode.TRACK:
        tr = d.track_yaw if axis == "yaw" else d.track_pitch
        track = control.tf([tr.kp * tr.wlag], [1.0, tr.wlag, 0.0])  # K lag / s (angle)
        meas += complex(track(s)) * np.exp(-s * (p.cam_latency_s + 0.5 / p.cam_fps))
    return complex(complex(pi_lag(s)) * meas)


def linear_bmi(
    base_axis: str,
    amp: float,
    freq_hz: float,
    psi: float = 0.0,
    theta: float = 0.0,
    plant: PlantParams | None = None,
    mode: Mode = Mode.TRACK,
    rate_hz: float = 1000.0,
    design_: design.Design | None = None,
) -> tuple[float, float]:
    """(pitch, yaw) BMI in dB of the linear model (module doc) at one frequency."""
    p = plant or load_preset()
    d = design_ or design.design_all(p, rate_hz)
    s = 2j * math.pi * freq_hz
    vdt = 2.0 * p.dead_time_s * p.pwm_hz * p.supply_v
    ib = p.supply_v / (8.0 * p.motor_l * p.pwm_hz) if p.motor_l > 0 else math.inf
    g = vdt / ib
    winding = control.tf([p.motor_l, p.motor_r + g], [1.0])
    w_el = 1.0 / complex(winding(s))
    drive = p.supply_v * p.motor_kt * w_el
    gx, gy, gz_b = _projections(base_axis, psi)
    ct, st = math.cos(theta), math.sin(theta)
    ip = p.inertia_p

    def z_rel(k: int, rel_amp: float) -> complex:
        b_df = 4.0 * p.fric_c[k] / (math.pi * rel_amp) if rel_amp > 0 else 0.0
        z = p.motor_kt * p.motor_ke * w_el + p.fric_v[k] + p.cable_c[k] + b_df
        return complex(z + p.cable_k[k] / s)

    # pitch: J s w = G u - Z (w - gy), u = -C_p w
    c_p = _controller(p, d, "pitch", mode, s, rate_hz)
    j_p = ip[1][1] + p.motor_j
    rel = abs(gy) * amp
    h_p = 0j
    for _ in range(20):
        zp = z_rel(1, rel)
        h_p = zp * gy / (j_p * s + zp + drive * c_p)
        rel = abs(h_p - gy) * amp
    # yaw: s (M11 gz + m_x gx) = G u - Z (gz - gz_b), u = -C_y (st gx + ct gz)
    c_y = _controller(p, d, "yaw", mode, s, rate_hz)
    m11 = (
        p.inertia_g[2]
        + p.motor_j
        + ip[0][0] * st * st
        - 2.0 * ip[0][2] * st * ct
        + ip[2][2] * ct * ct
    )
    m_x = (ip[2][2] - ip[0][0]) * st * ct + ip[0][2] * (ct * ct - st * st)
    rel = abs(gz_b) * amp + abs(gx * st) * amp
    h_y = 0j
    for _ in range(20):
        zy = z_rel(0, rel)
        gz = (-gx * (m_x * s + drive * c_y * st) + zy * gz_b) / (m11 * s + zy + drive * c_y * ct)
        h_y = st * gx + ct * gz
        rel = abs(gz - gz_b) * amp
    return _lin_db(h_p), _lin_db(h_y)


def _lin_db(h: complex) -> float:
    return 20.0 * math.log10(abs(h)) if abs(h) > 1e-15 else -math.inf


def sweep(
    freqs: Sequence[float] = DEFAULT_FREQS,
    base_axis: str = "y",
    amp: float = 0.5,
    psi: float = 0.0,
    theta: float = 0.0,
    seed: int = 0,
    plant: PlantParams | None = None,
    mode: Mode = Mode.TRACK,
    substeps: int = SUBSTEPS,
    cycles: float = SWEEP_CYCLES,
    min_s: float = SWEEP_MIN_ANALYSIS_S,
) -> list[SweepRow]:
    """BMI per frequency at ``substeps`` and at twice as many (half the plant step), and
    the linear model's."""
    p = plant or load_preset()
    d = design.design_all(p)
    rows = []
    for f in freqs:
        a = bmi_point(base_axis, amp, f, psi, theta, substeps, seed, p, mode, cycles, min_s)
        b = bmi_point(base_axis, amp, f, psi, theta, 2 * substeps, seed, p, mode, cycles, min_s)
        lp, ly = linear_bmi(base_axis, amp, f, psi, theta, p, mode, design_=d)
        rows.append(
            SweepRow(float(f), amp, _db(a[0]), _db(a[1]), _db(b[0]), _db(b[1]), _db(lp), _db(ly))
        )
    return rows


def linear_curve(
    f_lo: float,
    f_hi: float,
    base_axis: str = "y",
    amp: float = 0.5,
    psi: float = 0.0,
    theta: float = 0.0,
    plant: PlantParams | None = None,
    mode: Mode = Mode.TRACK,
    points: int = 120,
) -> list[tuple[float, float, float]]:
    """The linear model's (f Hz, pitch dB, yaw dB) on a log grid, for the figure."""
    p = plant or load_preset()
    d = design.design_all(p)
    out = []
    for f in np.geomspace(f_lo, f_hi, points):
        lp, ly = linear_bmi(base_axis, amp, float(f), psi, theta, p, mode, design_=d)
        out.append((float(f), lp, ly))
    return out


def sweep_figure(
    rows: Sequence[SweepRow],
    path: Path,
    title: str,
    curve: Sequence[tuple[float, float, float]] | None = None,
) -> str:
    """BMI (dB) against log frequency, both platform axes, at the plant step and half of
    it, with the linear model (``curve``: :func:`linear_curve`; else its values at the
    sweep's frequencies)."""
    from skyhold.plot_style import GRID_ALPHA, save_figure, subplots

    fig, ax = subplots(1, 1)
    f = [r.freq_hz for r in rows]

    def col(name: str) -> list[float]:
        return [math.nan if getattr(r, name) is None else getattr(r, name) for r in rows]

    for axis, colour in (("pitch", "tab:blue"), ("yaw", "tab:orange")):
        sym = "ω_yp" if axis == "pitch" else "ω_zp"
        ax.semilogx(f, col(f"bmi_{axis}_db"), "o-", color=colour, label=f"{axis} ({sym}), twin")
        ax.semilogx(
            f, col(f"bmi_{axis}_db_half_step"), "x", color=colour, label=f"{axis}, half step"
        )
        if curve:
            k = 1 if axis == "pitch" else 2
            cf = [c[0] for c in curve]
            cv = [c[k] if math.isfinite(c[k]) else math.nan for c in curve]
            ax.semilogx(cf, cv, "--", color=colour, label=f"{axis}, linear model")
        else:
            ax.semilogx(
                f, col(f"linear_{axis}_db"), "--", color=colour, label=f"{axis}, linear model"
            )
    ax.set_xlabel("base-motion frequency (Hz)")
    ax.set_ylabel("BMI (dB)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=GRID_ALPHA)
    ax.legend(loc="best", fontsize="small")
    return save_figure(fig, path)
