"""The Tukey circle's compiled kernel (circle_fit_kernel) against its numpy version."""

from __future__ import annotations

import numpy as np
import pytest

from skyhold.vision_pi import circle_fit


def _case(
    rng: np.random.Generator,
) -> tuple[
    np.ndarray, tuple[float, float, float], int, np.ndarray | None, tuple[float, float] | None
]:
    """Limb points on an arc of 3-7 rad (some far off it), a start near the circle,
    and maybe per-point weights (some zero) and a radius prior."""
    n = int(rng.integers(0, 300))
    r = float(rng.uniform(10.0, 150.0))
    ang = rng.uniform(-1.5, 1.5 + rng.uniform(0.0, 4.0), n)
    pts = np.column_stack([50 + r * np.cos(ang), 60 + r * np.sin(ang)])
    pts += rng.normal(0.0, rng.uniform(0.01, 2.0), (n, 2))
    if n and rng.uniform() < 0.3:  # a terminator or mare rim: a fifth pulled off
        pts[: n // 5] += rng.normal(0.0, 5.0, (n // 5, 2))
    prior = None
    if rng.uniform() < 0.5:
        prior = rng.uniform(0.0, 1.0, n)
        if rng.uniform() < 0.3:
            prior[rng.uniform(size=n) < 0.5] = 0.0
    radius_prior = None
    if rng.uniform() < 0.3:
        radius_prior = (r + float(rng.normal(0.0, 1.0)), float(rng.uniform(0.05, 2.0)))
    start = (50 + rng.normal(0.0, 2.0), 60 + rng.normal(0.0, 2.0), r + rng.normal(0.0, 2.0))
    return pts, start, int(rng.integers(1, 10)), prior, radius_prior


def test_compiled_tukey_circle_is_the_numpy_one() -> None:
    if circle_fit._COMPILED_ROBUST is None:
        pytest.skip("numba missing: only the numpy path exists here")
    rng = np.random.default_rng(11)
    for _ in range(400):
        pts, start, iterations, prior, radius_prior = _case(rng)
        want = circle_fit._robust_circle_numpy(pts, start, 4.0, iterations, prior, radius_prior)
        got = circle_fit.robust_circle(pts, start, 4.0, iterations, prior, radius_prior)
        assert max(abs(a - b) for a, b in zip(want[:3], got[:3], strict=True)) < 1e-9
        assert np.array_equal(want[3], got[3])


def test_numpy_path_is_used_when_the_kernels_are_off() -> None:
    rng = np.random.default_rng(3)
    pts, start, _, prior, _ = _case(rng)
    try:
        circle_fit.use_kernels(False)
        assert circle_fit._ROBUST is None
        got = circle_fit.robust_circle(pts, start, prior=prior)
    finally:
        circle_fit.use_kernels(True)
    want = circle_fit._robust_circle_numpy(pts, start, prior=prior)
    assert got[:3] == want[:3] and np.array_equal(got[3], want[3])
    assert circle_fit._ROBUST is circle_fit._COMPILED_ROBUST


def test_few_or_degenerate_points_return_the_start() -> None:
    """Fewer than 8 points, or all on one spot (a singular step): the start back and
    every point kept, by either path."""
    start = (1.0, 2.0, 3.0)
    try:
        for pts in (np.empty((0, 2)), np.ones((5, 2)), np.zeros((20, 2))):
            for compiled in (True, False):
                circle_fit.use_kernels(compiled)
                cu, cv, r, sel = circle_fit.robust_circle(pts, start)
                assert (cu, cv, r) == start
                assert sel.shape == (pts.shape[0],) and bool(sel.all())
    finally:
        circle_fit.use_kernels(True)


def test_warm_up_runs() -> None:
    circle_fit.warm_up()
