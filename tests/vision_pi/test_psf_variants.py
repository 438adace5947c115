"""The seeing PSF's variants (tests/vision_pi/psf_variants.py) and what they show."""

from __future__ import annotations

import math

import numpy as np
import pytest

from . import render_indep
from .psf_variants import VARIANTS, errors, psf_variant, variant_kernel

SS = 8


def _seeing(seed: int) -> tuple[np.ndarray, dict[str, float]]:
    return render_indep.psf_kernel("seeing", 1.0, SS, np.random.default_rng(seed))


def _moments(k: np.ndarray) -> tuple[float, float, float, float, float]:
    """Sum, centroid (x, y) and second moments (xx, yy) px of a kernel."""
    h = k.shape[0] // 2
    y, x = np.mgrid[-h : h + 1, -h : h + 1] / SS
    s = float(k.sum())
    return (
        s,
        float((k * x).sum()),
        float((k * y).sum()),
        float((k * x * x).sum()),
        float((k * y * y).sum()),
    )


@pytest.mark.parametrize("variant", VARIANTS)
def test_variants_have_unit_sum_and_the_kernels_shape(variant: str) -> None:
    k, draws = _seeing(3)
    out = variant_kernel(k, draws, SS, variant)
    assert out.shape == k.shape
    assert math.isclose(float(out.sum()), 1.0, rel_tol=1e-9)
    assert (out >= 0).all()


def test_sym_and_round_are_symmetric_and_keep_the_radial_profile() -> None:
    k, draws = _seeing(5)
    sym = variant_kernel(k, draws, SS, "sym")
    rnd = variant_kernel(k, draws, SS, "round")
    assert np.allclose(sym, sym[::-1, ::-1])
    assert np.allclose(rnd, rnd.T) and np.allclose(rnd, rnd[::-1, :])
    _, cx, cy, _, _ = _moments(sym)
    assert abs(cx) < 1e-9 and abs(cy) < 1e-9
    # the rotational average keeps the mean squared radius (the ring sums are kept)
    _, _, _, kxx, kyy = _moments(k / k.sum())
    _, _, _, rxx, ryy = _moments(rnd)
    assert math.isclose(rxx + ryy, kxx + kyy, rel_tol=0.05)
    assert math.isclose(rxx, ryy, rel_tol=1e-6)


@pytest.mark.parametrize("variant", ["moffat_ell", "gauss_ell"])
def test_elliptical_cores_follow_the_drawn_ellipse(variant: str) -> None:
    """Half maximum at FWHM / 2 along the wide axis and q x that along the narrow one."""
    k, draws = _seeing(7)
    out = variant_kernel(k, draws, SS, variant)
    h = out.shape[0] // 2
    th, q, fwhm = draws["axis_angle"], draws["axis_ratio"], draws["fwhm"]
    for ang, half_width in ((th, fwhm / 2), (th + math.pi / 2, q * fwhm / 2)):
        t = np.linspace(0.0, 3.0 * fwhm, 3001)
        xs = h + t * SS * math.cos(ang)
        ys = h + t * SS * math.sin(ang)
        vals = out[np.rint(ys).astype(int), np.rint(xs).astype(int)] / out[h, h]
        cross = t[np.argmax(vals < 0.5)]
        assert abs(cross - half_width) < 1.5 / SS + 0.02 * half_width


def test_unknown_variant_is_refused() -> None:
    k, draws = _seeing(1)
    with pytest.raises(ValueError, match="unknown PSF variant"):
        variant_kernel(k, draws, SS, "blurry")


def test_the_renderer_is_restored_after_a_variant() -> None:
    original = render_indep.psf_kernel
    with psf_variant("round"):
        assert render_indep.psf_kernel is not original
    assert render_indep.psf_kernel is original


def test_seeing_half_moon_is_in_bound_once_its_psf_is_made_round() -> None:
    """The seeing half Moon out of bound at 2592x1944 (test_render_indep's NOT_MET) is
    the PSF's anisotropy: its rotational average (same radial profile, wings and blobs
    spread round) puts the same frames within 0.05 px (0.15-0.43 px as they are)."""
    worst = max(e for e, _ in errors("round", "2592x1944", "half", 3))
    assert worst < 0.05
