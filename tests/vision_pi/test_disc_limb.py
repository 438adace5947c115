"""The full disc's limb-point weights by step height (services/vision_pi/disc_limb.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from skyhold.vision_pi.circle_fit import robust_circle
from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.disc_limb import (
    conditional_weights,
    highland_height,
    limb_weights,
    shading_fall,
)

from .render import random_maria, render
from .test_robustness import random_scene


def test_weights_are_the_squared_height_ratio_to_the_highlands_either_way() -> None:
    h = np.array([100.0] * 12 + [50.0, 25.0, 130.0, 0.0])
    w = limb_weights(h)
    assert w is not None
    # the upper quartile is the highlands' 100: a height above it is a misfit of the
    # same ratio (130 -> (100 / 130)^2)
    assert np.allclose(w[:12], 1.0) and math.isclose(w[14], (100.0 / 130.0) ** 2)
    assert math.isclose(w[12], 0.25) and math.isclose(w[13], 0.0625) and w[15] == 0.0


def test_no_weights_without_enough_points_or_a_positive_reference() -> None:
    assert limb_weights(np.ones(7)) is None
    assert limb_weights(np.zeros(20)) is None


def test_a_dim_biased_stretch_of_the_limb_moves_the_weighted_circle_less() -> None:
    """A mare at the limb over 70 deg: its points at 0.5 of the highlands' step and
    0.4 px outside the limb (as measured at 2.8 px blur, r = 20 px); the biweight
    keeps them (they are within 4 robust sigmas of 0.15 px noise), the weights take
    them down by 4x."""
    rng = np.random.default_rng(5)
    n, r, cu, cv = 96, 20.0, 50.3, 40.7
    phi = np.arange(n) * (2 * math.pi / n)
    mare = np.abs(((phi - 1.0 + math.pi) % (2 * math.pi)) - math.pi) < math.radians(35)
    dist = r + 0.15 * rng.standard_normal(n) + np.where(mare, 0.4, 0.0)
    pts = np.column_stack([cu + dist * np.cos(phi), cv + dist * np.sin(phi)])
    height = np.where(mare, 90.0, 180.0) + 5.0 * rng.standard_normal(n)
    start = (cu + 0.3, cv - 0.2, r)
    u0, v0, _, sel0 = robust_circle(pts, start)
    u1, v1, _, _ = robust_circle(pts, start, prior=limb_weights(height))
    assert sel0[mare].all()  # the biweight alone does not reject them
    e0, e1 = math.hypot(u0 - cu, v0 - cv), math.hypot(u1 - cu, v1 - cv)
    assert e1 < 0.5 * e0, (e0, e1)


def _ring(n: int = 72) -> tuple[np.ndarray, np.ndarray]:
    phi = np.arange(n) * (2 * math.pi / n)
    return phi, np.column_stack([30.0 + 20.0 * np.cos(phi), 40.0 + 20.0 * np.sin(phi)])


def test_a_terminator_lowers_the_heights_in_its_cos2_shape() -> None:
    """Heights falling to 0.4 of the highlands' where a terminator (dark side at 1 rad)
    lies deepest, as cos i -> 0 there: a clear positive fall, tens of sigmas."""
    rng = np.random.default_rng(3)
    phi, pts = _ring()
    t2 = np.maximum(np.cos(phi - 1.0), 0.0) ** 2
    h = 180.0 * (1.0 - 0.6 * t2) + 6.0 * rng.standard_normal(phi.size)
    fall, sigma = shading_fall(h, pts, 30.0, 40.0, 1.0)
    assert 0.5 < fall < 0.7 and fall > 10 * sigma, (fall, sigma)
    # the opposite direction: the heights rise there, no fall
    fall_b, _ = shading_fall(h, pts, 30.0, 40.0, 1.0 + math.pi)
    assert fall_b < 0.1


def test_maria_on_the_highlands_level_or_elsewhere_give_no_fall() -> None:
    """A mare at 0.5 of the highlands' step 100-150 deg away from the deficit's
    direction, and heights above the highlands (noise) where the deficit is: no
    significant fall towards it."""
    rng = np.random.default_rng(4)
    phi, pts = _ring()
    rel = np.abs(((phi - 1.0 + math.pi) % (2 * math.pi)) - math.pi)
    mare = (rel > math.radians(100)) & (rel < math.radians(150))
    h = np.where(mare, 90.0, 180.0) + 6.0 * rng.standard_normal(phi.size)
    h[rel < math.radians(40)] *= 1.2
    fall, sigma = shading_fall(h, pts, 30.0, 40.0, 1.0)
    assert fall < 3.0 * sigma, (fall, sigma)


def test_shading_fall_needs_eight_points() -> None:
    _, pts = _ring(7)
    assert shading_fall(np.ones(7), pts, 30.0, 40.0, 0.0) == (0.0, math.inf)


def test_highland_height_is_the_upper_quartile_by_nearest_rank() -> None:
    heights = np.arange(1.0, 10.0)  # 9 heights: rank round(0.75 x 8) = 6 -> 7.0
    assert highland_height(heights) == 7.0
    assert highland_height(heights[:7]) is None  # fewer than 8
    assert highland_height(-heights) is None  # no positive reference


def _correlated_limb(
    rng: np.random.Generator, slope: float, n: int = 200
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float]]:
    """A clean limb whose points' radial errors move with their heights' noise, as a
    step + ramp fit's do: height 120 DN x (1 + 0.1 N), residual -``slope`` (q - 1) +
    0.07 N px; returns (points, heights, residuals, true circle)."""
    cu, cv, r = 300.4, 250.6, 80.0
    phi = np.arange(n) * (2 * math.pi / n)
    q = 1.0 + 0.1 * rng.standard_normal(n)
    res = -slope * (q - 1.0) + 0.07 * rng.standard_normal(n)
    pts = np.column_stack([cu + (r + res) * np.cos(phi), cv + (r + res) * np.sin(phi)])
    return pts, 120.0 * q, res, (cu, cv, r)


def test_conditional_weights_follow_the_residuals_slope_on_the_heights() -> None:
    """With residuals -1 px x (q - 1) + 0.07 px noise, a point at q = 0.8 expects
    0.07^2 + 0.2^2 px^2 against 0.07^2 at q = 1: it is weighted ~1 / (1 / 0.64 + 8)
    (the slope and spread measured on the 200 points: within 35 %, 28 % here); with no slope the
    weights are the height weights'."""
    rng = np.random.default_rng(11)
    _, h, res, _ = _correlated_limb(rng, 1.0)
    used = np.ones(h.size, dtype=bool)
    w = conditional_weights(h, res, used)
    base = limb_weights(h)
    assert w is not None and base is not None
    q = h / highland_height(h)
    expect = 1.0 / (1.0 / base + ((q - 1.0) / 0.07) ** 2)
    far = np.abs(q - 1.0) > 0.1  # where the slope, not the noise term, decides
    ratio = np.abs(np.log(w[far] / expect[far]))
    assert np.all(ratio < 0.3), float(ratio.max())
    _, h0, res0, _ = _correlated_limb(rng, 0.0)
    w0, base0 = conditional_weights(h0, res0, used), limb_weights(h0)
    assert w0 is not None and base0 is not None
    assert np.all(w0 <= base0) and np.all(w0 >= 0.8 * base0)


