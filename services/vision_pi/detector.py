"""Pure target detector: one frame (numpy) -> one :class:`Detection`. No I/O.

Pixel convention (shared with :mod:`skyhold.camera_model`): the centre of the top-left
pixel is (0, 0), ``u`` to the right, ``v`` down; all positions and radii are in pixels.

Moon mode (bright object on a dark sky)
    1. background level and noise from the border ring of the search window
       (median and 1.4826 x MAD), so a sky gradient is followed locally;
    2. threshold at ``background + detect_sigma x noise``, keep the largest connected
       component;
    3. sub-pixel edge points: along rays from the component's centroid through its
       contour points, the first moment of the profile's fall, then (above 50 sigma)
       a blurred step + inner ramp fitted to each ray (:func:`step_ramp_edges`: limb
       darkening, maria and cloud just inside the limb do not move it);
    4. the disc: a circle fitted to the *limb*. The lit part of any phase is bounded
       by the limb (a half circle from cusp to cusp) and the terminator, which always
       lies *inside* the disc; so the fit starts from the minimum enclosing circle and
       iteratively keeps only edge points on or outside the current circle, rejecting
       the terminator (:func:`limb_circle`);
    5. for a full disc (limb points all the way round) a Tukey-weighted circle through
       them all (:func:`robust_circle`); for a partial Moon a Tukey circle through the
       lit limb's points, refined by the limb-model fit where that agrees with it
       (the lit-part centroid of a half Moon is off by about 0.4 R). See
       docs/vision.md for the measured errors.

Colour mode (the paper's laboratory targets): the centroid (binary moments) of the
largest blob inside a configured HSV range (OpenCV ranges: H 0-179, S and V 0-255; a
hue range with ``low > high`` wraps through red).

Not-found reasons follow PHD2's rejection codes (:class:`Reason`).

Here: :func:`detect` and the Moon's stages (:func:`_detect_moon`). The pieces live in
their own modules of this package: ``frame`` (:class:`Window`, gray views, checks),
``detector_config`` (:class:`DetectorConfig`), ``detection`` (:class:`Detection`,
:class:`Reason`, :class:`BlurHint`), ``sky_model`` (the sky under a window),
``candidates`` (the Moon among the components), ``edge_points`` (first-moment limb
points), ``step_ramp`` (the step + ramp edge model and its compiled search switch),
``carried_blur`` (a tracker's blur checked), ``circle_fit`` (the circles through limb
points), ``lit_part`` (a circle's tests against the lit part), ``smear_estimate`` (the
blur by direction with the lit part's shape taken out), ``phase_correction`` (the
phase-bias corrected circle), ``colour_target`` (colour mode), ``order_stats`` and
``biweight`` (small shared statistics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi.candidates import _Candidate, _candidates, _pick_moon, _touches, outline
from skyhold.vision_pi.carried_blur import _blur_trials
from skyhold.vision_pi.circle_fit import (
    angular_coverage,
    circle_covariance,
    correlation_inflation,
    limb_circle,
    position_angles,
    robust_circle,
)
from skyhold.vision_pi.colour_target import _detect_colour
from skyhold.vision_pi.detection import (
    BlurHint,
    Detection,
    OuterBlur,
    PhaseHint,
    Reason,
    not_found,
)
from skyhold.vision_pi.detector_config import DetectorConfig, _radius_prior
from skyhold.vision_pi.disc_limb import conditional_weights, limb_weights, shading_fall
from skyhold.vision_pi.edge_blur import DirectionalBlur
from skyhold.vision_pi.edge_points import Edges, subpixel_edges
from skyhold.vision_pi.frame import (
    Frame,
    Window,
    check_frame,
    saturation_level,
    to_gray,
)
from skyhold.vision_pi.glow import lit_limb_glow, measure_glow
from skyhold.vision_pi.hull_start import CUSPS_ONLY_FRACTION, hull_circle
from skyhold.vision_pi.limb_model import LD_MAX, SIGMA_MAX, LimbModelFit, fit_limb_model
from skyhold.vision_pi.lit_part import (
    centroid_tolerance,
    disc_fill,
    phase_mismatch,
    terminator_deficit,
)
from skyhold.vision_pi.order_stats import _median, _quantile
from skyhold.vision_pi.outer_blur import carried_at, measure_outer_blur
from skyhold.vision_pi.phase_bias import phase_from_fill
from skyhold.vision_pi.phase_correction import _phase_corrected_circle
from skyhold.vision_pi.sky_model import SkyModel, _ring_drift, fit_sky
from skyhold.vision_pi.smear_estimate import EdgeEstimate, _crescent_smear, _smear_psf, _with_smear
from skyhold.vision_pi.smear_psf import Smear
from skyhold.vision_pi.step_ramp import (
    COMPILED_SEARCH,
    psf_sigma,
    step_ramp_blurs,
    step_ramp_edges,
    use_search,
    warm_up,
)

#: the detector's public API (the names the vision service, the tracker, the tests and
#: the benchmarks import from here; each is defined in its own module)
__all__ = [
    "COMPILED_SEARCH",
    "BlurHint",
    "Detection",
    "DetectorConfig",
    "PhaseHint",
    "Reason",
    "SkyModel",
    "Window",
    "check_frame",
    "detect",
    "not_found",
    "saturation_level",
    "to_gray",
    "use_search",
    "warm_up",
]


FloatArray = NDArray[np.float64]

_DEFAULT_CONFIG = DetectorConfig()
#: the glow check on the side opposite the lit direction only on a lit part filling at
#: least this much of its circle (gibbous)
GLOW_FLIPPED_MIN_FILL = 0.6
#: a glow the candidate grew into: its foot near or above the candidate's threshold (the
#: contour lies in the glow, which rises inwards from it), at least this part of it
GLOW_FOOT_MIN = 0.75
#: the lit-limb glow check's depth (px) before twice the limb's blur sigma is added
GLOW_LIT_DEPTH_PX = 3.0


def detect(
    frame: NDArray[np.generic],
    config: DetectorConfig = _DEFAULT_CONFIG,
    window: Window | None = None,
    expected_radius: float | None = None,
    sky: SkyModel | None = None,
    blur: BlurHint | None = None,
    phase: PhaseHint | None = None,
) -> Detection:
    """Find the target in ``frame`` (gray or BGR, uint8/uint16), searching ``window``
    (whole frame if None). ``expected_radius`` (px) enables the size-jump check.
    ``sky``: a sky fitted on an earlier frame (``Detection.sky``), used instead of a
    new fit when it covers the window and its outer ring still fits within
    ``sky_reuse_drift_sigma`` noise sigmas (else refitted). ``blur``: the blur of an
    earlier frame (``Detection.blur``), for the step + ramp edges without a search
    over blurs. ``phase``: a partial Moon's phase of an earlier frame
    (``Detection.phase``), used by the phase-bias correction without its refinement
    while the lit fill agrees with it (``phase_carry_fill``)."""
    problem = check_frame(frame)
    if problem:
        return not_found(Reason.CAMERA_ERROR, problem)
    if config.mode == "colour" and (frame.ndim != 3 or frame.shape[2] < 3):
        return not_found(Reason.CAMERA_ERROR, "colour mode needs a BGR frame")
    height, width = frame.shape[:2]
    used_roi = window is not None
    win = window if window is not None else Window(0, 0, width, height)
    if win.width < 8 or win.height < 8:
        win, used_roi = Window(0, 0, width, height), False
    crop = frame[win.y0 : win.y1, win.x0 : win.x1]
    if config.mode == "colour":
        return _detect_colour(crop, config, win, used_roi, width, height, expected_radius)
    return _detect_moon(
        to_gray(crop), config, win, used_roi, width, height, expected_radius, sky, blur, phase
    )


def _decimate(contour: FloatArray, n: int) -> FloatArray:
    """About ``n`` points evenly spread along the contour (all of them if fewer)."""
    if n <= 0 or contour.shape[0] <= n:
        return contour
    idx = np.linspace(0, contour.shape[0], n, endpoint=False).astype(np.int64)
    return contour[idx]


def _expected_disc(
    win: Window, width: int, height: int, expected_radius: float | None
) -> tuple[float, float, float] | None:
    """Where a tracking window expects the Moon (u, v, radius px in the window): at its
    centre (:meth:`Tracker.window` centres it on the last position), within 1.25
    radii + 4 px (the disc moves and its glow spreads); None when the window was
    clipped by the frame (its centre is not the last position) or no radius is known."""
    if expected_radius is None or not expected_radius > 0:
        return None
    if win.x0 == 0 or win.y0 == 0 or win.x1 == width or win.y1 == height:
        return None
    return ((win.width - 1) / 2.0, (win.height - 1) / 2.0, 1.25 * expected_radius + 4.0)


@dataclass(frozen=True)
class _Blob:
    """The Moon's candidate in the window: the sky-subtracted window ``signal`` (DN),
    the components' ``labels`` and the one picked (``cand``), its bounding ``box``
    (slices of the window) and its pixels there (``inside``), its peak over the noise
    (``snr``), its clipped pixels in the box (``on_sat``, ``n_sat`` of them), and its
    :func:`~skyhold.vision_pi.candidates.outline` (contour and centroid, px)."""

    signal: NDArray[np.float32]
    labels: NDArray[np.int32]
    cand: _Candidate
    box: tuple[slice, slice]
    inside: NDArray[np.bool_]
    snr: float
    on_sat: NDArray[np.bool_]
    n_sat: int
    outline: tuple[FloatArray, tuple[float, float]]


@dataclass(frozen=True)
class _FirstMoment:
    """The first-moment limb: the candidate's outer ``contour`` and binary ``centroid``
    (px, window), its minimum ``enclosing`` circle's centre with a radius ignoring the
    outermost 10 % of edge points (the refit's start), the ``rays`` through the
    decimated contour, the ``edges`` on them and those on the limb circle (``used``),
    that ``circle`` (u, v, r px), the limb's fall width ``blur`` (px) and the rays'
    ``reach`` (px) of the second pass."""

    contour: FloatArray
    centroid: tuple[float, float]
    enclosing: tuple[float, float, float]
    rays: FloatArray
    edges: Edges
    used: NDArray[np.bool_]
    circle: tuple[float, float, float]
    blur: float
    reach: float


@dataclass(frozen=True)
class _StepRamp:
    """The limb after the step + ramp edges: ``edges``, ``used`` and ``circle`` are the
    step + ramp ones where ``kept`` (they agreed with the first moment's), else the
    first moment's; ``first_moment`` = the first moment's (edges, used, circle) for a
    faint partial Moon's return to them. ``edge_sigma``, ``edge_blur``: the kept
    blur (NaN, None: not kept) and ``blur_checked`` (:attr:`BlurHint.checked`);
    ``prior_kept``: the carried round blur used as it came; ``prior_dir``: the
    carried directional blur used; ``sr_blur``: the search's round blur, kept or not;
    ``estimate``: how the kept points were measured; ``recentred``: the circle was kept
    by the recheck against the first moment's, which ``disagreed``."""

    edges: Edges
    used: NDArray[np.bool_]
    circle: tuple[float, float, float]
    first_moment: tuple[Edges, NDArray[np.bool_], tuple[float, float, float]]
    kept: bool = False
    edge_sigma: float = math.nan
    edge_blur: DirectionalBlur | None = None
    blur_checked: bool = False
    prior_kept: bool = False
    prior_dir: DirectionalBlur | None = None
    sr_blur: float = math.nan
    estimate: EdgeEstimate | None = None
    recentred: bool = False
    disagreed: bool = False


@dataclass(frozen=True)
class _Limb:
    """A circle (u, v, r px, window) and the limb points it went through
    (``limb_pts`` (N, 2) px, ``n_limb`` of them)."""

    u: float
    v: float
    r: float
    n_limb: int
    limb_pts: FloatArray

    @property
    def circle(self) -> tuple[float, float, float]:
        return self.u, self.v, self.r


@dataclass(frozen=True)
class _Shape:
    """Full disc or partial Moon: ``full``; ``theta`` the lit direction (rad) where a
    terminator was found in a full-looking disc (else None); ``limb`` the circle;
    ``pts`` every edge point (N, 2) px and ``edges``, ``used`` the edges in use (the
    first moment's again for a faint partial Moon: ``step_ramp`` False then);
    ``lit_fraction``: the lit part's fill of the circle (:func:`disc_fill`)."""

    full: bool
    theta: float | None
    limb: _Limb
    pts: FloatArray
    edges: Edges
    used: NDArray[np.bool_]
    step_ramp: bool
    lit_fraction: float


def _detect_moon(
    gray: Frame,
    cfg: DetectorConfig,
    win: Window,
    used_roi: bool,
    width: int,
    height: int,
    expected_radius: float | None,
    prior_sky: SkyModel | None = None,
    prior_blur: BlurHint | None = None,
    prior_phase: PhaseHint | None = None,
    recentre: bool = False,
    core_level: float | None = None,
) -> Detection:
    """Moon mode on the gray window (the module's docstring): the sky, the candidate,
    its first-moment and step + ramp limb, full disc or partial Moon, the lit limb's
    circle, its phase-bias correction or limb-model fit, then the final checks.
    ``recentre``: the frame's second fit (``step_ramp_recheck``); ``core_level``: the
    candidate's threshold (DN above the sky) on a fit again above a glow beyond the lit
    limb (``glow_core``)."""

    def _again(recentre_: bool, core_level_: float | None) -> Detection:
        """The frame fitted again (``step_ramp_recheck``, ``glow_core``)."""
        return _detect_moon(
            gray,
            cfg,
            win,
            used_roi,
            width,
            height,
            expected_radius,
            prior_sky,
            prior_blur,
            prior_phase,
            recentre_,
            core_level_,
        )

    expected = _expected_disc(win, width, height, expected_radius) if used_roi else None
    sky, surface = _window_sky(gray, cfg, win, prior_sky, expected)
    noise = max(sky.noise, cfg.noise_floor_dn)
    bg = float(surface[win.height // 2, win.width // 2])
    common: dict[str, object] = {
        "background": bg,
        "noise": noise,
        "window": win,
        "used_roi": used_roi,
        "sky": sky,
    }
    blob = _moon_blob(
        gray, surface, bg, noise, cfg, win, width, height, expected_radius, common, core_level
    )
    if isinstance(blob, Detection):
        return blob
    common["snr"] = blob.snr
    fm = _first_moment_limb(blob, cfg)
    sr = _step_ramp_limb(blob, fm, cfg, prior_blur, recentre)
    shape = _disc_or_partial(blob, fm, sr, cfg)
    limb, theta, method, sr_circle = _lit_limb_circle(blob, fm, shape, cfg, noise)
    smear: Smear | None = None
    phase_hint: PhaseHint | None = None
    outer: OuterBlur | None = None
    if method == "limb" and theta is not None and cfg.phase_bias and cfg.method != "moments":
        corrected, smear, phase_hint, outer = _phase_bias_circle(
            blob, fm, sr, limb, theta, shape.lit_fraction, cfg, noise, prior_blur, prior_phase
        )
        if corrected is not None:
            limb, method = corrected, "limb_phase"  # the limb model not after it
    if method == "limb" and cfg.limb_model and theta is not None:
        limb, method = _limb_model_circle(blob, fm, limb, theta, sr_circle, cfg)
    cu, cv, r = limb.circle
    if cfg.glow_core and theta is not None and method != "moments":
        # a circle out in a glow beyond the bright limb (its candidate's contour lay
        # there) has the limb's step well inside it on the lit side; or, on a gibbous
        # Moon, on the other side, where the glow flipped the lit direction and the
        # circle runs through the terminator there: taken where that side's step rises
        # higher than the lit side's (a gibbous terminator's ramp, seen from the dark
        # limb, has a glow ray's shape too but rises to less than the bright limb's
        # level; a crescent's is as sharp and as high as a limb: not there). Fitted
        # again on the candidate above that glow, once; refused if still so
        blur_px = sr.edge_sigma if math.isfinite(sr.edge_sigma) else fm.blur
        # a limb on the circle rises within a px or two of it; one rising more than
        # its blur's width (and the start's 2 px) inside it is off the circle
        depth = max(GLOW_LIT_DEPTH_PX + 2.0 * blur_px, cfg.glow_min_depth_fraction * r)
        glow = lit_limb_glow(blob.signal, (cu, cv, r), theta, depth)
        if (
            glow.rays < cfg.glow_lit_fraction * glow.of
            and shape.lit_fraction >= GLOW_FLIPPED_MIN_FILL
        ):
            flipped = lit_limb_glow(blob.signal, (cu, cv, r), theta + math.pi, depth)
            if flipped.top > glow.top:  # the side found dark is the brighter one
                glow = flipped
        if glow.rays >= cfg.glow_lit_fraction * glow.of:
            if core_level is None and glow.foot >= GLOW_FOOT_MIN * cfg.detect_sigma * noise:
                return _again(recentre, glow.core_level(cfg.glow_core_fraction))
            # still there, or no glow above the candidate's threshold for it to have
            # grown into (the circle is off the limb for another reason)
            return not_found(
                Reason.NO_CANDIDATE,
                f"limb off its circle: the limb's step inside it on {glow.rays} of "
                f"{glow.of} lit rays",
                **common,
            )
    refused = _refusal(fm.contour, limb, method, cfg, expected_radius, common)
    if refused is not None:
        return refused
    if sr.disagreed and not recentre and cfg.step_ramp_recheck and method in ("limb", "limb_model"):
        # a partial Moon whose phase-bias correction declined, from a first-moment circle
        # the step + ramp one disagreed with: the frame again from the step + ramp circle
        # re-measured on its own centre (``step_ramp_recheck``)
        return _again(True, core_level)
    return Detection(
        found=True,
        u=cu + win.x0,
        v=cv + win.y0,
        radius=r,
        reason=Reason.OK,
        method=method,
        limb_points=limb.n_limb,
        blur=BlurHint(sr.edge_sigma, sr.edge_blur, sr.blur_checked, smear, outer),
        phase=phase_hint if method == "limb_phase" else None,
        **common,  # type: ignore[arg-type]
    )


def _window_sky(
    gray: Frame,
    cfg: DetectorConfig,
    win: Window,
    prior_sky: SkyModel | None,
    expected: tuple[float, float, float] | None,
) -> tuple[SkyModel, NDArray[np.float32]]:
    """The window's sky and its surface (DN): ``prior_sky`` where it covers the window
    and its outer ring still fits (``sky_reuse_drift_sigma``), else fitted afresh with
    a tracking window's ``expected`` disc (u, v, radius px in the window) left out."""
    surface: NDArray[np.float32] | None = None
    sky = prior_sky
    if sky is not None and sky.covers(win):
        surface = sky.surface_on(win.x0, win.y0, win.width, win.height)
        drift = _ring_drift(gray, surface)
        if not abs(drift) <= cfg.sky_reuse_drift_sigma * max(sky.noise, cfg.noise_floor_dn):
            surface = None
    if surface is None or sky is None:
        sky = replace(
            fit_sky(
                gray,
                cfg.sky_tile_samples,
                cfg.sky_quadratic_min_tiles,
                expected,
            ),
            x0=win.x0,
            y0=win.y0,
        )
        surface = sky.surface()
    return sky, surface


def _moon_blob(
    gray: Frame,
    surface: NDArray[np.float32],
    bg: float,
    noise: float,
    cfg: DetectorConfig,
    win: Window,
    width: int,
    height: int,
    expected_radius: float | None,
    common: dict[str, object],
    core_level: float | None = None,
) -> _Blob | Detection:
    """The Moon's candidate above ``detect_sigma`` noise sigmas (``bg``, ``noise`` DN),
    or the not-found :class:`Detection` (with ``common``'s fields) that refuses the
    frame: a saturated sky, nothing above the threshold, too faint, touching the
    frame's or the window's border, saturated, too small."""
    sat = saturation_level(gray, cfg)
    if bg + cfg.detect_sigma * noise >= sat:
        return not_found(Reason.SATURATED, "background at the saturated level", **common)
    signal = gray.astype(np.float32)
    signal -= surface  # sky-subtracted DN
    level = cfg.detect_sigma * noise
    if core_level is not None:
        level = max(level, core_level)
    mask = (signal > np.float32(level)).view(np.uint8)
    labels, cands = _candidates(mask, cfg.min_area_px)
    if not cands:
        return not_found(
            Reason.NO_CANDIDATE, f"nothing {cfg.detect_sigma:g} sigma above the sky", **common
        )
    cand = _pick_moon(labels, cands, signal, expected_radius)
    shape: tuple[FloatArray, tuple[float, float]] | None = None
    if cfg.glow_core:
        labels, cand, shape = _glow_core(signal, labels, cand, cfg)
    box = (slice(cand.y0, cand.y0 + cand.h), slice(cand.x0, cand.x0 + cand.w))
    inside = labels[box] == cand.label
    peak = float(signal[box][inside].max())
    snr = peak / noise
    kw = {**common, "snr": snr}
    if snr < cfg.min_snr or peak < cfg.min_contrast:
        return not_found(Reason.TOO_FAINT, f"peak {peak:.1f} DN, snr {snr:.1f}", **kw)
    on_frame_edge, on_window_edge = _touches(cand, win, width, height, cfg.edge_margin_px)
    if on_frame_edge:
        return not_found(Reason.TOUCHING_EDGE, "candidate touches the frame border", **kw)
    if on_window_edge:
        return not_found(Reason.TOUCHING_EDGE, "candidate touches the tracking window", **kw)
    on_sat = inside & (gray[box] >= sat)  # the Moon's clipped pixels
    n_sat = int(np.count_nonzero(on_sat))
    if n_sat > cfg.max_saturated_fraction * cand.area:
        return not_found(Reason.SATURATED, f"{n_sat} of {cand.area} px saturated", **kw)
    if 0.5 * max(cand.w, cand.h) < cfg.min_radius_px:
        return not_found(Reason.TOO_SMALL, f"{cand.w}x{cand.h} px", **kw)
    if shape is None:
        shape = outline(inside, (cand.x0, cand.y0))
    return _Blob(signal, labels, cand, box, inside, snr, on_sat, n_sat, shape)


def _glow_core(
    signal: NDArray[np.float32], labels: NDArray[np.int32], cand: _Candidate, cfg: DetectorConfig
) -> tuple[NDArray[np.int32], _Candidate, tuple[FloatArray, tuple[float, float]] | None]:
    """The candidate cut above the glow its contour lies in (``glow_core``): the largest
    component of its pixels above the core level (its outline None: not measured), or
    as it is, with its outline."""
    box = (slice(cand.y0, cand.y0 + cand.h), slice(cand.x0, cand.x0 + cand.w))
    shape = outline(labels[box] == cand.label, (cand.x0, cand.y0))
    depth = max(cfg.glow_min_depth_px, cfg.glow_min_depth_fraction * 0.5 * max(cand.w, cand.h))
    # every fourth ray first: a glow on 90 % of the rays has it on more than 0.65 of those
    glow = measure_glow(signal, *shape, depth, prescreen=cfg.glow_ray_fraction - 0.25)
    if glow is None or glow.rays < cfg.glow_ray_fraction * glow.of:
        return labels, cand, shape
    level = np.float32(glow.core_level(cfg.glow_core_fraction))
    mask = ((labels == cand.label) & (signal > level)).view(np.uint8)
    core_labels, cores = _candidates(mask, cfg.min_area_px)
    if not cores:
        return labels, cand, shape
    return core_labels, cores[0], None


def _first_moment_limb(blob: _Blob, cfg: DetectorConfig) -> _FirstMoment:
    """The first-moment limb points on rays through the candidate's contour and the
    limb circle through them (from the enclosing circle; from the hull's circle where
    that one holds only the cusps: ``hull_start``), measured again on rays from that
    circle's centre with a reach and window that follow the limb's blur."""
    signal, snr = blob.signal, blob.snr
    # the candidate's contour and sub-pixel centroid, in window coordinates
    contour, centroid = blob.outline
    (eu, ev), _ = cv2.minEnclosingCircle(contour.astype(np.float32))
    # a faint Moon's edges are noisy: more of its contour's points average them down
    rays = _decimate(contour, cfg.ray_count(snr, contour.shape[0]))
    edges = subpixel_edges(signal, rays, centroid, reach=cfg.edge_reach_px)
    pts = edges.points if len(edges) >= 8 else rays
    # start: the enclosing circle's centre, and a radius that ignores the outermost
    # 10 % of edge points (noise); the limb is at least half of the edge points
    er = _quantile(np.hypot(pts[:, 0] - eu, pts[:, 1] - ev), 0.9)
    cu, cv, r, used = limb_circle(pts, (float(eu), float(ev), er))
    if cfg.hull_start and int(used.sum()) < CUSPS_ONLY_FRACTION * pts.shape[0]:
        # a circle through the cusps alone (a short lit limb's enclosing circle lies
        # inside it): again from the circle through the edge points' hull (hull_start)
        start = hull_circle(pts)
        if start is not None:
            alt = limb_circle(pts, start)
            if int(alt[3].sum()) > int(used.sum()):
                cu, cv, r, used = alt
    # second pass: rays from the disc centre cross the limb at right angles; the
    # reach and window follow the blur measured on the limb
    blur = 1.0
    if len(edges) >= 8:
        blur = _median(edges.sigma[used])
    reach = max(cfg.edge_reach_px, 2.0 + 4.0 * blur)
    # ... unless the first pass already had them: rays from a centroid at the circle's
    # centre (a full disc) and a reach and window the blur fits in
    redo = (
        len(edges) < 8
        or math.hypot(centroid[0] - cu, centroid[1] - cv) > 0.05 * r
        or reach > cfg.edge_reach_px + 1.0
        or 2.5 * blur > 3.0
    )
    if redo:
        edges2 = subpixel_edges(
            signal, rays, (cu, cv), reach=reach, half_window=max(3.0, 2.5 * blur)
        )
        if len(edges2) >= 8:
            edges = edges2
            cu, cv, r, used = limb_circle(edges.points, (cu, cv, r))
            blur = _median(edges.sigma[used])
    return _FirstMoment(
        contour, centroid, (float(eu), float(ev), er), rays, edges, used, (cu, cv, r), blur, reach
    )


def _step_ramp_limb(
    blob: _Blob,
    fm: _FirstMoment,
    cfg: DetectorConfig,
    prior_blur: BlurHint | None,
    recentre: bool,
) -> _StepRamp:
    """The edges by the step + ramp profile model (maria, limb darkening and cloud just
    inside the limb move the first-moment edges, by -0.8..+0.3 px round a disc at
    r = 20 px), on the same rays from the first moment's circle's centre; below
    ``low_snr`` the step alone (the noise of three linear parameters outweighs that
    bias there). Kept where most limb rays fit and their circle agrees with the first
    moment's (or, on the frame's second fit ``recentre``, comes back to itself when
    measured again from its own centre)."""
    signal, snr, rays = blob.signal, blob.snr, fm.rays
    edges, used, blur = fm.edges, fm.used, fm.blur
    cu, cv, r = fm.circle
    out = _StepRamp(edges, used, fm.circle, (edges, used, fm.circle))
    if not (cfg.step_ramp_edges and len(edges) >= 8):
        return out
    sr_blur = math.nan  # the step + ramp search's round blur, kept or not
    recentred = False  # the step + ramp circle kept against the first moment's (recheck)
    disagreed = False  # ... which it disagreed with
    blurs = step_ramp_blurs(blur)
    sr_args = {
        "reach": max(cfg.edge_reach_px, 2.0 + 4.0 * blurs[-1]),
        "search_on": edges.points[used] if int(used.sum()) >= 8 else None,
        "full_model": snr >= cfg.low_snr,
        "median_choice": cfg.blur_median,
        # below low_snr the step alone's per-direction best blurs scatter by a
        # trial step or more with the noise: a round PSF reads as anisotropic
        # (0.4-0.7 on faint crescents under a round 1.9-2.9 px blur), and the
        # smear or ellipse it implies moves the phase-bias correction by 3-5 px
        "directional_fit": snr >= cfg.low_snr or cfg.directional_low_snr,
        "pixel_floor": cfg.directional_pixel_floor,
    }
    tried, prior_dir = _blur_trials(prior_blur, blurs, signal, rays, (cu, cv), sr_args)
    prior_kept = prior_blur is not None and prior_dir is None and tried == (prior_blur.edge_sigma,)
    out = replace(out, prior_kept=prior_kept, prior_dir=prior_dir)
    sr_edges, sr_sigma, sr_dir = step_ramp_edges(
        signal,
        rays,
        (cu, cv),
        tried,
        directional=prior_dir,
        **sr_args,  # type: ignore[arg-type]
    )
    sr_call = (tried, (cu, cv))
    wider = tuple(b for b in blurs if b > sr_sigma and b >= blur)
    if 2 * len(sr_edges) < int(used.sum()) and wider:
        # most rays failed at the blur that fitted the search's rays best: a blur
        # narrower than the limb's (maria and the Lommel-Seeliger rim sharpen a few
        # profiles; 1.1 px chosen for 2.4, 12 of 64 rays fitted); the first
        # moment's width is a lower bound of the blur (the window truncates it),
        # so search again at or above it
        sr_edges, sr_sigma, sr_dir = step_ramp_edges(
            signal,
            rays,
            (cu, cv),
            wider,
            **sr_args,  # type: ignore[arg-type]
        )
        sr_call = (wider, (cu, cv))
    # most limb rays must fit (a blur far wider than measured fits few)
    if not (len(sr_edges) >= 8 and 2 * len(sr_edges) >= int(used.sum())):
        return out
    if sr_dir is None:
        sr_blur = sr_sigma
    su, sv, sr, sr_used = limb_circle(sr_edges.points, (cu, cv, r))
    agrees = math.hypot(su - cu, sv - cv) <= max(1.0, 0.05 * r)
    disagreed = not agrees
    if not agrees and recentre:
        # the two circles disagree, and the first moment's can be the one off
        # (its window truncates a wide blur: 2.8 px off on a gibbous Moon under
        # 2.9 px, the step + ramp's 0.8; a faint crescent's noisy first moments:
        # 6.6 px off, 0.4): the rays' directions follow the first-moment centre,
        # so the step + ramp edges again on rays from their own circle's centre,
        # at the blur chosen, until the circle comes back to itself (two or
        # three passes: it moved 0.73, then 0.02 px); one that keeps moving with
        # its rays' centre, or loses most rays, is not the limb's. Only on the
        # frame's second fit (``recentre``, below): at the gibbous phase both
        # circles (through limb and terminator) are often 1-6 px off here and
        # the phase-bias correction recovers from the first moment's; keeping
        # the step + ramp circle on every disagreement moved 11 held-out frames
        # both ways (2 into their bound, 3 out of it)
        for _ in range(cfg.step_ramp_recheck_passes):
            re_edges, _, _ = step_ramp_edges(
                signal,
                rays,
                (su, sv),
                (sr_sigma,) if sr_dir is None else sr_call[0],
                directional=sr_dir,
                **sr_args,  # type: ignore[arg-type]
            )
            if len(re_edges) < 8 or 2 * len(re_edges) < int(used.sum()):
                break
            qu, qv, qr, q_used = limb_circle(re_edges.points, (su, sv, sr))
            moved = math.hypot(qu - su, qv - sv)
            sr_call = (sr_call[0], (su, sv))
            sr_edges, sr_used = re_edges, q_used
            su, sv, sr = qu, qv, qr
            if moved <= cfg.step_ramp_recheck_px:
                agrees = recentred = True
                break
    out = replace(out, sr_blur=sr_blur, recentred=recentred, disagreed=disagreed)
    if not agrees:
        return out
    return replace(
        out,
        edges=sr_edges,
        used=sr_used,
        circle=(su, sv, sr),
        kept=True,
        edge_sigma=sr_sigma,
        edge_blur=sr_dir,
        blur_checked=prior_kept and sr_sigma == tried[0],
        estimate=EdgeEstimate(  # the blur it chose, or the directional's range
            (sr_sigma,) if sr_dir is None else sr_call[0],
            float(sr_args["reach"]),  # type: ignore[arg-type]
            bool(sr_args["full_model"]),
            sr_dir,
            sr_edges,
            sr_call[1],
        ),
    )


def _disc_or_partial(blob: _Blob, fm: _FirstMoment, sr: _StepRamp, cfg: DetectorConfig) -> _Shape:
    """Full disc or partial Moon: limb points all round (either estimator's) or a lit
    part that fills the circle, with the lit centroid at its centre; a faint partial
    Moon goes back to its first-moment edges (the limb model does better there); a
    full-looking disc with a terminator's deficit (and the step heights falling
    towards it) is gibbous: its circle through the limb side alone."""
    rays, centroid, blur, snr = fm.rays, fm.centroid, fm.blur, blob.snr
    edges, used, step_ramp = sr.edges, sr.used, sr.kept
    cu, cv, r = sr.circle
    pts = edges.points if len(edges) >= 8 else rays
    n_limb = int(used.sum())
    limb_pts = pts[used]
    on = np.abs(np.hypot(pts[:, 0] - cu, pts[:, 1] - cv) - r) < max(1.0, 0.02 * r)
    # full: limb points all round, and the lit part's centroid at the circle's centre
    # (a gibbous Moon's terminator can pass for limb within the on-circle tolerance)
    covered = pts[on]
    if step_ramp:  # a direction where either estimator finds the limb (the model drops
        # rays it cannot fit: a dim mare at the limb)
        fm_points = sr.first_moment[0].points
        fm_on = np.abs(np.hypot(fm_points[:, 0] - cu, fm_points[:, 1] - cv) - r) < max(
            1.0, 0.02 * r
        )
        covered = np.concatenate([covered, fm_points[fm_on]])
    # ... or the lit part fills the circle (a dim mare on the limb leaves a gap in
    # the limb points, not in the lit area; a gibbous Moon near full that passes is
    # then found by its terminator's deficit below)
    lit_fraction = disc_fill(fm.contour, cu, cv, r)
    blur_px = sr.edge_sigma if math.isfinite(sr.edge_sigma) else blur
    full = (
        angular_coverage(covered, cu, cv) > cfg.full_disc_coverage
        or lit_fraction >= cfg.full_disc_fill
    ) and math.hypot(centroid[0] - cu, centroid[1] - cv) <= centroid_tolerance(r, blur_px)
    if not full and step_ramp and snr < cfg.low_snr:
        # a faint partial Moon: the limb model (every band pixel) does better than a
        # circle through the step-only edges (under-exposed half Moons at 640x480:
        # 0.54 against 0.15 px); back to the first-moment edges and circle
        fm_edges0, fm_used0, fm_circle0 = sr.first_moment
        if sr.recentred:
            # ... not the first-moment circle found off above: its edges again, on rays
            # from the step + ramp circle's centre
            fm_edges = subpixel_edges(
                blob.signal, rays, (cu, cv), reach=fm.reach, half_window=max(3.0, 2.5 * blur)
            )
            if len(fm_edges) >= 8:
                fu, fv, fr, f_used = limb_circle(fm_edges.points, (cu, cv, r))
                fm_edges0, fm_used0, fm_circle0 = fm_edges, f_used, (fu, fv, fr)
        edges, used, (cu, cv, r) = fm_edges0, fm_used0, fm_circle0
        step_ramp = False
        pts = edges.points if len(edges) >= 8 else rays
        n_limb, limb_pts = int(used.sum()), pts[used]
    theta: float | None = None
    if full and cfg.method != "moments":
        # ... and no terminator hidden in the circle: near full phase it lies less
        # than a pixel inside, a circle through it moves to the lit side (1.7 px at
        # 20 deg, r = 40 px); found as a significant inward cos^2 deficit (10 sigma:
        # maria at the limb of a full Moon reach 9 sigma, either sign)
        d, d_sigma, dark, _ = terminator_deficit(pts[on], cu, cv, r)
        gibbous = d > max(cfg.gibbous_min_deficit_px, cfg.gibbous_deficit_sigma * d_sigma)
        if gibbous and len(edges) >= 8:
            # ... with the step heights falling towards it, as at a terminator (cos i
            # -> 0 there under any law; maria that move limb points inward do not
            # lower the heights in the terminator's cos^2 shape: disc_limb.shading_fall)
            fall, fall_sigma = shading_fall(edges.inner[on], pts[on], cu, cv, dark)
            gibbous = fall > cfg.gibbous_shading_sigma * fall_sigma
        if gibbous:
            full = False
            theta = dark + math.pi
            ang = np.arctan2(pts[:, 1] - cv, pts[:, 0] - cu) - dark
            limb_side = np.cos(ang) < 0.25  # the deficit there is < 6 % of d
            if int(limb_side.sum()) >= 8:
                cu, cv, r, used_half = limb_circle(pts[limb_side], (cu, cv, r))
                n_limb, limb_pts = int(used_half.sum()), pts[limb_side][used_half]
    limb = _Limb(cu, cv, r, n_limb, limb_pts)
    return _Shape(full, theta, limb, pts, edges, used, step_ramp, lit_fraction)


def _lit_limb_circle(
    blob: _Blob, fm: _FirstMoment, shape: _Shape, cfg: DetectorConfig, noise: float
) -> tuple[_Limb, float | None, str, bool]:
    """The circle through the limb: a full disc's Tukey circle through all its step +
    ramp points (or its intensity moments, ``method="moments"``); a partial Moon's
    through the lit limb (the half circle towards the lit centroid, refitted from the
    enclosing circle where the centroid sits at the centre), then its Tukey circle
    through the step + ramp points of the whole lit limb. Returns (the circle, the lit
    direction theta rad or None, the method, whether that Tukey circle was kept)."""
    signal, cand, labels = blob.signal, blob.cand, blob.labels
    centroid, blur, enclosing = fm.centroid, fm.blur, fm.enclosing
    full, theta, pts, edges, step_ramp = (
        shape.full,
        shape.theta,
        shape.pts,
        shape.edges,
        shape.step_ramp,
    )
    cu, cv, r = shape.limb.circle
    n_limb, limb_pts = shape.limb.n_limb, shape.limb.limb_pts
    method = "disc" if full else "limb"
    # the lit part of any phase spans the disc's diameter along the cusps' line (less
    # only where thin cusps fall below the threshold): no circle may be wider
    r_max = 0.5 * max(cand.w, cand.h) + 2.0 + 2.0 * blur
    # nor may it be narrower than the lit part's enclosing circle: such a first circle
    # runs between limb and terminator (``lit_direction_check``)
    narrow = cfg.lit_direction_check and r < cfg.lit_check_enclosing * enclosing[2]
    if full and cfg.method != "moments" and step_ramp:
        # the disc: a Tukey-weighted circle through all the step + ramp limb points,
        # each also weighted by its squared step height (inverse variance; a mare at
        # or just inside the limb lowers the step and biases the edge outward)
        su, sv, sr, sel = robust_circle(pts, (cu, cv, r), prior=limb_weights(edges.inner))
        if cfg.disc_conditional_weights:
            # ... then by the inverse of each point's expected squared residual given
            # its height: its edge and height move together (disc_limb)
            res = np.hypot(pts[:, 0] - su, pts[:, 1] - sv) - sr
            prior = conditional_weights(edges.inner, res, sel)
            if prior is not None:
                su, sv, sr, sel = robust_circle(pts, (su, sv, sr), prior=prior)
        if math.hypot(su - cu, sv - cv) <= 1.0:
            cu, cv, r = su, sv, sr
            n_limb, limb_pts = int(sel.sum()), pts[sel]
    if cfg.method == "moments":
        cu, cv = _intensity_moments(signal, cu, cv, r, noise)
        method = "moments"
    if (
        not full
        and theta is None
        and cfg.method != "moments"
        and math.hypot(centroid[0] - cu, centroid[1] - cv) < 0.05 * r
    ):
        # a partial Moon's lit centroid lies >= 0.05 r from its centre beyond 28 deg
        # from full (4 r (1 - cos a) / (3 pi); within 25 deg the disc test above takes
        # it): a centroid at the centre means a circle between limb and terminator (a
        # 45 deg gibbous Moon under 2 px blur: r 18.2 for 20.2, its lit direction then
        # noise, 8.4 px off); refit from the enclosing circle with a tolerance that only
        # shrinks
        su, sv, sr, s_used = limb_circle(pts, enclosing, shrink_only=True)
        if int(s_used.sum()) >= 8:
            cu, cv, r = su, sv, sr
            n_limb, limb_pts = int(s_used.sum()), pts[s_used]
    if not full and theta is None and cfg.method != "moments":
        # the lit limb is the half circle centred on the direction of the lit part's
        # centroid; beyond +-90 deg lies the terminator (close to the limb for a
        # gibbous Moon, so the residual test alone cannot reject it near the cusps)
        for _ in range(2):
            off = math.hypot(centroid[0] - cu, centroid[1] - cv)
            if not off > max(0.05, 0.003 * r):
                break
            theta = math.atan2(centroid[1] - cv, centroid[0] - cu)
            if narrow:
                theta = _lit_side(theta, pts, edges, (cu, cv))
            ang = position_angles(pts, (cu, cv), theta)
            arc = pts[np.abs(ang) < math.radians(cfg.limb_half_arc_deg)]
            if arc.shape[0] < 8:
                break
            pu, pv = cu, cv
            au, av, ar, used_arc = limb_circle(arc, (cu, cv, r))
            if not (ar <= r_max and abs(ar - r) <= 0.15 * r):
                # wider than the lit part can be, or 15 % off the circle through the
                # limb points all round (which rejected the terminator): maria or a
                # cloud edge on the arc, not the limb
                break
            cu, cv, r = au, av, ar
            n_limb = int(used_arc.sum())
            limb_pts = arc[used_arc]
            if math.hypot(cu - pu, cv - pv) < 0.01 * off:
                break  # the lit direction would move < 0.6 deg: the same arc again
    step_ramp_circle = False
    if method == "limb" and theta is not None and step_ramp:
        # a partial Moon: a Tukey circle through the step + ramp points of the whole lit
        # limb (the arc above leaves its centre uncertain along the lit direction):
        # every point within ``step_ramp_half_arc_deg`` of the lit direction whose
        # model window lies on the lit part (the Moon lit ``depth`` px inside it
        # along the ray: not near a cusp, where the terminator closes in)
        depth = 2.0 * float(edges.sigma.max()) + 3.0
        dx, dy = pts[:, 0] - cu, pts[:, 1] - cv
        ang = position_angles(pts, (cu, cv), theta)
        dist = np.maximum(np.hypot(dx, dy), 1e-9)
        scale = np.maximum(r - depth, 0.0) / dist
        ix = np.rint(cu + dx * scale).astype(np.int64)
        iy = np.rint(cv + dy * scale).astype(np.int64)
        h, w = labels.shape
        inside_ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        lit_deep = np.zeros(pts.shape[0], dtype=bool)
        lit_deep[inside_ok] = labels[iy[inside_ok], ix[inside_ok]] == cand.label
        arc_pts = pts[(np.abs(ang) < math.radians(cfg.step_ramp_half_arc_deg)) & lit_deep]
        if arc_pts.shape[0] >= 16:
            su, sv, sr, sel = robust_circle(arc_pts, (cu, cv, r))
            if math.hypot(su - cu, sv - cv) <= max(2.0, 0.05 * r) and int(sel.sum()) >= 8:
                cu, cv, r = su, sv, sr
                n_limb, limb_pts = int(sel.sum()), arc_pts[sel]
                step_ramp_circle = True
    return _Limb(cu, cv, r, n_limb, limb_pts), theta, method, step_ramp_circle


def _lit_side(theta: float, pts: FloatArray, edges: Edges, centre: tuple[float, float]) -> float:
    """The lit direction ``theta`` (rad), or the edges' bright side where it points
    more than 90 deg away from it: the direction from ``centre`` of the edge points
    weighted by their inside level above the median (the lit limb's inside is bright,
    the terminator's falls to the sky). A circle between limb and terminator can have
    its centre beyond the lit centroid and flip the centroid's direction (JPEG blocks on
    a 45 deg gibbous Moon at 640x480: 7.5 px off, session 18)."""
    if len(edges) != pts.shape[0] or len(edges) < 8:
        return theta
    dx, dy = pts[:, 0] - centre[0], pts[:, 1] - centre[1]
    d = np.maximum(np.hypot(dx, dy), 1e-9)
    w = np.maximum(edges.inner - float(np.median(edges.inner)), 0.0)
    su, sv = float((w * dx / d).sum()), float((w * dy / d).sum())
    if su == 0.0 and sv == 0.0:
        return theta
    bright = math.atan2(sv, su)
    if abs((theta - bright + math.pi) % (2.0 * math.pi) - math.pi) > 0.5 * math.pi:
        return bright
    return theta


def _phase_bias_circle(
    blob: _Blob,
    fm: _FirstMoment,
    sr: _StepRamp,
    limb: _Limb,
    theta: float,
    lit_fraction: float,
    cfg: DetectorConfig,
    noise: float,
    prior_blur: BlurHint | None,
    prior_phase: PhaseHint | None = None,
) -> tuple[_Limb | None, Smear | None, PhaseHint | None, OuterBlur | None]:
    """A partial Moon's circle through step + ramp limb points corrected for the blur's
    bias on each ray, measured by the same estimator on a noise-free model of the lit
    part (module phase_bias: the strip between limb and terminator), with the PSF's
    smear where the blur differs by direction (carried, or measured here; a crescent's
    also where the search resolved none). ``prior_phase``: a carried phase, used
    without the model's refinement through the lit area where this frame's fill
    agrees with it (``phase_carry_fill``). Returns (the corrected circle, None where
    the correction declined; the smear used; the phase used, for the next frame: the
    carried hint itself where it was used; the outer-fall blur by direction used,
    measured or a tracker's carried one, None where not measured)."""
    signal, rays, snr, cand = blob.signal, fm.rays, blob.snr, blob.cand
    cu, cv, r = limb.circle
    edge_sigma, blur = sr.edge_sigma, fm.blur
    smear: Smear | None = None
    phase = phase_from_fill(lit_fraction)  # rad, from the lit part's share of the disc
    carried = (
        prior_phase is not None and abs(lit_fraction - prior_phase.fill) <= cfg.phase_carry_fill
    )
    sr_estimate = sr.estimate
    if sr_estimate is None:  # no step + ramp limb: its edges from this circle
        blur_e = edge_sigma if math.isfinite(edge_sigma) else blur
        if (
            cfg.disagreed_sr_blur
            and not math.isfinite(edge_sigma)
            and math.isfinite(sr.sr_blur)
            and phase > math.radians(cfg.crescent_smear_phase_deg)
            and snr >= cfg.low_snr
        ):
            # a crescent whose step + ramp circle disagreed: that estimator is the
            # one run here, at the blur its own search fitted (the first moment's
            # width is truncated by its window on the thin lit band: 1.55-1.92 px
            # for 2.4-3.0; not on gibbous Moons, whose first moment is not, and
            # where the search's blur moved 3 held-out frames out of bound; nor
            # below low_snr, where the search fits the step alone, whose blur is
            # low: 0.39-0.76 px for 0.86-1.35 on faint crescents, 0.5-1.6 px off)
            blur_e = sr.sr_blur
        sr_estimate = EdgeEstimate(
            (blur_e,), max(cfg.edge_reach_px, 2.0 + 4.0 * blur_e), snr >= cfg.low_snr
        )
    if cfg.smear_psf and sr_estimate.directional is not None:
        # the phase-bias model's PSF as a straight smear where the blur differs by
        # direction: carried with a carried directional blur, else measured
        if prior_blur is not None and sr.prior_dir is not None:
            smear = prior_blur.smear
        else:
            smear = _smear_psf(
                signal,
                rays,
                (cu, cv, r),
                theta,
                phase,
                sr_estimate.directional.mean_sigma,
                sr_estimate.reach,
                sr_estimate.full_model,
                math.radians(cfg.step_ramp_half_arc_deg),
                robust=cfg.smear_robust,
                fall_mid=cfg.smear_fall_mid,
            )
    elif (
        cfg.smear_psf
        and cfg.crescent_smear
        and sr_estimate.full_model
        and phase > math.radians(cfg.crescent_smear_phase_deg)
    ):
        if not sr.prior_kept:  # the frame's own search ran (not a carried round blur)
            sr_estimate, smear = _crescent_smear(
                signal,
                rays,
                (cu, cv, r),
                theta,
                phase,
                sr_estimate,
                math.radians(cfg.step_ramp_half_arc_deg),
                fall_mid=cfg.smear_fall_mid,
            )
        elif cfg.crescent_smear_carry and prior_blur is not None and prior_blur.smear is not None:
            # the carried round blur kept: the smear measured with it, carried too
            sr_estimate, smear = _with_smear(sr_estimate, prior_blur.smear)
    if carried and prior_phase is not None:
        # the model's phase refined on an earlier frame (the smear's estimate above
        # stays on the fill's, as without a carried phase)
        phase = prior_phase.phase  # rad
    clipped = (cand.x0, cand.y0, blob.on_sat) if cfg.phase_bias_clip and blob.n_sat else None
    psf_shape = None
    outer: OuterBlur | None = None
    if (
        cfg.outer_blur
        and sr_estimate.directional is None
        and smear is None
        and clipped is None
        and sr_estimate.full_model
        and phase <= math.radians(cfg.outer_blur_max_phase_deg)
        and sr_estimate.sigmas[0] >= cfg.outer_blur_min_sigma_px
    ):
        # a PSF's anisotropy under the search's resolution, from the outer fall:
        # a tracker's carried one with its carried blur, its shape at this frame's
        # blur (the PSF's shape holds over seconds); at the tracker's blur refit
        # (a hint without a blur) measured again, the carried shape kept where the
        # new measure does not resolve one (its z is noisy: a gibbous astig Moon's
        # refits read 3.2 and 1.6 after 9.5 on the first frame)
        prior_outer = prior_blur.outer if prior_blur is not None else None
        if (
            prior_outer is not None
            and prior_blur is not None
            and math.isfinite(prior_blur.edge_sigma)
        ):
            outer = carried_at(prior_outer, sr_estimate.sigmas[0])
        else:
            outer = measure_outer_blur(
                signal,
                rays,
                (cu, cv, r),
                theta,
                phase,
                sr_estimate,
                math.radians(cfg.step_ramp_half_arc_deg),
                cfg.outer_blur_min_z,
            )
            if outer.blur is None and prior_outer is not None and prior_outer.blur is not None:
                outer = carried_at(prior_outer, sr_estimate.sigmas[0])
        psf_shape = outer.blur
        if psf_shape is not None:
            sr_estimate = replace(sr_estimate, edges=None, centre=None, directional=psf_shape)
    pc = _phase_corrected_circle(
        signal,
        rays,
        (cu, cv, r),
        theta,
        phase,
        sr_estimate,
        math.radians(cfg.step_ramp_half_arc_deg),
        (
            float(cand.area),
            _quantile(signal[blob.box][blob.inside].astype(np.float64), 0.9),
            cfg.detect_sigma * noise,
        ),
        radius_prior=_radius_prior(cfg),
        clipped=clipped,
        sector_law=cfg.phase_bias_law,
        smear=smear,
        phase_known=carried,
        psf_shape=psf_shape,
    )
    if pc is None:
        return None, smear, None, outer
    pu, pv, pr, limb_pts, used_phase = pc
    hint = prior_phase if carried else PhaseHint(used_phase, lit_fraction)
    return _Limb(pu, pv, pr, int(limb_pts.shape[0]), limb_pts), smear, hint, outer


def _limb_model_circle(
    blob: _Blob,
    fm: _FirstMoment,
    limb: _Limb,
    theta: float,
    independent: bool,
    cfg: DetectorConfig,
) -> tuple[_Limb, str]:
    """The limb circle refined by the limb model's fit (:func:`fit_limb_model`, on the
    band of pixels round the lit limb; a second pass on the first's circle) where it
    agrees with the circle (:func:`_model_agrees`; ``independent``: that circle was
    the step + ramp Tukey circle). Returns (the circle, ``"limb_model"`` where the
    model's, else ``"limb"``); the limb points stay the circle's."""
    signal, cand = blob.signal, blob.cand
    cu, cv, r = limb.circle
    limb_pts, method = limb.limb_pts, "limb"
    prior = _radius_prior(cfg)
    lit = blob.labels == cand.label
    sig0 = psf_sigma(fm.blur)
    band = max(4.0, 3.0 * sig0)
    su, sv, sr = cu, cv, r
    start_blur = (sig0, 0.3)
    circle, guard = (cu, cv, r), circle_covariance(limb_pts, cu, cv, r)
    inflation = correlation_inflation(limb_pts, cu, cv, r)
    for _ in range(cfg.limb_model_passes):  # a second pass selects the band around
        fit = fit_limb_model(  # the first's circle
            signal,
            (su, sv, sr),
            theta,
            math.radians(cfg.limb_model_half_arc_deg),
            lit,
            prior,
            band_in=band,
            band_out=band,
            blur=start_blur,
            max_pixels=cfg.limb_model_max_pixels,
            tol_px=cfg.limb_model_tol_px,
        )
        # the model has no maria and a Gaussian edge: where it moves far from the
        # limb circle (a dark mare across the band, a wide blur) it is not trusted
        # (with a known-radius prior, the crescents' tool, the model is trusted)
        if fit is None or not _model_agrees(
            fit, circle, guard, len(limb_pts), cfg, prior, independent, inflation
        ):
            break
        moved = max(math.hypot(fit.u - su, fit.v - sv), abs(fit.radius - sr))
        su, sv, sr = fit.u, fit.v, fit.radius
        start_blur = (fit.sigma, fit.limb_darkening)
        cu, cv, r, method = fit.u, fit.v, fit.radius, "limb_model"
        if moved < cfg.limb_model_repass_px:
            break  # the band would hardly change
    return replace(limb, u=cu, v=cv, r=r), method


def _refusal(
    contour: FloatArray,
    limb: _Limb,
    method: str,
    cfg: DetectorConfig,
    expected_radius: float | None,
    common: dict[str, object],
) -> Detection | None:
    """The not-found :class:`Detection` for a circle that failed, is too small, is at
    odds with the lit part (``contour``) or jumps in size; None for a circle kept."""
    cu, cv, r = limb.circle
    if not (math.isfinite(cu) and math.isfinite(cv) and math.isfinite(r)):
        return not_found(Reason.NO_CANDIDATE, "circle fit failed", **common)
    if r < cfg.min_radius_px:
        return not_found(Reason.TOO_SMALL, f"radius {r:.2f} px", **common)
    mismatch, d_lit = phase_mismatch(contour, cu, cv, r)
    if method != "moments" and mismatch < -cfg.phase_mismatch_max * r:
        # the lit part's centroid much nearer the centre than its area allows (the
        # threshold's growth and the terminator's shading only move it outwards): not
        # the Moon's circle; a refused frame is safer than one 10 px off (not for
        # ``method="moments"``, asked for, which is no circle fit)
        return not_found(
            Reason.NO_CANDIDATE,
            f"circle at odds with the lit part: centroid {d_lit + mismatch:.1f} px from "
            f"the centre, {d_lit:.1f} px expected",
            **common,
        )
    if expected_radius is not None and expected_radius > 0:
        jump = abs(r - expected_radius) / expected_radius
        if jump > cfg.size_jump_ratio:
            return not_found(
                Reason.SIZE_JUMP, f"radius {r:.1f} px, expected {expected_radius:.1f}", **common
            )
    return None


def _model_agrees(
    fit: LimbModelFit,
    circle: tuple[float, float, float],
    circle_cov: FloatArray,
    limb_points: int,
    cfg: DetectorConfig,
    prior: tuple[float, float] | None,
    independent: bool = False,
    inflation: float = 1.0,
) -> bool:
    """Whether the limb-model fit may replace the limb circle it started from.

    The model has no maria and a Gaussian edge; where a dark mare crosses its band or
    the blur is wide it drags the centre off by several px, and it then ends pinned at
    a bound of its parameter box (limb darkening 0.95: the band darker than any limb
    darkening, or blur at its bound). So: a move of the centre up to
    max(``limb_model_max_move_px``, 1.5 % r) (the edges' own error) is always kept;
    a larger one only from a fit inside its box, and only up to
    ``limb_model_max_move_sigma`` times the circle's centre uncertainty, taken with the
    limb points' residuals fully correlated (sqrt(N) x the least-squares sigma, along
    its longest axis): a crescent's short arc leaves its circle uncertain along the lit
    direction, where the model rightly moves a pixel or two (issue 14). With a radius
    prior (the crescents' tool) the model is trusted within max(3 px, 15 % r)."""
    cu, cv, r = circle
    move = math.hypot(fit.u - cu, fit.v - cv)
    if prior is not None:
        return move <= max(3.0, 0.15 * r)
    floor = 0.0 if independent else max(cfg.limb_model_max_move_px, 0.015 * r)
    if move <= floor:
        return True
    pinned = fit.limb_darkening >= LD_MAX - 0.01 or not 0.31 < fit.sigma < SIGMA_MAX - 0.01
    if pinned:
        return False
    worst = float(np.linalg.eigvalsh(circle_cov[:2, :2])[-1])
    sigma = math.sqrt(max(0.0, worst) * (inflation**2 if independent else limb_points))
    return math.isfinite(sigma) and move <= cfg.limb_model_max_move_sigma * sigma


def _intensity_moments(
    signal: NDArray[np.float32], cu: float, cv: float, r: float, noise: float
) -> tuple[float, float]:
    """Sky-subtracted intensity centroid inside a box of half-size r + 4 px."""
    h, w = signal.shape
    half = r + 4.0
    x0, y0 = max(0, math.floor(cu - half)), max(0, math.floor(cv - half))
    x1, y1 = min(w, math.ceil(cu + half) + 1), min(h, math.ceil(cv + half) + 1)
    patch = signal[y0:y1, x0:x1].copy()
    # pixels within 3 sigma of the sky carry only noise: drop them (symmetric, unbiased)
    patch[patch < 3.0 * noise] = 0.0
    m = cv2.moments(patch)
    if m["m00"] <= 0:
        return math.nan, math.nan
    return m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0
