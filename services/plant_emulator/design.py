"""Controller design by the Bode technique (paper Sec. IV): rate and tracking loops.

Rate loop (per axis): plant duty -> LOS rate ``G(s) = Vs kt / ((L s + R)(J s + b) + kt ke)``
seen through the gyro DLPF (first order) and a pure delay (gyro group delay beyond the
DLPF pole + MCU sampling-to-PWM latency + half a sample for the PWM hold). Controller
``C(s) = Kp (1 + wi/s) wl/(s + wl)`` with the lag pole ``wl`` fixed (above 150 Hz). For a
trial crossover ``wc`` the PI zero ``wi`` takes the phase left over above the margin
target and ``Kp`` sets |L(j wc)| = 1; ``wc`` is bisected until the closed loop's -3 dB
bandwidth equals the target (38 Hz).
Tracking loop: angle error -> rate command ``K wl/(s + wl)``, plant = closed rate loop / s
seen through the camera delay (latency + half a frame period); ``K`` bisected for the
closed-loop bandwidth target (1 Hz): the ``paper`` profile.
Gyro-aided tracking loop (``skyhold`` profile, #16): the core carries the camera error to
now with the platform gyro, so the camera delay leaves the loop; ``K wl/(s + wl) + ki/s``
on the closed rate loop / s, ``K`` as large as a 10 dB / 50 deg nominal margin allows
(>= 6 dB / 40 deg over the +-20 % inertia, motor constant and friction corners).
All loops are then discretised by Tustin at the firmware rate.
Braking curve of the tracking loops: the deceleration each axis holds at full duty on the
weakest +-20 % corner (:func:`braking_decel`); the core keeps the tracking rate command
within ``sqrt(2 a |e|)`` beyond ``|e| = a / K^2`` (firmware/core/README.md).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from skyhold import cli_args
from skyhold.plant_emulator.plant_params import PRESET_HELP, PlantParams, load_preset
from skyhold.schemas.params import load_params
from skyhold.schemas.profiles import PROFILES

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

FREQS = np.logspace(-2, np.log10(2000.0), 6000)  # Hz


@dataclass(frozen=True)
class LoopDesign:
    """One designed loop. Gains in firmware units; frequencies in Hz; margins in deg."""

    axis: str
    kp: float  # duty/(rad/s) (rate) or 1/s (tracking)
    wi: float  # rad/s PI zero (0 for tracking)
    wlag: float  # rad/s lag pole
    crossover_hz: float
    phase_margin_deg: float
    bandwidth_hz: float  # closed-loop -3 dB
    resonance_db: float  # max |T| in dB (0 if none)
    discrete: tuple[tuple[float, ...], tuple[float, ...]]  # Tustin (num, den) in z^-1


def rate_plant(p: PlantParams, axis: str, w: Array) -> CArray:
    """Duty -> LOS rate frequency response (rad/s per unit duty) at ``w`` rad/s."""
    j = _axis_inertia(p, axis)
    s = 1j * w
    b = p.fric_v[0 if axis == "yaw" else 1] + p.cable_c[0 if axis == "yaw" else 1]
    den = (p.motor_l * s + p.motor_r) * (j * s + b) + p.motor_kt * p.motor_ke
    return np.asarray(p.supply_v * p.motor_kt / den, dtype=np.complex128)


def _axis_inertia(p: PlantParams, axis: str) -> float:
    ip = p.inertia_p
    if axis == "yaw":
        return p.inertia_g[2] + ip[2][2] + p.motor_j  # theta = 0
    return ip[1][1] + p.motor_j


def sensor_delay_s(p: PlantParams, rate_hz: float) -> float:
    """Pure delay of the rate loop: gyro delay beyond its DLPF pole, MCU latency, PWM hold."""
    extra = max(0.0, p.gyro_delay_s - 1.0 / (2 * math.pi * p.gyro_dlpf_hz))
    return round(extra * rate_hz) / rate_hz + p.latency_s + 0.5 / rate_hz


def rate_loop_open(
    p: PlantParams, axis: str, kp: float, wi: float, wl: float, rate_hz: float, w: Array
) -> CArray:
    """Open-loop L(jw) of the rate loop."""
    s = 1j * w
    c = kp * (1 + wi / s) * wl / (s + wl)
    dlpf = 1.0 / (1 + s / (2 * math.pi * p.gyro_dlpf_hz))
    return c * rate_plant(p, axis, w) * dlpf * np.exp(-s * sensor_delay_s(p, rate_hz))  # type: ignore[no-any-return]


def _margins(l_open: CArray, f: Array) -> tuple[float, float, float, float]:
    """(crossover Hz, phase margin deg, -3 dB bandwidth Hz, resonance dB) of unity feedback."""
    mag = np.abs(l_open)
    i = int(np.flatnonzero(mag >= 1.0)[-1]) if np.any(mag >= 1.0) else 0
    fc = float(f[i])
    pm = float(180.0 + np.degrees(np.angle(l_open[i])))
    pm = (pm + 180.0) % 360.0 - 180.0
    t = np.abs(l_open / (1 + l_open))
    below = np.flatnonzero(t < 1 / math.sqrt(2))
    bw = float(f[below[0]]) if below.size else float(f[-1])
    return fc, pm, bw, float(20 * np.log10(max(float(np.max(t)), 1.0)))


def tustin(
    num: list[float], den: list[float], period: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Bilinear transform of a rational H(s) (coefficients highest power first) -> H(z^-1)."""
    n = max(len(num), len(den)) - 1
    num = [0.0] * (n + 1 - len(num)) + num
    den = [0.0] * (n + 1 - len(den)) + den
    k = 2.0 / period
    bz = np.zeros(n + 1)
    az = np.zeros(n + 1)
    for i in range(n + 1):  # term s^(n-i) -> k^(n-i) (1 - z^-1)^(n-i) (1 + z^-1)^i
        poly = np.array([1.0])
        for _ in range(n - i):
            poly = np.convolve(poly, [1.0, -1.0])
        for _ in range(i):
            poly = np.convolve(poly, [1.0, 1.0])
        bz += num[i] * k ** (n - i) * poly
        az += den[i] * k ** (n - i) * poly
    return tuple(float(x) for x in bz / az[0]), tuple(float(x) for x in az / az[0])


