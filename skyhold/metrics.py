"""Performance metrics of the stabilised platform (pure numpy, no I/O).

Units: time in seconds, rates in rad/s, angles in rad on input; results in dB, mrad, %
and s as named in each field.

* **BMI** (paper eq. 4): ``20 log10(A_platform / A_base)`` at the disturbance frequency.
  The base signal is cut into cycles: by its upward zero crossings (with hysteresis, so
  noise cannot make spurious cycles) or, if the disturbance frequency is given, into
  consecutive windows of one period. In every cycle both signals are least-squares
  fitted with ``a sin(2 pi f t) + b cos(2 pi f t) + c`` where ``f`` is that cycle's own
  frequency (1 / its duration); the amplitude is ``hypot(a, b)``. This rejects noise and
  harmonics and works with uneven sampling. The paper's "median amplitude" is the median
  of these per-cycle amplitudes, for the base and for each platform axis.
* **Jitter**: the LOS rate is integrated (trapezoid) to an angle, a straight line is
  removed (bias and slow drift), and the maximum |angle| and RMS are reported in mrad.
* **Tracking error**: RMS and max of the pointing error in mrad (radial for two axes).
* **Step response**: overshoot (% of the step), rise time (10 %-90 %), settling time
  (last entry into a band of +-``band`` of the step around the final value).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

__all__ = [
    "BmiResult",
    "JitterResult",
    "StepResult",
    "TrackingResult",
    "bmi_by_axis",
    "bmi_db",
    "cycle_bounds",
    "jitter",
    "step_response",
    "tracking_error",
]


def _as_1d(x: ArrayLike, name: str) -> Array:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be one-dimensional, got shape {arr.shape}")
    return arr


def _check_time(t: Array, n: int) -> None:
    if t.shape[0] != n:
        raise ValueError(f"time has {t.shape[0]} samples, signal has {n}")
    if n < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("time must have at least two strictly increasing samples")


@dataclass(frozen=True)
class BmiResult:
    """Base motion isolation of one platform axis (paper eq. 4)."""

    bmi_db: float  #: 20 log10(platform / base amplitude), dB
    base_amplitude: float  #: median per-cycle base amplitude, input rate units
    platform_amplitude: float  #: median per-cycle platform amplitude, input rate units
    frequency_hz: float  #: median disturbance frequency over the cycles, Hz
    cycles: int  #: number of complete cycles used

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def cycle_bounds(
    t: ArrayLike, base: ArrayLike, freq_hz: float | None = None, hysteresis: float = 0.3
) -> Array:
    """Times (s) that cut ``base`` into complete disturbance cycles.

    With ``freq_hz``: consecutive windows of one period from the first sample. Without:
    upward zero crossings of the mean-removed signal, counted only when the signal went
    below ``-hysteresis * A`` and then above ``+hysteresis * A`` (``A`` = sqrt(2) * RMS,
    the amplitude of an equivalent sine); the crossing time is linearly interpolated.
    """
    tt = _as_1d(t, "t")
    x = _as_1d(base, "base")
    _check_time(tt, x.shape[0])
    if freq_hz is not None:
        if freq_hz <= 0:
            raise ValueError("freq_hz must be positive")
        period = 1.0 / freq_hz
        n = int(np.floor((tt[-1] - tt[0]) / period + 1e-9))
        bounds_fixed: Array = tt[0] + period * np.arange(n + 1, dtype=np.float64)
        return bounds_fixed
    x = x - np.mean(x)
    amp = np.sqrt(2.0) * float(np.sqrt(np.mean(x * x)))
    if amp == 0.0:
        return np.empty(0, dtype=np.float64)
    h = hysteresis * amp
    bounds: list[float] = []
    armed = False  # true once the signal has been below -h since the last crossing
    last_neg = 0  # index of the last sample below zero while armed
    for i in range(x.shape[0]):
        xi = x[i]
        if xi < -h:
            armed = True
        if armed and xi < 0.0:
            last_neg = i
        if armed and xi > h:
            j = last_neg  # x[j] < 0 <= x[j+1]: interpolate the crossing
            x0, x1 = x[j], x[j + 1]
            frac = -x0 / (x1 - x0) if x1 != x0 else 0.0
            bounds.append(float(tt[j] + frac * (tt[j + 1] - tt[j])))
            armed = False
    return np.asarray(bounds, dtype=np.float64)


def _cycle_amplitude(t: Array, x: Array, t0: float, t1: float) -> float | None:
    """Amplitude of the sine at 1/(t1-t0) Hz fitted to x over [t0, t1); None if too few."""
    sel = (t >= t0) & (t < t1)
    if np.count_nonzero(sel) < 4:
        return None
    w = 2.0 * np.pi / (t1 - t0)
    ts = t[sel] - t0
    design = np.column_stack([np.sin(w * ts), np.cos(w * ts), np.ones_like(ts)])
    coef, *_ = np.linalg.lstsq(design, x[sel], rcond=None)
    return float(np.hypot(coef[0], coef[1]))


def _median_cycle_amplitude(t: Array, x: Array, bounds: Array) -> tuple[float, int]:
    amps = [
        a
        for t0, t1 in itertools.pairwise(bounds)
        if (a := _cycle_amplitude(t, x, float(t0), float(t1))) is not None
    ]
    if not amps:
        raise ValueError("no complete disturbance cycle with enough samples")
    return float(np.median(amps)), len(amps)


def bmi_db(
    t: ArrayLike,
    base_rate: ArrayLike,
    platform_rate: ArrayLike,
    freq_hz: float | None = None,
) -> BmiResult:
    """BMI of one platform axis against one base axis (paper eq. 4); see module doc.

    ``t`` in s; rates in the same units (rad/s). Raises ``ValueError`` if the base signal
    has fewer than one complete cycle.
    """
    tt = _as_1d(t, "t")
    b = _as_1d(base_rate, "base_rate")
    p = _as_1d(platform_rate, "platform_rate")
    _check_time(tt, b.shape[0])
    if p.shape != b.shape:
        raise ValueError("base_rate and platform_rate must have the same length")
    bounds = cycle_bounds(tt, b, freq_hz)
    if bounds.shape[0] < 2:
        raise ValueError("base rate has no complete disturbance cycle")
    base_amp, n = _median_cycle_amplitude(tt, b, bounds)
    plat_amp, _ = _median_cycle_amplitude(tt, p, bounds)
    if base_amp <= 0.0:
        raise ValueError("base rate amplitude is zero")
    ratio = max(plat_amp, np.finfo(np.float64).tiny) / base_amp
    return BmiResult(
        bmi_db=float(20.0 * np.log10(ratio)),
        base_amplitude=base_amp,
        platform_amplitude=plat_amp,
        frequency_hz=float(1.0 / np.median(np.diff(bounds))),
        cycles=n,
    )


def bmi_by_axis(
    t: ArrayLike,
    base_rate: ArrayLike,
    platform_rates: Mapping[str, ArrayLike],
    freq_hz: float | None = None,
) -> dict[str, BmiResult]:
    """BMI of every platform axis (e.g. ``{"pitch": w_yp, "yaw": w_zp}``) against one base
    axis (the disturbed one, e.g. ``w_yb``): aligned and cross-coupled BMI in one call."""
    return {name: bmi_db(t, base_rate, rate, freq_hz) for name, rate in platform_rates.items()}


@dataclass(frozen=True)
class JitterResult:
    """Angle jitter from an integrated LOS rate."""

    max_mrad: float  #: max |detrended angle|, mrad
    rms_mrad: float  #: RMS of the detrended angle, mrad

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def jitter(t: ArrayLike, los_rate: ArrayLike) -> JitterResult:
    """Integrate ``los_rate`` (rad/s) over ``t`` (s), remove a fitted line, report mrad."""
    tt = _as_1d(t, "t")
    w = _as_1d(los_rate, "los_rate")
    _check_time(tt, w.shape[0])
    angle = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(tt))])
    slope, offset = np.polyfit(tt - tt[0], angle, 1)
    resid = angle - (slope * (tt - tt[0]) + offset)
    return JitterResult(
        max_mrad=float(np.max(np.abs(resid)) * 1e3),
        rms_mrad=float(np.sqrt(np.mean(resid * resid)) * 1e3),
    )


@dataclass(frozen=True)
class TrackingResult:
    """Pointing error statistics."""

    rms_mrad: float  #: RMS error, mrad
    max_mrad: float  #: max |error|, mrad
    samples: int  #: number of finite samples used

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def tracking_error(error_rad: ArrayLike) -> TrackingResult:
    """RMS and max of a pointing error in rad: shape (N,) per axis, or (N, 2) for the
    radial error of two axes. Non-finite samples (target lost) are skipped."""
    e = np.asarray(error_rad, dtype=np.float64)
    if e.ndim == 2:
        e = np.hypot(e[:, 0], e[:, 1]) if e.shape[1] == 2 else np.linalg.norm(e, axis=1)
    elif e.ndim != 1:
        raise ValueError(f"error must be (N,) or (N, k), got shape {e.shape}")
    e = np.abs(e[np.isfinite(e)])
    if e.shape[0] == 0:
        raise ValueError("no finite tracking error sample")
    return TrackingResult(
        rms_mrad=float(np.sqrt(np.mean(e * e)) * 1e3),
        max_mrad=float(np.max(e) * 1e3),
        samples=int(e.shape[0]),
    )


@dataclass(frozen=True)
class StepResult:
    """Step response figures; times are measured from the step time."""

    initial: float  #: value before the step, input units
    final: float  #: value the response settles to, input units
    peak: float  #: extreme value in the step's direction, input units
    overshoot_pct: float  #: (peak - final) / (final - initial) * 100, >= 0
    rise_time_s: float | None  #: 10 % -> 90 % of the step, s (None if never reached)
    settling_time_s: float | None  #: last entry into the band, s (None if not settled)
    band: float  #: settling band as a fraction of the step size

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _first_crossing(t: Array, y: Array, level: float) -> float | None:
    """First time (interpolated) at which y (rising, normalised) reaches level."""
    idx = np.flatnonzero(y >= level)
    if idx.shape[0] == 0:
        return None
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    y0, y1 = y[i - 1], y[i]
    return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1]))


def step_response(
    t: ArrayLike,
    y: ArrayLike,
    t_step: float | None = None,
    initial: float | None = None,
    final: float | None = None,
    band: float = 0.02,
) -> StepResult:
    """Overshoot, rise and settling time of a step response ``y(t)``.

    ``t_step`` defaults to ``t[0]``; ``initial`` to the last sample at or before the step;
    ``final`` (e.g. the commanded value) to the mean of the last 10 % of samples. Works
    for steps up or down, and for an error signal that steps to its initial value and
    decays to zero (paper Figs. 9-10: pass the error, ``final=0``).
    """
    tt = _as_1d(t, "t")
    yy = _as_1d(y, "y")
    _check_time(tt, yy.shape[0])
    if not 0.0 < band < 1.0:
        raise ValueError("band must be in (0, 1)")
    ts = float(tt[0]) if t_step is None else float(t_step)
    after = tt >= ts
    if np.count_nonzero(after) < 2:
        raise ValueError("fewer than two samples after the step")
    ta, ya = tt[after] - ts, yy[after]
    if initial is None:
        before = np.flatnonzero(tt <= ts)
        y0 = float(yy[before[-1]]) if before.shape[0] else float(ya[0])
    else:
        y0 = float(initial)
    tail = max(1, ya.shape[0] // 10)
    yf = float(np.mean(ya[-tail:])) if final is None else float(final)
    size = yf - y0
    if size == 0.0:
        raise ValueError("step size is zero (final == initial)")
    z = (ya - y0) / size  # normalised: 0 before, 1 at the final value
    zpeak = float(np.max(z))
    peak = y0 + zpeak * size
    overshoot = max(0.0, (zpeak - 1.0) * 100.0)
    t10 = _first_crossing(ta, z, 0.1)
    t90 = _first_crossing(ta, z, 0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    outside = np.flatnonzero(np.abs(z - 1.0) > band)
    if outside.shape[0] == 0:
        settling: float | None = 0.0
    elif int(outside[-1]) == z.shape[0] - 1:
        settling = None
    else:
        i = int(outside[-1])  # last sample outside; interpolate the entry into the band
        edge = 1.0 + band if z[i] > 1.0 else 1.0 - band
        z0, z1 = z[i], z[i + 1]
        frac = (edge - z0) / (z1 - z0) if z1 != z0 else 1.0
        settling = float(ta[i] + frac * (ta[i + 1] - ta[i]))
    return StepResult(
        initial=y0,
        final=yf,
        peak=float(peak),
        overshoot_pct=float(overshoot),
        rise_time_s=rise,
        settling_time_s=settling,
        band=band,
    )
