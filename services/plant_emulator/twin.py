"""The real-time twin: a :class:`~skyhold.plant_emulator.rig.Rig` plus the base table,
the base attitude and ground truth, stepped one control tick at a time."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from skyhold.plant_emulator.attitude import (
    Quat,
    Vec,
    base_to_platform,
    errors_of,
    platform_to_base,
    quat_integrate,
    quat_rotate,
)
from skyhold.plant_emulator.base_table import BaseTable
from skyhold.schemas import messages as m


class Twin:
    """Firmware core + plant + sensors + base motion, stepped one control tick at a time.

    The closed loop is :class:`~skyhold.plant_emulator.rig.Rig`, the same code as the
    batch runner's; the twin adds the base table, the base attitude and ground truth.
    The camera is the vision service, so the core keeps its own camera parameters
    (set them with a parameter write, as on hardware). ``saved_page``: the parameter
    page the core boots from (None: none, the defaults). ``firmware_params``: values set
    in the core after it booted (a control profile's, ``profiles.toml``), through the
    core's own parameter check.
    """

    def __init__(
        self,
        rate_hz: float = 1000.0,
        telemetry_hz: float = 500.0,
        base: Any = None,
        target_offset_rad: tuple[float, float] = (0.0, 0.0),
        preset: str = "modeller",
        seed: int = 0,
        substeps: int | None = None,
        base_period_s: float = 300.0,
        psi0: float = 0.0,
        theta0: float = 0.0,
        hold_base_until_calibrated: bool = False,
        base_delay_s: float = 0.0,
        saved_page: bytes | None = None,
        firmware_params: Mapping[str, float] | None = None,
    ) -> None:
        from skyhold.plant_emulator.base_motion import Still
        from skyhold.plant_emulator.plant_params import load_preset
        from skyhold.plant_emulator.rig import SUBSTEPS, Rig

        params = load_preset(preset)
        divider = max(1, round(rate_hz / telemetry_hz))
        ns = SUBSTEPS if substeps is None else substeps
        self.rig = Rig(
            params,
            rate_hz,
            seed,
            ns,
            psi0,
            theta0,
            {**(firmware_params or {}), "telemetry_divider": float(divider)},
            saved_page,
        )
        self.fw = self.rig.fw
        self.plant = self.rig.plant
        self.sensors = self.rig.sensors
        self.base = BaseTable(base if base is not None else Still(), rate_hz, base_period_s)
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.substeps = ns
        self.tick = 0
        #: ticks from the start (or from the end of the gyro calibration) to the motion
        self.base_delay_ticks = max(0, round(base_delay_s * rate_hz))
        #: tick at which the base profile starts; None while it waits for the gyro
        #: calibration (a car parked while the platform powers up).
        self.base_start_tick: int | None = (
            None if hold_base_until_calibrated else self.base_delay_ticks
        )
        self.q_base: Quat = (1.0, 0.0, 0.0, 0.0)
        self.w_base: Vec = (0.0, 0.0, 0.0)
        self.w_p: Vec = (0.0, 0.0, 0.0)
        self._wb = np.zeros((ns, 3))
        self._dwb = np.zeros((ns, 3))
        y, p = target_offset_rad
        d_p = (math.cos(p) * math.cos(y), math.cos(p) * math.sin(y), -math.sin(p))
        self.target_i = platform_to_base(self.plant.psi, self.plant.theta, d_p)

    @property
    def sim_time_s(self) -> float:
        """Time since start (s)."""
        return self.tick * self.dt

    def step(self) -> None:
        """One control tick: base rows, the closed loop (:meth:`Rig.step`), base attitude."""
        if self.base_start_tick is None and not self.fw.calibrating:
            self.base_start_tick = self.tick + self.base_delay_ticks
        if self.base_start_tick is not None and self.tick >= self.base_start_tick:
            self.base.rows(self.tick - self.base_start_tick, self._wb, self._dwb)
        wb = self._wb
        self.rig.step(wb, self._dwb)
        r = self.rig.rates
        self.w_p = (float(r[3]), float(r[4]), float(r[5]))
        w0: Vec = (float(wb[0, 0]), float(wb[0, 1]), float(wb[0, 2]))
        h = self.rig.h
        q = self.q_base
        for i in range(self.substeps):
            q = quat_integrate(q, (float(wb[i, 0]), float(wb[i, 1]), float(wb[i, 2])), h)
        self.q_base = q
        self.w_base = w0
        self.tick += 1

    def prefetch(self) -> bool:
        """Evaluate base-motion rows ahead of the clock (see :meth:`BaseTable.prefetch`)."""
        start = self.base_start_tick
        return self.base.prefetch(0 if start is None else max(0, self.tick - start))

    def truth(self, seq: int, stamp_ns: int) -> m.GroundTruth:
        """The exact state now."""
        psi, theta, q = self.plant.psi, self.plant.theta, self.q_base
        los_i = quat_rotate(q, platform_to_base(psi, theta, (1.0, 0.0, 0.0)))
        a, b, c, d = q
        t_b = quat_rotate((a, -b, -c, -d), self.target_i)
        t_p = base_to_platform(psi, theta, t_b)
        ey, ep = errors_of(t_p)
        return m.GroundTruth(
            stamp_ns=stamp_ns,
            seq=seq,
            sim_time_s=self.sim_time_s,
            psi=psi,
            theta=theta,
            los_i=los_i,
            target_i=self.target_i,
            target_p=t_p,
            los_error_yaw=ey,
            los_error_pitch=ep,
            base_attitude_wxyz=q,
            base_rate_b=self.w_base,
            platform_rate_p=self.w_p,
        )