def design_rate(
    p: PlantParams,
    axis: str,
    bw_hz: float = 38.0,
    lag_hz: float = 160.0,
    pm_deg: float = 50.0,
    rate_hz: float = 1000.0,
) -> LoopDesign:
    """Bode design of one PI + lag rate loop for a closed-loop bandwidth ``bw_hz``."""
    wl = 2 * math.pi * lag_hz
    w = 2 * math.pi * FREQS

    def trial(fc: float) -> tuple[float, float, LoopDesign | None]:
        wc = np.array([2 * math.pi * fc])
        l0 = rate_loop_open(p, axis, 1.0, 0.0, wl, rate_hz, wc)[0]
        spare = 180.0 + math.degrees(math.atan2(l0.imag, l0.real)) - pm_deg
        if spare <= 0.5:
            return fc, math.inf, None
        wi = float(wc[0] * math.tan(math.radians(min(spare, 89.0))))
        kp = 1.0 / abs(rate_loop_open(p, axis, 1.0, wi, wl, rate_hz, wc)[0])
        fcx, pm, bw, res = _margins(rate_loop_open(p, axis, kp, wi, wl, rate_hz, w), FREQS)
        num = [kp * wl, kp * wl * wi]  # Kp wl (s + wi) / (s (s + wl))
        den = [1.0, wl, 0.0]
        d = LoopDesign(axis, kp, wi, wl, fcx, pm, bw, res, tustin(num, den, 1.0 / rate_hz))
        return fc, bw, d

    lo, hi = 1.0, 200.0
    best: LoopDesign | None = None
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        _, bw, d = trial(mid)
        if d is None or bw > bw_hz:
            hi = mid
        else:
            lo, best = mid, d
    if best is None:
        raise ValueError(f"{axis}: no crossover reaches the phase margin target")
    return best


