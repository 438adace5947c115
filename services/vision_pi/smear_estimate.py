"""The blur by direction of a partial Moon's lit limb with the lit part's shape taken out
(px): the elliptical PSF of :func:`_psf_anisotropy` and the straight smear of
:func:`_smear_psf` / :func:`_crescent_smear`, for the phase-bias model; and
:class:`EdgeEstimate`, how the step + ramp limb points were measured, so that the same
estimator runs on a model."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.circle_fit import position_angles
from skyhold.vision_pi.edge_blur import (
    ANISOTROPY_MIN,
    MIN_DIRECTIONS,
    SMOOTH_HALF_WIDTH,
    DirectionalBlur,
    fit_directional_blur,
)
from skyhold.vision_pi.edge_points import Edges
from skyhold.vision_pi.phase_bias import lit_disc_patch
from skyhold.vision_pi.smear_psf import PIXEL_VARIANCE, Smear, shape_free_blur
from skyhold.vision_pi.step_ramp import (
    _step_ramp_search,
    psf_sigma,
    step_ramp_blurs,
    step_ramp_edges,
)

FloatArray = NDArray[np.float64]


def _psf_anisotropy(
    signal: NDArray[np.float32],
    rays: FloatArray,
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    measured: DirectionalBlur,
    reach: float,
    full_model: bool,
    search_rays: int = 24,
) -> DirectionalBlur | None:
    """The PSF's blur by direction, from the ``measured`` one less what the lit part's
    shape adds: on a partial Moon the step + ramp blur widens towards the cusps (the
    lit strip narrows), which the directional fit takes for an astigmatic PSF (0.45 on
    a 130 deg crescent under a round 2.3 px blur). The same search and fit run on the
    data and on the noise-free lit disc under the round PSF of the measured rms blur;
    the model's apparent (a, b, c) less its true (sigma^2, 0, 0) is the shape's part.
    Returns the corrected model, or None where it is round (anisotropy below
    ``ANISOTROPY_MIN``) or not resolvable."""
    cu, cv, _ = circle
    sig = measured.mean_sigma
    psf = psf_sigma(sig)
    shape = (int(signal.shape[0]), int(signal.shape[1]))
    mx, my, model = lit_disc_patch(shape, circle, theta, phase, psf)
    blurs = step_ramp_blurs(sig)
    sub = rays[:: max(1, rays.shape[0] // search_rays)]
    fits = []
    for img, dx, dy in ((signal, 0, 0), (model, mx, my)):
        found = _step_ramp_search(
            img,
            sub - np.array([dx, dy]),
            (cu - dx, cv - dy),
            blurs,
            reach=reach,
            full_model=full_model,
        )
        fits.append(fit_directional_blur(found.phi, found.sse, found.ok, found.sigmas))
    data, ref = fits
    if data is None or ref is None:
        return measured if data is None else None
    a = data.a - (ref.a - sig * sig)
    out = DirectionalBlur(a, data.b - ref.b, data.c - ref.c)
    if not a > 0 or out.anisotropy < ANISOTROPY_MIN:
        return None
    return out


#: the smear search's trial blurs beyond :func:`step_ramp_blurs`' (x the edge sigma):
#: a smear's widest direction is sqrt(1 + e) ~ 1.4x the rms blur for an anisotropy e
#: near 1, and that rms is measured low where the search's top blur cuts it off (the
#: first-moment edge width truncated by its window), so 1.6x does not hold it
_SMEAR_TRIAL_EXTRA = (2.0, 2.5)


def _smear_psf(
    signal: NDArray[np.float32],
    rays: FloatArray,
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    sig: float,
    reach: float,
    full_model: bool,
    half_arc: float,
    robust: bool = False,
    off_lit_axis: bool = False,
    fall_mid: bool = False,
) -> Smear | None:
    """The straight smear (:mod:`skyhold.vision_pi.smear_psf`) of a partial Moon, or
    None where its blur does not differ by direction (a round PSF: the phase-bias
    model's Gaussian serves) or is not resolved.

    The blur by direction is measured by the step + ramp search and the directional
    fit on every ray of the lit limb (within ``half_arc`` rad of ``theta``; the
    detector's own search takes 24 of the limb rays, which on a half Moon at 1296x972
    put a 5.7 px smear's axis 22 and 68 deg off in two searches of one frame), at the
    trial blurs of the limb's edge sigma ``sig`` px widened by ``_SMEAR_TRIAL_EXTRA``.
    Where that is anisotropic (``ANISOTROPY_MIN``), the lit part's shape is taken out
    by the same measure on the noise-free lit disc (``circle``, ``theta``, ``phase``)
    under the PSF found so far (:func:`~skyhold.vision_pi.smear_psf.shape_free_blur`):
    a crescent's narrowing cusps widen the step + ramp blur towards them under any
    PSF. ``robust``: the frame's harmonic is fitted robustly to its per-direction blurs
    (:func:`~skyhold.vision_pi.edge_blur.robust_harmonic_fit`: a mare edge or a crater
    at the limb, or a few noisy rays at an end of the arc, give an isolated bump of
    the blurs, which least squares read as a smear along it: a held-out 1296x972 half
    Moon's 5.25 px smear at 129 deg became 7.7 px at 104 deg, 2.87 px off), and each
    model's over the frame's weights (the same directions left out on both).
    ``off_lit_axis``: a frame measure whose widest blur lies within the
    directional pooling's half-width (``SMOOTH_HALF_WIDTH``) of the lit direction is
    refused too (:func:`_crescent_smear`: without the 24-ray search's gate).
    ``fall_mid``: each ray's search, on the frame and on the models alike, centred on
    the middle of its fall's half-maximum run (:func:`~skyhold.vision_pi.step_ramp._fall_mid`)
    instead of its
    steepest sample: on a model with sharp optics (s0 ~0.3 px) the steepest sample of
    the smear's ramp sits at a corner, the blurs near the smear's own lose their fit
    on most rays along the smear, and the model measured the widest blur still fitted
    there (1.1-1.4 px on the optics suite's 1296x972 half Moon for ~1.9 px; 1.8 px
    at s0 0.45), jumping with s0."""
    cu, cv, r = circle
    lit_rays = rays[np.abs(position_angles(rays, (cu, cv), theta)) < half_arc]
    if lit_rays.shape[0] < MIN_DIRECTIONS:
        return None
    blurs = tuple(sorted(set(step_ramp_blurs(sig)) | {f * sig for f in _SMEAR_TRIAL_EXTRA}))
    reach_w = max(reach, 2.0 + 4.0 * blurs[-1])
    shape = (int(signal.shape[0]), int(signal.shape[1]))

    def measure(
        img: NDArray[np.float32], dx: int, dy: int, weights: FloatArray | None = None
    ) -> DirectionalBlur | None:
        found = _step_ramp_search(
            img,
            lit_rays - np.array([dx, dy], dtype=np.float64),
            (cu - dx, cv - dy),
            blurs,
            reach=reach_w,
            full_model=full_model,
            fall_mid=fall_mid,
        )
        return fit_directional_blur(
            found.phi,
            found.sse,
            found.ok,
            found.sigmas,
            subgrid=True,
            robust=robust and weights is None,
            weights=weights,
        )

    data = measure(signal, 0, 0)
    if data is None or data.anisotropy < ANISOTROPY_MIN or data.min_sigma**2 < PIXEL_VARIANCE:
        # round, or no blur at all: a narrowest edge sharper than the pixel's own box
        # (an anisotropy near or above 1) is the maria's or a short arc's pattern in
        # the search's best blurs, not a PSF (a 130 deg crescent at r = 20 px under a
        # round 2.2 px blur: 1.06, read as an 11.6 px smear)
        return None
    if off_lit_axis and abs(math.sin(data.axis - theta)) < math.sin(SMOOTH_HALF_WIDTH):
        # the lit limb's middle is where the model's law and phase (from the lit fill)
        # and the texture misfit the limb, symmetrically about the lit direction: a
        # pattern of axis theta, which a smear along it cannot be told from (round
        # PSFs on held-out crescents read 9-14 deg off it, as 1.3-5.6 px smears that
        # moved them 0.02-0.08 -> 0.17-0.80 px)
        return None

    def on_model(smear: Smear) -> DirectionalBlur | None:
        kernel = smear.kernel()
        margin = reach_w + 2.0 * (kernel.shape[0] // 2) + 4.0
        mx, my, model = lit_disc_patch(
            shape, circle, theta, phase, smear.sigma, band=(r - margin, r + margin), kernel=kernel
        )
        return measure(model, mx, my, data.weights) if model.size else None

    free = shape_free_blur(data, on_model)
    if free is None or free.anisotropy < ANISOTROPY_MIN:
        return None
    return Smear.from_blur(free)


def _crescent_smear(
    signal: NDArray[np.float32],
    rays: FloatArray,
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    est: EdgeEstimate,
    half_arc: float,
    fall_mid: bool = False,
) -> tuple[EdgeEstimate, Smear | None]:
    """A crescent's smear where the detector's own step + ramp search resolved none
    (``est`` round): :func:`_smear_psf` on every lit-limb ray at its wider trial blurs,
    with all its refusals (a narrowest blur below the pixel's box, a model that cannot
    reproduce the frame's measure). Where a smear is found, the estimate is the same
    but with that smear's blur by direction (:meth:`Smear.blur`) and its points to be
    measured again with it (the phase-bias model runs the same estimator on the model);
    else ``est`` unchanged and None.

    Why: on a crescent the ~24 rays of the search (every k-th first-moment limb point,
    trial blurs up to 1.6x the first-moment width) read a 4.5-6 px smear as 0.23-0.31
    anisotropic, below ``ANISOTROPY_MIN``, while every lit-limb ray at trials up to
    2.5x reads 0.56-0.82 (held-out optics, offset 104729: 640x480 crescents #4 / #5,
    1296x972 #4; the optics suite's 640x480 crescent #0), and the Gaussian model's
    correction then leaves 1.4-2.0 px (0.06-0.46 with the true smear). Least squares
    on its per-direction blurs (not ``smear_robust``): with the robust fit a round-PSF
    crescent (held-out optics +104729, 2592x1944 defocus #0) left its off-axis
    directions out, passed the lit-axis refusal and went 0.429 -> 0.908 px, and no
    frame was better."""
    if est.directional is not None or not est.sigmas:
        return est, None
    smear = _smear_psf(
        signal,
        rays,
        circle,
        theta,
        phase,
        est.sigmas[0],
        est.reach,
        est.full_model,
        half_arc,
        off_lit_axis=True,
        fall_mid=fall_mid,
    )
    if smear is None:
        return est, None
    return _with_smear(est, smear)


def _with_smear(est: EdgeEstimate, smear: Smear) -> tuple[EdgeEstimate, Smear]:
    """``est`` with ``smear``'s blur by direction, its points to be measured again."""
    return replace(est, directional=smear.blur(), edges=None, centre=None), smear


@dataclass(frozen=True)
class EdgeEstimate:
    """How the step + ramp limb points were (or are to be) measured, for the same
    estimator on a model: the trial blurs ``sigmas`` (px), ``reach`` (px),
    ``full_model``, the ``directional`` blur used, and the points ``edges`` with the
    rays' ``centre`` (u, v) px (None: to be measured from the circle's centre)."""

    sigmas: tuple[float, ...]
    reach: float
    full_model: bool
    directional: DirectionalBlur | None = None
    edges: Edges | None = None
    centre: tuple[float, float] | None = None

    def on(
        self, image: NDArray[np.float32], rays: FloatArray, centre: tuple[float, float]
    ) -> Edges:
        """The estimator's points on ``image`` along ``rays`` from ``centre``."""
        edges, _, _ = step_ramp_edges(
            image,
            rays,
            centre,
            self.sigmas,
            reach=self.reach,
            full_model=self.full_model,
            directional=self.directional,
        )
        return edges

    @property
    def per_ray(self) -> bool:
        """Whether each ray's point depends on that ray alone (one trial blur and no
        directional model: no search over blurs, no grid of blurs set by all rays), so
        the estimator may run on a subset of the rays with the same points on them."""
        return self.directional is None and len(self.sigmas) == 1
