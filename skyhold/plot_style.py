"""The figures' one style: units, sizes, mode bands, data gaps, spectra (matplotlib, Agg).

Used by the supervisor's run plots (:mod:`skyhold.supervisor.plots`) and the emulator's
batch figures (:mod:`skyhold.plant_emulator.sim_plots`), so that no service imports
another for its look. Every figure shows rates in deg/s and angles in mrad
(:data:`RATE_UNIT`, :data:`ANGLE_UNIT`); data arrive in SI units (rad, rad/s, s) and are
scaled here. Only the laptop needs matplotlib (the ``laptop`` extra): import this module
lazily from a command line.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, get_args

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import ArrayLike, NDArray

from skyhold.schemas.messages import ModeName

Array = NDArray[np.float64]

RAD_TO_DEG = 180.0 / math.pi  #: rad -> deg (and rad/s -> deg/s)
RAD_TO_MRAD = 1e3  #: rad -> mrad
RATE_UNIT = "deg/s"  #: the unit of every rate axis
ANGLE_UNIT = "mrad"  #: the unit of every pointing angle and error axis

FIGSIZE = (9.0, 4.5)  #: inches, one panel
TALL = (9.0, 6.5)  #: inches, two stacked panels
DPI = 110
LINE_WIDTH = 0.8
GRID_ALPHA = 0.3
#: a time step longer than this many times the median step is a gap in the data
GAP_FACTOR = 5.0

#: firmware modes in the order of their codes (serial protocol ``Mode``, analysis codes)
MODE_NAMES: tuple[str, ...] = get_args(ModeName)
#: band colour of each mode (light, so the curves stay readable over them)
MODE_COLOURS = {
    "idle": "0.55",
    "manual": "tab:purple",
    "stabilise": "tab:blue",
    "track": "tab:green",
    "safe": "tab:red",
}
MODE_ALPHA = 0.15
#: the spectra end here (Hz): above the rate loops' ~38 Hz design bandwidth nothing is
#: controlled, and the Nyquist frequency of the telemetry caps it further
SPECTRUM_MAX_HZ = 50.0


def subplots(nrows: int = 1, ncols: int = 1, **kw: Any) -> tuple[Any, Any]:
    """``plt.subplots`` on the Agg backend, with a layout engine that fits the labels."""
    kw.setdefault("layout", "constrained")
    return plt.subplots(nrows, ncols, **kw)


def save_figure(fig: Any, path: Path) -> str:
    """Write ``fig`` as PNG (the bounding box grown to hold every label) and close it."""
    fig.savefig(path, dpi=DPI, bbox_inches="tight", pad_inches=0.1)
    plt.close(fig)
    return str(path)


def rate_label(what: str) -> str:
    """An axis label for a rate, e.g. ``"platform rate (deg/s)"``."""
    return f"{what} ({RATE_UNIT})"


def angle_label(what: str) -> str:
    """An axis label for an angle or error, e.g. ``"tracking error (mrad)"``."""
    return f"{what} ({ANGLE_UNIT})"


def gap_breaks(t: Array, factor: float = GAP_FACTOR) -> NDArray[np.bool_]:
    """``True`` at index i when the step t[i] - t[i-1] is a gap (longer than ``factor``
    times the median step); index 0 is never a gap."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(t.shape[0], dtype=bool)
    if t.shape[0] < 3:
        return out
    dt = np.diff(t)
    med = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    if med > 0.0:
        out[1:] = dt > factor * med
    return out


def with_gaps(t: ArrayLike, *ys: ArrayLike, factor: float = GAP_FACTOR) -> tuple[Array, ...]:
    """``(t, *ys)`` with a NaN row put before every gap in ``t``, so a line plot breaks
    there instead of drawing a straight line across the missing data."""
    ta = np.asarray(t, dtype=np.float64)
    cols = [np.asarray(y, dtype=np.float64) for y in ys]
    idx = np.flatnonzero(gap_breaks(ta, factor))
    if idx.shape[0] == 0:
        return (ta, *cols)
    t_nan = (ta[idx - 1] + ta[idx]) / 2.0
    t_out = np.insert(ta, idx, t_nan)
    return (t_out, *(np.insert(c, idx, np.nan) for c in cols))


def mask(x: ArrayLike, keep: ArrayLike) -> Array:
    """``x`` with NaN where ``keep`` is false (a gap in the plot, no sample invented)."""
    return np.where(np.asarray(keep, dtype=bool), np.asarray(x, dtype=np.float64), np.nan)


def mode_spans(t: Array, codes: Array) -> list[tuple[float, float, str]]:
    """Contiguous runs of one mode as ``(start s, end s, mode name)``; a run ends where
    the next begins (or at the last sample). Codes index :data:`MODE_NAMES`."""
    t = np.asarray(t, dtype=np.float64)
    c = np.asarray(codes)
    if t.shape[0] == 0:
        return []
    cuts = np.flatnonzero(np.diff(c) != 0) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [t.shape[0] - 1]])
    spans = []
    for s, e in zip(starts, ends, strict=True):
        code = int(c[s])
        name = MODE_NAMES[code] if 0 <= code < len(MODE_NAMES) else f"mode {code}"
        spans.append((float(t[s]), float(t[e]), name))
    return spans


