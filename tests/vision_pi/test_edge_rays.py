"""The limb rays at a fixed spacing along the contour (``DetectorConfig.edge_ray_spacing_px``):
a large Moon's limb measured on rays about 2 contour pixels apart, a small one's on the
96 rays as before (bit-identical); the disc refine on the fixed 96 by default (its cost
is per ray on every tracked frame) and, with ``follow_spacing``, on as many as the
detector."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.disc_refine import CONTOUR_PX_PER_RADIUS, RefineConfig
from skyhold.vision_pi.tracker import Tracker

from .render import render
from .test_robustness import scene as class_scene


def test_ray_count_follows_the_contour() -> None:
    cfg = DetectorConfig()
    assert cfg.edge_ray_spacing_px == 2.0
    assert cfg.ray_count(100.0, 121) == 96  # r = 20 px: the contour's 121 px / 2 < 96
    assert cfg.ray_count(100.0, 493) == 246  # r = 80.7 px (2592x1944)
    assert cfg.ray_count(20.0, 493) == 300  # under-exposed: at least edge_points_low_snr
    assert cfg.ray_count(20.0, 826) == 413
    assert replace(cfg, edge_ray_spacing_px=0.0).ray_count(100.0, 826) == 96
    rcfg = RefineConfig(follow_spacing=True)
    assert rcfg.ray_count(100.0, cfg, 80.0) == round(CONTOUR_PX_PER_RADIUS * 80.0 / 2.0)
    assert rcfg.ray_count(100.0, cfg, 20.0) == 96
    assert RefineConfig().ray_count(100.0, cfg, 80.0) == 96  # the default: fixed counts
    assert RefineConfig().ray_count(20.0, cfg, 80.0) == 300
    assert RefineConfig(rays=64).ray_count(100.0, cfg, 80.0) == 64


def _frame(mode: str, cls: str = "gradient") -> tuple[np.ndarray, float, float, float]:
    rng = np.random.default_rng(11)
    sc = class_scene(mode, cls, "full", 0, rng)
    return render(sc, rng), sc.u, sc.v, sc.radius


def test_small_disc_unchanged() -> None:
    """640x480 (r ~20 px): the spacing leaves 96 rays, every field the same."""
    img, _, _, r = _frame("640x480")
    assert r < 30
    a = detect(img, DetectorConfig())
    b = detect(img, DetectorConfig(edge_ray_spacing_px=0.0))
    assert a.found and (a.u, a.v, a.radius, a.limb_points) == (b.u, b.v, b.radius, b.limb_points)


def test_large_disc_uses_more_rays() -> None:
    """2592x1944 (r ~80 px): about one ray per 2 contour px, so more limb points and the
    centre still within the bound."""
    img, u, v, _ = _frame("2592x1944")
    a = detect(img, DetectorConfig())
    b = detect(img, DetectorConfig(edge_ray_spacing_px=0.0))
    assert a.found and b.found and a.method == "disc"
    assert b.limb_points <= 96 < 2 * b.limb_points < a.limb_points
    assert math.hypot(a.u - u, a.v - v) < 0.1


def test_refine_keeps_the_locks_ray_count() -> None:
    """The tracker's disc refine measures on the lock's rays (its references are per ray)
    whatever the radius it moves to."""
    rng = np.random.default_rng(5)
    sc = class_scene("2592x1944", "gradient", "full", 0, rng)
    rcfg = RefineConfig(follow_spacing=True)
    tr = Tracker(refine=rcfg)
    methods = []
    for k in range(6):
        s = replace(sc, u=sc.u + 2.0 * k)
        d = tr.process(render(s, rng))
        methods.append(d.method)
        assert d.found and math.hypot(d.u - s.u, d.v - s.v) < 0.1
    assert "disc_refine" in methods
    lock = tr._lock
    assert lock is not None
    n = rcfg.ray_count(lock.snr, DetectorConfig(), lock.ref_radius)
    assert lock.ref_kept.size == n > 96
