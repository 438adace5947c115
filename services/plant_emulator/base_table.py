"""Base motion for the real-time shell: ``--base`` specs and a lazily tabulated profile."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


class BaseTable:
    """A base-motion profile (``base_motion``) tabulated at the tick rate for real time.

    Rows are evaluated lazily, :data:`CHUNK` ticks at a time as the clock reaches them (a
    300 s table of a 600-line vehicle profile would take seconds to build up front), and
    the table repeats after ``period_s`` (s). Within a tick the plant substeps get the
    rate and derivative interpolated linearly between the tick samples
    (:func:`~skyhold.plant_emulator.rig.interpolate_rows`): the batch runner evaluates
    the profile at every substep; the two differ by < 1e-5 of the rate for base motion
    below 10 Hz.
    """

    CHUNK = 50
    #: :meth:`prefetch` keeps this many rows evaluated ahead of the clock, ...
    LOOKAHEAD = 200
    #: ... this many at a time (about 0.25 ms for a 600-line vehicle profile here)
    PREFETCH_ROWS = 10

    def __init__(self, profile: Any, rate_hz: float, period_s: float = 300.0) -> None:
        self.profile = profile
        self.rate_hz = rate_hz
        self.n = n = max(2, round(period_s * rate_hz))
        self.w = np.zeros((n, 3))
        self.dw = np.zeros((n, 3))
        self._done = 0  # rows [0, _done) are evaluated

    def _fill(self, k: int, chunk: int | None = None) -> None:
        """Evaluate rows up to ``k``, at least ``chunk`` (:data:`CHUNK`) at a time."""
        while self._done <= k:
            a = self._done
            b = min(self.n, max(k + 1, a + (self.CHUNK if chunk is None else chunk)))
            # one sample either side, so that a CSV's numerical derivative is central
            t = np.arange(a - 1, b + 1, dtype=np.float64) / self.rate_hz
            w, dw = self.profile.rates(t)
            self.w[a:b] = w[1:-1]
            self.dw[a:b] = dw[1:-1]
            self._done = b

    def prefetch(self, tick: int) -> bool:
        """Evaluate the next :data:`PREFETCH_ROWS` rows if fewer than :data:`LOOKAHEAD` lie
        ahead of ``tick``; True if it did. The real-time shell calls it in the slack before
        a deadline, so a tick itself never pays for a chunk (a 50-row chunk of the car
        profile took 1.1 ms: a late tick every 50 ticks)."""
        k = tick % self.n
        if self._done >= self.n or self._done >= k + self.LOOKAHEAD:
            return False
        self._fill(min(self.n - 1, self._done + self.PREFETCH_ROWS - 1), self.PREFETCH_ROWS)
        return True

    def at(self, tick: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(rate rad/s, derivative rad/s^2) in base axes at tick ``tick``."""
        k = tick % self.n
        self._fill(k)
        w, dw = self.w[k], self.dw[k]
        return (float(w[0]), float(w[1]), float(w[2])), (float(dw[0]), float(dw[1]), float(dw[2]))

    def rows(self, tick: int, out_w: Any, out_dw: Any) -> None:
        """Fill the substep rows (``out_w``/``out_dw``, shape (substeps, 3)) of ``tick``."""
        from skyhold.plant_emulator.rig import interpolate_rows

        k = tick % self.n
        self._fill(min(k + 1, self.n - 1))
        interpolate_rows(self.w, self.dw, k, out_w.shape[0], out_w, out_dw)


def base_profile(spec: str, seed: int) -> Any:
    """Parse ``--base``: none, car, rough, ship, sine:AXIS:FREQ_HZ:AMP_RAD_S, csv:PATH.

    ``car`` and ``rough`` are the same definitions as ``sim bmi --motion car|rough``
    (:func:`base_motion.car`, :func:`base_motion.rough_road`)."""
    from skyhold.plant_emulator import base_motion as bm

    if spec == "none":
        return bm.Still()
    if spec == "car":
        return bm.car(seed=seed)
    if spec == "rough":
        return bm.rough_road(seed=seed)
    if spec == "ship":
        return bm.Ship(seed=seed)
    if spec.startswith("csv:"):
        return bm.CsvReplay.load(spec[4:])
    parts = spec.split(":")
    if parts[0] == "sine" and len(parts) == 4 and parts[1] in ("x", "y", "z"):
        try:
            freq, amp = float(parts[2]), float(parts[3])
        except ValueError:
            pass
        else:
            if freq > 0 and math.isfinite(freq) and math.isfinite(amp):
                return bm.sine(parts[1], amp, freq)
    raise ValueError(
        f"bad --base {spec!r}: use none, car, rough, ship, sine:AXIS:FREQ_HZ:AMP_RAD_S or csv:PATH"
    )
