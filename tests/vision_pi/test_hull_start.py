"""A crescent's first limb circle fitted again from its edge points' convex hull where
it held the cusps alone (DetectorConfig.hull_start; docs/vision.md, session 12, branch
crem): the generalisation check's one refused frame and two frames of the session's
crescent class check (seeds no suite uses)."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest

from skyhold.vision_pi.circle_fit import kasa_circle
from skyhold.vision_pi.detector import Detection, DetectorConfig, detect
from skyhold.vision_pi.hull_start import hull_circle, hull_vertices

from .render import Scene, random_maria, render
from .test_robustness import random_scene

#: generalisation.py's row 640x480 r*1.00 crescent maria+blur2 (its seed under
#: PYTHONHASHSEED=0: hash(("640x480", 1.0, "crescent", ("maria", "blur2"))) % 2**31)
GEN_SEED = 1095393396


def _gen_frame(k: int) -> tuple[Scene, np.ndarray]:
    """Frame ``k`` of that row, drawn as generalisation.errors draws it."""
    rng = np.random.default_rng(GEN_SEED)
    for i in range(k + 1):
        sc = random_scene("640x480", 1.0, 130.0, i, rng)
        sc = replace(sc, maria=random_maria(rng))
        sc = replace(sc, blur=rng.uniform(1.8, 2.5))
        img = render(sc, rng)
    return sc, img


def _class_frame(mode: str, seed: int, k: int) -> tuple[Scene, np.ndarray]:
    """Frame ``k`` of the session's class check (/work/scratch/crem/classcheck.py):
    crescents 100-150 deg, r 15-40 px, maria, 0-3 px blur."""
    rng = np.random.default_rng(seed)
    base_r = Scene.for_mode(mode).radius
    for i in range(k + 1):
        r = rng.uniform(15.0, 40.0)
        ph = rng.uniform(100.0, 150.0)
        sc = random_scene(mode, r / base_r, ph, i, rng)
        sc = replace(sc, maria=random_maria(rng), blur=rng.uniform(0.0, 3.0))
        img = render(sc, rng)
    return sc, img


def _err(sc: Scene, det: Detection) -> float:
    return math.hypot(det.u - sc.u, det.v - sc.v)


def test_dim_cusped_crescent_no_longer_refused() -> None:
    """Minnaert crescent (k 0.79, 2.18 px blur): the enclosing circle's limb circle went
    through the two cusps, 19 px off; the frame was refused ("circle at odds with the
    lit part")."""
    sc, img = _gen_frame(3)
    old = detect(img, DetectorConfig(hull_start=False, glow_core=False))
    assert not old.found and "at odds with the lit part" in old.detail
    det = detect(img)
    assert det.found and _err(sc, det) < 0.5


@pytest.mark.parametrize(
    ("mode", "seed", "k", "old_found"),
    [("1296x972", 912732, 94, True), ("1296x972", 912732, 174, False)],
)
def test_class_check_frames(mode: str, seed: int, k: int, old_found: bool) -> None:
    """The class check's 10 px miss (#94) and a refused frame (#174), within 1 px now."""
    sc, img = _class_frame(mode, seed, k)
    old = detect(img, DetectorConfig(hull_start=False, glow_core=False))
    assert old.found == old_found
    if old.found:
        assert _err(sc, old) > 3.0
    det = detect(img)
    assert det.found and _err(sc, det) < 1.0


def test_hull_circle_of_a_crescent_is_its_limb() -> None:
    """A 130 deg crescent (r 20 px) whose cusps are cut at +-70 deg from the lit
    direction: the hull is its limb arc and the two cut ends (the terminator bends the
    same way, inside), so the hull's circle is the limb's to ~1 px (the cut ends pull
    it), where the enclosing circle is the cusps' chord's (centre 6.8 px to the lit
    side, radius 18.8)."""
    r, c = 20.0, (100.0, 50.0)
    a = np.radians(np.linspace(-70.0, 70.0, 41))
    limb = np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a)], axis=1)
    term = np.stack(
        [c[0] + r * math.cos(math.radians(130.0)) * -np.cos(a), c[1] + r * np.sin(a)], axis=1
    )
    pts = np.concatenate([limb, term])
    assert hull_vertices(pts).shape[0] >= 41
    circle = hull_circle(pts)
    assert circle is not None
    assert math.hypot(circle[0] - c[0], circle[1] - c[1]) < 1.5 and abs(circle[2] - r) < 1.5
    (eu, _), er = cv2.minEnclosingCircle(pts.astype(np.float32))
    assert eu - c[0] > 5.0 and er < r - 1.0


def test_kasa_circle_degenerate() -> None:
    line = np.stack([np.arange(6.0), 2.0 * np.arange(6.0)], axis=1)
    assert kasa_circle(line) is None
    assert kasa_circle(line[:2]) is None
    assert hull_circle(line) is None
