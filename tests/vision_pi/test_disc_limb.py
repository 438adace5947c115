"""The full disc's limb-point weights by step height (services/vision_pi/disc_limb.py)."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi.circle_fit import robust_circle
from skyhold.vision_pi.disc_limb import highland_height, limb_weights, shading_fall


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
