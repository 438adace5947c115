"""The phase-bias correction's blur where the step + ramp circle disagreed with the
first moment's (DetectorConfig.disagreed_sr_blur; docs/vision.md, session 12, branch
crem): crescents under 2.4-3.0 px blur whose first-moment width (the window truncates
it) was 0.6-0.7x the step + ramp search's."""

from __future__ import annotations

import math

import pytest

from skyhold.vision_pi.detector import DetectorConfig, detect

from .test_hull_start import _class_frame, _gen_frame


@pytest.mark.parametrize(
    ("where", "before"),
    [("gen 640x480 crescent maria+blur2 #0", 1.2), ("class 1296x972 #65", 1.1)],
)
def test_crescent_correction_at_the_search_blur(where: str, before: float) -> None:
    sc, img = _gen_frame(0) if where.startswith("gen") else _class_frame("1296x972", 912732, 65)
    old = detect(img, DetectorConfig(disagreed_sr_blur=False))
    new = detect(img)
    assert old.found and new.found and new.method == "limb_phase"
    assert math.hypot(old.u - sc.u, old.v - sc.v) > before
    assert math.hypot(new.u - sc.u, new.v - sc.v) < 0.6
