"""Held-out frames of the detector: every case of a robustness suite on seeds the suites
never use (docs/vision.md calls it ``heldout``), to tell a change that generalises from
one fitted to the suites' frames.

Sets: ``robust`` (the classes of test_robustness, 108 cases), ``optics`` (the PSFs of
test_robustness_optics, 27 cases) and ``faint_maria`` (under-exposed x0.15 partial Moons
WITH maria, which the ``under`` class has not: 9 cases). A case's seed is its suite seed
plus ``--offset``; its frames are drawn in order, so frame k of a case is only the same
with the same ``--frames`` >= k + 1 and offset::

    PYTHONPATH=. .venv/bin/python -m tests.vision_pi.heldout robust --frames 6

(~1-3 min a set at 6 frames on one core). One line per case (its worst error, each
frame's, ``ok`` or ``MISS`` against the suite's bound), then the totals; compare two runs
row by row.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from skyhold.vision_pi.detector import detect

from . import test_robustness as robust
from . import test_robustness_optics as optics
from .render import Scene, random_maria, render
from .render_optics import render_optics

SETS = ("robust", "optics", "faint_maria")
#: the suites' seeds plus this: the default held-out frames
DEFAULT_OFFSET = 7919

Frame = Callable[[str, str, str, int, np.random.Generator], tuple[float, float, np.ndarray]]


def _robust_frame(
    mode: str, kind: str, phase: str, i: int, rng: np.random.Generator
) -> tuple[float, float, np.ndarray]:
    sc, img = _robust_scene_frame(mode, kind, phase, i, rng)
    return sc.u, sc.v, img


def _optics_frame(
    mode: str, kind: str, phase: str, i: int, rng: np.random.Generator
) -> tuple[float, float, np.ndarray]:
    sc = optics.scene(mode, kind, phase, i, rng)  # type: ignore[arg-type]
    return sc.u, sc.v, render_optics(sc, rng)


def _faint_maria_frame(
    mode: str, kind: str, phase: str, i: int, rng: np.random.Generator
) -> tuple[float, float, np.ndarray]:
    sc = robust.random_scene(mode, 1.0, robust.PHASES[phase], i, rng)
    sc = replace(sc, exposure=0.15, maria=random_maria(rng))
    return sc.u, sc.v, render(sc, rng)


def cases(name: str) -> tuple[Sequence[str], Sequence[str], dict[str, float], Frame]:
    """A set's kinds, phases, bounds (px by phase) and frame maker."""
    if name == "robust":
        return robust.CLASSES, list(robust.PHASES), robust.BOUND, _robust_frame
    if name == "optics":
        return optics.PSFS, list(optics.PHASES), optics.BOUND, _optics_frame
    if name == "faint_maria":
        return ("faint_maria",), ["gibbous", "half", "crescent"], robust.BOUND, _faint_maria_frame
    raise ValueError(name)


def _seed(name: str, mode: str, kind: str, phase: str) -> int:
    if name == "optics":
        return optics._seed(mode, kind, phase)
    return robust._seed(mode, kind, phase)


def errors(name: str, mode: str, kind: str, phase: str, frames: int, offset: int) -> list[float]:
    """Centre errors (px; inf for a frame not found) of one held-out case."""
    make = cases(name)[3]
    rng = np.random.default_rng(_seed(name, mode, kind, phase) + offset)
    out = []
    for i in range(frames):
        u, v, img = make(mode, kind, phase, i, rng)
        det = detect(img)
        out.append(math.hypot(det.u - u, det.v - v) if det.found else math.inf)
    return out


def robust_frame(
    mode: str, cls: str, phase: str, k: int, offset: int = DEFAULT_OFFSET
) -> tuple[Scene, np.ndarray]:
    """Frame ``k`` of a ``robust`` case's held-out draw and its scene: frames 0..k drawn
    in order, as :func:`errors` draws them (for a test of one traced frame)."""
    rng = np.random.default_rng(_seed("robust", mode, cls, phase) + offset)
    for i in range(k + 1):
        sc, img = _robust_scene_frame(mode, cls, phase, i, rng)
    return sc, img


def _robust_scene_frame(
    mode: str, cls: str, phase: str, i: int, rng: np.random.Generator
) -> tuple[Scene, np.ndarray]:
    sc = robust.scene(mode, cls, phase, i, rng)
    return sc, render(sc, rng)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tests.vision_pi.heldout",
        description="The detector on held-out frames: a suite's cases on other seeds.",
    )
    p.add_argument("set", choices=SETS, help="which cases")
    p.add_argument("--frames", type=int, default=2, help="frames a case (default 2)")
    p.add_argument("--offset", type=int, default=DEFAULT_OFFSET, help="added to the suite's seeds")
    p.add_argument("--modes", default=",".join(robust.MODES), help="comma-separated WxH")
    p.add_argument("--kinds", default="", help="comma-separated classes or PSFs (default all)")
    return p


def main(argv: list[str]) -> int:
    """Print one line per case and the totals; 2 on a usage error."""
    p = _parser()
    try:
        a = p.parse_args(argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)
    kinds, phases, bound, _ = cases(a.set)
    modes = [m for m in a.modes.split(",") if m]
    chosen = [k for k in a.kinds.split(",") if k] or list(kinds)
    bad = [m for m in modes if m not in robust.MODES] + [k for k in chosen if k not in kinds]
    if a.frames < 1 or bad or not modes:
        what = f"unknown {', '.join(bad)}" if bad else "--frames must be a positive integer"
        print(f"heldout: {what if modes else 'no mode given'}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    n_cases = miss_cases = miss_frames = gross = 0
    worst = (0.0, "")
    for mode in modes:
        for kind in chosen:
            for phase in phases:
                e = errors(a.set, mode, kind, phase, a.frames, a.offset)
                b = bound[phase]
                over = sum(x > b for x in e)
                n_cases += 1
                miss_cases += over > 0
                miss_frames += over
                gross += max(e) > 3 * b
                worst = max(worst, (max(e) / b, f"{mode} {kind} {phase}"))
                each = " ".join(f"{x:.3f}" for x in e)
                print(f"{mode:>9} {kind:>14} {phase:>8} max {max(e):7.3f} errs {each} "
                      f"{'MISS' if over else 'ok'}", flush=True)  # fmt: skip
    print(f"out of bound: {miss_cases} of {n_cases} cases, {miss_frames} of "
          f"{n_cases * a.frames} frames; gross (> 3x bound) {gross}; worst / bound "
          f"{worst[0]:.2f} ({worst[1]}); {time.perf_counter() - t0:.0f} s")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
