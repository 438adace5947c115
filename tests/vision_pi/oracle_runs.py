"""What-if runs of the detector on the robustness suite's out-of-bound frames: what
would fix them if the detector knew more than a frame tells it.

Per frame of each NOT_MET case of tests/vision_pi/test_robustness.py (its own scenes
and noise draws), the centre error (px) of ``detect()`` as it is, and with:

* ``law``: the phase-bias model (services/vision_pi/phase_bias.py) shaded by the
  renderer's true law and parameter (Minnaert or lunar-Lambert), no maria;
* ``law+maria``: the same with the scene's true maria in the model;
* ``radius``: the exact radius as ``DetectorConfig.radius_prior_px`` (sigma 0.2 px).

An error that falls with ``law+maria`` is the maria's bias on the limb points, one that
does not is something else (a wrong blur, noise: the CRLB in crlb.py says which).

``python -m tests.vision_pi.oracle_runs [KIND ...]`` (a few minutes on one core).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi import phase_bias
from skyhold.vision_pi.detector import Detection, DetectorConfig, detect

from . import test_robustness as suite
from .render import Scene, render, shading

F64 = NDArray[np.float64]
RUNS = ("law", "law+maria", "radius")


@contextmanager
def model_shading(scene: Scene, with_maria: bool) -> Iterator[None]:
    """The phase-bias model shaded by ``scene``'s law (and maria) while in the block:
    the model's own circle, lit direction and phase, the renderer's brightness."""
    own = phase_bias.shading

    def truth(x: F64, y: F64, lit_direction: float, phase: float, law_l: float) -> F64:
        del law_l
        sc = replace(scene, limb_angle=lit_direction, phase=phase)
        return shading(x, y, sc if with_maria else replace(sc, maria=()))

    phase_bias.shading = truth
    try:
        yield
    finally:
        phase_bias.shading = own


def frame_errors(scene: Scene, image: NDArray[np.uint8]) -> list[float]:
    """Centre error (px; inf if not found) as is, then for each of :data:`RUNS`."""

    def err(run: Callable[[], Detection]) -> float:
        d = run()
        return math.hypot(d.u - scene.u, d.v - scene.v) if d.found else math.inf

    out = [err(lambda: detect(image))]
    for with_maria in (False, True):
        with model_shading(scene, with_maria):
            out.append(err(lambda: detect(image)))
    prior = DetectorConfig(radius_prior_px=scene.radius, radius_prior_sigma_px=0.2)
    out.append(err(lambda: detect(image, prior)))
    return out


def main(argv: list[str]) -> int:
    """Print the table (arguments: kinds to keep; default every NOT_MET case)."""
    known = set(suite.CLASSES)
    bad = [a for a in argv if a not in known]
    if bad:
        print(f"oracle_runs: unknown kind {bad[0]!r} (one of {', '.join(suite.CLASSES)})",
              file=sys.stderr)  # fmt: skip
        return 2
    head = ("as-is", *RUNS)
    print(f"{'kind':>15} {'phase':>8} {'mode':>10} {'#':>2} {'law':>13} "
          + " ".join(f"{h:>9}" for h in head))  # fmt: skip
    for kind, phase, mode in suite.NOT_MET:
        if argv and kind not in argv:
            continue
        rng = np.random.default_rng(suite._seed(mode, kind, phase))
        for i in range(suite.FRAMES[mode]):
            sc = suite.scene(mode, kind, phase, i, rng)
            errs = frame_errors(sc, render(sc, rng))
            print(f"{kind:>15} {phase:>8} {mode:>10} {i:>2} {sc.law:>13} "
                  + " ".join(f"{e:9.3f}" for e in errs), flush=True)  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
