"""The closed loop, defined once: sensors -> emulated firmware -> H-bridge -> plant.

Both runners step a :class:`Rig`: the batch runner (:mod:`.batch`, ``skyhold sim``) and
the real-time shell (:class:`.realtime.Twin`, ``skyhold emulator serve``). Per control
tick (period ``1/rate_hz``):

1. the gyros and pots are sampled at the tick instant (true platform rate from the
   kinematics, base rate at the first substep),
2. the firmware runs one step on those counts,
3. the plant advances by ``substeps`` fixed steps; the first ``n_old`` still use the
   previous duties: the MCU latency (``latency_s``, I2C reads + soft-float control law)
   between sampling and the PWM update, rounded to whole substeps.

The base rate and its derivative are given per plant substep (rows of (N, 3) arrays,
rad/s and rad/s^2 in base axes), so both runners feed the same base-motion model.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numba import njit
from numpy.typing import NDArray

from skyhold.plant_emulator.firmware import Firmware
from skyhold.plant_emulator.io_types import Drive, SensorFrame
from skyhold.plant_emulator.plant import PSI, THETA, Plant, advance, kinematics
from skyhold.plant_emulator.plant_params import PlantParams
from skyhold.plant_emulator.sensors import Sensors

Array = NDArray[np.float64]

#: Plant substeps per control tick: 0.25 ms at 1 kHz, converged (2 -> 4 moved BMI 3 dB,
#: 4 -> 8 < 0.2 dB).
SUBSTEPS = 4


@njit(cache=True)
def interpolate_rows(w: Array, dw: Array, k: int, ns: int, out_w: Array, out_dw: Array) -> None:
    """Substep rows of tick ``k`` from tick-rate samples: linear between rows ``k`` and
    ``k + 1`` (wrapping at the end of the table) of ``w``/``dw`` into ``out_w``/``out_dw``."""
    n = w.shape[0]
    k1 = k + 1 if k + 1 < n else 0
    for i in range(ns):
        a = i / ns
        for c in range(3):
            out_w[i, c] = w[k, c] + a * (w[k1, c] - w[k, c])
            out_dw[i, c] = dw[k, c] + a * (dw[k1, c] - dw[k, c])


class Rig:
    """Plant + sensors + emulated firmware, stepped one control tick at a time.

    ``firmware_params`` override the firmware defaults (``pot_counts_per_rad`` always
    comes from the sensors). Angles in rad, rates in Hz.
    """

    def __init__(
        self,
        params: PlantParams,
        rate_hz: float = 1000.0,
        seed: int = 0,
        substeps: int = SUBSTEPS,
        psi0: float = 0.0,
        theta0: float = 0.0,
        firmware_params: Mapping[str, float] | None = None,
    ) -> None:
        self.params = params
        self.plant = Plant(params, psi0, theta0)
        self.sensors = Sensors(params, rate_hz, seed)
        self.fw = Firmware(
            {"pot_counts_per_rad": self.sensors.pot_counts_per_rad, **(firmware_params or {})},
            rate_hz,
        )
        self.rate_hz = rate_hz
        self.substeps = substeps
        self.h = 1.0 / (rate_hz * substeps)  #: plant step (s)
        self.n_old = min(substeps, round(params.latency_s / self.h))  #: latency substeps
        self.duty = (0.0, 0.0)  #: duties applied before this tick's PWM update
        #: gimbal (G axes) and platform (P axes) true rates at the last sampling, rad/s
        self.rates = np.zeros(6)
        self.tick = 0

    def step(
        self,
        wb: Array,
        dwb: Array,
        j: int = 0,
        observe: Callable[[Drive], None] | None = None,
    ) -> Drive:
        """One tick with base rows ``j .. j + substeps - 1`` of ``wb``/``dwb``.

        ``observe(drive)`` (optional) sees the state at the sampling instant, after the
        firmware step and before the plant moves (the batch runner records there).
        """
        x = self.plant.x
        kinematics(x, wb[j], self.rates)
        c = self.sensors.sample_counts(self.rates[3:6], wb[j], x[PSI], x[THETA])
        drive = self.fw.step(
            SensorFrame(
                (int(c[0]), int(c[1]), int(c[2])),
                (int(c[3]), int(c[4]), int(c[5])),
                int(c[6]),
                int(c[7]),
            )
        )
        if observe is not None:
            observe(drive)
        dy, dp = drive.duty_yaw, drive.duty_pitch
        advance(x, self.plant.v, wb, dwb, j, self.substeps, self.n_old, *self.duty, dy, dp, self.h)
        self.duty = (dy, dp)
        self.tick += 1
        return drive
