"""Robustness to the optics (issue 14): the detector on frames of
tests/vision_pi/render_optics.py, a second renderer apart from render.py: crater
texture over maria, non-Gaussian PSFs (defocus disc, Moffat seeing, motion smear),
vignetting and JPEG.

Bounds as in test_robustness (px of the frame, every frame): full 0.1, half 0.3,
crescent (125 deg) 1.0. A case out of bound is an ``xfail(strict=True)`` naming the
error measured (``python -m tests.vision_pi.test_robustness_optics`` prints them).
"""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from skyhold.camera_model import CameraModel
from skyhold.vision_pi.detector import detect

from .render_optics import OpticsScene, Psf, psf_kernel, render_optics, textured
from .robustness_cases import case_params, print_table

MODES = ("640x480", "1296x972", "2592x1944")
PHASES = {"full": 0.0, "half": 90.0, "crescent": 125.0}
BOUND = {"full": 0.1, "half": 0.3, "crescent": 1.0}
PSFS: tuple[Psf, ...] = ("defocus", "moffat", "motion")
#: PSF size range (px): defocus radius, Moffat alpha (~ FWHM), motion smear length
SIZES: dict[Psf, tuple[float, float]] = {
    "defocus": (0.5, 3.0),
    "moffat": (0.7, 2.5),
    "motion": (1.0, 6.0),
}
FRAMES = 2

#: (psf, phase, mode) -> the worst error measured (px) where the bound is not met:
#: ``python -m tests.vision_pi.test_robustness_optics``, 2026-12-16 (session 7), these seeds;
#: motion half 1296 re-measured 2026-12-17 (session 9, the smear PSF: 2.463 before);
#: again session 11 (``moth``, the smear's harmonic fitted robustly: 0.514 before, a
#: lucky draw of a scene whose mean over 8 noise draws is ~1.2 px, docs/vision.md);
#: motion crescent 640 left 2026-12-17 (session 11, branch motc, crescent_smear: 2.009
#: -> 0.565, within its 1 px bound); motion half 1296 again session 11 (``moth2``, the
#: smear measure's search from the middle of each ray's fall: 1.024 before; mean over its
#: 8 noise draws 1.014 -> 0.610; re-measured merged below).
NOT_MET: dict[tuple[str, str, str], float] = {
    ("defocus", "half", "640x480"): 0.370,
    ("motion", "full", "640x480"): 0.115,
    ("motion", "half", "1296x972"): 0.604,
}


def scene(mode: str, psf: Psf, phase: str, i: int, rng: np.random.Generator) -> OpticsScene:
    """Frame ``i``: random position, radius x 0.9-1.8 of the camera model's, bright-limb
    and smear directions, PSF size; JPEG (quality 85) on every other frame."""
    cam = CameraModel.for_mode(mode)
    r = cam.moon_radius_px * rng.uniform(0.9, 1.8)
    maria, craters = textured(rng)
    return OpticsScene(
        width=cam.width,
        height=cam.height,
        u=rng.uniform(3.0 * r, cam.width - 3.0 * r),
        v=rng.uniform(3.0 * r, cam.height - 3.0 * r),
        radius=r,
        phase=math.radians(PHASES[phase]),
        limb_angle=rng.uniform(0.0, 2.0 * math.pi),
        psf=psf,
        psf_size=rng.uniform(*SIZES[psf]),
        psf_angle=rng.uniform(0.0, math.pi),
        maria=maria,
        craters=craters,
        jpeg_quality=85 if i % 2 else None,
    )


def errors(mode: str, psf: Psf, phase: str, n: int = FRAMES) -> list[float]:
    """Centre errors (px) of the case's frames; inf for a frame not found."""
    rng = np.random.default_rng(_seed(mode, psf, phase))
    out = []
    for i in range(n):
        sc = scene(mode, psf, phase, i, rng)
        det = detect(render_optics(sc, rng))
        out.append(math.hypot(det.u - sc.u, det.v - sc.v) if det.found else math.inf)
    return out


def _seed(*parts: str) -> int:
    return sum((k + 7) * ord(c) for k, c in enumerate("|".join(parts)))


@pytest.mark.parametrize("psf", PSFS)
def test_psf_is_normalised_and_centre_symmetric(psf: Psf) -> None:
    """The truth of these tests is the disc's geometric centre: only right if the PSF
    has its centre of mass (and its symmetry centre) at its middle pixel."""
    for size in SIZES[psf]:
        k = psf_kernel(OpticsScene(1, 1, 0.0, 0.0, 1.0, psf=psf, psf_size=size, psf_angle=0.7))
        assert k.shape[0] % 2 == 1 and k.shape[0] == k.shape[1]
        assert math.isclose(float(k.sum()), 1.0, rel_tol=1e-9)
        np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-12)


CASES = case_params(PSFS, list(PHASES), MODES, BOUND, NOT_MET)


@pytest.mark.parametrize("mode,psf,phase", CASES)
def test_optics_case_within_bound_on_every_frame(mode: str, psf: Psf, phase: str) -> None:
    errs = errors(mode, psf, phase)
    assert max(errs) <= BOUND[phase], errs


def main() -> int:
    """Print the worst and RMS error per PSF, phase and resolution (argument: frames)."""
    n = int(sys.argv[1]) if len(sys.argv) > 1 else FRAMES
    print_table("psf", PSFS, list(PHASES), MODES, BOUND, lambda m, k, p: errors(m, k, p, n))  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
