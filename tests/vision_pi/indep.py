"""The detector on frames of the independent renderer (tests/vision_pi/render_indep.py):
worst centre error, refusals and the bias along the Sun's direction per phase x mode x
switch.

``PYTHONPATH=. .venv/bin/python -m tests.vision_pi.indep [--frames N] [--modes M,..]
[--cases C,..] [--phases P,..] [--tracker] [--no-lit-check]`` (2592x1944: half the frames)
"""

from __future__ import annotations

import argparse
import math
import time
from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.tracker import Tracker

from .render_indep import Switches, Truth, render

MODES = ("640x480", "1296x972", "2592x1944")
PHASES = {"full": 0.0, "gibbous": 45.0, "half": 90.0, "crescent": 130.0}
BOUND = {"full": 0.1, "gibbous": 0.3, "half": 0.3, "crescent": 1.0}
BASE = Switches()
#: the cases: one switch each on the linear Lommel-Seeliger baseline, then stacks
CASES: dict[str, Switches] = {
    "baseline": BASE,
    "gamma": replace(BASE, gamma=True),
    "sharpen": replace(BASE, sharpen=True),
    "gamma+sharpen": replace(BASE, gamma=True, sharpen=True),
    "maria": replace(BASE, maria=True),
    "rays": replace(BASE, rays=True),
    "seeing": replace(BASE, psf="seeing"),
    "defocus": replace(BASE, psf="defocus"),
    "astig": replace(BASE, psf="astig"),
    "hapke": replace(BASE, photometry="hapke"),
    "jpeg": replace(BASE, jpeg=True),
    "colour": replace(BASE, colour=True),
    "raw10": replace(BASE, depth="10"),
    "raw16": replace(BASE, depth="16"),
    "gradient": replace(BASE, gradient=True),
    "planet": replace(BASE, planet=True),
    "cloud": replace(BASE, cloud="thin"),
    "aureole_near": replace(BASE, cloud="near"),
    "aureole_dense": replace(BASE, cloud="dense"),
    "pi_isp": replace(
        BASE, gamma=True, sharpen=True, jpeg=False, colour=True, maria=True, rays=True, psf="seeing"
    ),
}


@dataclass(frozen=True)
class Result:
    """One frame: centre error (px; inf when refused), the error along the Sun's
    image direction (px; + towards the bright limb), radius error (px), reason, method."""

    err: float
    along: float
    dr: float
    reason: str
    method: str


def seed_of(*parts: str | int) -> int:
    """A deterministic seed from the case's names."""
    return sum((k + 1) * ord(c) for k, c in enumerate("/".join(map(str, parts)))) * 7919


def measure(frame: np.ndarray, truth: Truth, config: DetectorConfig | None = None) -> Result:
    """``detect()`` on the whole frame against the truth."""
    det = detect(frame, config) if config is not None else detect(frame)
    if not det.found:
        return Result(math.inf, math.nan, math.nan, str(det.reason), det.method)
    du, dv = det.u - truth.u, det.v - truth.v
    along = du * math.cos(truth.bright_pa) - dv * math.sin(truth.bright_pa)
    return Result(math.hypot(du, dv), along, det.radius - truth.radius, "ok", det.method)


def run_case(
    mode: str, phase: str, case: str, n: int, config: DetectorConfig | None = None
) -> list[Result]:
    """``n`` frames of one case."""
    out = []
    for i in range(n):
        frame, truth = render(mode, PHASES[phase], CASES[case], seed_of(mode, phase, case, i))
        out.append(measure(frame, truth, config))
    return out


def summary(res: list[Result], bound: float) -> str:
    """worst / mean along-Sun bias / refusals as one table cell."""
    found = [r for r in res if r.reason == "ok"]
    worst = max((r.err for r in found), default=math.nan)
    mark = "!!" if worst > 3 * bound else ("! " if worst > bound else "  ")
    along = float(np.mean([r.along for r in found])) if found else math.nan
    dr = float(np.mean([r.dr for r in found])) if found else math.nan
    refused = Counter(r.reason for r in res if r.reason != "ok")
    methods = Counter(r.method for r in found)
    ref = " ".join(f"{k}:{v}" for k, v in refused.items())
    meth = ",".join(sorted(methods))
    return f"{worst:7.3f}{mark} b{along:+6.3f} dr{dr:+6.2f} {len(found)}/{len(res)} {meth} {ref}"