def flag_spans(t: Array, flag: ArrayLike) -> list[tuple[float, float]]:
    """``(start s, end s)`` of each run of ``True`` in ``flag`` (ends as in
    :func:`mode_spans`)."""
    t = np.asarray(t, dtype=np.float64)
    f = np.asarray(flag, dtype=bool)
    if t.shape[0] == 0:
        return []
    cuts = np.flatnonzero(np.diff(f.astype(np.int8)) != 0) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [t.shape[0] - 1]])
    return [(float(t[s]), float(t[e])) for s, e in zip(starts, ends, strict=True) if f[s]]


def shade_modes(ax: Any, t: Array, codes: Array, legend: bool = True) -> list[Any]:
    """Shade each mode's time span on ``ax`` in its colour (labelled once per mode for
    the legend when ``legend``); returns the patches."""
    patches = []
    seen: set[str] = set()
    for start, end, name in mode_spans(t, codes):
        label = f"mode: {name}" if legend and name not in seen else None
        seen.add(name)
        colour = MODE_COLOURS.get(name, "0.5")
        patches.append(ax.axvspan(start, end, color=colour, alpha=MODE_ALPHA, lw=0, label=label))
    return patches


def segments(t: Array, x: Array, factor: float = GAP_FACTOR) -> list[tuple[Array, Array]]:
    """``(t, x)`` cut into pieces with finite samples and no time gap in each."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if t.shape[0] == 0:
        return []
    cuts = np.flatnonzero(gap_breaks(t, factor))
    return [
        (tp, xp)
        for tp, xp in zip(np.split(t, cuts), np.split(x, cuts), strict=True)
        if tp.shape[0] > 1
    ]


def welch_asd(
    t: Array, x: Array, segment_s: float, max_hz: float = SPECTRUM_MAX_HZ
) -> tuple[Array, Array]:
    """Amplitude spectral density of ``x`` (unit/sqrt(Hz)) by Welch's method: Hann
    windows of ``segment_s`` seconds, half overlapping, mean removed per window, the
    periodograms averaged. Each gap-free stretch is resampled to its median step and
    windowed on its own, so no window straddles a gap. Frequencies above ``max_hz`` or
    the Nyquist frequency are dropped; empty arrays if no stretch is long enough."""
    pieces = segments(t, x)
    if not pieces:
        return np.zeros(0), np.zeros(0)
    dt = float(np.median(np.concatenate([np.diff(tp) for tp, _ in pieces])))
    fs = 1.0 / dt
    n = max(8, round(segment_s * fs))
    window = np.hanning(n)
    scale = 1.0 / (fs * float(np.sum(window**2)))
    psds = []
    for tp, xp in pieces:
        m = int((tp[-1] - tp[0]) / dt) + 1
        if m < n:
            continue
        tu = tp[0] + dt * np.arange(m)
        xu = np.interp(tu, tp, xp)
        for start in range(0, m - n + 1, n // 2):
            seg = xu[start : start + n]
            spec = np.fft.rfft((seg - np.mean(seg)) * window)
            psd = np.abs(spec) ** 2 * scale
            psd[1:-1] *= 2.0  # one-sided
            psds.append(psd)
    if not psds:
        return np.zeros(0), np.zeros(0)
    f: Array = np.fft.rfftfreq(n, dt).astype(np.float64)
    asd: Array = np.sqrt(np.mean(psds, axis=0)).astype(np.float64)
    keep = (f > 0.0) & (f <= min(max_hz, fs / 2.0))
    return f[keep], asd[keep]


def mark_frequency(ax: Any, freq_hz: float, label: str, colour: str = "tab:red") -> Any:
    """A dashed vertical line at ``freq_hz`` with ``label`` in the legend."""
    return ax.axvline(freq_hz, color=colour, lw=1.0, ls="--", label=label)


def legend(ax: Any, loc: str = "best", ncols: int = 1) -> Any:
    """The project's legend: small type, framed, never over the plotted labels."""
    return ax.legend(loc=loc, fontsize="small", ncols=ncols, framealpha=0.85)


def axis_labels(fig: Any) -> list[str]:
    """Every x and y label of ``fig``'s axes (for tests and checks)."""
    labels: list[str] = []
    for ax in fig.axes:
        labels += [ax.get_xlabel(), ax.get_ylabel()]
    return [x for x in labels if x]


def finite_runs(y: ArrayLike) -> int:
    """How many NaN-separated runs of finite values ``y`` has (1 = no gap)."""
    ok = np.isfinite(np.asarray(y, dtype=np.float64))
    return int(np.sum(ok[1:] & ~ok[:-1]) + (1 if ok.shape[0] and ok[0] else 0))
