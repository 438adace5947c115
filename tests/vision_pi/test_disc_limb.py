"""The full disc's limb-point weights by step height (services/vision_pi/disc_limb.py)."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi.detector import robust_circle
from skyhold.vision_pi.disc_limb import limb_weights


def test_weights_are_the_squared_height_against_the_highlands() -> None:
    h = np.array([100.0] * 12 + [50.0, 25.0, 130.0, 0.0])
    w = limb_weights(h)
    assert w is not None
    # the upper quartile is the highlands' 100: a height above it counts as 100
    assert np.allclose(w[:12], 1.0) and math.isclose(w[14], 1.0)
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
