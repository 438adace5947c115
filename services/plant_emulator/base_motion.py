"""Base angular-rate profiles (base axes x_b, y_b, z_b; rad/s), seeded and vectorised.

Every profile gives ``rates(t) -> (w, dw)``: arrays of shape (N, 3) of the base rate and
its time derivative at the times ``t`` (s, from the start of the motion; zero before).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
AXES = {"x": 0, "y": 1, "z": 2}


class BaseMotion(Protocol):
    """A base-rate profile."""

    def rates(self, t: Array) -> tuple[Array, Array]:
        """(rate, derivative), each (N, 3), at times ``t`` (s)."""
        ...


def _ramp(t: Array, ramp_s: float) -> tuple[Array, Array]:
    """Smooth start: raised-cosine envelope over ``ramp_s`` and its derivative."""
    if ramp_s <= 0:
        return np.where(t >= 0, 1.0, 0.0), np.zeros_like(t)
    x = np.clip(t / ramp_s, 0.0, 1.0)
    env = 0.5 - 0.5 * np.cos(np.pi * x)
    denv = np.where((t > 0) & (t < ramp_s), 0.5 * np.pi / ramp_s * np.sin(np.pi * x), 0.0)
    return env, denv


@dataclass(frozen=True)
class Still:
    """No base motion."""

    def rates(self, t: Array) -> tuple[Array, Array]:
        z = np.zeros((t.shape[0], 3))
        return z, z.copy()


@dataclass(frozen=True)
class MultiSine:
    """Sum of sines ``amp sin(2 pi f t + phase)`` about base axes; raised-cosine start."""

    components: Sequence[tuple[str, float, float, float]]  # (axis, amp rad/s, Hz, phase rad)
    ramp_s: float = 0.5

    def rates(self, t: Array) -> tuple[Array, Array]:
        w = np.zeros((t.shape[0], 3))
        dw = np.zeros_like(w)
        env, denv = _ramp(t, self.ramp_s)
        if len(self.components) > _MANY:
            for k, lines in self._axis_lines.items():
                s, c = _sum_sine_arrays(t, *lines)
                w[:, k] = s * env
                dw[:, k] = c * env + s * denv
            return w, dw
        for axis, amp, f, ph in self.components:
            if axis not in AXES:
                raise ValueError(f"unknown base axis {axis!r}; use x, y or z")
            wt = 2 * math.pi * f * t + ph
            k = AXES[axis]
            w[:, k] += amp * np.sin(wt) * env
            dw[:, k] += amp * (2 * math.pi * f * np.cos(wt) * env + np.sin(wt) * denv)
        return w, dw

    @cached_property
    def _axis_lines(self) -> dict[int, tuple[Array, Array, Array]]:
        """(amp, omega, phase) arrays per base axis, built once: building them from the
        tuples cost 300 us per call, a spike in the real-time shell's tick."""
        if any(c[0] not in AXES for c in self.components):
            raise ValueError("unknown base axis; use x, y or z")
        out: dict[int, tuple[Array, Array, Array]] = {}
        for axis, k in AXES.items():
            comps = [c for c in self.components if c[0] == axis]
            if comps:
                out[k] = _line_arrays(comps)
        return out


#: above this many lines a MultiSine is summed as a matrix product, in row blocks
_MANY = 16
_BLOCK_ELEMENTS = 1 << 20


def _line_arrays(comps: Sequence[tuple[str, float, float, float]]) -> tuple[Array, Array, Array]:
    """(amp, omega rad/s, phase) arrays of sine lines (axis, amp, Hz, phase)."""
    amp = np.array([c[1] for c in comps])
    om = 2 * math.pi * np.array([c[2] for c in comps])
    ph = np.array([c[3] for c in comps])
    return amp, om, ph


