"""Base motion for the real-time shell: ``--base`` specs and a lazily tabulated profile."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from skyhold.plant_emulator.base_motion import AXES, MultiSine, _line_arrays, _ramp

Array = NDArray[np.float64]


class SineRows:
    """Rows of a sum of sines (``base_motion.MultiSine``) at t = k / ``rate_hz`` by phasor
    recurrence, :data:`BLOCK` rows at a time: the rate (rad/s) and its derivative (rad/s^2)
    per base axis, the same values as ``MultiSine.rates`` to rounding.

    Each line is a phasor z = exp(i (omega t + phase)): block q's rows are
    z_q exp(i omega j / rate_hz), j < :data:`BLOCK` (one complex product with a table
    made once, summed into the axes by one matrix product); z_(q+1) = z_q exp(i omega
    BLOCK / rate_hz), and every ``anchor_blocks`` blocks z is evaluated afresh from t (the
    direct cos and sin), so rounding cannot accumulate over more than that many products
    (None: never, a drifting reference for the tests). A row depends only on its index,
    not on the order or grouping of the calls: a block away from the last one is reached
    from its anchor, through the same products as in sequence (deterministic replay).
    """

    #: rows per block (= BaseTable.PREFETCH_ROWS: one prefetch evaluates one block)
    BLOCK = 10
    #: blocks between exact evaluations of the phasors (1 s at 1 kHz)
    ANCHOR_BLOCKS = 100

    def __init__(
        self, sines: MultiSine, rate_hz: float, anchor_blocks: int | None = ANCHOR_BLOCKS
    ) -> None:
        comps = list(sines.components)
        if any(c[0] not in AXES for c in comps):
            raise ValueError("unknown base axis; use x, y or z")
        m = len(comps)
        self.sines = sines
        axis = np.array([AXES[c[0]] for c in comps], dtype=np.intp)
        amp, self.omega, self.phase = _line_arrays(comps)
        self.ramp_s = float(sines.ramp_s)
        self.rate_hz = rate_hz
        self.anchor_blocks = anchor_blocks
        # (6, M): rows 0-2 pick Im(amp z) into each axis (the rate), rows 3-5 Re(amp omega z)
        gain = np.zeros((6, m))
        gain[axis, np.arange(m)] = amp
        gain[3 + axis, np.arange(m)] = amp * self.omega
        self._gain = gain.astype(np.complex128)  # complex once, not cast on every block
        j = np.arange(self.BLOCK, dtype=np.float64) / rate_hz
        self._within = np.exp(1j * np.outer(self.omega, j))  # (M, BLOCK)
        self._step = np.exp(1j * self.omega * (self.BLOCK / rate_hz))
        self._q = -1
        self._z = np.ones(m, dtype=np.complex128)

    def exact(self, q: int) -> NDArray[np.complex128]:
        """The phasors at the first row of block ``q``, from t (direct cos and sin)."""
        arg = self.omega * ((q * self.BLOCK) / self.rate_hz) + self.phase
        return np.cos(arg) + 1j * np.sin(arg)

    def phasors(self, q: int) -> NDArray[np.complex128]:
        """The phasors at the first row of block ``q`` (q >= 0) by the recurrence."""
        if q != self._q:
            n = self.anchor_blocks
            q0 = 0 if n is None else q - q % n  # the anchor block q is reached from
            if q0 <= self._q < q:
                q0, z = self._q, self._z  # on the way already: the same products
            else:
                z = self.exact(q0)
            for _ in range(q - q0):
                z = z * self._step
            self._q, self._z = q, z
        return self._z

    def block(self, q: int) -> tuple[Array, Array]:
        """(rate, derivative), each (:data:`BLOCK`, 3), of rows q*BLOCK ... q*BLOCK+BLOCK-1."""
        out = np.dot(self._gain * self.phasors(q), self._within)  # (6, BLOCK)
        s, c = out[:3].imag.T, out[3:].real.T
        t0 = q * self.BLOCK
        if t0 / self.rate_hz >= self.ramp_s:  # past the start ramp: envelope 1, slope 0
            return s, c
        t = np.arange(t0, t0 + self.BLOCK, dtype=np.float64) / self.rate_hz
        env, denv = _ramp(t, self.ramp_s)
        return s * env[:, None], c * env[:, None] + s * denv[:, None]


def sine_lines(profile: Any) -> MultiSine | None:
    """The profile's ``MultiSine`` (itself, or its ``sines``), or None if it has none."""
    if isinstance(profile, MultiSine):
        return profile
    sines = getattr(profile, "sines", None)
    return sines if isinstance(sines, MultiSine) else None


class BaseTable:
    """A base-motion profile (``base_motion``) tabulated at the tick rate for real time.

    Rows are evaluated lazily, :data:`CHUNK` ticks at a time as the clock reaches them (a
    300 s table of a 600-line vehicle profile would take seconds to build up front), or
    ahead of it by :meth:`prefetch`; a sum of sines by phasor recurrence
    (:class:`SineRows`: ``profile.rates`` to float64 rounding, over an hour of the car's
    rows within 7e-14 rad/s and 1.0e-12 rad/s^2), and
    the table repeats after ``period_s`` (s). Within a tick the plant substeps get the
    rate and derivative interpolated linearly between the tick samples
    (:func:`~skyhold.plant_emulator.rig.interpolate_rows`): the batch runner evaluates
    the profile at every substep; the two differ by < 1e-5 of the rate for base motion
    below 10 Hz.
    """

    CHUNK = 50
    #: :meth:`prefetch` keeps this many rows evaluated ahead of the clock, ...
    LOOKAHEAD = 200
    #: ... this many at a time (one :class:`SineRows` block: 15-55 us for the car's 600
    #: lines on this shared 2-core machine, 1/7-1/12 of the direct evaluation's 0.3-0.5 ms)
    PREFETCH_ROWS = SineRows.BLOCK

    def __init__(
        self, profile: Any, rate_hz: float, period_s: float = 300.0, phasor: bool = True
    ) -> None:
        """``phasor``: evaluate a sum of sines (car, rough, ship, sine) by
        :class:`SineRows`; False, or any other profile (CSV, none): ``profile.rates``."""
        self.profile = profile
        self.rate_hz = rate_hz
        self.n = n = max(2, round(period_s * rate_hz))
        self.w = np.zeros((n, 3))
        self.dw = np.zeros((n, 3))
        self._done = 0  # rows [0, _done) are evaluated
        lines = sine_lines(profile) if phasor else None
        self._sines = SineRows(lines, rate_hz) if lines is not None else None

    def _fill(self, k: int, chunk: int | None = None) -> None:
        """Evaluate rows up to ``k``, at least ``chunk`` (:data:`CHUNK`) at a time (by
        :class:`SineRows`: whole blocks, so that ``_done`` stays on a block boundary)."""
        while self._done <= k:
            a = self._done
            b = min(self.n, max(k + 1, a + (self.CHUNK if chunk is None else chunk)))
            if self._sines is not None:
                size = SineRows.BLOCK
                for q in range(a // size, -(-b // size)):
                    w, dw = self._sines.block(q)
                    r0 = q * size
                    r1 = min(self.n, r0 + size)
                    self.w[r0:r1] = w[: r1 - r0]
                    self.dw[r0:r1] = dw[: r1 - r0]
                self._done = min(self.n, -(-b // size) * size)
                continue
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
