"""Cost of the real-time shell's base-motion table (``base_table.BaseTable``): per row of
the profile's evaluation and per ``prefetch`` call (10 rows), car and ship profiles, by
the direct evaluation (``phasor=False``: ``profile.rates``) and by the phasor recurrence
(``SineRows``, the default) in the same run, with their ratio.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_base_table.py [--seconds 20]``.
Each figure is the median (and p99) over the prefetch calls that fill ``--seconds`` of the
table at 1 kHz from t = 0 (the 0.5/1 s start ramp included), wall clock of this process,
the two tables' calls in turn; the machine may be shared, so the load average is printed
beside it.
"""

from __future__ import annotations

import argparse
import os
import time

from skyhold.plant_emulator.base_table import BaseTable, base_profile

RATE_HZ = 1000.0


def interleaved_costs(tables: list[BaseTable], calls: int) -> list[list[float]]:
    """Wall time (s) of each of ``calls`` row-evaluating prefetch calls per table, the
    tables' calls taken in turn (so that a busy spell of the machine hits them alike)."""
    out: list[list[float]] = [[] for _ in tables]
    tick = 0
    while min(len(c) for c in out) < calls and all(t._done < t.n for t in tables):
        did = False
        for table, costs in zip(tables, out, strict=True):
            t0 = time.perf_counter()
            if table.prefetch(tick):
                costs.append(time.perf_counter() - t0)
                did = True
        if not did:
            tick += BaseTable.PREFETCH_ROWS
    return out


def stats_us(samples: list[float]) -> tuple[float, float]:
    """(median, p99) in us."""
    s = sorted(samples)
    return s[len(s) // 2] * 1e6, s[min(len(s) - 1, int(0.99 * len(s)))] * 1e6


def measure(name: str, seconds: float) -> float:
    """Print the direct and the phasor figures for the profile ``name``; returns the
    ratio of their medians (direct / phasor)."""
    profile = base_profile(name, 0)
    tables = [
        BaseTable(profile, RATE_HZ, period_s=seconds + 1.0, phasor=phasor)
        for phasor in (False, True)
    ]
    calls = int(seconds * RATE_HZ) // BaseTable.PREFETCH_ROWS
    medians = []
    for how, costs in zip(("direct", "phasor"), interleaved_costs(tables, calls), strict=True):
        med, p99 = stats_us(costs)
        medians.append(med)
        print(
            f"{name:4s} {how}: prefetch of {BaseTable.PREFETCH_ROWS} rows median {med:.1f} us "
            f"(p99 {p99:.1f} us), {med / BaseTable.PREFETCH_ROWS:.2f} us per row, "
            f"{len(costs)} calls"
        )
    ratio = medians[0] / medians[1]
    print(f"{name:4s}: phasor = direct / {ratio:.1f}")
    return ratio


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="table time filled per profile")
    ns = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, {RATE_HZ:g} Hz rows")
    for name in ("car", "ship"):
        measure(name, ns.seconds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