def tracking_open(
    p: PlantParams, rate: LoopDesign, k: float, wl: float, rate_hz: float, w: Array
) -> CArray:
    """Open-loop of the tracking loop (angle error -> angle), with camera delay."""
    s = 1j * w
    lr = rate_loop_open(p, rate.axis, rate.kp, rate.wi, rate.wlag, rate_hz, w)
    dlpf = 1.0 / (1 + s / (2 * math.pi * p.gyro_dlpf_hz))
    t_rate = lr / dlpf / (1 + lr)  # true LOS rate per rate command
    cam_delay = p.cam_latency_s + 0.5 / p.cam_fps
    return k * wl / (s + wl) * t_rate / s * np.exp(-s * cam_delay)  # type: ignore[no-any-return]


def design_tracking(
    p: PlantParams,
    rate: LoopDesign,
    bw_hz: float = 1.0,
    lag_hz: float = 12.0,
    rate_hz: float = 1000.0,
) -> LoopDesign:
    """P + lag tracking loop: the gain that gives a closed-loop bandwidth ``bw_hz``."""
    wl = 2 * math.pi * lag_hz
    w = 2 * math.pi * FREQS
    lo, hi = 0.01, 100.0
    for _ in range(60):
        k = math.sqrt(lo * hi)
        _, _, bw, _ = _margins(tracking_open(p, rate, k, wl, rate_hz, w), FREQS)
        if bw > bw_hz:
            hi = k
        else:
            lo = k
    k = lo
    fc, pm, bw, res = _margins(tracking_open(p, rate, k, wl, rate_hz, w), FREQS)
    disc = tustin([k * wl], [1.0, wl], 1.0 / rate_hz)
    return LoopDesign(rate.axis, k, 0.0, wl, fc, pm, bw, res, disc)


def tracking_open_aided(
    p: PlantParams,
    rate: LoopDesign,
    k: float,
    wl: float,
    ki: float,
    rate_hz: float,
    w: Array,
) -> CArray:
    """Open loop of the gyro-aided tracking loop (``gyro_aid`` = 1; angle error -> angle).

    The core carries each camera error to now with the integrated platform gyro, so the
    loop's feedback is the gyro's LOS angle: the camera only sets its offset, and its delay
    leaves the loop. Plant: the closed rate loop from rate command to *measured* rate
    (``L/(1+L)``: the gyro DLPF and the sensor delay are inside ``L``), integrated.
    Controller (sh_core.c): ``K wl/(s + wl) + ki/s`` (the integral bypasses the lag)."""
    s = 1j * w
    lr = rate_loop_open(p, rate.axis, rate.kp, rate.wi, rate.wlag, rate_hz, w)
    c = k * wl / (s + wl) + ki / s
    out: CArray = c * lr / (1 + lr) / s
    return out


def gain_phase_margins(l_open: CArray, f: Array) -> tuple[float, float]:
    """(gain margin dB, phase margin deg) of unity feedback around ``l_open`` on ``f`` (Hz):
    the gain margin at the first -180 deg crossing above the gain crossover (inf if none),
    the phase margin at the last unity-gain crossing."""
    mag = np.abs(l_open)
    above = np.flatnonzero(mag >= 1.0)
    ic = int(above[-1]) if above.size else 0
    pm = float(180.0 + np.degrees(np.angle(l_open[ic])))
    pm = (pm + 180.0) % 360.0 - 180.0
    ph = np.unwrap(np.angle(l_open))
    cross = np.flatnonzero((ph[ic:-1] > -math.pi) & (ph[ic + 1 :] <= -math.pi))
    if cross.size == 0:
        return math.inf, pm
    i = ic + int(cross[0]) + 1
    return float(-20 * np.log10(max(float(mag[i]), 1e-300))), pm


