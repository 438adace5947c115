"""The lit-disc model and the per-ray bias bookkeeping of services/vision_pi/phase_bias.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.vision_pi.phase_bias import (
    _day_box,
    corrected_points,
    lit_disc,
    phase_from_fill,
    radial_bias,
)


@pytest.mark.parametrize("phase_deg", [0.0, 45.0, 90.0, 130.0, 180.0])
def test_phase_from_fill_inverts_the_lit_area_of_a_sphere(phase_deg: float) -> None:
    a = math.radians(phase_deg)
    assert phase_from_fill((1.0 + math.cos(a)) / 2.0) == pytest.approx(a, abs=1e-9)


def test_phase_from_fill_clips_a_fill_outside_0_1() -> None:
    assert phase_from_fill(1.2) == 0.0
    assert phase_from_fill(-0.1) == pytest.approx(math.pi)


@pytest.mark.parametrize("phase_deg", [45.0, 90.0, 130.0])
def test_lit_disc_has_the_lit_area_of_its_phase_towards_its_lit_direction(
    phase_deg: float,
) -> None:
    r, theta, a = 30.0, 0.7, math.radians(phase_deg)
    img = lit_disc((120, 140), (70.3, 60.6, r), theta, a, 0.0)
    lit = img > 0
    area = float(lit.sum())
    expected = (1.0 + math.cos(a)) / 2.0 * math.pi * r * r
    # the terminator's and the limb's partly lit pixels: ~2 r of perimeter x 1 px
    assert area == pytest.approx(expected, abs=4.0 * r)
    ys, xs = np.nonzero(lit)
    along = (xs.mean() - 70.3) * math.cos(theta) + (ys.mean() - 60.6) * math.sin(theta)
    # the lit area's centroid: 4 r (1 - cos a) / (3 pi) towards the lit limb
    assert along == pytest.approx(4.0 * r * (1.0 - math.cos(a)) / (3.0 * math.pi), abs=0.6)


def test_lit_disc_is_blurred_by_its_psf_and_keeps_its_flux() -> None:
    sharp = lit_disc((80, 80), (40.0, 40.0, 15.0), 0.0, math.pi / 2, 0.0)
    soft = lit_disc((80, 80), (40.0, 40.0, 15.0), 0.0, math.pi / 2, 2.0)
    assert float(soft.sum()) == pytest.approx(float(sharp.sum()), rel=1e-3)
    assert float(soft.max()) < float(sharp.max())
    assert float(soft[40, 40 + 17]) > 0.0 == float(sharp[40, 40 + 17])  # outside the limb


def test_radial_bias_pairs_points_on_the_same_ray() -> None:
    centre, r = (10.0, 20.0), 12.0
    ang = np.radians([-60.0, 0.0, 30.0, 75.0])

    def on(rho: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.stack([centre[0] + rho * np.cos(a), centre[1] + rho * np.sin(a)], axis=1)

    model = on(r + np.array([0.5, -0.2, 1.0]), ang[:3])  # no model point at 75 deg
    measured = on(np.full(4, r + 2.0), ang)
    bias, ok = radial_bias(measured, model, centre, (*centre, r))
    assert ok.tolist() == [True, True, True, False]
    assert bias[:3] == pytest.approx([0.5, -0.2, 1.0])
    moved = corrected_points(measured[ok], bias[ok], centre)
    rho = np.hypot(moved[:, 0] - centre[0], moved[:, 1] - centre[1])
    assert rho == pytest.approx(r + 2.0 - np.array([0.5, -0.2, 1.0]))
    ang_moved = np.arctan2(moved[:, 1] - centre[1], moved[:, 0] - centre[0])
    assert ang_moved == pytest.approx(ang[:3])  # along their rays


def test_radial_bias_of_an_empty_model_marks_no_point() -> None:
    bias, ok = radial_bias(np.ones((3, 2)), np.empty((0, 2)), (0.0, 0.0), (0.0, 0.0, 1.0))
    assert not ok.any() and (bias == 0).all()


def test_day_box_holds_every_pixel_of_the_disc_on_the_day_side() -> None:
    """The box lit_disc_patch looks at holds every pixel within r of the centre on the
    day side of the cut (brute force over a fine grid, random geometries), and is no
    larger than the disc's box."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        cu, cv, r = rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(1, 60)
        t = rng.uniform(-math.pi, math.pi)
        cut = rng.uniform(-1.2 * r, 1.2 * r)
        x0, y0, x1, y1 = _day_box(cu, cv, r, math.cos(t), math.sin(t), cut)
        g = np.linspace(-r, r, 161)
        x, y = np.meshgrid(g, g)
        on = (x * x + y * y <= r * r) & (x * math.cos(t) + y * math.sin(t) > cut)
        if not on.any():
            continue
        u, v = cu + x[on], cv + y[on]
        assert x0 <= u.min() and u.max() < x1 and y0 <= v.min() and v.max() < y1
        assert x0 >= math.floor(cu - r) - 1 and x1 <= math.ceil(cu + r) + 2
        assert y0 >= math.floor(cv - r) - 1 and y1 <= math.ceil(cv + r) + 2
