"""A full disc's round blur refined between the step + ramp search's trial blurs
(``DetectorConfig.disc_blur_refine``, :func:`step_ramp.refine_round_blur`): on a
noise-free blurred step the refined blur is the edge's own (the step's blur with the
bilinear sampling's tent, variance 1/6 px^2) to within a step of the dense grid (the
rays' sampling phases leave it no closer: 2.13 px for an edge of 2.24 with 2.2 a trial)."""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.step_ramp import (
    DENSE_BLUR_RATIO,
    refine_round_blur,
    step_ramp_blurs,
    step_ramp_edges,
)

from .render import render
from .test_robustness import scene as class_scene


def _disc(sigma: float, r: float = 60.0, size: int = 200) -> tuple[np.ndarray, float]:
    """A flat disc of 200 DN at the centre of a size x size image, its edge a Gaussian
    blur of ``sigma`` px (a blurred step's exact profile, no noise)."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    c = (size - 1) / 2.0
    d = np.hypot(x - c, y - c)
    return (200.0 * ndtr((r - d) / sigma)).astype(np.float32), c


def test_refined_blur_is_the_true_one() -> None:
    for true in (1.3, 2.2, 2.86):
        img, c = _disc(true)
        ang = np.linspace(0, 2 * math.pi, 96, endpoint=False)
        pts = np.column_stack([c + 60.0 * np.cos(ang), c + 60.0 * np.sin(ang)])
        edge = math.sqrt(true * true + 1.0 / 6.0)  # the rays sample bilinearly
        trials = step_ramp_blurs(true)
        reach = 2.0 + 4.0 * trials[-1]
        _, grid_sigma, _ = step_ramp_edges(img, pts, (c, c), trials, reach=reach, search_on=pts)
        refined = refine_round_blur(img, pts, (c, c), grid_sigma, trials, reach, True, True)
        assert refined != grid_sigma
        assert abs(math.log(refined / edge)) <= 1.01 * math.log(DENSE_BLUR_RATIO)


def test_refine_leaves_a_blur_at_the_grid_end() -> None:
    img, c = _disc(2.0)
    pts = np.array([[c + 60.0 * math.cos(a), c + 60.0 * math.sin(a)] for a in range(12)])
    trials = (1.0, 1.5, 2.0)
    assert refine_round_blur(img, pts, (c, c), 2.0, trials, 10.0, True, True) == 2.0


def test_full_disc_only() -> None:
    """A full disc's detection carries a refined blur (off the trial grid); a half
    Moon's is the trial grid's, as without the refine."""
    rng = np.random.default_rng(3)
    full = class_scene("2592x1944", "blur", "full", 0, rng)
    img = render(full, rng)
    on, off = detect(img, DetectorConfig(disc_blur_refine=True)), detect(img)
    assert on.method == off.method == "disc" and on.blur is not None and off.blur is not None
    assert on.blur.edge_sigma != off.blur.edge_sigma
    assert math.hypot(on.u - full.u, on.v - full.v) < 0.1
    half = class_scene("2592x1944", "blur", "half", 0, rng)
    img = render(half, rng)
    a, b = detect(img, DetectorConfig(disc_blur_refine=True)), detect(img)
    assert a.method != "disc"
    assert (a.u, a.v, a.radius) == (b.u, b.v, b.radius)
