"""The frame's own shading law per sector (services/vision_pi/law_sectors.py) and its
use in the detector's phase-bias model of a faint partial Moon."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from skyhold.vision_pi import law_sectors
from skyhold.vision_pi.circle_fit import arc_weights
from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.law_sectors import SectorLaw, fit_sector_law, sector_law_patch
from skyhold.vision_pi.phase_bias import lit_disc, lit_disc_patch

from .render import Mare, Scene, moon_signal, render

SHAPE = (120, 140)
CIRCLE = (70.3, 60.6, 30.0)
THETA, PHASE, PSF = 0.7, math.radians(90.0), 1.2


def _noisy(image: np.ndarray, seed: int, noise: float = 2.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.asarray(image + noise * rng.standard_normal(image.shape), dtype=np.float32)


@pytest.mark.parametrize("law_l", [0.2, 0.6, 1.0])
def test_a_lunar_lambert_disc_gives_its_own_l_in_every_sector(law_l: float) -> None:
    # a 27 DN half Moon (the under-exposed frames' level) with 2 DN of noise
    img = 27.0 * lit_disc(SHAPE, CIRCLE, THETA, PHASE, PSF, law_l=law_l)
    law = fit_sector_law(_noisy(img, 1), CIRCLE, THETA, PHASE, PSF)
    assert law is not None
    assert law.psi.size == 3
    assert np.all(np.abs(law.law_l - law_l) <= 0.1), law.law_l


def test_a_minnaert_disc_looks_lommel_seeliger_at_the_lit_limb_lambert_at_the_cusps() -> None:
    # the renderer's Minnaert law (k = 0.7): its limb profile has the same shape at
    # every position angle, which the lunar-Lambert family has only with L falling
    # from the sub-solar point towards the cusps
    sc = Scene(
        width=SHAPE[1], height=SHAPE[0], u=CIRCLE[0], v=CIRCLE[1], radius=CIRCLE[2],
        phase=PHASE, limb_angle=THETA, law="minnaert", law_k=0.7, blur=PSF, moon_dn=27.0,
    )  # fmt: skip
    x0, y0, patch = moon_signal(sc)
    img = np.zeros(SHAPE)
    img[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
    law = fit_sector_law(_noisy(img, 2), CIRCLE, THETA, PHASE, PSF)
    assert law is not None
    assert law.law_l[0] > law.law_l[-1] + 0.3, law.law_l


def test_a_mare_across_a_sector_refuses_the_fit() -> None:
    # albedo 0.5 over a cap near the disc's centre: no law of the family fits there
    sc = Scene(
        width=SHAPE[1], height=SHAPE[0], u=CIRCLE[0], v=CIRCLE[1], radius=CIRCLE[2],
        phase=PHASE, limb_angle=THETA, law="lunar_lambert", law_k=0.6, blur=PSF,
        moon_dn=27.0,
    )  # fmt: skip
    direction = (0.5 * math.cos(THETA), 0.5 * math.sin(THETA), math.sqrt(0.75))
    clear = moon_signal(sc)
    dark = moon_signal(replace(sc, maria=(Mare(direction, 0.35, 0.5),)))
    fits = []
    for x0, y0, patch in (clear, dark):
        img = np.zeros(SHAPE)
        img[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
        fits.append(fit_sector_law(_noisy(img, 3), CIRCLE, THETA, PHASE, PSF))
    assert fits[0] is not None
    assert fits[1] is None


def test_a_constant_sector_law_renders_the_fixed_law_model() -> None:
    law = SectorLaw(np.radians([15.0, 45.0, 75.0]), np.full(3, 0.35))
    band = (20.0, 40.0)
    x0, y0, mixed = sector_law_patch(SHAPE, CIRCLE, THETA, PHASE, PSF, law, band=band)
    x1, y1, fixed = lit_disc_patch(SHAPE, CIRCLE, THETA, PHASE, PSF, law_l=0.35, band=band)
    assert (x0, y0) == (x1, y1)
    np.testing.assert_allclose(mixed, fixed, atol=1e-5)


def test_the_law_varies_linearly_between_the_sectors_centres() -> None:
    law = SectorLaw(np.radians([15.0, 45.0, 75.0]), np.array([1.0, 0.5, 0.2]))
    got = law.at(np.radians([-10.0, 30.0, -60.0, 89.0]))
    np.testing.assert_allclose(got, [1.0, 0.75, 0.35, 0.2], atol=1e-6)


def test_an_under_exposed_minnaert_half_moon_is_not_pulled_towards_its_lit_limb() -> None:
    """Four under-exposed (x0.15: ~27 DN over a 1.5 DN sky) Minnaert half Moons at
    640x480: with the fixed L = 0.6 the centre moves towards the lit limb (the model's
    lunar-Lambert rim over-corrects the cusps); with the frame's own L per sector (and
    the limb points weighted by their arc) the rms offset along the lit direction is at
    least halved and every frame is within the half Moon's 0.3 px bound."""
    base = Scene.for_mode("640x480", phase=PHASE, law="minnaert", law_k=0.75, exposure=0.15)
    along: dict[bool, list[float]] = {True: [], False: []}
    for i in range(4):
        rng = np.random.default_rng(40 + i)
        sc = replace(
            base,
            u=base.u + rng.uniform(-40, 40),
            v=base.v + rng.uniform(-40, 40),
            limb_angle=rng.uniform(0, 2 * math.pi),
            blur=rng.uniform(1.0, 1.5),
        )
        frame = render(sc, rng)
        for on in (True, False):
            det = detect(frame, DetectorConfig(phase_bias_law=on))
            assert det.found and det.method == "limb_phase", det
            t = sc.limb_angle
            along[on].append((det.u - sc.u) * math.cos(t) + (det.v - sc.v) * math.sin(t))
    rms = {on: math.sqrt(float(np.mean(np.square(along[on])))) for on in along}
    assert rms[True] <= 0.5 * rms[False], along
    assert max(abs(a) for a in along[True]) <= 0.3, along


