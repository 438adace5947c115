"""A motion smear's point spread function, for the phase-bias model (pure numpy).

Why: the platform turning during the exposure drags the image along a straight line
(the exposure, ~ms, is short against the base motion's period, ~s, so the rate is
constant over it): the PSF is the optics' round blur swept along a segment of length
L px, a box of variance L^2 / 12 along the smear and nothing across it. A box's edge
profile is a ramp of width L, not an erf, and the step + ramp estimator's limb points
on it, and their bias near the cusps of a partial Moon, are not those of a Gaussian of
the same variance: on an optics-suite half Moon at 1296x972 (5.7 px smear along the
cusps' line) the phase-bias model under the true kernel leaves 0.37 px, under the
elliptical Gaussian of the same covariance 1.17 px.

The smear is read off the blur by direction (:mod:`skyhold.vision_pi.edge_blur`):
a segment of length L along ``axis`` over a round Gaussian of s0 has the covariance
s0^2 I + (L^2 / 12) d d^T, so the narrowest direction's variance is s0^2 and the
widest's s0^2 + L^2 / 12. The measured directional blur of a partial Moon also holds
the lit part's shape (the strip narrows towards the cusps); :func:`shape_free_blur`
takes it out by running the same estimator on the model under the PSF found so far
and moving the PSF by the difference (a fixed-point iteration; its first step from
a round PSF is the detector's earlier one-step shape correction).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.edge_blur import DirectionalBlur

FloatArray = NDArray[np.float64]

#: the pixel's own box (px^2), in every step + ramp blur and in no PSF
PIXEL_VARIANCE = 1.0 / 12.0
#: the optics' narrowest blur a PSF is given (px): the Gaussian is sampled at pixel
#: centres, which below ~0.3 px no longer sum to its own weight wherever it sits
MIN_SIGMA = 0.3
#: segment samples per px of smear (their Gaussians overlap: a smooth box)
SAMPLES_PER_PX = 4


@dataclass(frozen=True)
class Smear:
    """A straight smear: ``length`` px along ``axis`` (rad, image angle, mod pi) over
    a round Gaussian PSF of ``sigma`` px (the optics, without the pixel's box)."""

    length: float
    axis: float
    sigma: float

    @staticmethod
    def from_blur(blur: DirectionalBlur) -> Smear:
        """The smear whose covariance, with the pixel's box, is ``blur``'s: sigma^2 =
        the narrowest direction's variance less the pixel's, L^2 / 12 = the widest's
        less the narrowest's."""
        lo = max(blur.min_sigma**2 - PIXEL_VARIANCE, MIN_SIGMA**2)
        hi = max(blur.max_sigma**2 - PIXEL_VARIANCE, lo)
        return Smear(math.sqrt(12.0 * (hi - lo)), blur.axis, math.sqrt(lo))

    def blur(self) -> DirectionalBlur:
        """The blur by direction (with the pixel's box) of this PSF: its covariance
        sigma^2 I + (L^2 / 12) d d^T plus the pixel's, the inverse of :meth:`from_blur`
        (for sigma >= ``MIN_SIGMA``)."""
        half = self.length**2 / 24.0
        return DirectionalBlur(
            self.sigma**2 + PIXEL_VARIANCE + half,
            half * math.cos(2.0 * self.axis),
            half * math.sin(2.0 * self.axis),
        )

    def kernel(self) -> FloatArray:
        """The PSF on the pixel grid (rows v, columns u; odd size, unit sum, centre
        at its middle; centre-symmetric): the mean of Gaussians of ``sigma`` at
        evenly spaced points of the segment (the midpoints of equal parts)."""
        s = max(self.sigma, MIN_SIGMA)
        n = max(1, math.ceil(self.length * SAMPLES_PER_PX))
        t = (np.arange(n) + 0.5) / n * self.length - 0.5 * self.length
        half = math.ceil(0.5 * self.length + 4.0 * s)
        g = np.arange(-half, half + 1, dtype=np.float64)
        cx, cy = t * math.cos(self.axis), t * math.sin(self.axis)
        ex = np.exp(-0.5 * ((g[None, :] - cx[:, None]) / s) ** 2)  # (n, size): u
        ey = np.exp(-0.5 * ((g[None, :] - cy[:, None]) / s) ** 2)  # (n, size): v
        k = ey.T @ ex  # sum over the segment's points of the separable Gaussians
        return np.asarray(k / k.sum(), dtype=np.float64)


def shape_free_blur(
    measured: DirectionalBlur,
    on_model: Callable[[Smear], DirectionalBlur | None],
    iterations: int = 5,
    tol: float = 0.02,
    accept: float = 0.28,
) -> DirectionalBlur | None:
    """The blur by direction (with the pixel's box, as ``measured``) of the PSF whose
    noise-free model the estimator measures as it measured the frame: ``measured`` =
    the estimator's (a, b, c) on the frame, ``on_model(smear)`` = the same estimator's
    on the model of the lit part under that PSF (None: not resolved).

    Starts from the round PSF of ``measured``'s rms blur; its first step moves (a, b,
    c) by measured - on_model (the shape's share, as under a round PSF); later steps
    by that residual over the map's slope along the last step (a secant: the model's
    measure changes up to ~2x as fast as the PSF's own (a, b, c) under a smear, where a
    full step would swing between two PSFs), the gain held in [0.25, 1]. At most
    ``iterations`` models; stops when the residual is < ``tol`` px^2 in each term.
    Returns the PSF whose model's measure came closest to ``measured`` (the residual's
    norm) among those physically possible (the narrowest direction's variance at
    least the pixel's box: a larger anisotropy is the shape's or the maria's pattern
    read as a PSF), if its residual's norm is within ``accept`` x the measured rms
    variance ``a`` (the measure's resolution: half the trial blurs' spacing in
    variance, (1.25^2 - 1) / 2; a model that cannot come closer is not the frame's
    profile under some PSF: on a 640x480 crescent with maria under a round blur the
    round model measured 0.33 px^2 for the frame's 2.06, and the smears tried after
    never reached it); else None, as when the first model is not resolved."""
    target = np.array([measured.a, measured.b, measured.c])
    cur = np.array([measured.a, 0.0, 0.0])
    best: tuple[float, DirectionalBlur] | None = None
    prev: tuple[FloatArray, FloatArray] | None = None
    for _ in range(iterations):
        blur = DirectionalBlur(float(cur[0]), float(cur[1]), float(cur[2]))
        got = on_model(Smear.from_blur(blur))
        if got is None:
            break
        m = np.array([got.a, got.b, got.c])
        resid = target - m
        err = float(np.linalg.norm(resid))
        if (best is None or err < best[0]) and blur.min_sigma**2 >= PIXEL_VARIANCE:
            best = (err, blur)  # (no PSF is narrower than the pixel's box anywhere)
        if float(np.abs(resid).max()) < tol:
            break
        gain = 1.0
        if prev is not None:
            dp, dm = cur - prev[0], m - prev[1]
            slope = float(dm @ dp) / max(float(dp @ dp), 1e-12)
            gain = min(1.0, max(0.25, 1.0 / slope)) if slope > 0 else 0.25
        prev = (cur, m)
        cur = cur + gain * resid
        if not cur[0] > 0:
            break
    if best is None or best[0] > accept * measured.a:
        return None
    return best[1]
