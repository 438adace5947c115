"""Cost of the real-time shell's base-motion table (``base_table.BaseTable``): per row of
the profile's evaluation and per ``prefetch`` call (10 rows), car and ship profiles, by
the direct evaluation (``phasor=False``: ``profile.rates``) and by the phasor recurrence
(``SineRows``, the default) in the same run, with their ratio.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_base_table.py [--seconds 20]``.
Each figure is the median (and p99) over the prefetch calls that fill ``--seconds`` of the
table at 1 kHz from t = 0 (the 0.5/1 s start ramp included), wall clock of this process;
the machine may be shared, so the load average is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

from skyhold.plant_emulator.base_table import BaseTable, base_profile

RATE_HZ = 1000.0


def prefetch_costs(table: BaseTable, calls: int) -> list[float]:
    """Wall time (s) of each of ``calls`` prefetch calls that evaluate rows."""
    out: list[float] = []
    tick = 0
    while len(out) < calls and table._done < table.n:
        t0 = time.perf_counter()
        did = table.prefetch(tick)
        dt = time.perf_counter() - t0
        if did:
            out.append(dt)
        else:
            tick += BaseTable.PREFETCH_ROWS
    return out


def stats_us(samples: list[float]) -> tuple[float, float]:
    """(median, p99) in us."""
    s = sorted(samples)
    return s[len(s) // 2] * 1e6, s[min(len(s) - 1, int(0.99 * len(s)))] * 1e6


def measure(name: str, seconds: float, **table_kw: Any) -> float:
    """Print one line for the profile ``name``; returns the median per call (us)."""
    profile = base_profile(name, 0)
    table = BaseTable(profile, RATE_HZ, period_s=seconds + 1.0, **table_kw)
    calls = int(seconds * RATE_HZ) // BaseTable.PREFETCH_ROWS
    med, p99 = stats_us(prefetch_costs(table, calls))
    how = ", ".join(f"{k}={v}" for k, v in table_kw.items()) or "default"
    print(
        f"{name:4s} ({how}): prefetch of {BaseTable.PREFETCH_ROWS} rows median {med:.1f} us "
        f"(p99 {p99:.1f} us), {med / BaseTable.PREFETCH_ROWS:.2f} us per row, {calls} calls"
    )
    return med


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="table time filled per profile")
    ns = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, {RATE_HZ:g} Hz rows")
    for name in ("car", "ship"):
        direct = measure(name, ns.seconds, phasor=False)
        phasor = measure(name, ns.seconds, phasor=True)
        print(f"{name:4s}: phasor / direct = 1 / {direct / phasor:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
