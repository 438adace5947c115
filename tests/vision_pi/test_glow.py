"""A glow round the Moon (skyhold.vision_pi.glow, ``DetectorConfig.glow_core``), on frames
of the independent renderer (render_indep): a full Moon under a dew aureole is cut above
its glow and found within the issue's 0.1 px (without the cut its radius is tens of px
too large); a partial Moon whose circle lies out in the glow is fitted again above it;
plain Moons of every phase are left as they are (session 19, issue 14)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from skyhold.vision_pi.candidates import outline
from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.frame import to_gray
from skyhold.vision_pi.glow import measure_glow
from skyhold.vision_pi.sky_model import fit_sky

from .heldout import robust_frame
from .indep import CASES, PHASES, seed_of
from .render_indep import render
from .test_hull_start import _gen_frame

OFF = DetectorConfig(glow_core=False)


def _glow_rays(frame: np.ndarray, cfg: DetectorConfig = OFF) -> tuple[int, int]:
    """(glow rays, rays) of the frame's candidate above 3 noise sigmas, without the cut."""
    gray = to_gray(frame)
    sky = fit_sky(gray, cfg.sky_tile_samples, cfg.sky_quadratic_min_tiles, None)
    signal = gray.astype(np.float32) - sky.surface()
    mask = (signal > 3.0 * max(sky.noise, cfg.noise_floor_dn)).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x0, y0, w, h = (int(stats[k, i]) for i in range(4))
    inside = labels[y0 : y0 + h, x0 : x0 + w] == k
    glow = measure_glow(signal, *outline(inside, (x0, y0)), max(8.0, 0.04 * max(w, h)))
    assert glow is not None
    return glow.rays, glow.of


@pytest.mark.parametrize("mode,case,i", [
    ("2592x1944", "aureole_dense", 0),
    ("2592x1944", "aureole_dense", 1),
    ("1296x972", "aureole_dense", 2),
    ("2592x1944", "aureole_near", 1),
])  # fmt: skip
def test_a_full_moon_in_a_glow_is_cut_above_it(mode: str, case: str, i: int) -> None:
    frame, t = render(mode, PHASES["full"], CASES[case], seed_of(mode, "full", case, i))
    rays, of = _glow_rays(frame)
    assert rays >= 0.9 * of
    on, off = detect(frame), detect(frame, OFF)
    assert on.found and off.found
    assert math.hypot(on.u - t.u, on.v - t.v) <= 0.1
    assert abs(on.radius - t.radius) < 1.0
    # without the cut the circle lies out in the glow
    assert off.radius - t.radius > 10.0


@pytest.mark.parametrize("phase", list(PHASES))
@pytest.mark.parametrize("case", ["baseline", "maria", "sharpen", "seeing"])
def test_plain_moons_are_not_taken_for_a_glow(case: str, phase: str) -> None:
    """No frame of these cases reaches the glow check's 0.9 of its rays, and the
    detection is bitwise the one without the check."""
    for i in range(2):
        frame, _ = render("1296x972", PHASES[phase], CASES[case], seed_of("glow", case, phase, i))
        rays, of = _glow_rays(frame)
        assert rays < 0.9 * of
        on, off = detect(frame), detect(frame, OFF)
        assert (on.u, on.v, on.radius) == (off.u, off.v, off.radius)


@pytest.mark.parametrize("mode,phase,i", [
    ("1296x972", "gibbous", 1),  # the circle out in the glow on the lit side
    ("1296x972", "gibbous", 3),  # ... on the other: the glow flipped the lit direction
    ("1296x972", "half", 0),
    ("2592x1944", "gibbous", 1),
])  # fmt: skip
def test_a_partial_moon_in_a_glow_is_fitted_again_above_it(mode: str, phase: str, i: int) -> None:
    """A dense aureole beyond the bright limb: without the check 11-27 px off; with it,
    fitted again on the candidate above the glow, within the half Moon's 0.3 px."""
    case = "aureole_dense"
    frame, t = render(mode, PHASES[phase], CASES[case], seed_of(mode, phase, case, i))
    on, off = detect(frame), detect(frame, OFF)
    assert on.found and off.found
    assert math.hypot(on.u - t.u, on.v - t.v) <= 0.3
    assert math.hypot(off.u - t.u, off.v - t.v) > 5.0


def test_a_gibbous_moon_under_thin_cloud_is_not_refused() -> None:
    """The held-out frame whose terminator, seen from the dark limb, is a sharp step deep
    inside the circle (the other-side check without its brightness condition refused
    it): found, bitwise as without the check."""
    sc, frame = robust_frame("1296x972", "cloud", "gibbous", 3)
    on, off = detect(frame), detect(frame, OFF)
    assert on.found
    assert (on.u, on.v, on.radius) == (off.u, off.v, off.radius)
    assert math.hypot(on.u - sc.u, on.v - sc.v) <= 0.3


def test_a_circle_off_the_limb_without_a_glow_is_refused() -> None:
    """A crescent's first circle through its two cusps alone (hull_start off: 12-19 px
    off the limb; docs/vision.md, session 12) has the limb's step well inside it on the
    lit side but no glow for the candidate to have grown into: refused, not fitted again."""
    _, img = _gen_frame(3)
    det = detect(img, DetectorConfig(hull_start=False))
    assert not det.found
    assert det.detail.startswith("limb off its circle")
    assert detect(img).found  # the default config's hull start finds it
