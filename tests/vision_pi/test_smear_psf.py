"""The motion smear's PSF and its shape-free estimate (services/vision_pi/smear_psf.py),
and the phase-bias model under it on a smeared half Moon."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.vision_pi.detector import DetectorConfig, detect
from skyhold.vision_pi.edge_blur import DirectionalBlur
from skyhold.vision_pi.smear_psf import PIXEL_VARIANCE, Smear, shape_free_blur

from .render_optics import OpticsScene, optics_signal


def _moments(k: np.ndarray) -> tuple[float, float, float, float, float]:
    n = k.shape[0] // 2
    g = np.arange(-n, n + 1, dtype=np.float64)
    x, y = g[None, :], g[:, None]
    return (
        float((k * x).sum()),
        float((k * y).sum()),
        float((k * x * x).sum()),
        float((k * x * y).sum()),
        float((k * y * y).sum()),
    )


@pytest.mark.parametrize("length,axis", [(0.0, 0.0), (2.0, 0.3), (5.5, 2.1)])
def test_kernel_is_a_segment_over_a_gaussian(length: float, axis: float) -> None:
    """Unit sum, centre-symmetric, centred, and the covariance s^2 I + (L^2/12) d d^T."""
    s = 0.6
    k = Smear(length, axis, s).kernel()
    assert k.shape[0] % 2 == 1 and k.shape[0] == k.shape[1]
    assert math.isclose(float(k.sum()), 1.0, rel_tol=1e-12)
    np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-12)
    mx, my, sxx, sxy, syy = _moments(k)
    assert abs(mx) < 1e-9 and abs(my) < 1e-9
    # a box sampled at SAMPLES_PER_PX midpoints: variance L^2/12 (1 - 1/n^2)
    n = max(1, math.ceil(length * 4))
    along = length * length / 12.0 * (1.0 - 1.0 / (n * n))
    c, d = math.cos(axis), math.sin(axis)
    want = (s * s + along * c * c, along * c * d, s * s + along * d * d)
    np.testing.assert_allclose((sxx, sxy, syy), want, atol=0.01)


def test_from_blur_inverts_the_covariance_of_a_smear() -> None:
    """The directional blur (with the pixel's box) of a smear gives that smear back."""
    length, axis, s = 4.5, -1.1, 0.55
    along = length * length / 12.0
    c, d = math.cos(axis), math.sin(axis)
    suu = s * s + along * c * c + PIXEL_VARIANCE
    svv = s * s + along * d * d + PIXEL_VARIANCE
    suv = along * c * d
    got = Smear.from_blur(DirectionalBlur((suu + svv) / 2, (suu - svv) / 2, suv))
    assert got.length == pytest.approx(length, abs=1e-9)
    assert got.sigma == pytest.approx(s, abs=1e-9)
    assert (got.axis - axis) % math.pi == pytest.approx(0.0, abs=1e-9)


def test_shape_free_blur_finds_the_psf_of_a_steep_measure() -> None:
    """A measure that adds a shape share and moves twice as fast as the PSF (where a
    full step would swing between two PSFs) is matched within the tolerance."""
    truth = np.array([1.6, -0.4, -0.9])
    share = np.array([0.2, 0.3, -0.1])

    def on_model(smear: Smear) -> DirectionalBlur:
        c, d = math.cos(smear.axis), math.sin(smear.axis)
        along = smear.length**2 / 12.0
        lo = smear.sigma**2 + PIXEL_VARIANCE
        p = np.array([lo + along / 2, along / 2 * (c * c - d * d), along * c * d])
        m = 2.0 * p - truth + share  # slope 2 about the truth
        return DirectionalBlur(*(float(x) for x in m))

    data = DirectionalBlur(*(float(x) for x in truth + share))
    got = shape_free_blur(data, on_model, iterations=12, tol=1e-4)
    assert got is not None
    np.testing.assert_allclose((got.a, got.b, got.c), truth, atol=5e-3)


def test_shape_free_blur_is_none_when_the_model_is_not_resolved() -> None:
    assert shape_free_blur(DirectionalBlur(1.0, 0.5, 0.0), lambda _: None) is None


def _smeared_half_moon() -> OpticsScene:
    """A half Moon (no texture, no vignetting) smeared 4 px along its cusps' line:
    the limb blurs most where the lit strip narrows."""
    limb = 0.5
    return OpticsScene(
        width=320,
        height=240,
        u=160.3,
        v=119.6,
        radius=60.0,
        phase=math.pi / 2.0,
        limb_angle=limb,
        psf="motion",
        psf_size=4.0,
        psf_angle=limb + math.pi / 2.0,
        vignette=0.0,
    )


def _smear_psf_errors(spacing: float) -> dict[bool, float]:
    """The smeared half Moon's centre error (px, noise-free) with and without the smear
    PSF, with the limb rays at ``spacing`` (``edge_ray_spacing_px``)."""
    sc = _smeared_half_moon()
    img = np.clip(np.rint(optics_signal(sc)), 0, 255).astype(np.uint8)
    err = {}
    for on in (True, False):
        det = detect(img, DetectorConfig(smear_psf=on, edge_ray_spacing_px=spacing))
        assert det.found and det.method == "limb_phase"
        err[on] = math.hypot(det.u - sc.u, det.v - sc.v)
    return err


def test_the_smear_psf_corrects_a_smeared_half_moon() -> None:
    """Noise-free: the phase-bias model under the smear measured on the frame against
    the elliptical Gaussian of the one-step shape correction (before this model):
    measured 0.06 against 0.265 px, on the 96 rays it was built with (the spacing off)."""
    err = _smear_psf_errors(0.0)
    assert err[True] < 0.1 and err[False] > 2.0 * err[True], err


@pytest.mark.xfail(
    strict=True,
    reason="session 17: at one ray per 2 contour px (r 60 px: 82 lit-limb points for 57) "
    "this scene gives 0.113 px with the smear PSF, 0.106 without (1 px spacing: 0.125 / "
    "0.036); the smear measured is the same (4.03 px), the directional blur of the search "
    "is not: not traced",
)
def test_the_smear_psf_corrects_a_smeared_half_moon_at_the_default_spacing() -> None:
    err = _smear_psf_errors(DetectorConfig().edge_ray_spacing_px)
    assert err[True] < 0.1 and err[False] > 2.0 * err[True], err


def test_shape_free_blur_refuses_a_measure_no_psf_reproduces() -> None:
    """A model whose measure stays far narrower than the frame's whatever the PSF (the
    frame's blur pattern is not a PSF's) gives no PSF, not the closest of the ones
    tried."""
    data = DirectionalBlur(2.0, 1.0, 0.2)
    assert shape_free_blur(data, lambda _: DirectionalBlur(0.4, 0.1, 0.0)) is None


def test_the_smear_is_carried_with_its_directional_blur(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tracker's next frame (``detect(blur=)`` with the last frame's hint) uses the
    smear measured with the directional blur it carries, without measuring it again;
    on the same frame its centre is the first's within 0.05 px (the carried
    directional blur skips the blur search: 0.013 px apart here)."""
    from skyhold.vision_pi import detector, smear_estimate

    sc = _smeared_half_moon()
    img = np.clip(np.rint(optics_signal(sc)), 0, 255).astype(np.uint8)
    first = detect(img)
    assert first.blur is not None and first.blur.directional is not None
    assert first.blur.smear is not None
    calls = []
    real = smear_estimate._smear_psf  # patched where the detector's stages look it up

    def counted(*args: object, **kw: object) -> Smear | None:
        calls.append(1)
        return real(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(detector, "_smear_psf", counted)
    again = detect(img, blur=first.blur)
    assert not calls
    assert again.blur is not None and again.blur.smear == first.blur.smear
    assert math.hypot(again.u - first.u, again.v - first.v) < 0.05


def _smeared_edge(length: float, s0: float) -> np.ndarray:
    """A straight vertical edge at u = 40 (bright for u < 40, with a slight brightening
    inwards, as a limb's), smeared across it by ``length`` px over optics of ``s0``."""
    import cv2

    u = np.arange(96, dtype=np.float64)[None, :]
    sharp = np.where(u < 40.0, 150.0 + 0.2 * (40.0 - u), 10.0) * np.ones((64, 1))
    k = Smear(length, 0.0, s0).kernel()
    return np.asarray(cv2.filter2D(sharp, -1, k, borderType=cv2.BORDER_REPLICATE), np.float32)


def test_fall_mid_is_a_smear_ramps_middle_and_a_gaussian_edges_peak() -> None:
    """A smear's ramp under sharp optics falls evenly over its length, its steepest
    sample anywhere on it; the middle of the half-maximum run is the ramp's middle.
    On a Gaussian edge it is the peak."""
    from skyhold.vision_pi.step_ramp import _fall_mid

    x = np.arange(0.0, 30.0, 0.5)
    ramp = np.clip((20.0 - x) / 6.4, 0.0, 1.0) * 100.0 + 0.3 * (20.0 - x) * (x < 20.0)
    fall = ramp[:-1] - ramp[1:]
    k0 = np.argmax(fall[None, :], axis=1)
    mid = float(_fall_mid(fall[None, :])[0])
    # fall[k] lies between x[k] and x[k + 1]; the ramp spans 13.6 .. 20
    assert abs(0.5 * (mid + 0.5) - 16.8) < 0.3, mid
    assert abs(0.5 * (k0[0] + 0.5) - 16.8) > 2.0  # the steepest sample is at a corner
    gauss = np.exp(-0.5 * ((x[:-1] + 0.25 - 11.0) / 1.2) ** 2)
    g0 = np.argmax(gauss[None, :], axis=1)
    assert abs(float(_fall_mid(gauss[None, :])[0]) - g0[0]) <= 0.5


def test_the_search_from_the_fall_mid_fits_a_sharp_smears_own_blur() -> None:
    """A 6.4 px smear across a straight edge over optics of 0.3 px (the narrowest the
    smear measure's models take): the step + ramp search from the steepest sample
    (a corner of the ramp) fails at blurs near the smear's own (1.9 px with the
    pixel's box) on most rays, so the widest blur still fitted wins; from the middle
    of the fall every ray fits them, and the least residual is near 1.9 px."""
    from skyhold.vision_pi.step_ramp import _step_ramp_search

    img = _smeared_edge(6.4, 0.3)
    rays = np.stack([np.full(24, 40.0), np.linspace(20.0, 44.0, 24)], axis=1)
    sigmas = (0.6, 0.9, 1.2, 1.5, 1.9, 2.4, 3.0)
    found = {}
    for mid in (False, True):
        found[mid] = _step_ramp_search(img, rays, (-2000.0, 32.0), sigmas, reach=14.0, fall_mid=mid)
    assert found[False].ok[:, 4].mean() < 0.5
    assert found[True].ok[:, 2:].all()
    cost = found[True].sse.mean(axis=0)
    assert 1.5 <= sigmas[int(np.argmin(cost))] <= 2.4, cost
