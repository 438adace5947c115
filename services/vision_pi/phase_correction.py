"""A partial Moon's circle corrected for the blur's bias on its limb points (px): the
same estimator on a noise-free model of the lit part, clipped where the frame clips,
each data point moved by the model's error on its ray, and a Tukey circle through them
(:func:`_phase_corrected_circle`; the model itself is :mod:`skyhold.vision_pi.phase_bias`)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.circle_fit import arc_weights, position_angles, robust_circle
from skyhold.vision_pi.edge_blur import DirectionalBlur
from skyhold.vision_pi.law_sectors import fit_sector_law, sector_law_patch
from skyhold.vision_pi.order_stats import _median, _quantile
from skyhold.vision_pi.phase_bias import corrected_points, lit_disc_patch, radial_bias
from skyhold.vision_pi.smear_estimate import EdgeEstimate, _psf_anisotropy
from skyhold.vision_pi.smear_psf import Smear
from skyhold.vision_pi.step_ramp import psf_sigma

FloatArray = NDArray[np.float64]


def _model_clip(
    signal: NDArray[np.float32],
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    psf: float,
    cov: tuple[float, float, float] | None,
    clipped: tuple[int, int, NDArray[np.bool_]],
    kernel: FloatArray | None = None,
) -> float | None:
    """The phase-bias model's level (its own units) at which the frame's Moon clips:
    the median of the model over the clipped region's boundary pixels (clipped, with an
    unclipped 4-neighbour), where the true brightness crosses the saturated level. Local:
    neither the Moon's brightness nor the shading law (the model's is not the frame's)
    enters; a mare inside the clipped band adds a minority of boundary pixels. None if
    fewer than 8 boundary pixels lie on the model."""
    mx, my, model = lit_disc_patch(
        (int(signal.shape[0]), int(signal.shape[1])),
        circle,
        theta,
        phase,
        psf,
        cov=cov,
        kernel=kernel,
    )
    if model.size == 0:
        return None
    on = np.zeros(model.shape, dtype=np.uint8)
    _mask_on(on, (mx, my), clipped, True)
    # (erode's default border keeps a pixel on the patch's edge: only the mask's own
    # unclipped 4-neighbours make a boundary)
    edge = (on - cv2.erode(on, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)))) > 0
    if int(np.count_nonzero(edge)) < 8:
        return None
    return _quantile(model[edge].astype(np.float64), 0.5)


def _mask_on(
    target: NDArray[np.generic],
    at: tuple[int, int],
    clipped: tuple[int, int, NDArray[np.bool_]],
    value: NDArray[Any] | bool,
) -> None:
    """Set ``target`` (its top-left pixel at ``at`` in the frame's window) to ``value``
    on the pixels of the ``clipped`` mask (x0, y0, mask) it covers, in place; ``value``
    an array of ``target``'s shape takes its own values there."""
    (mx, my), (bx, by, mask) = at, clipped
    h, w = target.shape[:2]
    x0, y0 = max(mx, bx), max(my, by)
    x1, y1 = min(mx + w, bx + mask.shape[1]), min(my + h, by + mask.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    sub = target[y0 - my : y1 - my, x0 - mx : x1 - mx]
    on = mask[y0 - by : y1 - by, x0 - bx : x1 - bx]
    if isinstance(value, np.ndarray):
        sub[on] = value[y0 - my : y1 - my, x0 - mx : x1 - mx][on]
    else:
        sub[on] = value


def _phase_corrected_circle(
    signal: NDArray[np.float32],
    rays: FloatArray,
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    est: EdgeEstimate,
    half_arc: float,
    lit: tuple[float, float, float] | None = None,
    passes: int = 2,
    radius_prior: tuple[float, float] | None = None,
    clipped: tuple[int, int, NDArray[np.bool_]] | None = None,
    sector_law: bool = False,
    smear: Smear | None = None,
    phase_known: bool = False,
    psf_shape: DirectionalBlur | None = None,
) -> tuple[float, float, float, FloatArray, float] | None:
    """A partial Moon's circle through its step + ramp limb points corrected for the
    blur's bias (:mod:`skyhold.vision_pi.phase_bias`): the estimator ``est`` (its
    points, or measured here from the circle's centre) runs on the same rays from the
    same centre on a noise-free rendering of the lit disc (this circle, lit direction
    ``theta`` rad, ``phase`` rad, the PSF of the estimator's blur less the pixel's box,
    a directional one less the lit part's shape: :func:`_psf_anisotropy`); each data
    point is moved along its ray by the model's radial error there, and a Tukey circle
    is fitted to those within ``half_arc`` rad of the lit direction; a second pass
    renders the model at that circle. ``lit`` = (area px, level DN, threshold DN): the
    lit part's area above the detection threshold and its 90th-percentile level, to
    refine ``phase`` through the same threshold on the model. ``clipped`` = (x0, y0,
    mask): the Moon's pixels at the saturated level (a mask on the box at x0, y0 of
    ``signal``): the sensor clips after the optics' blur, so a clipped limb is a
    flattened blurred step and the model must clip too: on those pixels (only: a mare
    on the rim leaves its pixels unclipped in the frame, and the model has no maria)
    to the model's level at the clipped region's boundary (:func:`_model_clip`);
    ``radius_prior`` = (r0, sigma) px, as in :func:`robust_circle`. ``sector_law``: for
    the step-alone estimator (``est.full_model`` False) with ``lit`` given, the model's
    lunar-Lambert L per sector of position angle from the frame's own interior
    (:func:`~skyhold.vision_pi.law_sectors.fit_sector_law`; the fixed L where that
    fit is refused). ``smear``: with a directional ``est``, the model's PSF is this
    straight smear (:func:`~skyhold.vision_pi.smear_estimate._smear_psf`) instead of the elliptical
    Gaussian. ``phase_known``: ``phase`` was refined on an earlier frame (a tracker's
    :class:`~skyhold.vision_pi.detection.PhaseHint`), used as it is, without the
    refinement's two renders of the lit disc. ``psf_shape``: the PSF's blur by
    direction, already free of the lit part's shape (``est.directional`` measured by
    :func:`~skyhold.vision_pi.outer_blur.measure_outer_blur`), used as the model's
    elliptical PSF without :func:`_psf_anisotropy`'s search. Returns (u, v, r, the corrected points
    used, the phase used (rad)) or None (too few points)."""
    cu, cv, r = circle
    shape = (int(signal.shape[0]), int(signal.shape[1]))
    if est.edges is not None and est.centre is not None:
        data, rc = est.edges, est.centre
    else:
        data, rc = est.on(signal, rays, (cu, cv)), (cu, cv)
    if len(data) < 8:
        return None
    sig = est.directional.mean_sigma if est.directional is not None else est.sigmas[0]
    psf = psf_sigma(sig)
    cov = None
    kernel = None
    kernel_alt = None  # the smear one length error longer: each correction's uncertainty
    if smear is not None and est.directional is not None:
        kernel, psf = smear.kernel(), smear.sigma
        kernel_alt = replace(smear, length=smear.length + SMEAR_LENGTH_SIGMA_PX).kernel()
    if est.directional is not None and kernel is None:
        shape_free = (
            psf_shape
            if psf_shape is not None
            else _psf_anisotropy(
                signal, rays, (cu, cv, r), theta, phase, est.directional, est.reach, est.full_model
            )
        )
        if shape_free is not None:  # sigma^2(phi) = a + b cos 2phi + c sin 2phi, less the pixel
            d = shape_free
            cov = (d.a + d.b - 1.0 / 12.0, d.c, d.a - d.b - 1.0 / 12.0)
            if max(cov[0], cov[2]) <= 0.0:
                cov = None  # sharper than the pixel both ways: no shape to model (was
                # a ValueError in the margin's sqrt, session 18's dense aureole)
    if lit is not None and not phase_known:
        # the phase from the lit area, through the same threshold on the model: the
        # threshold's cut of the blurred limb and of the terminator's shading moves
        # the data's area as much as the model's (f = (1 + cos a) / 2)
        # (two Newton steps: at a low snr the threshold's share is large, one leaves
        # under-exposed half Moons at 640x480 0.94 px off against 0.73)
        area, level, thr = lit
        for _ in range(2):
            _, _, model = lit_disc_patch(
                shape, (cu, cv, r), theta, phase, psf, cov=cov, kernel=kernel
            )
            mod = model[model > 0.1 * float(model.max())] if model.size else model
            if not mod.size:
                break
            scale = level / _quantile(mod.astype(np.float64), 0.9)
            m_area = float(np.count_nonzero(model * np.float32(scale) > thr))
            c = math.cos(phase) + 2.0 * (area - m_area) / (math.pi * r * r)
            phase = math.acos(min(1.0, max(-1.0, c)))
    # the estimator's samples lie within ``reach`` of the rays' contour points, which
    # lie within a few blurs of the limb on the lit arc; the blur's own 4 sigma beyond
    margin = est.reach + 8.0 * (math.sqrt(max(cov[0], cov[2])) if cov else psf) + 4.0
    if kernel_alt is not None:
        margin = est.reach + 2.0 * (kernel_alt.shape[0] // 2) + 4.0
    on_arc = np.abs(position_angles(data.points, rc, theta)) < half_arc
    model_rays = rays
    if est.per_ray:
        # only the on-arc data points are corrected: the model's points are needed on
        # their rays alone (a point lies on its ray from ``rc``: the same angle, to
        # float rounding; 1e-3 rad of slack keeps every such ray)
        model_rays = rays[np.abs(position_angles(rays, rc, theta)) < half_arc + 1e-3]
    model_clip = (
        None
        if clipped is None
        else _model_clip(signal, (cu, cv, r), theta, phase, psf, cov, clipped, kernel)
    )
    # the step alone (below low_snr) has no inner ramp to take up the limb profile's
    # shape, so its bias follows the shading law, whose rim changes with the position
    # angle in a law-dependent way: the model takes the frame's own L per sector
    # (module law_sectors; the clip level above stays the fixed law's: a faint Moon
    # does not clip)
    law = (
        fit_sector_law(signal, (cu, cv, r), theta, phase, psf, cov, kernel)
        if sector_law and lit is not None and not est.full_model
        else None
    )
    out = None
    for _ in range(passes):
        band = (r - margin, r + margin)
        if law is not None:
            mx, my, model = sector_law_patch(
                shape, (cu, cv, r), theta, phase, psf, law, cov=cov, band=band, kernel=kernel
            )
        else:
            mx, my, model = lit_disc_patch(
                shape, (cu, cv, r), theta, phase, psf, cov=cov, band=band, kernel=kernel
            )
        if model.size == 0:
            return out
        bias, ok = _model_bias(
            est, data.points, model_rays, rc, (cu, cv, r), (mx, my, model), model_clip, clipped
        )
        weight = None
        if kernel_alt is not None:
            alt = _alt_bias(
                signal, est, data.points, model_rays, rc, (cu, cv, r), theta, phase, psf,
                (r - margin, r + margin), kernel_alt, model_clip, clipped,
            )  # fmt: skip
            ok &= np.isfinite(alt)
            spread = np.where(ok, alt - bias, 0.0)
        sel = ok & on_arc
        if int(sel.sum()) < 16:
            return out
        pts = corrected_points(data.points[sel], bias[sel], rc)
        # with the frame's own law (faint, no maria), one vote per pixel of limb
        # (arc_weights: the terminator's rays crowd the cusps); on the frames whose
        # law fit is refused (maria) it was worse (combined half 640x480 0.61 -> 0.76);
        # with a smear, each point's weight also falls with its correction's spread
        if law is not None:
            weight = arc_weights(data.points[sel], rc, r)
        if kernel_alt is not None:
            smear_w = _correction_weights(pts, (cu, cv, r), spread[sel])
            weight = smear_w if weight is None else weight * smear_w
        su, sv, sr, used = robust_circle(pts, (cu, cv, r), prior=weight, radius_prior=radius_prior)
        # the correction moves each point by the model's bias on its ray; through an
        # arc of +-85 deg a pattern of such moves shifts the circle by at most ~2x
        # their largest (centre along the lit direction against radius): a circle
        # further than 1 px + 3x that from the Tukey circle through the same points
        # uncorrected, or a quarter of the radius from the start (the lit part's
        # extent: the same bound as the final centroid test), is a failed fit (a
        # short, noisy arc fitted by a huge circle: r = 3e5 px once), not a correction
        nu, nv, nr, _ = robust_circle(data.points[sel], (cu, cv, r), radius_prior=radius_prior)
        limit = 1.0 + 3.0 * float(np.abs(bias[sel]).max())
        far = 0.25 * circle[2]
        if not (
            math.hypot(su - nu, sv - nv) <= limit
            and abs(sr - nr) <= limit
            and math.hypot(su - circle[0], sv - circle[1]) <= far
            and abs(sr - circle[2]) <= far
        ):
            return out
        cu, cv, r = su, sv, sr
        out = (cu, cv, r, pts[used], phase)
    return out


#: the smear length's measurement error (px): the phase-bias model's correction of each
#: limb point is also taken at a smear this much longer, and a point whose correction
#: changes by more than the points' scatter counts for less (1.4826 x MAD of the
#: estimated less the true length on 42 smeared partial Moons of the optics renderer,
#: seed 555, not the suite's: 0.35 px; mean -0.09, RMS with outliers 0.65)
SMEAR_LENGTH_SIGMA_PX = 0.35


def _alt_bias(
    signal: NDArray[np.float32],
    est: EdgeEstimate,
    points: FloatArray,
    rays: FloatArray,
    rc: tuple[float, float],
    circle: tuple[float, float, float],
    theta: float,
    phase: float,
    psf: float,
    band: tuple[float, float],
    kernel: FloatArray,
    model_clip: float | None,
    clipped: tuple[int, int, NDArray[np.bool_]] | None,
) -> FloatArray:
    """The model's radial bias on each of ``points`` (NaN where its ray is not
    fitted) under the PSF ``kernel``: :func:`_phase_corrected_circle`'s pass, at
    another PSF."""
    shape = (int(signal.shape[0]), int(signal.shape[1]))
    patch = lit_disc_patch(shape, circle, theta, phase, psf, band=band, kernel=kernel)
    if patch[2].size == 0:
        return np.full(points.shape[0], np.nan)
    bias, ok = _model_bias(est, points, rays, rc, circle, patch, model_clip, clipped)
    return np.where(ok, bias, np.nan)


def _model_bias(
    est: EdgeEstimate,
    points: FloatArray,
    rays: FloatArray,
    rc: tuple[float, float],
    circle: tuple[float, float, float],
    patch: tuple[int, int, NDArray[np.float32]],
    model_clip: float | None,
    clipped: tuple[int, int, NDArray[np.bool_]] | None,
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """The estimator ``est``'s radial bias on each of the frame's ``points`` (and
    where it is valid) on the noise-free model ``patch`` = (x0, y0, image) of
    ``circle``: clipped at ``model_clip`` on the frame's clipped pixels (in place), the
    estimator run on the patch with ``rays`` and centre ``rc`` shifted onto it."""
    mx, my, model = patch
    if model_clip is not None and clipped is not None:
        _mask_on(model, (mx, my), clipped, np.minimum(model, np.float32(model_clip)))
    shift = np.array([mx, my], dtype=np.float64)
    ref = est.on(model, rays - shift, (rc[0] - mx, rc[1] - my))
    return radial_bias(points, ref.points + shift, rc, circle)


def _correction_weights(
    points: FloatArray, circle: tuple[float, float, float], spread: FloatArray
) -> FloatArray:
    """Weights 1 / (1 + (spread / s)^2) of corrected limb points: ``spread`` px = how
    far each one's correction moves when the PSF is off by its measurement error, s =
    the points' own scatter about ``circle`` (1.4826 x the median absolute difference
    of neighbours along the limb over sqrt 2: noise, not the smooth pattern of a
    bias). A point whose correction is uncertain beyond its noise is a point of that
    larger variance (inverse-variance weight)."""
    cu, cv, r = circle
    ang = np.arctan2(points[:, 1] - cv, points[:, 0] - cu)
    res = np.hypot(points[:, 0] - cu, points[:, 1] - cv) - r
    res = res[np.argsort(ang)]
    s = max(0.02, 1.4826 * _median(np.abs(np.diff(res))) / math.sqrt(2.0))
    return np.asarray(1.0 / (1.0 + (spread / s) ** 2), dtype=np.float64)