def test_conditional_weights_need_eight_used_points() -> None:
    h = np.full(20, 100.0)
    used = np.zeros(20, dtype=bool)
    used[:7] = True
    assert conditional_weights(h, np.zeros(20), used) is None
    assert conditional_weights(np.ones(7), np.zeros(7), np.ones(7, dtype=bool)) is None


def test_a_low_stretch_whose_edges_moved_with_its_heights_moves_the_circle_less() -> None:
    """Over 90 deg of the limb the heights are 0.75 of the highlands' (a mare at the
    limb) and the points lie out by the clean limb's own slope on q (+0.25 px): the
    stretch's share of the weight falls from ~0.17 (height weights) to ~0.07, and the
    centre's error to ~0.4-0.6 of the height weights' (seeds 4-9)."""
    rng = np.random.default_rng(4)
    pts, h, res, (cu, cv, r) = _correlated_limb(rng, 1.0)
    n = h.size
    phi = np.arange(n) * (2 * math.pi / n)
    low = np.abs(((phi - 2.0 + math.pi) % (2 * math.pi)) - math.pi) < math.radians(45)
    h = np.where(low, 0.75 * h, h)
    res = np.where(low, res + 0.25, res)
    pts = np.column_stack([cu + (r + res) * np.cos(phi), cv + (r + res) * np.sin(phi)])
    start = (cu + 0.2, cv - 0.1, r)
    u0, v0, r0, sel0 = robust_circle(pts, start, prior=limb_weights(h))
    d0 = np.hypot(pts[:, 0] - u0, pts[:, 1] - v0) - r0
    w = conditional_weights(h, d0, sel0)
    assert w is not None
    base = limb_weights(h)
    assert base is not None
    share0, share1 = base[low].sum() / base.sum(), w[low].sum() / w.sum()
    assert share1 < 0.5 * share0, (share0, share1)
    u1, v1, _, _ = robust_circle(pts, (u0, v0, r0), prior=w)
    e0, e1 = math.hypot(u0 - cu, v0 - cv), math.hypot(u1 - cu, v1 - cv)
    assert e0 > 0.05 and e1 < 0.65 * e0, (e0, e1)


def test_the_detectors_full_moons_with_maria_and_blur_are_closer_with_the_weights() -> None:
    """detect() on 16 full Moons at 1296x972 with maria and 1.5-3 px blur (the suites'
    renderer, seeds no suite uses): the conditional weights lower the RMS centre error
    by more than 5 % (measured 7-18 % over five such sets of 8 frames)."""
    rng = np.random.default_rng(100)
    on: list[float] = []
    off: list[float] = []
    plain = DetectorConfig(disc_conditional_weights=False)
    for i in range(16):
        sc = random_scene("1296x972", 1.0, 0.0, i, rng)
        sc = replace(sc, maria=random_maria(rng), blur=rng.uniform(1.5, 3.0))
        img = render(sc, rng)
        a, b = detect(img), detect(img, plain)
        assert a.method == b.method == "disc", (a.method, b.method)
        on.append(math.hypot(a.u - sc.u, a.v - sc.v))
        off.append(math.hypot(b.u - sc.u, b.v - sc.v))
    rms_on, rms_off = (math.sqrt(float(np.mean(np.square(e)))) for e in (on, off))
    assert rms_on < 0.95 * rms_off, (rms_on, rms_off)