def perturbed(p: PlantParams, inertia: float, motor: float, friction: float) -> PlantParams:
    """The plant with its inertias, motor constants (k_t = k_e) and friction scaled."""
    ip = tuple(tuple(x * inertia for x in row) for row in p.inertia_p)
    return p.with_(
        inertia_p=ip,
        inertia_g=tuple(x * inertia for x in p.inertia_g),
        motor_j=p.motor_j * inertia,
        motor_kt=p.motor_kt * motor,
        motor_ke=p.motor_ke * motor,
        fric_c=tuple(x * friction for x in p.fric_c),
        fric_s=tuple(x * friction for x in p.fric_s),
        fric_v=tuple(x * friction for x in p.fric_v),
    )


#: the +-20 % corners of the robustness goal (inertia, motor constant, friction)
CORNERS_INERTIA = CORNERS_MOTOR = (0.8, 1.2)
CORNERS = tuple((a, b, c) for a in CORNERS_INERTIA for b in CORNERS_MOTOR for c in (0.8, 1.2))


def design_tracking_aided(
    p: PlantParams,
    rate: LoopDesign,
    gm_db: float = 10.0,
    pm_deg: float = 50.0,
    lag_hz: float = 40.0,
    ki_corner_hz: float = 0.5,
    rate_hz: float = 1000.0,
) -> LoopDesign:
    """The gyro-aided tracking loop: the largest ``K`` whose loop keeps ``gm_db`` and
    ``pm_deg`` on the nominal plant, with the integral zero ``ki = K 2 pi ki_corner_hz``
    (a decade below the crossover). The targets leave room for the +-20 % corners
    (:func:`robustness`: >= 6 dB, >= 40 deg). ``wi`` of the result holds ``ki`` (1/s^2)."""
    wl = 2 * math.pi * lag_hz
    w = 2 * math.pi * FREQS
    wz = 2 * math.pi * ki_corner_hz

    def ok(k: float) -> bool:
        gm, pm = gain_phase_margins(tracking_open_aided(p, rate, k, wl, k * wz, rate_hz, w), FREQS)
        return gm >= gm_db and pm >= pm_deg

    lo, hi = 4.0 * wz, 1000.0  # a crossover above the integral zero
    if not ok(lo):
        raise ValueError(f"{rate.axis}: no aided tracking gain meets {gm_db} dB / {pm_deg} deg")
    for _ in range(60):
        k = math.sqrt(lo * hi)
        if ok(k):
            lo = k
        else:
            hi = k
    k = lo
    l_open = tracking_open_aided(p, rate, k, wl, k * wz, rate_hz, w)
    fc, pm, bw, res = _margins(l_open, FREQS)
    disc = tustin([k * wl], [1.0, wl], 1.0 / rate_hz)
    return LoopDesign(rate.axis, k, k * wz, wl, fc, pm, bw, res, disc)


def robustness(
    p: PlantParams,
    rates: tuple[LoopDesign, LoopDesign],
    tracks: tuple[LoopDesign, LoopDesign],
    rate_hz: float = 1000.0,
) -> dict[str, tuple[float, float]]:
    """Worst (gain margin dB, phase margin deg) over :data:`CORNERS` of the rate loops and
    the aided tracking loops (whose rate loop is the perturbed plant's, with the nominal
    gains), per loop name."""
    w = 2 * math.pi * FREQS
    out: dict[str, tuple[float, float]] = {}
    for rate, track in zip(rates, tracks, strict=True):
        worst_r = (math.inf, math.inf)
        worst_t = (math.inf, math.inf)
        for corner in CORNERS:
            q = perturbed(p, *corner)
            lr = rate_loop_open(q, rate.axis, rate.kp, rate.wi, rate.wlag, rate_hz, w)
            gm, pm = gain_phase_margins(lr, FREQS)
            worst_r = (min(worst_r[0], gm), min(worst_r[1], pm))
            lt = tracking_open_aided(q, rate, track.kp, track.wlag, track.wi, rate_hz, w)
            gm, pm = gain_phase_margins(lt, FREQS)
            worst_t = (min(worst_t[0], gm), min(worst_t[1], pm))
        out[f"rate_{rate.axis}"] = worst_r
        out[f"track_{rate.axis}_aided"] = worst_t
    return out


