"""The step + ramp search's blur by direction used only where its narrowest edge is at
least the pixel's own box (DetectorConfig.directional_pixel_floor; docs/vision.md,
session 11, branch disc3): on a held-out full Moon of test_robustness (seed offset
104729, ``python -m tests.vision_pi.heldout robust --offset 104729``) three maria on the
upper limb widened the per-direction best blurs there (1.4-1.8 px for a true 0.39 px
edge), the directional fit read them as a pure smear along v (its narrowest edge at 0
px) and the disc's circle was 0.64 px off."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.smear_psf import PIXEL_VARIANCE

from . import heldout
from . import test_robustness as rob
from . import test_robustness_optics as optics
from .render_optics import render_optics

HELD_OUT = 104729


def test_maria_read_as_a_smear_are_refused_on_a_full_moon() -> None:
    """640x480 blur full, frame 1 (r = 20.2 px, blur 0.26 px, Minnaert 0.77, maria):
    without the floor the directional model (anisotropy ~1) is used, 0.64 px off; with
    it the round blur, within the full disc's 0.1 px bound."""
    sc, img = heldout.robust_frame("640x480", "blur", "full", 1, HELD_OUT)
    off = detect(img, DetectorConfig(directional_pixel_floor=False))
    on = detect(img, DetectorConfig(directional_pixel_floor=True))
    assert off.found and on.found and off.method == on.method == "disc"
    assert off.blur is not None and off.blur.directional is not None
    assert off.blur.directional.min_sigma**2 < PIXEL_VARIANCE
    assert math.hypot(off.u - sc.u, off.v - sc.v) > 0.5
    assert on.blur is not None and on.blur.directional is None
    assert math.hypot(on.u - sc.u, on.v - sc.v) < rob.BOUND["full"]


def test_a_real_smear_keeps_its_directional_blur() -> None:
    """A 4.3 px motion smear on a full Moon (test_robustness_optics, 640x480 frame 1):
    its narrowest edge is wider than the pixel's box, so the floor leaves it as it was."""
    rng = np.random.default_rng(optics._seed("640x480", "motion", "full"))
    for i in range(2):
        sc = optics.scene("640x480", "motion", "full", i, rng)
        img = render_optics(sc, rng)
    off = detect(img, DetectorConfig(directional_pixel_floor=False))
    on = detect(img, DetectorConfig(directional_pixel_floor=True))
    assert on.blur is not None and on.blur.directional is not None
    assert on.blur.directional.min_sigma**2 >= PIXEL_VARIANCE
    assert (off.u, off.v, off.radius) == (on.u, on.v, on.radius)
