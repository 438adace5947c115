"""The Cramer-Rao bound of tests/vision_pi/crlb.py on cases with a known answer: an
analytic Gaussian spot, a least-squares fit on noisy spots, the per-pixel information
against differences of the level probabilities, the miss probability against the
Rayleigh law and Monte Carlo, the renderer's bound against render()'s own noise."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import least_squares

from . import test_robustness as rob
from .crlb import (
    Bound,
    Step,
    _sun_moved,
    any_miss_probability,
    centre_covariance,
    conditioning,
    fisher,
    gradients,
    main,
    mare_names,
    miss_probability,
    optics_bound,
    pixel_information,
    recording,
    render_bound,
)
from .render import Mare, Scene, moon_signal, render, sky_signal
from .render_optics import OpticsScene, Psf

SPOT = {"u": 12.3, "v": 11.6, "amp": 40.0, "s": 2.0, "sky": 5.0}  # px, DN, px, DN
NOISE = 1.5  # DN, constant
N = 25  # px, frame side


def _spot(p: Mapping[str, float]) -> np.ndarray:
    y, x = np.mgrid[0:N, 0:N].astype(np.float64)
    r2 = (x - p["u"]) ** 2 + (y - p["v"]) ** 2
    return np.asarray(p["amp"] * np.exp(-0.5 * r2 / p["s"] ** 2) + p["sky"])


def _spot_moved(delta: Mapping[str, float]) -> np.ndarray:
    return _spot({k: v + delta.get(k, 0.0) for k, v in SPOT.items()})


def _spot_cov() -> np.ndarray:
    steps = [Step(n, 1e-3) for n in SPOT]  # u, v first
    g = gradients(_spot_moved, steps)
    return centre_covariance(fisher(g, np.full(N * N, NOISE**-2)))


def test_gaussian_spot_bound_is_the_analytic_one() -> None:
    """F_uu = sum (A (x - u) / s^2 exp(-r^2 / 2 s^2))^2 / sigma^2 = pi A^2 / (2 sigma^2),
    the amplitude, width and sky uncoupled by parity: var(u) = 2 sigma^2 / (pi A^2)."""
    cov = _spot_cov()
    expected = 2.0 * NOISE**2 / (math.pi * SPOT["amp"] ** 2)
    np.testing.assert_allclose(np.diag(cov), [expected, expected], rtol=1e-3)
    assert abs(cov[0, 1]) < 1e-3 * expected


def test_least_squares_fit_of_noisy_spots_reaches_the_bound() -> None:
    """The least-squares fit of the exact model under Gaussian noise is efficient: its
    empirical std of u and v is the bound's (400 frames: the std's own spread ~3.5 %)."""
    rng = np.random.default_rng(5)
    names = list(SPOT)
    start = np.array([SPOT[n] for n in names])
    fits = []
    for _ in range(400):
        img = _spot(SPOT) + NOISE * rng.standard_normal((N, N))

        def resid(x: np.ndarray, img: np.ndarray = img) -> np.ndarray:
            return np.asarray(_spot(dict(zip(names, x, strict=True))) - img).ravel()

        fits.append(least_squares(resid, start + 0.05).x[:2])
    emp = np.std(np.asarray(fits), axis=0)
    bound = np.sqrt(np.diag(_spot_cov()))
    np.testing.assert_allclose(emp, bound, rtol=0.15)


def _level_probs(mu: float, epd: float, read: float, fs: int) -> np.ndarray:
    """P(reading = k), k = 0..fs, of round(N(mu, mu / epd + read^2)) clipped: by erf."""
    sig = math.sqrt(mu / epd + read**2)
    cdf = [0.5 * math.erfc(-(k + 0.5 - mu) / (sig * math.sqrt(2.0))) for k in range(fs)]
    c = np.array([0.0, *cdf, 1.0])
    return np.asarray(np.diff(c))


@pytest.mark.parametrize("mu", [1.0, 3.0, 60.0, 250.0, 254.0, 258.0])
def test_pixel_information_is_that_of_the_clipped_rounded_reading(mu: float) -> None:
    """J(mu) = sum_k (dp_k / dmu)^2 / p_k, here by differences of p_k from erf, at the
    zero clip, mid-range and about full scale."""
    epd, read, fs, d = 17.0, 2.0, 255, 1e-4
    p = _level_probs(mu, epd, read, fs)
    dp = (_level_probs(mu + d, epd, read, fs) - _level_probs(mu - d, epd, read, fs)) / (2 * d)
    ok = p > 1e-15
    expected = float(np.sum(dp[ok] ** 2 / p[ok]))
    got = float(pixel_information(np.array([mu]), epd, read, fs)[0])
    assert got == pytest.approx(expected, rel=2e-3)


def test_pixel_information_is_the_inverse_variance_away_from_the_clips() -> None:
    mu = np.linspace(20.0, 200.0, 10)
    j = pixel_information(mu, 17.0, 2.0, 255)
    np.testing.assert_allclose(j * (mu / 17.0 + 4.0 + 1.0 / 12.0), 1.0, rtol=2e-3)
    assert pixel_information(np.array([300.0]), 17.0, 2.0, 255)[0] < 1e-6 * j[-1]


def test_miss_probability_of_an_isotropic_error_is_rayleigh() -> None:
    for sigma, b in ((0.1, 0.2), (0.1, 0.05), (0.3, 1.0)):
        p = miss_probability(np.eye(2) * sigma**2, b)
        assert p == pytest.approx(math.exp(-0.5 * (b / sigma) ** 2), rel=1e-9, abs=1e-300)


def test_miss_probability_of_an_elongated_error_matches_monte_carlo() -> None:
    cov = np.array([[0.02, 0.012], [0.012, 0.01]])
    rng = np.random.default_rng(3)
    e = rng.multivariate_normal([0.0, 0.0], cov, size=400_000)
    mc = float(np.mean(np.hypot(e[:, 0], e[:, 1]) > 0.3))
    se = math.sqrt(mc * (1 - mc) / e.shape[0])
    assert abs(miss_probability(cov, 0.3) - mc) < 4 * se
    line = np.diag([0.04, 0.0])  # one axis only: P(|z| > b / sigma)
    assert miss_probability(line, 0.3) == pytest.approx(math.erfc(1.5 / math.sqrt(2)))


def test_any_miss_probability_combines_independent_frames() -> None:
    c = np.eye(2) * 0.01
    p = miss_probability(c, 0.2)
    assert any_miss_probability([c, c, c], 0.2) == pytest.approx(1 - (1 - p) ** 3)


def test_sun_chart_is_regular_at_full_moon() -> None:
    """Moving the Sun back from a full Moon is a phase of the same size towards the
    opposite limb (the tangent step d is an angle atan(d)); across the phase, a
    limb-angle change of d / sin(phase)."""
    phase, limb = _sun_moved(0.0, 0.4, -0.01, 0.0)
    assert phase == pytest.approx(math.atan(0.01), rel=1e-9)
    assert limb == pytest.approx(0.4 - math.pi, abs=1e-9)
    phase, limb = _sun_moved(math.radians(130.0), 0.4, 0.0, 1e-4)
    assert phase == pytest.approx(math.radians(130.0), abs=1e-8)
    assert limb == pytest.approx(0.4 + 1e-4 / math.sin(math.radians(130.0)), rel=1e-6)


@pytest.mark.parametrize("phase", [0.0, 90.0])
def test_render_bound_does_not_depend_on_the_step(phase: float) -> None:
    sc = Scene.for_mode("640x480", phase=math.radians(phase), limb_angle=0.4, u=300.3, v=200.7)
    sc = replace(sc, law="minnaert", exposure=0.15)
    b1, b2 = render_bound(sc).std, render_bound(sc, 0.5).std
    assert b2 == pytest.approx(b1, rel=0.03)
    assert 0.0 < b1 < 0.5  # a Moon of ~27 DN, r = 20 px


def test_render_noise_is_what_the_bound_assumes() -> None:
    """The one-step linearised estimator u = u0 + (F^-1 G^T J (y - mu0))_u on render()'s
    own frames: its spread is the bound only if J is render()'s inverse variance per
    pixel (shot and read noise at the exposure, rounding) and mu0 its mean."""
    sc = Scene.for_mode("640x480", u=300.3, v=200.7, blur=1.2)
    x0, y0, patch = moon_signal(sc)
    h, w = patch.shape
    mean0 = sky_signal(sc).astype(np.float64)[y0 : y0 + h, x0 : x0 + w] + patch
    # the gradients of the centre, brightness and sky on the box (the Moon's x, y edges)
    gx = np.gradient(patch, axis=1)
    gy = np.gradient(patch, axis=0)
    g = np.stack([-gx.ravel(), -gy.ravel(), (patch / sc.moon_dn).ravel(), np.ones(h * w)])
    j = pixel_information(mean0, sc.electrons_per_dn, sc.read_noise_dn, sc.full_scale).ravel()
    fim = fisher(g, j)
    gain = np.linalg.solve(fim, g * j[None, :])[:2]  # (2, pixels)
    rng = np.random.default_rng(11)
    est = []
    for _ in range(300):
        y = render(sc, rng).astype(np.float64)[y0 : y0 + h, x0 : x0 + w]
        est.append(gain @ (y - mean0).ravel())
    emp = np.std(np.asarray(est), axis=0)
    np.testing.assert_allclose(emp, np.sqrt(np.diag(centre_covariance(fim))), rtol=0.15)
    assert np.all(np.abs(np.mean(est, axis=0)) < 4 * emp / math.sqrt(300))


def test_recording_sees_the_scenes_a_suite_renders() -> None:
    with recording(rob, "render") as seen:
        errs = rob.errors("640x480", "under", "half", 1)
    assert len(seen) == 1 and len(errs) == 1
    rng = np.random.default_rng(rob._seed("640x480", "under", "half"))
    assert seen[0] == rob.scene("640x480", "under", "half", 0, rng)
    assert vars(rob)["render"] is render  # restored


def test_a_known_nuisance_is_left_out_of_the_inverse() -> None:
    """u couples to r only: with r estimated var(u) = 1 / (F_uu - F_ur^2 / F_rr),
    with r known 1 / F_uu."""
    fim = np.array([[4.0, 0.0, 1.5], [0.0, 2.0, 0.0], [1.5, 0.0, 1.0]])
    b = Bound(fim, ("u", "v", "radius"))
    assert b.cov[0, 0] == pytest.approx(1.0 / (4.0 - 1.5**2))
    assert b.known("radius")[0, 0] == pytest.approx(0.25)
    assert b.known("radius")[1, 1] == pytest.approx(0.5)


@pytest.mark.parametrize("psf", ["defocus", "motion"])
def test_optics_bound_does_not_depend_on_the_step(psf: Psf) -> None:
    """The defocus disc's and the smear's kernels are sampled (area coverage, rounded
    positions): their size's difference must still be the kernel's, not its jumps."""
    sc = OpticsScene(640, 480, 300.3, 200.7, 25.0, math.radians(90.0), 0.4, psf, 2.0, 0.7)
    b1, b2 = optics_bound(sc).std, optics_bound(sc, 0.5).std
    assert b2 == pytest.approx(b1, rel=0.05)
    assert 0.0 < b1 < 0.1


def test_main_refuses_an_unknown_suite(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["nope"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: suites are robust, tracking, optics") and err.count("\n") == 1


# ------------------------------------------------------------- the maria unknown

#: a small blurred half Moon (r = 15 px, blur 2 px): the maria-free bound's frames
_HALF = Scene(
    width=64, height=64, u=31.3, v=32.6, radius=15.0, blur=2.0, law="minnaert", phase=math.pi / 2
)
#: a mare whose edge runs one blur width (2 px) inside the limb all round (a cap on the
#: disc's centre, angular radius asin(13 / 15)), one in the disc's middle (its edge 10 px
#: = 5 blur widths inside), one on the far side (no pixel sees it)
_LIMB_MARE = Mare((0.0, 0.0, 1.0), math.asin(13.0 / 15.0), 0.5)
_MIDDLE_MARE = Mare((0.0, 0.0, 1.0), 0.3, 0.5)
_FAR_MARE = Mare((0.0, 0.0, -1.0), 0.3, 0.5)


@pytest.fixture(scope="module")
def half_bounds() -> dict[str, Bound]:
    limb = replace(_HALF, maria=(_LIMB_MARE,))
    middle = replace(_HALF, maria=(_MIDDLE_MARE, _FAR_MARE))
    return {
        "none": render_bound(_HALF),
        "limb": render_bound(limb),
        "limb_free": render_bound(limb, maria_free=True),
        "limb_free_h2": render_bound(limb, 0.5, maria_free=True),
        "middle_free": render_bound(middle, maria_free=True),
    }


def test_unknown_maria_never_lower_the_bound(half_bounds: dict[str, Bound]) -> None:
    """More nuisances, less information on the centre: cov(free) - cov(known) is
    positive semi-definite (not only its worst axis), and the mare's 4 parameters are in."""
    known, free = half_bounds["limb"], half_bounds["limb_free"]
    assert free.names[: len(known.names)] == known.names
    assert free.names[len(known.names) :] == mare_names(0)
    diff = np.linalg.eigvalsh(free.cov - known.cov)
    assert diff.min() > -1e-6 * np.linalg.eigvalsh(known.cov).max()
    assert free.std > known.std


