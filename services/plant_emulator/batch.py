"""Batch runner: plant + sensors + firmware + camera, as fast as the CPU allows (no bus).

The closed loop itself (sensors -> firmware -> plant substeps with the MCU latency) is
:class:`~skyhold.plant_emulator.rig.Rig`, the same code the real-time shell steps; this
module adds the host side: the base profile evaluated at every plant substep, the mode
command after the gyro calibration, rate setpoints, and the camera. The camera is
sampled at its frame rate and its Target reaches the firmware after the
processing latency; the simulated host sends heartbeats at 10 Hz. Seeded.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from skyhold.plant_emulator.base_motion import BaseMotion, Still
from skyhold.plant_emulator.camera_sim import BatchCamera
from skyhold.plant_emulator.io_types import Drive
from skyhold.plant_emulator.plant import PSI, THETA, kinematics
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.plant_emulator.rig import SUBSTEPS, Rig
from skyhold.schemas.serial_protocol import Command, CommandCode, Heartbeat, Mode, Target

Array = NDArray[np.float64]
# recorded columns
REC = (
    "wpx",
    "wpy",
    "wpz",
    "wbx",
    "wby",
    "wbz",
    "psi",
    "theta",
    "duty_yaw",
    "duty_pitch",
    "err_yaw",
    "err_pitch",
    # the firmware's bias-corrected gyro rates (what telemetry reports), rad/s
    "gpx",
    "gpy",
    "gpz",
    "gbx",
    "gby",
    "gbz",
)
N_REC = len(REC)


@njit(cache=True)
def base_attitude(wb: Array, dt: float) -> Array:
    """Quaternions (w, x, y, z) of base -> inertial, integrated from base-axis rates."""
    n = wb.shape[0]
    q = np.empty((n, 4))
    q0, q1, q2, q3 = 1.0, 0.0, 0.0, 0.0
    for k in range(n):
        q[k, 0], q[k, 1], q[k, 2], q[k, 3] = q0, q1, q2, q3
        hx, hy, hz = 0.5 * dt * wb[k, 0], 0.5 * dt * wb[k, 1], 0.5 * dt * wb[k, 2]
        a0 = q0 - hx * q1 - hy * q2 - hz * q3
        a1 = q1 + hx * q0 + hz * q2 - hy * q3
        a2 = q2 + hy * q0 - hz * q1 + hx * q3
        a3 = q3 + hz * q0 + hy * q1 - hx * q2
        nrm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2 + a3 * a3)
        q0, q1, q2, q3 = a0 / nrm, a1 / nrm, a2 / nrm, a3 / nrm
    return q


@njit(cache=True)
def target_in_platform(q: Array, psi: float, theta: float, d_i: Array) -> Array:
    """Direction ``d_i`` (inertial) in platform axes for base attitude ``q``."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    # R_ib^T d_i  (rotate inertial vector into base axes)
    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    bx = r00 * d_i[0] + r10 * d_i[1] + r20 * d_i[2]
    by = r01 * d_i[0] + r11 * d_i[1] + r21 * d_i[2]
    bz = r02 * d_i[0] + r12 * d_i[1] + r22 * d_i[2]
    cp, sp, ct, st = math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta)
    gx, gy, gz = cp * bx + sp * by, -sp * bx + cp * by, bz  # Rz^T
    out = np.empty(3)
    out[0], out[1], out[2] = ct * gx - st * gz, gy, st * gx + ct * gz  # Ry^T
    return out


@njit(cache=True)
def record(
    x: Array, wb: Array, q: Array, d_i: Array, dy: float, dp: float, rec: Array, k: int
) -> None:
    """Write the truth of tick ``k`` into ``rec`` (columns :data:`REC`)."""
    r = np.empty(6)
    kinematics(x, wb, r)
    rec[k, 0], rec[k, 1], rec[k, 2] = r[3], r[4], r[5]
    rec[k, 3], rec[k, 4], rec[k, 5] = wb[0], wb[1], wb[2]
    rec[k, 6], rec[k, 7], rec[k, 8], rec[k, 9] = x[PSI], x[THETA], dy, dp
    d = target_in_platform(q, x[PSI], x[THETA], d_i)
    rec[k, 10] = math.atan2(d[1], d[0])
    rec[k, 11] = math.atan2(-d[2], math.hypot(d[0], d[1]))


@dataclass
class RunConfig:
    """One batch experiment. Times in s, angles in rad."""

    duration_s: float = 10.0
    mode: Mode = Mode.TRACK
    psi0: float = 0.0
    theta0: float = 0.0
    base: BaseMotion = field(default_factory=Still)
    motion_start_s: float = 2.0  # base motion starts here (after calibration + lock-on)
    target_yaw: float = 0.0  # initial target offset from the LOS (rad)
    target_pitch: float = 0.0
    step_time_s: float | None = None  # a jump of the target direction at this time
    step_yaw: float = 0.0
    step_pitch: float = 0.0
    rate_hz: float = 1000.0
    substeps: int = SUBSTEPS
    seed: int = 0
    plant: PlantParams | None = None
    firmware_params: dict[str, float] = field(default_factory=dict)
    #: STABILISE-mode host rate setpoint (yaw, pitch) in rad/s as a function of t (s),
    #: sent as SET_RATE every ``setpoint_every`` ticks (frequency-response experiments)
    rate_setpoint: Callable[[float], tuple[float, float]] | None = None
    setpoint_every: int = 1
    #: target offset (yaw, pitch) in rad added to the target direction, function of t (s)
    target_motion: Callable[[float], tuple[float, float]] | None = None


