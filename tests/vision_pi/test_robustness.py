"""Robustness classes (issue 14): the detector on frames of tests/vision_pi/render.py,
a renderer independent of its fit model (Minnaert and lunar-Lambert shading, maria,
Gaussian blur 0-3 px, sky gradients, thin cloud, street lights and planets, exposure).

Bound on every frame, in px of the frame: full Moon 0.1, half Moon 0.3, crescent
(130 deg) 1.0 (the issue states them at 2592x1944; here they are also held at 640x480
and 1296x972 in those frames' pixels); a gibbous Moon (45 deg, "maria at every
phase") is held to the half Moon's 0.3. ``combined`` stacks maria, 0-3 px blur and a
3x sky gradient on one frame; ``combined_large`` is the same at 1.78x the radius (an
independent renderer's 143.4 px at 2592x1944 against the 80.7 px of these scenes).
A class x phase x resolution that misses its bound is an ``xfail(strict=True)`` naming
the error measured (``python -m tests.vision_pi.test_robustness`` prints them all), not
a looser bound.

Run alone: ``.venv/bin/python -m pytest tests/vision_pi/test_robustness.py -q``.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace

import numpy as np
import pytest

from skyhold.vision_pi.detector import Detection, Reason, detect

from .render import Cloud, Light, Scene, random_maria, render
from .robustness_cases import case_params, print_table

MODES = ("640x480", "1296x972", "2592x1944")
PHASES = {"full": 0.0, "gibbous": 45.0, "half": 90.0, "crescent": 130.0}
BOUND = {"full": 0.1, "gibbous": 0.3, "half": 0.3, "crescent": 1.0}
FRAMES = {"640x480": 6, "1296x972": 4, "2592x1944": 3}
CLASSES = (
    "maria",
    "blur",
    "gradient",
    "cloud",
    "light",
    "over",
    "under",
    "combined",
    "combined_large",
)
#: the radius of a class's scenes over :meth:`Scene.for_mode`'s
RADIUS_SCALE = {"combined_large": 1.78}

#: (class, phase, mode) -> the worst error measured (px) where the bound is not met:
#: ``python -m tests.vision_pi.test_robustness``, 2026-12-16 (session 7; the under-exposed
#: half Moon at 640x480 re-measured 2026-12-17, session 9; the blur chosen by the median
#: ray, ``blur_median``, re-measured 2026-12-17, session 9; the limb rays one per 2 contour
#: px, ``edge_ray_spacing_px``, re-measured 2026-12-17, session 17: combined_large full 640
#: 0.107 -> 0.072 and half 2592 0.311 -> 0.279 now in bound; the full discs' conditional
#: weights, ``disc_conditional_weights``, re-measured 2026-12-18, session 20: combined full
#: 2592 0.102 -> 0.077 now in bound, under full 640 0.098 -> 0.108 out of it, a case the
#: CRLB calls noise-limited (docs/vision.md)), these seeds and frames per case.
NOT_MET: dict[tuple[str, str, str], float] = {
    ("blur", "full", "640x480"): 0.193,
    ("blur", "gibbous", "1296x972"): 0.382,
    ("blur", "half", "640x480"): 0.754,
    ("gradient", "half", "640x480"): 0.318,
    ("under", "full", "640x480"): 0.108,
    ("under", "half", "640x480"): 0.504,
    ("combined", "full", "640x480"): 0.214,
    ("combined", "gibbous", "640x480"): 0.372,
    ("combined", "gibbous", "1296x972"): 0.708,
    ("combined", "half", "640x480"): 0.605,
    ("combined", "half", "1296x972"): 0.361,
    ("combined_large", "gibbous", "640x480"): 0.428,
    ("combined_large", "half", "640x480"): 0.387,
}


def random_scene(
    mode: str, radius_scale: float, phase_deg: float, i: int, rng: np.random.Generator
) -> Scene:
    """Frame ``i``'s base scene at ``mode`` (the camera model's radius x ``radius_scale``,
    phase ``phase_deg``): random position 3.2 radii clear of the border, bright-limb
    angle, shading law (Minnaert k 0.6-0.8 on odd frames, lunar-Lambert L 0.5-1.0 on
    even ones) and 0.7-1.5 px blur."""
    base = Scene.for_mode(mode)
    r = base.radius * radius_scale
    u = rng.uniform(3.2 * r, base.width - 3.2 * r)
    v = rng.uniform(3.2 * r, base.height - 3.2 * r)
    law = "minnaert" if i % 2 else "lunar_lambert"
    k = rng.uniform(0.6, 0.8) if law == "minnaert" else rng.uniform(0.5, 1.0)
    return replace(
        base,
        radius=r,
        u=u,
        v=v,
        phase=math.radians(phase_deg),
        limb_angle=rng.uniform(0, 2 * math.pi),
        law=law,  # type: ignore[arg-type]
        law_k=k,
        blur=rng.uniform(0.7, 1.5),
    )


def scene(mode: str, cls: str, phase: str, i: int, rng: np.random.Generator) -> Scene:
    """Frame ``i`` of a class: random position, bright-limb angle, shading law (the two
    laws alternate) and 0.7-1.5 px blur, then the class's own difficulty (and radius)."""
    sc = random_scene(mode, RADIUS_SCALE.get(cls, 1.0), PHASES[phase], i, rng)
    r, u, v = sc.radius, sc.u, sc.v
    if cls == "maria":  # 4 maria at 0.45-0.6 of the highlands, some at the limb
        return replace(sc, maria=random_maria(rng))
    if cls == "blur":  # 0-3 px, with maria
        return replace(sc, blur=rng.uniform(0.0, 3.0), maria=random_maria(rng))
    if cls in ("combined", "combined_large"):  # maria, 0-3 px blur and a sky gradient
        return replace(
            sc,
            maria=random_maria(rng),
            blur=rng.uniform(0.0, 3.0),
            sky_dn=20.0,
            sky_ratio=3.0,
            sky_angle=rng.uniform(0, 2 * math.pi),
        )
    if cls == "gradient":  # light pollution: sky 20 -> 60 DN across the frame, Moon 200
        return replace(sc, sky_dn=20.0, sky_ratio=3.0, sky_angle=rng.uniform(0, 2 * math.pi))
    if cls == "cloud":  # a band dimming the disc by 30-60 %, with a glow on the sky
        c = Cloud(
            u + rng.uniform(-0.5, 0.5) * r,
            v + rng.uniform(-0.5, 0.5) * r,
            rng.uniform(0, math.pi),
            0.4 * r,
            rng.uniform(0.3, 0.6),
            glow=5.0,
        )
        return replace(sc, cloud=c)
    if cls == "light":  # a street light (core + halo) and a planet, both saturating
        a = rng.uniform(0, 2 * math.pi)
        b = a + rng.uniform(1.0, 5.0)
        d = rng.uniform(2.5, 3.0) * r
        street = Light(u + d * math.cos(a), v + d * math.sin(a), 3.0, 400.0, 4.0, 100.0)
        planet = Light(u + d * math.cos(b), v + d * math.sin(b), max(1.5, 0.05 * r), 400.0)
        return replace(sc, lights=(street, planet))
    if cls == "over":  # x1.3: the bright highlands clip at 255
        return replace(sc, exposure=1.3)
    if cls == "under":  # x0.15: the Moon ~27 DN over a 1.5 DN sky, snr ~ 12
        return replace(sc, exposure=0.15)
    raise ValueError(cls)