def test_arc_weights_give_each_pixel_of_limb_one_vote() -> None:
    # 20 points 2 deg apart on r = 20 px (0.70 px of limb each), then 20 more crowded
    # into the last 2 deg: the crowded ones stand for 0.035 px each, the spread ones for
    # their 0.70 px; at r = 60 px the spread ones would cover 2.1 px: capped at 1
    r = 20.0
    ang = np.radians(np.concatenate([np.arange(20) * 2.0, 38.0 + np.arange(1, 21) * 0.1]))
    pts = np.stack([5.0 + r * np.cos(ang), 7.0 + r * np.sin(ang)], axis=1)
    w = arc_weights(pts, (5.0, 7.0), r)
    assert w[1:19] == pytest.approx(np.full(18, r * math.radians(2.0)), rel=1e-9)
    assert w[21:39] == pytest.approx(np.full(18, r * math.radians(0.1)), rel=1e-9)
    assert arc_weights(pts * 3.0, (15.0, 21.0), 3.0 * r)[5] == 1.0


def _mare_frame(psi_deg: float, rho: float, radius: float, albedo: float) -> np.ndarray:
    """The 27 DN lunar-Lambert (L = 0.6) half Moon of these tests with one mare centred
    ``psi_deg`` from the lit direction, ``rho`` (of the radius) off the disc's centre."""
    sc = Scene(
        width=SHAPE[1], height=SHAPE[0], u=CIRCLE[0], v=CIRCLE[1], radius=CIRCLE[2],
        phase=PHASE, limb_angle=THETA, law="lunar_lambert", law_k=0.6, blur=PSF,
        moon_dn=27.0,
    )  # fmt: skip
    a = THETA + math.radians(psi_deg)
    centre = (rho * math.cos(a), rho * math.sin(a), math.sqrt(1.0 - rho * rho))
    x0, y0, patch = moon_signal(replace(sc, maria=(Mare(centre, radius, albedo),)))
    img = np.zeros(SHAPE)
    img[y0 : y0 + patch.shape[0], x0 : x0 + patch.shape[1]] = patch
    return img