def braking_decel(p: PlantParams, axis: str, duty_max: float) -> float:
    """The LOS deceleration (rad/s^2) ``axis`` holds on every +-20 % corner: the stall
    torque at ``duty_max`` of the supply less the H-bridge's dead-time loss
    (``2 t_d f_pwm Vs``), ``kt (duty_max Vs - loss) / R``, on the axis inertia (yaw at
    theta = 0, as the rate-loop design), at the corner of the weakest motor and the largest
    inertia (x 0.8 / 1.2). Back-EMF and friction help a braking motor: left out. The core
    scales the yaw figure by cos(theta) (the LOS turns at psi_dot cos(theta))."""
    loss = 2.0 * p.dead_time_s * p.pwm_hz * p.supply_v
    torque = p.motor_kt * (duty_max * p.supply_v - loss) / p.motor_r
    return torque * min(CORNERS_MOTOR) / (_axis_inertia(p, axis) * max(CORNERS_INERTIA))


@dataclass(frozen=True)
class Design:
    """The loops: rate loops, the paper's tracking loops (camera delay in the loop) and the
    gyro-aided tracking loops of the ``skyhold`` profile."""

    rate_yaw: LoopDesign
    rate_pitch: LoopDesign
    track_yaw: LoopDesign
    track_pitch: LoopDesign
    track_yaw_aided: LoopDesign
    track_pitch_aided: LoopDesign
    #: braking decelerations (rad/s^2) of the aided tracking loops (:func:`braking_decel`)
    decel_yaw: float
    decel_pitch: float

    def firmware_params(self, profile: str = "skyhold") -> dict[str, float]:
        """The firmware parameters this design sets for ``profile``: ``skyhold`` (the
        params.toml defaults: the aided tracking loops with their integral) or ``paper``
        (the paper's tracking loops; its [paper.params] in schemas/profiles.toml)."""
        if profile not in PROFILES:
            raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
        out: dict[str, float] = {}
        for name, d in (("yaw", self.rate_yaw), ("pitch", self.rate_pitch)):
            out[f"rate_{name}_kp"] = _round(d.kp)
            out[f"rate_{name}_wi"] = _round(d.wi)
            out[f"rate_{name}_wlag"] = _round(d.wlag)
        aided = profile == "skyhold"
        tracks = (
            (("yaw", self.track_yaw_aided), ("pitch", self.track_pitch_aided))
            if aided
            else (("yaw", self.track_yaw), ("pitch", self.track_pitch))
        )
        for name, d in tracks:
            out[f"track_{name}_kp"] = _round(d.kp)
            out[f"track_{name}_wlag"] = _round(d.wlag)
            if aided:
                out[f"track_{name}_ki"] = _round(d.wi)
        if aided:
            out["track_yaw_decel_rad_s2"] = _round(self.decel_yaw)
            out["track_pitch_decel_rad_s2"] = _round(self.decel_pitch)
        return out


def _round(x: float) -> float:
    return float(f"{x:.5g}")


