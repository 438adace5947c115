"""Batch speed of the emulator: simulated seconds per wall second at the default rates.

Run: ``.venv/bin/python benchmarks/bench_emulator.py [--seconds 20]``. Target: >= 50x real
time on one core (1 kHz firmware, 4 kHz plant, 15 fps camera, tracking with base motion).
The real-time shell's step-timing jitter is measured by its own benchmark (realtime.py).
"""

from __future__ import annotations

import argparse
import time

from skyhold.plant_emulator.base_motion import sine
from skyhold.plant_emulator.batch import RunConfig, run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated time per run")
    ap.add_argument("--repeat", type=int, default=3)
    ns = ap.parse_args()
    run(RunConfig(duration_s=1.0))  # compile / load the numba cache
    best = 0.0
    for _ in range(ns.repeat):
        t0 = time.perf_counter()
        run(RunConfig(duration_s=ns.seconds, base=sine("y", 1.1, 2.0)))
        best = max(best, ns.seconds / (time.perf_counter() - t0))
    print(f"batch speed: {best:.1f}x real time ({ns.seconds:g} s simulated, best of {ns.repeat})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
