"""The circles' compiled kernels (circle_fit_kernel) against their numpy versions."""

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


def _need_numba() -> None:
    if circle_fit._COMPILED is None:
        pytest.skip("numba missing: only the numpy path exists here")


def test_compiled_tukey_circle_is_the_numpy_one() -> None:
    _need_numba()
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
        assert circle_fit._KERNELS is None
        got = circle_fit.robust_circle(pts, start, prior=prior)
    finally:
        circle_fit.use_kernels(True)
    want = circle_fit._robust_circle_numpy(pts, start, prior=prior)
    assert got[:3] == want[:3] and np.array_equal(got[3], want[3])
    assert circle_fit._KERNELS is circle_fit._COMPILED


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


def _limb_case(rng: np.random.Generator) -> tuple[np.ndarray, tuple[float, float, float]]:
    """A lit limb's points (an arc of 1-6 rad) and a terminator's inside the disc."""
    r = float(rng.uniform(8.0, 150.0))
    n = int(rng.integers(3, 300))
    ang = rng.uniform(0.0, rng.uniform(1.0, 6.0), n)
    pts = np.column_stack([30 + r * np.cos(ang), 40 + r * np.sin(ang)])
    pts += rng.normal(0.0, rng.uniform(0.01, 1.0), (n, 2))
    m = int(rng.integers(0, n + 1))
    t = rng.uniform(-1.0, 1.0, m)  # the terminator: an ellipse's half inside the disc
    pts[:m] = np.column_stack([30 + r * 0.4 * np.sqrt(1 - t * t), 40 + r * t])
    start = (30 + rng.normal(0.0, 3.0), 40 + rng.normal(0.0, 3.0), r * rng.uniform(0.9, 1.1))
    return pts, start


def test_compiled_least_squares_and_limb_circles_are_the_numpy_ones() -> None:
    _need_numba()
    rng = np.random.default_rng(5)
    for _ in range(400):
        pts, start = _limb_case(rng)
        want = circle_fit._fit_circle_numpy(pts)
        got = circle_fit.fit_circle(pts)
        assert max(abs(a - b) for a, b in zip(want, got, strict=True)) < 1e-9
        shrink = bool(rng.uniform() < 0.5)
        lw = circle_fit._limb_circle_numpy(pts, start, shrink_only=shrink)
        lg = circle_fit.limb_circle(pts, start, shrink_only=shrink)
        assert max(abs(a - b) for a, b in zip(lw[:3], lg[:3], strict=True)) < 1e-9
        assert np.array_equal(lw[3], lg[3])


def test_singular_fits_fall_back_to_numpy() -> None:
    """Points on a line: the Kasa start's equations are singular; the compiled path
    returns numpy's least-squares answer, not an error."""
    line = np.column_stack([np.linspace(0.0, 10.0, 12), np.zeros(12)])
    for compiled in (True, False):
        circle_fit.use_kernels(compiled)
        try:
            got = circle_fit.fit_circle(line)
        finally:
            circle_fit.use_kernels(True)
        assert got == circle_fit._fit_circle_numpy(line)


def test_lag1_inflation_of_white_and_smooth_residuals() -> None:
    """1 for uncorrelated residuals (rho clipped at 0), sqrt((1 + rho) / (1 - rho)) for
    an AR(1) sequence, at most sqrt(N); 1 for too few or constant values."""
    rng = np.random.default_rng(11)
    white = rng.normal(0, 1, 4000)
    assert circle_fit.lag1_inflation(white) == pytest.approx(1.0, abs=0.05)
    ar = np.zeros(4000)
    for k in range(1, ar.size):
        ar[k] = 0.8 * ar[k - 1] + white[k]
    assert circle_fit.lag1_inflation(ar) == pytest.approx(3.0, rel=0.1)
    smooth = np.sin(np.linspace(0, 1, 16))
    assert circle_fit.lag1_inflation(smooth) <= 4.0
    assert circle_fit.lag1_inflation(np.ones(10)) == 1.0
    assert circle_fit.lag1_inflation(np.arange(3.0)) == 1.0