@pytest.mark.parametrize("seed", range(4))
def test_a_mare_in_a_sector_is_left_out_of_its_law(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a mare (albedo 0.55, 0.3 rad) towards a cusp, inside the 60-90 deg sector: it
    # darkens the sector's inner part, where the Lambert disc is brightest against the
    # Lommel-Seeliger one, so the fit over all its pixels takes it for L = 1; with the
    # mare's blocks left out the sector gives the Moon's own L = 0.6
    img = _noisy(_mare_frame(75.0, 0.4, 0.3, 0.55), seed)
    law = fit_sector_law(img, CIRCLE, THETA, PHASE, PSF)
    monkeypatch.setattr(law_sectors, "MARE_PASSES", 0)  # no mare rejection
    plain = fit_sector_law(img, CIRCLE, THETA, PHASE, PSF)
    assert law is not None and plain is not None
    assert law.psi.size == plain.psi.size == 3
    assert plain.law_l[2] >= 0.85, plain.law_l
    assert abs(law.law_l[2] - 0.6) <= 0.15, law.law_l
    assert law.law_l[0] == pytest.approx(plain.law_l[0], abs=0.02)  # the mare-free sector


@pytest.mark.parametrize("law_l", [0.2, 0.6, 1.0])
def test_a_mare_free_disc_keeps_all_its_pixels(
    law_l: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    img = _noisy(27.0 * lit_disc(SHAPE, CIRCLE, THETA, PHASE, PSF, law_l=law_l), 1)
    law = fit_sector_law(img, CIRCLE, THETA, PHASE, PSF)
    monkeypatch.setattr(law_sectors, "MARE_PASSES", 0)
    plain = fit_sector_law(img, CIRCLE, THETA, PHASE, PSF)
    assert law is not None and plain is not None
    np.testing.assert_allclose(law.law_l, plain.law_l, atol=0.02)


def test_pure_noise_leaves_out_no_more_blocks_than_chance(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # 40 sectors of 64 x 64 px (256 blocks each) of exact law plus 2 DN of white noise:
    # a block's mean falls 4 sigma below the fit in 3e-5 of the blocks, 0.3 expected
    # over the 10240; at 3 sigma (1.35e-3) ~14
    monkeypatch.setattr(law_sectors, "MARE_DILATE", 0)  # count the blocks themselves
    yy, xx = np.mgrid[0:64, 0:64]
    by, bx = (yy // law_sectors.BLOCK_PX).ravel(), (xx // law_sectors.BLOCK_PX).ravel()
    ls = 20.0 + 0.2 * xx.ravel() + 0.001 * (yy.ravel() - 32.0) ** 2
    a = np.stack([ls, 0.8 * ls - 0.1 * yy.ravel(), np.ones(ls.size)], axis=1)
    exact = a @ np.array([0.6, 0.4, 1.5])
    left_out = {4.0: 0, 3.0: 0}
    for seed in range(40):
        d = exact + 2.0 * np.random.default_rng(100 + seed).standard_normal(ls.size)
        for sigmas in left_out:
            monkeypatch.setattr(law_sectors, "MARE_SIGMAS", sigmas)
            keep = law_sectors._highland_pixels(a, d, by, bx, 2.0)
            left_out[sigmas] += int(np.count_nonzero(~keep)) // 16
    assert left_out[4.0] <= 2, left_out
    assert 4 <= left_out[3.0] <= 30, left_out


def test_a_sector_whose_highlands_do_not_fix_l_is_dropped() -> None:
    # a mare on the sub-solar limb fills most of the 0-30 deg sector: the interior
    # left hardly tells the Lommel-Seeliger disc from the Lambert one (L's sigma > 1):
    # that sector gives no law, the others theirs
    law = fit_sector_law(_noisy(_mare_frame(0.0, 0.7, 0.2, 0.5), 0), CIRCLE, THETA, PHASE, PSF)
    assert law is not None
    np.testing.assert_allclose(law.psi, np.radians([45.0, 75.0]))
