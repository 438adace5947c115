"""Generalisation check of the detector: the robustness classes' hardest mixes on other
seeds and radii than the suites' (docs/vision.md calls it ``gen_check``).

72 rows: every resolution x radius (the camera model's and 1.78x it: an independent
renderer's 143.4 px at 2592x1944) x phase (full, 45 deg gibbous, half, 130 deg
crescent) x mix (maria + 1.8-2.5 px blur, maria + a 3x sky gradient, maria + 0-3 px
blur + gradient), ``N`` frames each (default 4), with the suites' bounds. A row's seed
is Python's hash of its key, so the rows are the documented ones only under
``PYTHONHASHSEED=0``:

    PYTHONHASHSEED=0 PYTHONPATH=. .venv/bin/python -m tests.vision_pi.generalisation [N]

(~3-5 min on one core). A change tuned to the suites' seeds shows here.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.detector import detect

from .render import random_maria, render
from .test_robustness import random_scene

PHASES = {"full": 0.0, "half": 90.0, "crescent": 130.0, "gib45": 45.0}
BOUND = {"full": 0.1, "half": 0.3, "crescent": 1.0, "gib45": 0.3}
MIXES = (("maria", "blur2"), ("maria", "grad"), ("maria", "blur3", "grad"))


def errors(
    mode: str, rscale: float, phase: str, mix: tuple[str, ...], n: int, seed: int
) -> NDArray[np.float64]:
    """Centre errors (px; inf if not found) of ``n`` frames of one row."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        sc = random_scene(mode, rscale, PHASES[phase], i, rng)
        if "maria" in mix:
            sc = replace(sc, maria=random_maria(rng))
        if "blur2" in mix:
            sc = replace(sc, blur=rng.uniform(1.8, 2.5))
        if "blur3" in mix:
            sc = replace(sc, blur=rng.uniform(0.0, 3.0))
        if "grad" in mix:
            sc = replace(sc, sky_dn=20.0, sky_ratio=3.0, sky_angle=rng.uniform(0, 2 * math.pi))
        det = detect(render(sc, rng))
        out.append(math.hypot(det.u - sc.u, det.v - sc.v) if det.found else math.inf)
    return np.asarray(out)


def main(argv: list[str]) -> int:
    """Print the 72 rows (argument: frames per row, default 4)."""
    if os.environ.get("PYTHONHASHSEED") != "0":
        print("generalisation: run with PYTHONHASHSEED=0 (the rows' seeds)", file=sys.stderr)
        return 2
    try:
        n = int(argv[0]) if argv else 4
    except ValueError:
        n = 0
    if n < 1:
        print(f"generalisation: frames per row must be a positive integer, not {argv[0]!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    misses = 0
    for mode in ("640x480", "1296x972", "2592x1944"):
        for rscale in (1.0, 1.78):
            for phase in PHASES:
                for mix in MIXES:
                    t = time.perf_counter()
                    seed = hash((mode, rscale, phase, mix)) % 2**31
                    e = errors(mode, rscale, phase, mix, n, seed)
                    ok = "ok" if e.max() <= BOUND[phase] else "MISS"
                    misses += ok == "MISS"
                    print(f"{mode:>9} r*{rscale:4.2f} {phase:>8} {'+'.join(mix):>18} "
                          f"max {e.max():7.3f} rms {math.sqrt(np.mean(e**2)):7.3f} {ok} "
                          f"({time.perf_counter() - t:.1f}s)", flush=True)  # fmt: skip
    print(f"out of bound: {misses} of 72")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