def test_a_mare_a_blur_width_inside_the_limb_raises_the_bound(
    half_bounds: dict[str, Bound],
) -> None:
    """Unknown, its edge blurs into the limb's: its radius and centre trade with the
    Moon's (measured 0.097 px against 0.053 px without the mare); the bound at half the
    steps is the same."""
    none, free = half_bounds["none"].std, half_bounds["limb_free"].std
    assert free > 1.5 * none
    assert half_bounds["limb_free_h2"].std == pytest.approx(free, rel=0.03)


def test_a_mare_in_the_middle_leaves_the_limb_bound(half_bounds: dict[str, Bound]) -> None:
    """Unknown and 5 blur widths from the limb, the mare's edge tells nothing of the
    Moon's centre and takes nothing from the limb's: the bound of the frame without
    maria. The far-side mare's parameters reach no pixel: their zero rows are dropped
    (a finite bound, not a singular inverse)."""
    b = half_bounds["middle_free"]
    assert np.all(np.diag(b.fim)[-4:] == 0.0)  # the far-side mare's rows
    assert b.std == pytest.approx(half_bounds["none"].std, rel=0.05)
    assert conditioning(b.fim) < 1e6


@pytest.mark.parametrize("argv", [["--maria-free", "--bogus"], ["--modes"], ["--modes=,"]])
def test_main_refuses_a_bad_option(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