def design_all(
    p: PlantParams | None = None,
    rate_hz: float = 1000.0,
    rate_bw_hz: float = 38.0,
    track_bw_hz: float = 1.0,
) -> Design:
    """Design all loops for a preset (default: the modeller)."""
    p = p or load_preset()
    duty_max = load_params()["duty_max"].default
    ry = design_rate(p, "yaw", rate_bw_hz, rate_hz=rate_hz)
    rp = design_rate(p, "pitch", rate_bw_hz, rate_hz=rate_hz)
    return Design(
        ry,
        rp,
        design_tracking(p, ry, track_bw_hz, rate_hz=rate_hz),
        design_tracking(p, rp, track_bw_hz, rate_hz=rate_hz),
        design_tracking_aided(p, ry, rate_hz=rate_hz),
        design_tracking_aided(p, rp, rate_hz=rate_hz),
        braking_decel(p, "yaw", duty_max),
        braking_decel(p, "pitch", duty_max),
    )


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """CLI options of ``skyhold emulator design``."""
    ap.add_argument("--preset", default="modeller", metavar="NAME|FILE", help=PRESET_HELP)
    ap.add_argument(
        "--rate-hz", type=cli_args.positive_float, default=1000.0, help="firmware loop rate (Hz)"
    )
    ap.add_argument(
        "--rate-bw",
        type=cli_args.positive_float,
        default=38.0,
        help="rate-loop bandwidth target (Hz)",
    )
    ap.add_argument(
        "--track-bw",
        type=cli_args.positive_float,
        default=1.0,
        help="tracking bandwidth target (Hz)",
    )
    cli_args.add_profile_argument(
        ap,
        "tracking loops of --toml: skyhold (gyro-aided, the params.toml defaults) or "
        "paper (its [paper.params] in schemas/profiles.toml)",
    )
    ap.add_argument("--toml", action="store_true", help="print params.toml default values")
    cli_args.add_json_argument(ap, "the design", bare=True)


def run(ns: argparse.Namespace) -> int:
    """``skyhold emulator design``."""
    try:
        p = load_preset(ns.preset)
        d = design_all(p, ns.rate_hz, ns.rate_bw, ns.track_bw)
    except ValueError as exc:  # a bad plant file, or no design meets the targets
        print(f"skyhold emulator design: error: {exc}", file=sys.stderr)
        return 2
    loops = {
        "rate_yaw": d.rate_yaw,
        "rate_pitch": d.rate_pitch,
        "track_yaw": d.track_yaw,
        "track_pitch": d.track_pitch,
        "track_yaw_aided": d.track_yaw_aided,
        "track_pitch_aided": d.track_pitch_aided,
    }
    try:
        cli_args.json_output(ns.json, {k: asdict(v) for k, v in loops.items()})
    except OSError as exc:
        print(f"skyhold emulator design: cannot write {ns.json}: {exc.strerror}", file=sys.stderr)
        return 1
    if cli_args.is_stdout(ns.json):
        return 0
    if ns.toml:
        for name, value in d.firmware_params(ns.profile).items():
            print(f"{name} = {value}")
        return 0
    print(f"preset {ns.preset}, loop rate {ns.rate_hz:g} Hz")
    head = ("loop", "gain", "wi rad/s", "lag Hz", "fc Hz", "PM deg", "BW Hz", "Mr dB")
    print(f"{head[0]:<18}" + "".join(f"{h:>10}" for h in head[1:]))
    for k, v in loops.items():
        nums = (v.kp, v.wi, v.wlag / 2 / math.pi, v.crossover_hz, v.phase_margin_deg)
        nums2 = (v.bandwidth_hz, v.resonance_db)
        print(f"{k:<18}" + "".join(f"{x:>10.4g}" for x in nums + nums2))
    rob = robustness(p, (d.rate_yaw, d.rate_pitch), (d.track_yaw_aided, d.track_pitch_aided))
    print("\nworst margins over +-20 % inertia, motor constant, friction (goal >= 6 dB, 40 deg):")
    for k, (gm, pm) in rob.items():
        print(f"  {k:<18} GM {gm:5.1f} dB  PM {pm:5.1f} deg")
    print(
        f"braking decelerations of the tracking loops (worst corner): yaw {d.decel_yaw:.4g}, "
        f"pitch {d.decel_pitch:.4g} rad/s^2"
    )
    print("\nTustin difference equations (u_k = sum b_i e_{k-i} - sum a_i u_{k-i}):")
    for k, v in loops.items():
        b, a = v.discrete
        print(
            f"  {k}: b = {', '.join(f'{x:.6g}' for x in b)}; a = {', '.join(f'{x:.6g}' for x in a)}"
        )
    return 0