def errors(mode: str, cls: str, phase: str, n: int | None = None) -> list[float]:
    """Centre errors (px) of the class's frames; inf for a frame not found."""
    rng = np.random.default_rng(_seed(mode, cls, phase))
    out = []
    for i in range(n or FRAMES[mode]):
        sc = scene(mode, cls, phase, i, rng)
        det = detect(render(sc, rng))
        out.append(math.hypot(det.u - sc.u, det.v - sc.v) if det.found else math.inf)
    return out


def _seed(*parts: str) -> int:
    return sum((k + 1) * ord(c) for k, c in enumerate("/".join(parts)))


CASES = case_params(CLASSES, list(PHASES), MODES, BOUND, NOT_MET)


@pytest.mark.parametrize("mode,cls,phase", CASES)
def test_class_within_bound_on_every_frame(mode: str, cls: str, phase: str) -> None:
    errs = errors(mode, cls, phase)
    assert max(errs) <= BOUND[phase], errs


def _detect(sc: Scene, seed: int) -> Detection:
    return detect(render(sc, np.random.default_rng(seed)))


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("phase", list(PHASES))
def test_moon_partly_outside_the_frame_is_refused(mode: str, phase: str) -> None:
    """Refused as ``touching_edge`` (not fitted): with the limb cut, neither the disc
    nor the lit direction is known well enough for the bound."""
    base = Scene.for_mode(mode, phase=math.radians(PHASES[phase]), limb_angle=0.3)
    r = base.radius
    for k, (u, v) in enumerate(((base.width - 0.3 * r, base.v), (base.u, base.height - 0.5 * r))):
        det = _detect(replace(base, u=u, v=v, sky_dn=20.0, sky_ratio=3.0), k)
        assert det.reason is Reason.TOUCHING_EDGE and not det.found, det


@pytest.mark.parametrize("mode", MODES)
def test_heavy_exposure_errors_are_refused_with_their_reason(mode: str) -> None:
    base = Scene.for_mode(mode)
    burnt = _detect(replace(base, exposure=4.0), 1)  # the disc clips at 255
    assert burnt.reason is Reason.SATURATED and not burnt.found, burnt
    dark = _detect(replace(base, exposure=0.01, read_noise_dn=1.0), 2)  # ~2 DN Moon
    assert dark.reason in (Reason.TOO_FAINT, Reason.NO_CANDIDATE) and not dark.found, dark


def main() -> int:
    """Print the worst and RMS error per class, phase and resolution (argument: frames
    per case; default the tests' own)."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else None
    print_table("class", CLASSES, list(PHASES), MODES, BOUND, lambda m, c, p: errors(m, c, p, n))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