def tracker_run(mode: str, phase: str, case: str, n: int = 10, fixed: bool = True) -> list[float]:
    """A :class:`Tracker` on ``n`` frames of one scene drifting 0.3 px a frame: the same
    surface, sky, exposure and PSF with new noise (``fixed``), or every draw new (the
    exposure, sky, PSF and albedo map change each frame: a harsher, unphysical test)."""
    tr = Tracker()
    errs = []
    base_seed = seed_of("track", mode, phase, case)
    _, t0 = render(mode, PHASES[phase], CASES[case], base_seed)
    for i in range(n):
        c = (t0.u + 0.3 * i, t0.v - 0.2 * i)
        frame, truth = render(
            mode,
            PHASES[phase],
            CASES[case],
            base_seed if fixed else base_seed + 1 + i,
            radius_scale=t0.radius / _nominal(mode),
            centre=c,
            bright_pa=t0.bright_pa,
            noise_seed=base_seed + 1 + i,
        )
        det = tr.process(frame)
        errs.append(math.hypot(det.u - truth.u, det.v - truth.v) if det.found else math.inf)
    return errs


def _srgb_decode(x: np.ndarray) -> np.ndarray:
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


#: 8-bit encoded -> linear 10-bit (uint16) look-up tables: the exact sRGB curve, a 2.2 power
LUTS = {
    "lut": np.rint(_srgb_decode(np.arange(256) / 255.0) * 1023).astype(np.uint16),
    "pow2.2": np.rint((np.arange(256) / 255.0) ** 2.2 * 1023).astype(np.uint16),
}
GAMMA_VARIANTS: dict[str, tuple[Switches, str]] = {
    "linear": (BASE, ""),
    "srgb": (replace(BASE, gamma=True), ""),
    "srgb->lut": (replace(BASE, gamma=True), "lut"),
    "srgb->pow2.2": (replace(BASE, gamma=True), "pow2.2"),
    "srgb+sharp": (replace(BASE, gamma=True, sharpen=True), ""),
    "srgb+sharp->lut": (replace(BASE, gamma=True, sharpen=True), "lut"),
}


def gamma_rows(mode: str, phase: str, n: int) -> list[str]:
    """Worst, mean along-Sun bias +- its standard error and mean radius error (px) of the
    same ``n`` scenes linear, sRGB-encoded, and encoded then linearised by a LUT."""
    out = []
    for name, (sw, lut) in GAMMA_VARIANTS.items():
        res = []
        for i in range(n):
            frame, truth = render(mode, PHASES[phase], sw, seed_of("gamma", mode, phase, i))
            res.append(measure(LUTS[lut][frame] if lut else frame, truth))
        ok = [r for r in res if r.reason == "ok"]
        al = np.array([r.along for r in ok])
        se = float(al.std(ddof=1) / math.sqrt(len(al))) if len(al) > 1 else math.nan
        out.append(
            f"{mode:9} {phase:8} {name:16} worst {max(r.err for r in ok):.3f} "
            f"along {al.mean():+.3f}+-{se:.3f} dr {np.mean([r.dr for r in ok]):+.3f} "
            f"found {len(ok)}/{n}"
        )
    return out


def _nominal(mode: str) -> float:
    from skyhold.camera_model import CameraModel

    return CameraModel.for_mode(mode).moon_radius_px


def main() -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--phases", default=",".join(PHASES))
    ap.add_argument("--tracker", action="store_true", help="Tracker runs instead of detect()")
    ap.add_argument(
        "--tracker-redraw", action="store_true", help="every draw new on each tracker frame"
    )
    ap.add_argument(
        "--no-lit-check",
        action="store_true",
        help="DetectorConfig(lit_direction_check=False): as before session 18",
    )
    ap.add_argument(
        "--gamma", action="store_true", help="linear vs sRGB vs linearised (--frames each)"
    )
    a = ap.parse_args()
    if a.gamma:
        for mode in a.modes.split(","):
            for phase in a.phases.split(","):
                print("\n".join(gamma_rows(mode, phase, a.frames)), flush=True)
        return 0
    config = DetectorConfig(lit_direction_check=False) if a.no_lit_check else None
    for mode in a.modes.split(","):
        n = a.frames if mode != "2592x1944" else max(2, a.frames // 2)
        for case in a.cases.split(","):
            for phase in a.phases.split(","):
                t = time.perf_counter()
                if a.tracker:
                    errs = tracker_run(mode, phase, case, fixed=not a.tracker_redraw)
                    found = [e for e in errs if math.isfinite(e)]
                    cell = (
                        f"worst {max(found, default=math.nan):.3f} found {len(found)}/{len(errs)}"
                    )
                else:
                    cell = summary(run_case(mode, phase, case, n, config), BOUND[phase])
                dt = time.perf_counter() - t
                print(f"{mode:9} {case:14} {phase:8} {cell}  ({dt:.1f}s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
