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
from numpy.typing import NDArray

from skyhold.camera_model import OV5647_FULL, CameraModel
from skyhold.plant_emulator.base_motion import BaseMotion, Still
from skyhold.plant_emulator.camera_sim import BatchCamera, with_camera
from skyhold.plant_emulator.plant import PSI, THETA
from skyhold.plant_emulator.plant_params import PlantParams, load_preset
from skyhold.plant_emulator.rig import SUBSTEPS, Rig
from skyhold.plant_emulator.truth import N_REC, REC, base_attitude, target_in_platform
from skyhold.schemas.profiles import ControlProfile
from skyhold.schemas.serial_protocol import (
    Command,
    CommandCode,
    FrameEncoder,
    Heartbeat,
    Mode,
    Target,
)

Array = NDArray[np.float64]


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
    #: a control profile (``profiles.toml``): its params over the firmware defaults and
    #: its camera over the preset's; None: the defaults and the preset's camera
    profile: ControlProfile | None = None
    #: firmware parameters over the profile's (the experiment's own, e.g. a step test's)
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


def camera_params(cam: CameraModel) -> dict[str, float]:
    """The core's camera parameters for the batch camera ``cam``: its pinhole model
    (plan v2: pitch = cam_pixel_pitch_um x max(1, cam_full_width_px // width)) then
    gives exactly the camera's own pixel pitch and focal length."""
    binning = max(1, OV5647_FULL[0] // cam.width)
    return {
        "cam_focal_length_mm": cam.focal_length_m * 1e3,
        "cam_full_width_px": float(OV5647_FULL[0]),
        "cam_pixel_pitch_um": cam.pixel_pitch_m * 1e6 / binning,
    }


def _next_event(k: int, n: int, cfg: RunConfig, ev: _Events) -> int:
    """The first tick >= ``k`` at which the host does something (or ``n``)."""
    t = min(n, -(-k // ev.hb_every) * ev.hb_every, max(k, math.ceil(ev.next_frame)))
    if ev.cal_ticks >= k:
        t = min(t, ev.cal_ticks)
    if ev.step_tick >= k:
        t = min(t, ev.step_tick)
    if ev.pending:
        t = min(t, max(k, ev.pending[0][0]))
    if cfg.rate_setpoint is not None:
        first = max(k, ev.cal_ticks + 1)
        t = min(t, -(-first // cfg.setpoint_every) * cfg.setpoint_every)
    return t


@dataclass
class _Events:
    hb_every: int
    cal_ticks: int
    step_tick: int
    next_frame: float = 0.0
    pending: deque[tuple[int, Target]] = field(default_factory=deque)


def run(cfg: RunConfig) -> RunResult:
    """Run one experiment and return the recorded truth.

    Host messages reach the core as encoded frames (``fw.feed``), its replies and
    telemetry are drained and discarded; between two host events the closed loop runs
    in one compiled stretch (:meth:`Rig.run`).
    """
    prof = cfg.profile
    p = with_camera(cfg.plant or load_preset(), prof.camera if prof is not None else None)
    cam = BatchCamera(p, cfg.seed)
    rig = Rig(
        p,
        cfg.rate_hz,
        cfg.seed,
        cfg.substeps,
        cfg.psi0,
        cfg.theta0,
        {
            **camera_params(cam.model),
            **(prof.params if prof is not None else {}),
            **cfg.firmware_params,
        },
    )
    fw, x = rig.fw, rig.plant.x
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
    ev = _Events(
        hb_every=max(1, int(cfg.rate_hz / 10)),
        cal_ticks=int(fw.param("gyro_cal_ms") * 1e-3 * cfg.rate_hz) + 5,
        step_tick=n + 1 if cfg.step_time_s is None else int(cfg.step_time_s * cfg.rate_hz),
    )
    frame_every = cfg.rate_hz / p.cam_fps
    lat_ticks = round(cam.latency_s * cfg.rate_hz)
    encoder = FrameEncoder()
    seq = 0
    req = 0
    target = d_i
    k = 0
    while k < n:
        if k % ev.hb_every == 0:
            fw.feed(encoder.encode(Heartbeat(uptime_ms=k, state=0)))
        if k == ev.cal_ticks and cfg.mode != Mode.IDLE:
            req += 1
            fw.feed(encoder.encode(Command(req, CommandCode.SET_MODE, cfg.mode, 0.0, 0.0)))
        if k == ev.step_tick:
            target = d_i_step
        if cfg.rate_setpoint is not None and k > ev.cal_ticks and k % cfg.setpoint_every == 0:
            a, b = cfg.rate_setpoint(k / cfg.rate_hz)
            req = (req + 1) & 0xFFFF
            fw.feed(encoder.encode(Command(req, CommandCode.SET_RATE, Mode.STABILISE, a, b)))
        if k >= ev.next_frame:
            ev.next_frame += frame_every
            if cfg.target_motion is not None:
                oy, op = cfg.target_motion(k / cfg.rate_hz)
                target = _rot_zy(
                    cfg.psi0,
                    cfg.theta0,
                    _direction(cfg.target_yaw + oy, cfg.target_pitch + op),
                )
            d = target_in_platform(q[k * ns], x[PSI], x[THETA], target)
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
            ev.pending.append((k + lat_ticks, msg))
        while ev.pending and ev.pending[0][0] <= k:
            fw.feed(encoder.encode(ev.pending.popleft()[1]))
        nxt = _next_event(k + 1, n, cfg, ev)
        rig.run(wb, dwb, k * ns, nxt - k, True, rec, k, q, target)
        k = nxt
    t = np.arange(n) / cfg.rate_hz
    return RunResult(t, rec, cfg, {"faults": int(fw.faults), "mode": int(fw.mode)})
