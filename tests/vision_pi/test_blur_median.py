"""The blur most rays fit best (services/vision_pi/blur_median.py)."""

from __future__ import annotations

import math

import numpy as np

from skyhold.vision_pi.blur_median import MIN_RAYS, median_blur, median_relative_costs
from skyhold.vision_pi.detector import DetectorConfig, detect

from . import test_robustness as rob
from .render import render


def _curves(n_good: int, n_bad: int) -> tuple[np.ndarray, np.ndarray]:
    """Residuals (N, 7): ``n_good`` rays with their least at blur 3 (10 DN^2 there,
    rising as the squared grid distance), ``n_bad`` misfitted rays (a mare in the blur
    zone: 500-800 DN^2, falling steeply towards blur 1)."""
    k = np.arange(7, dtype=np.float64)
    good = 10.0 * (1.0 + (k - 3.0) ** 2)[None, :] * np.linspace(1.0, 3.0, n_good)[:, None]
    bad = (500.0 + 300.0 * np.abs(k - 1.0))[None, :] * np.ones((n_bad, 1))
    sse = np.vstack([good, bad])
    return sse, np.ones(sse.shape, dtype=bool)


def test_a_minority_of_misfitted_rays_does_not_choose_the_blur() -> None:
    sse, ok = _curves(12, 5)
    assert int(np.argmin(sse.sum(axis=0))) == 1  # the summed residual: the bad rays' blur
    assert median_blur(sse, ok) == 3


def test_a_blur_at_which_most_fits_fail_is_not_chosen() -> None:
    sse, ok = _curves(12, 0)
    ok[:8, 3] = False  # 8 of 12 rays not fitted at blur 3
    cost = median_relative_costs(sse, ok)
    assert cost is not None and math.isinf(cost[3])
    assert median_blur(sse, ok) in (2, 4)


def test_too_few_rays_leave_the_choice_to_the_caller() -> None:
    sse, ok = _curves(MIN_RAYS - 1, 0)
    assert median_blur(sse, ok) is None
    ok[:] = False
    assert median_blur(*_curves(MIN_RAYS, 0)) == 3 and median_blur(sse, ok) is None


def test_blur_of_a_gibbous_moon_with_maria_on_its_limb() -> None:
    """test_robustness's blur / gibbous / 1296x972 frame 0 (1.85 px PSF, r = 40 px,
    maria along the limb, its own noise draw): the summed residual chose 1.38 px, the
    median ray's blur is within half a trial step (x 1.25) of the true edge width."""
    rng = np.random.default_rng(rob._seed("1296x972", "blur", "gibbous"))
    sc = rob.scene("1296x972", "blur", "gibbous", 0, rng)
    frame = render(sc, rng)
    true_edge = math.sqrt(sc.blur**2 + 1.0 / 12.0)  # the PSF and the pixel's box
    by_sum = detect(frame, DetectorConfig(blur_median=False))
    by_median = detect(frame, DetectorConfig(blur_median=True))
    assert by_sum.blur is not None and by_median.blur is not None
    assert abs(math.log(by_median.blur.edge_sigma / true_edge)) < 0.5 * math.log(1.25)
    assert abs(math.log(by_sum.blur.edge_sigma / true_edge)) > 0.5 * math.log(1.25)
