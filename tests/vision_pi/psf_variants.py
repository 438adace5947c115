"""Which part of the independent renderer's seeing PSF moves a partial Moon's centre
(session 21, issue 14): the same frames with the frame's PSF replaced by a variant of it.

The seeing PSF (:func:`render_indep.psf_kernel`) is an elliptical Moffat core (axis
ratio q 0.7-1, FWHM 1.5-4 px at 2592x1944) plus 2-5 speckle blobs. The variants keep
every other draw of the frame (geometry, exposure, noise):

* ``asis``: the PSF itself;
* ``sym``: point-symmetrised (k + k rotated by 180 deg): no offset of the core from the
  centroid, no skew of the line spread functions, the anisotropy kept;
* ``round``: the rotational average of the PSF: its radial profile (core, wings and
  blobs spread round), no anisotropy;
* ``moffat_ell``: the frame's elliptical Moffat core alone (no blobs);
* ``gauss_ell``: an elliptical Gaussian of the core's FWHM and ellipse.

    PYTHONPATH=. .venv/bin/python -m tests.vision_pi.psf_variants [--frames N]
        [--mode 2592x1944] [--phase half] [--no-noise]

prints each variant's centre error per frame (px) and, in brackets, its component
along the Sun (+ towards the bright limb).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.detector import detect

from . import render_indep
from .indep import CASES, PHASES, seed_of

FloatArray = NDArray[np.float64]
VARIANTS = ("asis", "sym", "round", "moffat_ell", "gauss_ell")


def variant_kernel(
    kernel: FloatArray, draws: dict[str, float], ss: int, variant: str
) -> FloatArray:
    """``variant`` (of :data:`VARIANTS`) of a seeing ``kernel`` sampled at ``ss``
    samples a px with its ``draws`` (fwhm px, axis_ratio, axis_angle rad); unit sum."""
    if variant == "asis":
        return kernel
    half = kernel.shape[0] // 2
    y, x = (np.mgrid[-half : half + 1, -half : half + 1] / ss).astype(np.float64)
    if variant == "sym":
        out = kernel + kernel[::-1, ::-1]
    elif variant == "round":
        ring = np.rint(np.hypot(x, y) * ss).astype(np.intp)
        profile = np.bincount(ring.ravel(), kernel.ravel()) / np.bincount(ring.ravel())
        out = profile[ring]
    elif variant in ("moffat_ell", "gauss_ell"):
        fwhm, q, th = draws["fwhm"], draws["axis_ratio"], draws["axis_angle"]
        c, s = math.cos(th), math.sin(th)
        xr, yr = c * x + s * y, (-s * x + c * y) / q
        rr = xr * xr + yr * yr
        if variant == "moffat_ell":
            alpha = fwhm / (2.0 * math.sqrt(2.0 ** (1.0 / 3.0) - 1.0))
            out = (1.0 + rr / alpha**2) ** -3.0
        else:
            sigma = fwhm / (2.0 * math.sqrt(2.0 * math.log(2.0)))
            out = np.exp(-rr / (2.0 * sigma * sigma))
    else:
        raise ValueError(f"unknown PSF variant {variant!r}")
    return np.asarray(out / out.sum(), dtype=np.float64)


@contextmanager
def psf_variant(variant: str) -> Iterator[None]:
    """:func:`render_indep.render` with each seeing PSF replaced by its ``variant``."""
    original = render_indep.psf_kernel

    def kernel(
        kind: str, scale: float, ss: int, rng: np.random.Generator
    ) -> tuple[FloatArray, dict[str, float]]:
        k, draws = original(kind, scale, ss, rng)
        return (variant_kernel(k, draws, ss, variant) if kind == "seeing" else k), draws

    render_indep.psf_kernel = kernel
    try:
        yield
    finally:
        render_indep.psf_kernel = original


def errors(
    variant: str, mode: str, phase: str, frames: int, noise: bool = True
) -> list[tuple[float, float]]:
    """(centre error, its component along the Sun) px of ``detect()`` on the seeing
    case's first ``frames`` frames with the PSF's ``variant``."""
    sw = replace(CASES["seeing"], noise=noise)
    out = []
    with psf_variant(variant):
        for i in range(frames):
            frame, t = render_indep.render(
                mode, PHASES[phase], sw, seed_of(mode, phase, "seeing", i)
            )
            det = detect(frame)
            du, dv = det.u - t.u, det.v - t.v
            along = du * math.cos(t.bright_pa) - dv * math.sin(t.bright_pa)
            out.append((math.hypot(du, dv) if det.found else math.inf, along))
    return out


def main() -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--mode", default="2592x1944")
    ap.add_argument("--phase", default="half", choices=list(PHASES))
    ap.add_argument("--no-noise", action="store_true", help="noise-free frames (the bias alone)")
    a = ap.parse_args()
    for variant in VARIANTS:
        row = errors(variant, a.mode, a.phase, a.frames, noise=not a.no_noise)
        cells = " ".join(f"{e:.3f}({al:+.2f})" for e, al in row)
        print(f"{variant:10s} worst {max(e for e, _ in row):.3f}  {cells}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