@dataclass
class RunResult:
    """Recorded truth at the control rate: ``t`` (s) and columns :data:`REC`."""

    t: Array
    data: Array
    config: RunConfig
    extras: dict[str, Any] = field(default_factory=dict)

    def col(self, name: str) -> Array:
        """One recorded column."""
        return self.data[:, REC.index(name)]

    def window(self, start_s: float) -> slice:
        """Index slice from ``start_s`` to the end."""
        return slice(int(np.searchsorted(self.t, start_s)), None)


def _direction(yaw: float, pitch: float) -> Array:
    return np.array(
        [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), -math.sin(pitch)]
    )


def _rot_zy(psi: float, theta: float, d: Array) -> Array:
    """R_z(psi) R_y(theta) d: a platform-axes vector in base (= inertial at t=0) axes."""
    ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
    gx, gy, gz = ct * d[0] + st * d[2], d[1], -st * d[0] + ct * d[2]
    return np.array([cp * gx - sp * gy, sp * gx + cp * gy, gz])


def run(cfg: RunConfig) -> RunResult:
    """Run one experiment and return the recorded truth."""
    p = cfg.plant or load_preset()
    rig = Rig(
        p,
        cfg.rate_hz,
        cfg.seed,
        cfg.substeps,
        cfg.psi0,
        cfg.theta0,
        {"cam_focal_length_mm": p.cam_focal_mm, **cfg.firmware_params},
    )
    fw, x = rig.fw, rig.plant.x
    cam = BatchCamera(p, cfg.seed)
    n = round(cfg.duration_s * cfg.rate_hz)
    ns = cfg.substeps
    ts: Array = np.arange(n * ns, dtype=np.float64) * rig.h
    wb, dwb = cfg.base.rates(ts - cfg.motion_start_s)
    wb[ts < cfg.motion_start_s] = 0.0
    dwb[ts < cfg.motion_start_s] = 0.0
    q = base_attitude(wb, rig.h)
    d_i = _rot_zy(cfg.psi0, cfg.theta0, _direction(cfg.target_yaw, cfg.target_pitch))
    d_i_step = _rot_zy(
        cfg.psi0,
        cfg.theta0,
        _direction(cfg.target_yaw + cfg.step_yaw, cfg.target_pitch + cfg.step_pitch),
    )
    rec = np.zeros((n, N_REC))
    cal_ticks = int(fw.param("gyro_cal_ms") * 1e-3 * cfg.rate_hz) + 5
    step_tick = n + 1 if cfg.step_time_s is None else int(cfg.step_time_s * cfg.rate_hz)
    hb_every = max(1, int(cfg.rate_hz / 10))
    frame_every = cfg.rate_hz / p.cam_fps
    next_frame = 0.0
    pending: deque[tuple[int, Target]] = deque()
    lat_ticks = round(cam.latency_s * cfg.rate_hz)
    seq = 0
    req = 0
    target = d_i
    k = j = 0

    def observe(drive: Drive) -> None:
        record(x, wb[j], q[j], target, drive.duty_yaw, drive.duty_pitch, rec, k)
        row = rec[k]
        row[12], row[13], row[14] = fw.rates_p
        row[15], row[16], row[17] = fw.rates_b

    for k in range(n):
        j = k * ns
        if k % hb_every == 0:
            fw.receive(Heartbeat(uptime_ms=k, state=0))
        if k == cal_ticks and cfg.mode != Mode.IDLE:
            req += 1
            fw.receive(Command(req, CommandCode.SET_MODE, cfg.mode, 0.0, 0.0))
        if k == step_tick:
            target = d_i_step
        if cfg.rate_setpoint is not None and k > cal_ticks and k % cfg.setpoint_every == 0:
            a, b = cfg.rate_setpoint(k / cfg.rate_hz)
            req = (req + 1) & 0xFFFF
            fw.receive(Command(req, CommandCode.SET_RATE, Mode.STABILISE, a, b))
        if k >= next_frame:
            next_frame += frame_every
            if cfg.target_motion is not None:
                oy, op = cfg.target_motion(k / cfg.rate_hz)
                target = _rot_zy(
                    cfg.psi0,
                    cfg.theta0,
                    _direction(cfg.target_yaw + oy, cfg.target_pitch + op),
                )
            d = target_in_platform(q[j], x[PSI], x[THETA], target)
            px = cam.observe((float(d[0]), float(d[1]), float(d[2])))
            seq = (seq + 1) & 0xFFFF
            u, vv = px if px is not None else (math.nan, math.nan)
            msg = Target(
                seq,
                u,
                vv,
                cam.model.width,
                cam.model.height,
                px is not None,
                int(cam.latency_s * 1e6),
            )
            pending.append((k + lat_ticks, msg))
        while pending and pending[0][0] <= k:
            fw.receive(pending.popleft()[1])
        rig.step(wb, dwb, j, observe)
    t = np.arange(n) / cfg.rate_hz
    return RunResult(t, rec, cfg, {"faults": int(fw.faults), "mode": int(fw.mode)})