def _sum_sines(
    t: Array, comps: Sequence[tuple[str, float, float, float]], derivative: bool = True
) -> tuple[Array, Array]:
    """sum amp sin(2 pi f t + ph) and its time derivative (rad/s, rad/s^2) at ``t``."""
    return _sum_sine_arrays(t, *_line_arrays(comps), derivative=derivative)


def _sum_sine_arrays(
    t: Array, amp: Array, om: Array, ph: Array, derivative: bool = True
) -> tuple[Array, Array]:
    """:func:`_sum_sines` of lines given as arrays (see :func:`_line_arrays`)."""
    s = np.empty(t.shape[0])
    c = np.zeros(t.shape[0])
    rows = max(1, _BLOCK_ELEMENTS // amp.shape[0])
    for a in range(0, t.shape[0], rows):
        arg = np.outer(t[a : a + rows], om) + ph  # (rows, M)
        s[a : a + rows] = np.sin(arg) @ amp
        if derivative:
            c[a : a + rows] = np.cos(arg) @ (amp * om)
    return s, c


def _rows(
    first: list[tuple[int, list[str]]], reader: Iterator[list[str]]
) -> Iterator[tuple[int, list[str]]]:
    """(line number, row) of the rows already read, then of the reader's."""
    yield from first
    for row in reader:
        yield getattr(reader, "line_num", 0), row


def sine(axis: str, amp: float, freq_hz: float, ramp_s: float = 0.5) -> MultiSine:
    """A single sine about one base axis (rad/s, Hz)."""
    return MultiSine([(axis, amp, freq_hz, 0.0)], ramp_s)


@dataclass(frozen=True)
class RandomVehicle:
    """Band-limited random vehicle motion: many random-phase sines with a spectrum falling
    above ``corner_hz`` and cut at ``cutoff_hz`` (dominant content below 5 Hz), scaled so
    that each axis peaks at ``peak`` rad/s over ``duration_s`` (paper Sec. IV: < 0.05),
    or, with ``rms`` (rad/s), so that each axis has that RMS over ``duration_s``."""

    peak: float = 0.05
    corner_hz: float = 1.5
    cutoff_hz: float = 5.0
    duration_s: float = 60.0
    seed: int = 0
    n: int = 200
    rms: float | None = None
    _comps: tuple[tuple[str, float, float, float], ...] = field(
        default=(), init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        """Draw the seeded lines and scale them once (not on every ``rates`` call)."""
        rng = np.random.default_rng(self.seed)
        comps: list[tuple[str, float, float, float]] = []
        grid = np.linspace(0, self.duration_s, 20001)
        for axis in "xyz":
            f = rng.uniform(0.05, self.cutoff_hz, self.n)
            a = 1.0 / (1.0 + (f / self.corner_hz) ** 2) * rng.rayleigh(1.0, self.n)
            ph = rng.uniform(0, 2 * math.pi, self.n)
            trial = [
                (axis, float(ai), float(fi), float(p)) for ai, fi, p in zip(a, f, ph, strict=True)
            ]
            x = _sum_sines(grid, trial, derivative=False)[0]
            if self.rms is None:
                scale = self.peak / float(np.max(np.abs(x)))
            else:
                scale = self.rms / float(np.sqrt(np.mean(x * x)))
            comps += [(ax, ai * scale, fi, p) for ax, ai, fi, p in trial]
        object.__setattr__(self, "_comps", tuple(comps))

    @property
    def components(self) -> tuple[tuple[str, float, float, float], ...]:
        """(axis, amp rad/s, Hz, phase rad) of every line."""
        return self._comps

    @cached_property
    def sines(self) -> MultiSine:
        """The lines as a :class:`MultiSine` (0.5 s start ramp), built once."""
        return MultiSine(self._comps, 0.5)

    def rates(self, t: Array) -> tuple[Array, Array]:
        return self.sines.rates(t)


#: The car of issue #16 (road recordings not in this repository): per axis a median
#: per-cycle base rate of about 0.005 rad/s at about 1 Hz, as ``metrics.bmi_db`` measures a
#: base axis. RandomVehicle(rms=0.0055, corner_hz=2.0) gives 0.0043-0.0055 rad/s at
#: 0.9-1.27 Hz per axis over 60 s, seeds 0-2 (the paper's 0.05 rad/s peak vehicle gave
#: 0.010-0.017 rad/s at 0.65-1.17 Hz). `skyhold sim bmi --motion car` and `sim compare`
#: run it, and so do `skyhold emulator serve --base car` and the demo. Its 0.0055 rad/s RMS
#: is below the 0.01 rad/s RMS under which `supervisor analyze` reports no BMI
#: (analyze.BASE_MIN_RATE: at that rate the gyros' noise sets the BMI floor); ``rough``
#: (:func:`rough_road`) is the paper's 0.05 rad/s peak vehicle, ~0.015 rad/s RMS.
CAR_RMS_RAD_S = 0.0055
CAR_CORNER_HZ = 2.0


def car(duration_s: float = 60.0, seed: int = 0) -> RandomVehicle:
    """The car's base motion (:data:`CAR_RMS_RAD_S`, :data:`CAR_CORNER_HZ`), seeded."""
    return RandomVehicle(
        corner_hz=CAR_CORNER_HZ, duration_s=duration_s, seed=seed, rms=CAR_RMS_RAD_S
    )


def rough_road(duration_s: float = 60.0, seed: int = 0) -> RandomVehicle:
    """A rough road: the paper's vehicle bound, each axis peaking at 0.05 rad/s (Sec. IV),
    about 3x the car's rate; seeded."""
    return RandomVehicle(duration_s=duration_s, seed=seed)


@dataclass(frozen=True)
class Ship:
    """Ship-like motion: roll and pitch oscillations (periods of seconds) with slowly
    varying amplitude, plus a little yaw. Amplitudes are angles (rad)."""

    roll_rad: float = math.radians(5.0)
    roll_period_s: float = 8.0
    pitch_rad: float = math.radians(2.0)
    pitch_period_s: float = 5.5
    yaw_rad: float = math.radians(0.5)
    yaw_period_s: float = 12.0
    seed: int = 0

    @cached_property
    def sines(self) -> MultiSine:
        """The seeded lines as a :class:`MultiSine` (1 s start ramp), built once (building
        them on every ``rates`` call cost ~0.1 ms, most of a real-time prefetch)."""
        rng = np.random.default_rng(self.seed)
        comps: list[tuple[str, float, float, float]] = []
        for axis, ang, period in (
            ("x", self.roll_rad, self.roll_period_s),
            ("y", self.pitch_rad, self.pitch_period_s),
            ("z", self.yaw_rad, self.yaw_period_s),
        ):
            for dfrac in (-0.04, 0.0, 0.05):  # three close lines -> a beating envelope
                f = (1.0 + dfrac) / period
                amp = ang * 2 * math.pi * f / 3.0 * 2.0
                comps.append((axis, amp, f, float(rng.uniform(0, 2 * math.pi))))
        return MultiSine(comps, 1.0)

    def rates(self, t: Array) -> tuple[Array, Array]:
        return self.sines.rates(t)


#: what ``CsvReplay.load`` reads, for its one-line errors
CSV_EXPECTED = (
    "expected a header naming t or t_s and wx, wy, wz (each optionally suffixed _rad_s or "
    "_deg_s; other columns ignored), or a headerless file of 4 columns t,wx,wy,wz "
    "(s, rad/s), one sample per line, time increasing"
)
_RATE_UNITS = {"": 1.0, "_rad_s": 1.0, "_deg_s": math.pi / 180.0}


def _csv_columns(header: list[str]) -> tuple[list[int], list[float]] | None:
    """Indices of (t, wx, wy, wz) in a header and the rate unit factors, or None."""
    names = [h.strip().lower() for h in header]
    idx: list[int] = []
    scale: list[float] = []
    for want in ("t", "wx", "wy", "wz"):
        if want == "t":
            options = {"t": 1.0, "t_s": 1.0}
        else:
            options = {want + suffix: f for suffix, f in _RATE_UNITS.items()}
        hits = [(i, options[n]) for i, n in enumerate(names) if n in options]
        if len(hits) != 1:
            return None
        idx.append(hits[0][0])
        scale.append(hits[0][1])
    return idx, scale


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@dataclass(frozen=True)
class CsvReplay:
    """Replay of a recorded base-rate CSV (s, rad/s in base axes), increasing t.

    A header names the columns, in any order: ``t`` or ``t_s``, and ``wx``, ``wy``,
    ``wz``, each optionally suffixed ``_rad_s`` or ``_deg_s`` (the unit is applied; other
    columns are ignored), e.g. an IMU log ``t_s,wx_deg_s,wy_deg_s,wz_deg_s,ax,...``. A file
    whose first line is all numbers is read as headerless ``t,wx,wy,wz`` (s, rad/s).
    Linearly interpolated; zero outside the recording. A file it cannot read ->
    ValueError, one line naming the file, the line and what was expected."""

    t: Array
    w: Array

    @classmethod
    def load(cls, path: str | Path) -> CsvReplay:
        """Read and validate a CSV file."""
        rows: list[list[float]] = []
        try:
            with open(path, newline="", encoding="utf-8") as fh:
                reader = csv.reader(fh)
                first = next(reader, None)
                while first is not None and not any(c.strip() for c in first):
                    first = next(reader, None)
                if first is None:
                    raise ValueError(f"{path}: empty file; {CSV_EXPECTED}")
                if all(_is_number(c) for c in first):
                    if len(first) != 4:
                        raise ValueError(
                            f"{path}:{reader.line_num}: headerless line with {len(first)} "
                            f"columns; {CSV_EXPECTED}"
                        )
                    idx, scale = [0, 1, 2, 3], [1.0, 1.0, 1.0, 1.0]
                    pending: list[tuple[int, list[str]]] = [(reader.line_num, first)]
                else:
                    cols = _csv_columns(first)
                    if cols is None:
                        shown = ",".join(c.strip() for c in first)
                        raise ValueError(
                            f"{path}:{reader.line_num}: cannot use the header {shown!r}; "
                            + CSV_EXPECTED
                        )
                    idx, scale = cols
                    pending = []
                width = len(first)
                for line, row in _rows(pending, reader):
                    if not row or all(not c.strip() for c in row):
                        continue
                    if len(row) != width:
                        raise ValueError(f"{path}:{line}: expected {width} columns, got {len(row)}")
                    try:
                        vals = [float(row[i]) * s for i, s in zip(idx, scale, strict=True)]
                    except ValueError:
                        raise ValueError(f"{path}:{line}: not a number in {row!r}") from None
                    if not all(math.isfinite(v) for v in vals):
                        raise ValueError(f"{path}:{line}: non-finite value in {row!r}")
                    if rows and vals[0] <= rows[-1][0]:
                        raise ValueError(f"{path}:{line}: time {vals[0]} does not increase")
                    rows.append(vals)
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not a text (UTF-8) file; {CSV_EXPECTED}") from None
        except csv.Error as exc:
            raise ValueError(f"{path}: not a CSV file ({exc}); {CSV_EXPECTED}") from None
        if len(rows) < 2:
            raise ValueError(f"{path}: needs at least two samples; {CSV_EXPECTED}")
        arr = np.asarray(rows)
        return cls(arr[:, 0] - arr[0, 0], arr[:, 1:4])

    def rates(self, t: Array) -> tuple[Array, Array]:
        w = np.column_stack([np.interp(t, self.t, self.w[:, k], 0.0, 0.0) for k in range(3)])
        dw = np.gradient(w, t, axis=0) if t.shape[0] > 1 else np.zeros_like(w)
        return w, dw
