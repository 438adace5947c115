"""A partial Moon's PSF blur by direction, from the outer half of each lit-limb ray's
fall (px^2), for the phase-bias model's elliptical PSF (issue 14; docs/vision.md,
sessions 21-22).

Why the outer half: beyond the step + ramp edge a ray's profile is the PSF's spread of
the rim, and hardly the shading law's, which the step + ramp search's own blur by
direction (:func:`~skyhold.vision_pi.edge_blur.fit_directional_blur`) confuses with an
anisotropic PSF on partial Moons. An astigmatic PSF (axis ratio 0.7-0.95) is below the
anisotropy that search resolves (0.35), yet at 2592x1944 it moves a half Moon's
corrected limb by +-0.1-0.2 px round the arc and its centre by up to 0.4 px.

Per lit-limb point (:func:`outer_variance`): the second moment about the edge of the
profile's fall from the edge to ``OUTER_SIGMAS`` x the edge sigma beyond it, above a
local sky line fitted further out. The frame's less the round model's (the lit disc
under the estimator's round blur, on the same rays), divided by the model's own
response to a blur ``GAIN_FACTOR`` x wider (the window truncates the moment: ~0.5),
is the PSF's excess variance on that ray; sigma^2(phi) = a + b cos 2phi + c sin 2phi is
fitted to it by Tukey-reweighted least squares (:func:`harmonic`), and its shape kept
where hypot(b, c) is at least ``min_z`` standard errors: the larger of the residuals'
(:func:`harmonic`) and a block jackknife's over stretches of the limb
(:func:`jackknife_se`). The jackknife is the gate that holds: a mare on the rim, a
street light's halo or the shading law's misfit reshapes the fall in one stretch of
the limb, which reads as 4-6 residual standard errors on round-PSF frames but moves
the fit when that stretch is left out; a PSF's anisotropy is the whole limb's."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.biweight import tukey_weights
from skyhold.vision_pi.circle_fit import lag1_inflation, position_angles
from skyhold.vision_pi.detection import OuterBlur
from skyhold.vision_pi.edge_blur import TUKEY_C, DirectionalBlur
from skyhold.vision_pi.edge_points import ray_profiles
from skyhold.vision_pi.phase_bias import lit_disc_patch
from skyhold.vision_pi.smear_estimate import EdgeEstimate
from skyhold.vision_pi.smear_psf import PIXEL_VARIANCE
from skyhold.vision_pi.step_ramp import psf_sigma

FloatArray = NDArray[np.float64]

#: the outer window: from the edge to this many edge sigmas beyond it
OUTER_SIGMAS = 2.5
#: the local sky line: from 1 px beyond the window to this many edge sigmas + 2 px further
SKY_SIGMAS = 3.0
#: the model's blur widened by this to measure the moment's gain
GAIN_FACTOR = 1.2
#: samples along a ray (px)
SAMPLE_PX = 0.25
#: fewest lit-limb points for a measure
MIN_POINTS = 16
#: the lowest gain of the moment to a wider blur that is a measure
MIN_GAIN = 0.05
#: how far above the pixel's variance (px^2) the narrowest direction's must lie
MIN_EXCESS_OVER_PIXEL = 0.01
#: contiguous stretches of the lit limb of the anisotropy's block jackknife
JACKKNIFE_BLOCKS = 8


def outer_variance(
    image: NDArray[np.float32], points: FloatArray, centre: tuple[float, float], sigma: float
) -> FloatArray:
    """Per edge point (N, 2 px), the second moment (px^2) about it of the profile's
    fall from the point to ``OUTER_SIGMAS`` x ``sigma`` px outward along its ray from
    ``centre``, above the local sky: a line through the ray's samples from 1 px beyond
    that window to ``SKY_SIGMAS`` x ``sigma`` + 2 px further (a street light's halo or
    a cloud's glow beside the limb slopes the sky under the fall in one direction,
    which the moment would read as blur). NaN where the fall has no weight."""
    d = points - np.asarray(centre)
    unit = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    window = OUTER_SIGMAS * sigma
    offsets = np.arange(-1.0, window + SKY_SIGMAS * sigma + 2.0 + SAMPLE_PX / 2, SAMPLE_PX)
    prof = ray_profiles(image, points, unit, offsets).astype(np.float64)
    beyond = offsets > window + 1.0
    line = np.stack([np.ones(int(beyond.sum())), offsets[beyond]], 1)
    sky = np.linalg.lstsq(line, prof[:, beyond].T, rcond=None)[0]  # (2, N)
    prof -= sky[0][:, None] + sky[1][:, None] * offsets[None, :]
    fall = prof[:, :-1] - prof[:, 1:]
    x = offsets[:-1] + SAMPLE_PX / 2
    w = fall * ((x >= 0) & (x <= window))[None, :]
    total = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (w * x * x).sum(1) / total
    return np.asarray(np.where(total > 1e-9, out, np.nan))


def _design(phi: FloatArray) -> FloatArray:
    """The (1, cos 2phi, sin 2phi) columns (N, 3)."""
    return np.stack([np.ones_like(phi), np.cos(2 * phi), np.sin(2 * phi)], 1)


def _tukey_harmonics(
    design: FloatArray,
    y: FloatArray,
    masks: NDArray[np.bool_],
    start: FloatArray | None = None,
    iterations: int = 10,
) -> tuple[FloatArray, FloatArray]:
    """(a, b, c) (K, 3) and the Tukey weights (K, N) of y (N,) on ``design`` (N, 3)
    over each of the K subsets ``masks`` (K, N) at once, reweighted up to
    ``iterations`` times from ``start`` (3,) (None: each subset's least-squares fit)
    until the weights settle: the 3x3 normal equations, batched."""
    m = masks.astype(np.float64)

    def fit(w: FloatArray) -> FloatArray:
        normal = np.einsum("kn,ni,nj->kij", w, design, design) + 1e-12 * np.eye(3)
        return np.asarray(
            np.linalg.solve(normal, np.einsum("kn,ni,n->ki", w, design, y)[..., None])
        )[..., 0]

    rows = np.arange(masks.shape[0])
    count = np.maximum(masks.sum(1), 1)
    w = m
    coef = fit(w) if start is None else np.tile(start, (masks.shape[0], 1))
    for _ in range(iterations):
        res = y[None, :] - coef @ design.T
        srt = np.sort(np.where(masks, np.abs(res), np.inf), axis=1)  # the subset's first
        med = 0.5 * (srt[rows, (count - 1) // 2] + srt[rows, count // 2])
        scale = np.maximum(1.4826 * med, 1e-6)
        w_new = tukey_weights(res, TUKEY_C * scale[:, None]) * m
        coef = fit(w_new)
        settled = float(np.max(np.abs(w_new - w))) < 1e-4
        w = w_new
        if settled:
            break
    return coef, w


def jackknife_se(
    phi: FloatArray, y: FloatArray, blocks: int, start: FloatArray | None = None
) -> float:
    """The block-jackknife standard error (rms of b's and c's) of :func:`harmonic`'s
    fit: the points in position-angle order cut into ``blocks`` (>= 2) contiguous
    stretches of the limb, each left out in turn (each refit from ``start``, the whole
    fit's coefficients, if given). A PSF's anisotropy is the whole limb's; a mare, a
    halo or a law's misfit in one stretch moves the fit when that stretch is left out,
    which the residuals' scatter does not show."""
    if blocks < 2:
        raise ValueError(f"a jackknife needs at least 2 blocks, not {blocks}")
    block = np.empty(phi.size, dtype=np.int64)
    for k, part in enumerate(np.array_split(np.argsort(phi), blocks)):
        block[part] = k
    masks = block[None, :] != np.arange(blocks)[:, None]
    est = _tukey_harmonics(_design(phi), y, masks, start)[0][:, 1:]
    var = (blocks - 1) / blocks * ((est - est.mean(0)) ** 2).sum(0)
    return math.sqrt(0.5 * float(var.sum()))


def harmonic(phi: FloatArray, y: FloatArray) -> tuple[FloatArray, float]:
    """(a, b, c) of y = a + b cos 2phi + c sin 2phi (phi rad) by Tukey-reweighted least
    squares, and the standard error of b and c (their rms) from the weighted
    residuals, inflated by the kept residuals' lag-1 correlation along the limb
    (neighbouring rays share pixels, and a smooth misfit the harmonic does not take is
    no independent noise: :func:`~skyhold.vision_pi.circle_fit.lag1_inflation`)."""
    design = _design(phi)
    coefs, ws = _tukey_harmonics(design, y, np.ones((1, phi.size), dtype=bool))
    coef, w = coefs[0], ws[0]
    res = y - design @ coef
    s2 = float(np.sum(w * res**2) / max(1.0, float(np.sum(w)) - 3.0))
    normal = (design * w[:, None]).T @ design
    if np.linalg.cond(normal) > 1e12:
        return np.asarray(coef), math.inf
    cov = s2 * np.linalg.inv(normal)
    order = np.argsort(phi)
    kept = res[order][(w > 0)[order]]
    inflation = lag1_inflation(kept)
    return np.asarray(coef), inflation * math.sqrt(0.5 * (cov[1, 1] + cov[2, 2]))


def measure_outer_blur(
    signal: NDArray[np.float32],
    rays: FloatArray,
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    est: EdgeEstimate,
    half_arc: float,
    min_z: float,
) -> OuterBlur:
    """The PSF's blur by direction on a partial Moon: ``circle`` (u, v, r) px, lit
    direction ``theta`` and phase ``phase`` (rad), the round step + ramp estimator
    ``est`` on ``rays``, its points within ``half_arc`` rad of the lit direction. The
    blur keeps the estimator's rms (sigma^2 = its sigma's) with the measured shape, and
    is refused (None) where the anisotropy is under ``min_z`` standard errors, its
    narrowest direction is sharper than the pixel, or the measure has too few points
    or no gain."""
    cu, cv, _ = circle
    data = est.on(signal, rays, (cu, cv))
    arc = np.abs(position_angles(data.points, (cu, cv), theta)) < half_arc
    pts = data.points[arc]
    if pts.shape[0] < MIN_POINTS:
        return OuterBlur(None, math.nan)
    s0 = est.sigmas[0]
    shape = (int(signal.shape[0]), int(signal.shape[1]))
    measured = outer_variance(signal, pts, (cu, cv), s0)
    ang = np.arctan2(pts[:, 1] - cv, pts[:, 0] - cu)
    # the round model at the estimator's blur, measured on the model's own edge point
    # on the ray nearest each data point's
    mx, my, model = lit_disc_patch(shape, circle, theta, phase, psf_sigma(s0))
    shift = np.array([mx, my], dtype=np.float64)
    edges = est.on(model, rays - shift, (cu - mx, cv - my))
    if len(edges) == 0:
        return OuterBlur(None, math.nan)
    at = edges.points + shift
    ang_m = np.arctan2(at[:, 1] - cv, at[:, 0] - cu)
    near = np.argmin(np.abs(np.angle(np.exp(1j * (ang[:, None] - ang_m[None, :])))), 1)
    model_pts = at[near] - shift
    ref = outer_variance(model, model_pts, (cu - mx, cv - my), s0)
    excess = measured - ref  # px^2 of the moment, before its gain
    ok = np.isfinite(excess)
    n = int(ok.sum())
    if n < MIN_POINTS:
        return OuterBlur(None, math.nan)
    # z does not depend on the gain (the Tukey fit is scale-equivariant): the gain's
    # render only where the anisotropy passes the gate
    coef, se = harmonic(ang[ok], excess[ok])
    z = math.hypot(coef[1], coef[2]) / max(se, 1e-12)
    if z >= min_z:  # the jackknife's can only lower it (the larger error is used)
        se = max(se, jackknife_se(ang[ok], excess[ok], JACKKNIFE_BLOCKS, coef))
        z = math.hypot(coef[1], coef[2]) / max(se, 1e-12)
    if not z >= min_z:
        return OuterBlur(None, z, n)
    # the moment's gain: the model's response to a blur GAIN_FACTOR x wider
    mx, my, wider = lit_disc_patch(shape, circle, theta, phase, psf_sigma(s0 * GAIN_FACTOR))
    ref_w = outer_variance(wider, model_pts + shift - [mx, my], (cu - mx, cv - my), s0)
    gain = (ref_w - ref) / ((GAIN_FACTOR**2 - 1.0) * s0 * s0)
    gain_m = float(np.nanmedian(gain)) if np.isfinite(gain).any() else math.nan
    if not gain_m > MIN_GAIN:
        return OuterBlur(None, math.nan, n)
    coef = coef / gain_m
    a = s0 * s0 + coef[0]
    if not a > 0:
        return OuterBlur(None, z, n)
    # the shape only: the rms blur stays the estimator's
    return OuterBlur(_shape_at(float(coef[1]) / a, float(coef[2]) / a, s0), z, n)


def _shape_at(b: float, c: float, sigma: float) -> DirectionalBlur | None:
    """The blur by direction of shape (b / a, c / a) = (``b``, ``c``) at the rms edge
    blur ``sigma`` px (sigma^2 = a), or None where its narrowest direction is not above
    the pixel's variance (no shape to model)."""
    a = sigma * sigma
    blur = DirectionalBlur(a, b * a, c * a)
    return blur if blur.min_sigma**2 > PIXEL_VARIANCE + MIN_EXCESS_OVER_PIXEL else None


def carried_at(outer: OuterBlur, sigma: float) -> OuterBlur:
    """A carried outer-fall blur by direction with its shape at this frame's rms edge
    blur ``sigma`` px; a round one as it is."""
    if outer.blur is None or not outer.blur.a > 0:
        return outer
    shape = outer.blur
    return OuterBlur(_shape_at(shape.b / shape.a, shape.c / shape.a, sigma), outer.z, outer.points)
