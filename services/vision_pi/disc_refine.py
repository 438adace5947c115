"""Tracking refine of a full disc (pure, no I/O): the next frame of a locked full Moon
without the detector's search.

While the :class:`~skyhold.vision_pi.tracker.Tracker` is locked on a full disc (the
detector's method ``"disc"``: known centre, radius, blur and sky), the next frame needs
no sky fit, threshold, connected components, contour, first-moment pass or blur search.
:func:`refine_disc` samples ``rays`` rays across the predicted limb (equal position
angles, from the predicted centre; bilinear, one ``cv2.remap``), fits each ray's
profile by the detector's own blurred step + inner ramp at the known blur (the same
search kernel as :func:`~skyhold.vision_pi.step_ramp.step_ramp_edges`, so limb darkening
and maria just inside the limb do not move the edge; the step alone for a faint Moon,
as the detector does below ``low_snr``), and fits a Tukey-weighted circle through the limb points
(:func:`ray_circle`, as :func:`~skyhold.vision_pi.circle_fit.robust_circle`).

The result is checked cheaply, and refused (the tracker then runs the full
``detect()``) whenever anything is off (:class:`Refusal`): the disc near the frame
border, too few rays fitted or kept by the circle, a sector of the limb without
points, the radius changed, the centre moved beyond what the rays can see, the
residuals spread wider than at the lock, a terminator's inward deficit in the change
of the rays' residuals since the lock (a phase change: the detector's gibbous test,
:func:`~skyhold.vision_pi.lit_part.terminator_deficit`, with the maria's own
residuals taken out), inside levels changed
on a part of the limb (a cloud, an exposure change), the sky just outside the limb
moved (a cloud's glow), saturation inside the disc.

:func:`arm` makes the lock from a full ``detect()`` on the same frame: the refine is
run there too and must agree with the detector's centre (within max(``agree_px``,
3 of its own centre sigmas)); its per-ray inside levels, radius and residual spread are
the references of the checks above. Positions in px of the frame (centre of the
top-left pixel (0, 0), u right, v down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from skyhold.vision_pi import step_ramp as _step_ramp
from skyhold.vision_pi.circle_fit import _solve3
from skyhold.vision_pi.detector import (
    BlurHint,
    Detection,
    DetectorConfig,
    Reason,
    SkyModel,
    Window,
    check_frame,
    saturation_level,
    to_gray,
)
from skyhold.vision_pi.disc_limb import height_slope, limb_weights, slope_weights
from skyhold.vision_pi.order_stats import _median, _quantile

FloatArray = NDArray[np.float64]

_CIRCLE: Any
_DEFICIT: Any
_COMPILED: tuple[Any, Any] | None
try:  # numba has no wheels for 32-bit ARM (a Pi OS armv7l): numpy there
    from skyhold.vision_pi.disc_refine_kernel import ray_circle_kernel as _CIRCLE
    from skyhold.vision_pi.disc_refine_kernel import ray_deficit_kernel as _DEFICIT

    _COMPILED = (_CIRCLE, _DEFICIT)
except ImportError:  # pragma: no cover - exercised where numba is missing
    _CIRCLE = _DEFICIT = _COMPILED = None


def warm_up() -> None:
    """Load (on a fresh install: compile) the compiled circle and terminator test now
    rather than on the first refined frame (~0.5 s from numba's cache here); a no-op
    without numba. Compiles the kernels themselves, whichever :func:`use_kernels` chose
    (another thread may be refining by numpy meanwhile)."""
    if _COMPILED is None:
        return
    c, s, jac = _directions(16)
    ray_circle(np.column_stack([c, s]) * 10.0, (0.0, 0.0, 10.0), jac, kernel=_COMPILED[0])
    ray_deficit(np.zeros(16), np.ones(16, dtype=bool), 4, kernel=_COMPILED[1])


def use_kernels(compiled: bool) -> None:
    """The Tukey circle and the terminator test by their compiled kernels (when numba
    has them) or by numpy (as where numba is missing; for the benchmark's
    ``--no-numba``, and while a service's kernels compile on another thread)."""
    global _CIRCLE, _DEFICIT
    _CIRCLE, _DEFICIT = _COMPILED if compiled and _COMPILED is not None else (None, None)


def use_numpy() -> None:
    """:func:`use_kernels` (False)."""
    use_kernels(False)


class Refusal(StrEnum):
    """Why a refine was refused (the full detector runs instead)."""

    BAD_FRAME = "bad_frame"
    NEAR_BORDER = "near_border"
    FEW_RAYS = "few_rays"
    GAP = "gap"
    RADIUS = "radius"
    MOVED = "moved"
    SPREAD = "spread"
    TERMINATOR = "terminator"
    LEVEL_CHANGE = "level_change"
    SKY = "sky"
    SATURATED = "saturated"
    DISAGREES = "disagrees"
    #: the limb's blur differs by direction (a smear): the refine fits one blur
    DIRECTIONAL_BLUR = "directional_blur"
    #: the global check: the thresholded area changed since the lock (a cloud, an
    #: occlusion, a phase change, an exposure step)
    AREA = "area"
    #: the global check: the binary centroid moved off the refine's centre since the
    #: lock (a phase change, an occlusion)
    CENTROID = "centroid"


#: pixels on the 8-connected outer contour of a digital disc, per px of radius: each
#: octant steps r / sqrt(2) times along its major axis (4 sqrt(2) r in all)
CONTOUR_PX_PER_RADIUS = 4.0 * math.sqrt(2.0)


@dataclass(frozen=True)
class RefineConfig:
    """Settings of the disc refine (px of the frame).

    Attributes:
        rays: rays across the limb, at equal position angles; 0: as many as the
            detector's edge rays at their fixed counts (96, 300 below its ``low_snr``:
            noisier edges), or with ``follow_spacing`` one per the detector's
            ``edge_ray_spacing_px`` of the disc's contour pixels if more.
        follow_spacing: the refine's rays at the detector's spacing too. Off: the
            refine runs on every tracked frame and costs per ray; at 2592x1944 (r
            80.7 px, 228 rays against 96) its median went 0.73-0.78 -> 1.13-1.14 ms,
            2.6-2.8x -> 4.0-4.2x the threshold + contours + moments anchor (issue
            14's goal <= 3x; `benchmarks/bench_vision.py --roi-speed`, each tree's own
            run), while the tracked full Moons' accuracy moved within the suites'
            scatter.
        step: sample spacing along a ray (px), as the detector's.
        motion_px: how far (px) the limb may lie from the predicted circle: the
            steepest fall is looked for within this of it (the rays reach further by
            the model's window, 2 + 4 sigma).
        min_ray_fraction: at least this fraction of the rays fitted and kept by the
            Tukey circle.
        sectors, min_sector_fraction: each of ``sectors`` equal sectors of the turn
            keeps at least this fraction of its rays (no gap in the limb).
        max_radius_change_px, max_radius_change: the radius within max(px, this
            fraction of r) of the lock's (the Moon's apparent size changes by < 0.3 %
            an hour: distance and altitude).
        max_spread_ratio, spread_floor_px: the residuals' robust sigma at most this
            ratio x the lock's + the floor (px).
        max_level_change, max_changed_fraction: a ray whose inside level is off the
            lock's by more than this fraction is changed; refused when more than
            ``max_changed_fraction`` of the fitted rays are (a cloud, an exposure step).
        max_sky_drift_sigma: the local sky just outside the limb (per ray) moved from
            the lock's, in the median over the rays, by more than this many noise
            sigmas (or 1 DN) is refused (a cloud's glow, a light's halo).
        max_saturated_fraction: of a grid of pixels inside 0.9 r, more than this
            fraction at the saturated level is refused (the detector then decides).
        circle_iterations: the Tukey circle's reweighting steps (it starts within
            ``motion_px`` of the answer).
        deficit_directions: the terminator test's directions.
        agree_px: at the lock, the refine's centre within max(this, 3 of its centre
            sigmas) of the detector's.
        global_level: the global check's threshold: the sky just outside the limb +
            this fraction of the Moon's level inside it (medians over the rays, at the
            lock; 0.25: a mare of albedo 0.45 on the limb stays above it).
        global_phase: the global check's phase angle (rad): a full disc turning
            gibbous at phase angle a loses (1 - cos a) / 2 of its area and moves its
            binary centroid by 4 r (1 - cos a) / (3 pi) towards the lit limb; a change
            since the lock beyond that of this phase (or the floors) is refused.
            5 deg: the detector's own full-disc limit.
        global_area_floor, global_centroid_floor_px: the least tolerances of the
            global check (fraction of the area; px), ~4 sigmas of their scatter
            from frame to frame on the refined frames of the test classes' moving
            full Moons (the pixels' phase, the noise and, in the centroid's offset,
            the refine's own centre noise): the area's sigma 0.2-0.3 % at r = 20 px
            (max 0.8 %), < 0.1 % at r = 80 px; the offset's 0.03-0.065 px (max 0.16)
            at normal exposure, 0.06-0.08 px (max 0.24) under-exposed (snr ~22;
            2026-12-16, ``tests/vision_pi/test_disc_refine.py``'s sequences).
    """

    rays: int = 0
    follow_spacing: bool = False
    step: float = 0.5
    motion_px: float = 3.0
    min_ray_fraction: float = 0.7
    sectors: int = 8
    min_sector_fraction: float = 0.25
    max_radius_change_px: float = 0.3
    max_radius_change: float = 0.005
    max_spread_ratio: float = 2.0
    spread_floor_px: float = 0.05
    max_level_change: float = 0.3
    max_changed_fraction: float = 0.1
    max_sky_drift_sigma: float = 1.0
    max_saturated_fraction: float = 0.2
    agree_px: float = 0.05
    circle_iterations: int = 3
    deficit_directions: int = 16
    global_level: float = 0.25
    global_phase: float = math.radians(5.0)
    global_area_floor: float = 0.015
    global_centroid_floor_px: float = 0.3

    def __post_init__(self) -> None:
        if not (self.rays == 0 or self.rays >= 16) or self.step <= 0 or self.motion_px <= 0:
            raise ValueError("rays must be 0 or >= 16, step and motion_px > 0")

    def ray_count(self, snr: float, config: DetectorConfig, radius: float = 0.0) -> int:
        """The rays for a Moon of this snr and ``radius`` px: ``rays``, or (0) as many
        as the detector's edge rays (:meth:`DetectorConfig.ray_count`; with
        ``follow_spacing``, for the contour of a disc of that radius:
        :data:`CONTOUR_PX_PER_RADIUS` r pixels)."""
        if self.rays:
            return self.rays
        return config.ray_count(snr, CONTOUR_PX_PER_RADIUS * radius if self.follow_spacing else 0.0)


@dataclass(frozen=True)
class DiscFit:
    """One refine measurement: the circle (px), the rays' fitted edges and checks."""

    u: float
    v: float
    radius: float
    fitted: NDArray[np.bool_]  # per ray: edge fitted
    kept: NDArray[np.bool_]  # per ray: fitted and kept by the Tukey circle
    levels: FloatArray  # per ray: level inside the limb over the local sky (DN)
    outside: FloatArray  # per ray: the local sky just outside the limb (DN); NaN: none
    spread: float  # robust sigma of the kept points' radial residuals (px)
    centre_sigma: float  # the centre's sigma from that spread (px)
    residuals: FloatArray  # per ray: radial residual from the circle (px), 0: not kept
    saturated: float  # fraction of the inner grid at the saturated level
    threshold: float = math.nan  # the global check's threshold (DN); NaN: not measured
    area: float = math.nan  # the thresholded area of the disc's box (px^2)
    gu: float = math.nan  # its binary centroid (px of the frame)
    gv: float = math.nan
    #: the limb points' height slope (disc_limb.height_slope, 1 / unit height ratio)
    #: measured on this frame; NaN: carried from the lock, or no conditional weights
    slope: float = math.nan


@dataclass(frozen=True)
class DiscLock:
    """What the refine needs of the last frame: centre (px), velocity (px/frame),
    radius (px), blur (px), the sky and noise (DN), the detection's snr, and the
    references measured at the lock (per ray: the inside level and the sky just outside,
    DN, the residual px and whether kept; radius px, spread px). ``sky`` is only
    handed on (``Detection.sky``)."""

    u: float
    v: float
    du: float
    dv: float
    radius: float
    sigma: float
    sky: SkyModel
    noise: float
    snr: float
    background: float
    ref_radius: float
    ref_spread: float
    ref_levels: FloatArray = field(repr=False)
    ref_outside: FloatArray = field(repr=False)
    ref_residuals: FloatArray = field(repr=False)
    ref_kept: NDArray[np.bool_] = field(repr=False)
    #: the global check's references at the lock: threshold (DN), thresholded area
    #: (px^2) and the binary centroid's offset from the refine's centre (px)
    global_threshold: float = math.nan
    ref_area: float = math.nan
    ref_offset: tuple[float, float] = (math.nan, math.nan)
    #: the limb points' height slope at the lock (disc_limb.height_slope): the next
    #: frames' conditional weights use it instead of measuring it again (the scene,
    #: blur and noise stay; a ``detect()`` re-arms the lock every ``refine_every``
    #: frames); NaN: the height weights alone
    slope: float = math.nan


_GRID = np.linspace(-0.63, 0.63, 10)  # x r: a 10 x 10 grid inside 0.9 r
_ANGLES: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}
_TEMPLATES: dict[tuple[int, int], tuple[FloatArray, FloatArray]] = {}


def _directions(n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """cos and sin of ``n`` equal position angles from 0, and the circle's Jacobian
    rows (cos, sin, 1) at them (3, n)."""
    if n not in _ANGLES:
        th = np.arange(n) * (2.0 * math.pi / n)
        c, s = np.cos(th), np.sin(th)
        _ANGLES[n] = (c, s, np.stack([c, s, np.ones(n)]))
    return _ANGLES[n]


@dataclass(frozen=True)
class _Geometry:
    """The rays' sample layout for one (rays, reach, step, blur, motion): offsets along
    a ray (px), the unit directions and offsets as float32 (N, M) grids, the columns
    searched for the steepest fall, and the model window's index span."""

    offsets: FloatArray
    mid: FloatArray
    dx: NDArray[np.float32]
    dy: NDArray[np.float32]
    ox: NDArray[np.float32]
    oy: NDArray[np.float32]
    lo: int
    hi: int
    span: NDArray[np.intp]
    rows: NDArray[np.intp]


_GEOMETRY: dict[tuple[int, float, float, float, float], _Geometry] = {}


def _geometry(n: int, reach: float, step: float, sg: float, motion: float) -> _Geometry:
    key = (n, reach, step, sg, motion)
    if key not in _GEOMETRY:
        if len(_GEOMETRY) > 64:  # the blur changes at each lock: keep the cache small
            _GEOMETRY.clear()
        c, s, _ = _directions(n)
        offsets = np.arange(-reach, reach + step / 2, step)
        mid = offsets[:-1] + 0.5 * step
        look = np.nonzero(np.abs(mid) <= motion + 0.5 * step)[0]
        n_in = math.ceil((2.0 * sg + 1.0) / step)
        n_out = math.ceil((3.0 * sg + 1.0) / step) + 1
        ones = np.ones_like(offsets)
        _GEOMETRY[key] = _Geometry(
            offsets,
            mid,
            (c[:, None] * ones[None, :]).astype(np.float32),
            (s[:, None] * ones[None, :]).astype(np.float32),
            (c[:, None] * offsets[None, :]).astype(np.float32),
            (s[:, None] * offsets[None, :]).astype(np.float32),
            int(look[0]),
            int(look[-1]) + 1,
            np.arange(-n_in + 1, n_out + 1)[None, :],
            np.arange(n)[:, None],
        )
    return _GEOMETRY[key]


def _ray_circle_numpy(
    points: FloatArray,
    start: tuple[float, float, float],
    jac: FloatArray,
    iterations: int = 4,
    c: float = 4.0,
    prior: FloatArray | None = None,
) -> tuple[float, float, float, NDArray[np.bool_], FloatArray]:
    """Tukey-weighted circle through limb points on rays from ``start``'s centre: as
    :func:`~skyhold.vision_pi.circle_fit.robust_circle` (biweight at ``c`` robust sigmas
    of the radial residuals, 1.4826 x MAD about their median), but each step uses the
    rays' own directions (``jac``: rows cos, sin, 1 at each point's ray, (3, N)) as
    the Jacobian: the centre moves by < ``motion_px`` from ``start``, so that
    Jacobian's directions are within (move / r) rad of the exact ones; the residuals
    are the exact geometric distances, so the steps stop at the same circle up to
    (move / r) x the residuals' size (2e-3 px for a 1.5 px move at r = 20 px: test).
    ``prior``: per point weights the biweight's multiply (the detector's
    :func:`~skyhold.vision_pi.disc_limb.limb_weights`; None: equals).
    Returns (u, v, r px, mask of weight > 0, the residuals px)."""
    cu, cv, r = start
    px, py = points[:, 0], points[:, 1]
    res = np.hypot(px - cu, py - cv) - r
    sel = np.ones(res.size, dtype=bool)
    for _ in range(iterations):
        med = _quantile(res, 0.5)
        dev = res - med
        s = max(0.02, 1.4826 * _quantile(np.abs(dev), 0.5))
        t = dev * (1.0 / (c * s))
        w = np.maximum(1.0 - t * t, 0.0)
        w *= w
        if prior is not None:
            w *= prior
        sel = w > 0
        if int(np.count_nonzero(sel)) < 8:
            break
        jw = jac * w
        sol = _solve3(jw @ jac.T, jw @ res)
        if sol is None:
            break
        cu, cv, r = cu + sol[0], cv + sol[1], r + sol[2]
        res = np.hypot(px - cu, py - cv) - r
        if abs(sol[0]) + abs(sol[1]) + abs(sol[2]) < 1e-3:
            break
    return cu, cv, r, sel, res


def ray_circle(
    points: FloatArray,
    start: tuple[float, float, float],
    jac: FloatArray,
    iterations: int = 3,
    c: float = 4.0,
    kernel: Any = None,
    prior: FloatArray | None = None,
) -> tuple[float, float, float, NDArray[np.bool_], FloatArray]:
    """The Tukey circle of :func:`_ray_circle_numpy` (its docstring), by the compiled
    kernel (:mod:`skyhold.vision_pi.disc_refine_kernel`) where numba is installed and
    :func:`use_kernels` chose it (``kernel``: that one instead)."""
    kernel = kernel if kernel is not None else _CIRCLE
    if kernel is None:
        return _ray_circle_numpy(points, start, jac, iterations, c, prior)
    weights = np.ones(points.shape[0]) if prior is None else prior
    cu, cv, r, sel, res = kernel(
        np.ascontiguousarray(points, dtype=np.float64),
        float(start[0]),
        float(start[1]),
        float(start[2]),
        np.ascontiguousarray(jac, dtype=np.float64),
        int(iterations),
        float(c),
        np.ascontiguousarray(weights, dtype=np.float64),
    )
    return float(cu), float(cv), float(r), sel, res


def _inv3(m: FloatArray) -> FloatArray | None:
    """The inverse of a 3 x 3 matrix by cofactors (floats; a numpy call costs more),
    or None when singular."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    c00, c01, c02 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * c00 + b * c01 + c * c02
    if not abs(det) > 1e-300:
        return None
    adj = [
        [c00, c * h - b * i, b * f - c * e],
        [c01, a * i - c * g, c * d - a * f],
        [c02, b * g - a * h, a * e - b * d],
    ]
    return np.asarray(np.array(adj) / det, dtype=np.float64)


def ray_deficit(
    res: FloatArray, kept: NDArray[np.bool_], directions: int = 16, kernel: Any = None
) -> tuple[float, float]:
    """The terminator test of :func:`_ray_deficit_numpy` (its docstring), by the
    compiled kernel where numba is installed and :func:`use_kernels` chose it
    (``kernel``: that one instead)."""
    kernel = kernel if kernel is not None else _DEFICIT
    if kernel is None:
        return _ray_deficit_numpy(res, kept, directions)
    t2, base = _templates(res.size, directions)
    d, sigma = kernel(np.asarray(res, dtype=np.float64), kept, t2, base)
    return float(d), float(sigma)


def _templates(n: int, directions: int) -> tuple[FloatArray, FloatArray]:
    """max(0, cos(phi - theta))^2 at ``n`` equal position angles for ``directions``
    theta (J, N), and the circle basis (cos, sin, 1) (3, N)."""
    key = (n, directions)
    if key not in _TEMPLATES:
        c, s, _ = _directions(n)
        th = np.arange(directions) * (2.0 * math.pi / directions)
        t = np.clip(np.cos(th)[:, None] * c[None, :] + np.sin(th)[:, None] * s[None, :], 0, None)
        _TEMPLATES[key] = (t * t, np.stack([c, s, np.ones(n)]))
    return _TEMPLATES[key]


def _ray_deficit_numpy(
    res: FloatArray, kept: NDArray[np.bool_], directions: int = 16
) -> tuple[float, float]:
    """The detector's terminator test (:func:`~skyhold.vision_pi.detector.
    terminator_deficit`) on equally spaced rays: the residuals (px, 0 where not kept)
    against d x max(0, cos(phi - theta))^2 made orthogonal to the circle's own
    correction (cos, sin, 1) on the rays kept, for ``directions`` theta. Returns the
    best theta's d (px, inward positive) and its sigma from the robust spread (1.4826
    x MAD) of what that fit leaves."""
    t2, base = _templates(res.size, directions)
    k = kept.astype(np.float64)
    b = base * k
    inv = _inv3(b @ b.T)
    if inv is None:
        return 0.0, math.inf
    # the templates less their projection on the circle's correction, on the kept rays
    tmpl = (t2 - (inv @ (b @ t2.T)).T @ base) * k  # (J, N)
    norm2 = np.maximum(np.einsum("jn,jn->j", tmpl, tmpl), 1e-12)
    d = -(tmpl @ res) / norm2
    j = int(np.argmax(d * np.sqrt(norm2)))
    # what the circle correction and that deficit leave, on the kept rays
    left = (res - (inv @ (b @ res)) @ base + d[j] * tmpl[j])[kept]
    spread = 1.4826 * _median(np.abs(left - _median(left)))
    return float(d[j]), spread / math.sqrt(float(norm2[j]))


def measure_disc(
    frame: NDArray[np.generic],
    centre: tuple[float, float],
    radius: float,
    sigma: float,
    snr: float,
    config: DetectorConfig,
    rcfg: RefineConfig,
    global_threshold: float | None = None,
    n_rays: int | None = None,
    slope: float | None = None,
) -> DiscFit | Refusal:
    """The refine's measurement on ``frame`` around the predicted circle (``centre``,
    ``radius`` px) at blur ``sigma`` px, for a Moon of ``snr`` (the step + ramp
    model at or above the detector's ``low_snr``, the step alone below): rays, step +
    ramp edges, Tukey circle and the quantities the checks need;
    :attr:`Refusal.NEAR_BORDER` when the rays would leave the frame,
    :attr:`Refusal.FEW_RAYS` when fewer than 8 edges fit.

    ``global_threshold`` (DN): also the global check's measurement (:func:`binary_disc`
    on the disc's box, the rays' own crop) at this threshold; NaN: at the threshold
    this fit's levels give (the lock's); None: not measured. ``n_rays``: that many rays
    (a lock's, whose references are per ray), None: :meth:`RefineConfig.ray_count`.
    ``slope``: the conditional weights' height slope (a lock's: one Tukey circle with
    them); None: measured here about a first circle of the height weights (two
    circles); NaN: the height weights alone."""
    pu, pv = centre
    full_model = snr >= config.low_snr
    height, width = frame.shape[:2]
    sg = max(0.3, sigma)
    step = rcfg.step
    reach = rcfg.motion_px + 2.0 + 4.0 * sg
    outer = radius + reach + 2.0
    x0, y0 = math.floor(pu - outer), math.floor(pv - outer)
    x1, y1 = math.ceil(pu + outer) + 2, math.ceil(pv + outer) + 2
    m = config.edge_margin_px
    if x0 < m or y0 < m or x1 > width - m or y1 > height - m or radius <= reach:
        return Refusal.NEAR_BORDER
    gray = to_gray(frame[y0:y1, x0:x1])
    image = gray.astype(np.float32)
    if n_rays is None:
        n_rays = rcfg.ray_count(snr, config, radius)
    cx, cy, jac = _directions(n_rays)
    g = _geometry(n_rays, reach, step, sg, rcfg.motion_px)
    lu, lv = pu - x0, pv - y0  # the centre in the crop
    xs = (lu + g.dx * np.float32(radius)) + g.ox
    ys = (lv + g.dy * np.float32(radius)) + g.oy
    prof = cv2.remap(image, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    offsets = g.offsets
    # the steepest fall within motion_px (+ half a step) of the predicted limb
    fall = prof[:, g.lo : g.hi] - prof[:, g.lo + 1 : g.hi + 1]
    k0 = np.argmax(fall, axis=1) + g.lo
    e0 = g.mid[k0]
    idx = k0[:, None] + g.span
    n_off = offsets.size
    dtype = _step_ramp._WINDOW_DTYPE  # looked up now: a benchmark may switch to numpy
    ww = ((idx >= 0) & (idx < n_off)).astype(dtype)
    idx = np.minimum(np.maximum(idx, 0), n_off - 1)
    xw = offsets[idx].astype(dtype)
    yw = np.asarray(prof[g.rows, idx], dtype=dtype)
    search_px = 1.5  # as step_ramp_edges
    e_all, _, h_all, ok = _step_ramp._SEARCH(xw, yw, ww, e0, np.array([sg]), search_px, full_model)
    fitted = np.asarray(ok[:, 0], dtype=bool)
    if int(fitted.sum()) < 8:
        return Refusal.FEW_RAYS
    e = np.asarray(e_all[:, 0], dtype=np.float64)
    dist = radius + e
    pts = np.column_stack([pu + cx * dist, pv + cy * dist])[fitted]
    # each limb point weighted by its squared step height, as the detector's disc,
    # and (as it, too) by its expected squared residual given its height
    heights = np.asarray(h_all[:, 0], dtype=np.float64)[fitted]
    jac_fitted = jac[:, fitted]
    measured = math.nan
    if not config.disc_conditional_weights:
        slope = math.nan
    prior = slope_weights(heights, slope) if slope is not None and math.isfinite(slope) else None
    start = (pu, pv, radius)
    if prior is None:
        su, sv, sr, sel, res = ray_circle(
            pts, start, jac_fitted, rcfg.circle_iterations, prior=limb_weights(heights)
        )
        if slope is None:  # measured about that circle, then the circle again with it
            found = height_slope(heights, res, sel)
            if found is not None:
                measured = found
                prior = slope_weights(heights, found)
                start = (su, sv, sr)
    if prior is not None:
        su, sv, sr, sel, res = ray_circle(
            pts, start, jac_fitted, rcfg.circle_iterations, prior=prior
        )
    kept = np.zeros(n_rays, dtype=bool)
    kept[np.nonzero(fitted)[0][sel]] = True
    spread = 1.4826 * _median(np.abs(res[sel] - _median(res[sel])))
    n_kept = int(sel.sum())
    centre_sigma = spread * math.sqrt(2.0 / max(1, n_kept))
    full_res = np.zeros(n_rays)
    full_res[kept] = res[sel]
    # per ray, the local sky: the mean of the samples beyond the model's outer window
    # (not the detector's sky surface: measured here, it needs no model of the
    # window); the Moon's level: the mean inside its inner window, less that sky
    inside = offsets[None, :] < (e - (2.0 * sg + 1.0))[:, None]
    beyond = offsets[None, :] > (e + (3.0 * sg + 1.0))[:, None]
    n_in_s, n_out_s = inside.sum(axis=1), beyond.sum(axis=1)
    good = fitted & (n_in_s > 0) & (n_out_s > 0)
    outside = (prof * beyond).sum(axis=1) / np.maximum(n_out_s, 1)
    levels = (prof * inside).sum(axis=1) / np.maximum(n_in_s, 1) - outside
    outside = np.where(good, outside, np.nan)
    levels = np.where(good, levels, np.nan)
    # saturation: a grid inside 0.9 r (the detector refuses above its fraction)
    grid = _GRID * radius
    gu = np.rint(lu + grid).astype(np.intp)
    gv = np.rint(lv + grid).astype(np.intp)
    sat_level = saturation_level(gray, config)
    sat = float(np.count_nonzero(gray[gv[:, None], gu[None, :]] >= sat_level)) / float(grid.size**2)
    thr = area = cu = cv = math.nan
    if global_threshold is not None:
        thr = global_threshold
        if not math.isfinite(thr) and bool(good.any()):
            thr = float(np.median(outside[good])) + rcfg.global_level * float(
                np.median(levels[good])
            )
        if math.isfinite(thr):
            area, cu, cv = binary_disc(gray, thr)
            cu, cv = cu + x0, cv + y0
    return DiscFit(
        su,
        sv,
        sr,
        fitted,
        kept,
        levels,
        outside,
        spread,
        centre_sigma,
        full_res,
        sat,
        thr,
        area,
        cu,
        cv,
        measured,
    )


def binary_disc(gray: NDArray[np.generic], threshold: float) -> tuple[float, float, float]:
    """The global check's measurement: the area (px^2) of the pixels of ``gray`` above
    ``threshold`` (DN) and their binary centroid (px of ``gray``): the anchor's
    threshold and binary moments, the moments by the mask's row and column sums
    (``cv2.reduce``: 0.02 ms on a 184 px box here against 0.06 for ``cv2.moments``);
    no contours: a mask broken by a cloud or an occlusion shows in its area and
    centroid. (0, NaN, NaN) when empty."""
    if gray.dtype == np.uint8:
        _, mask = cv2.threshold(np.ascontiguousarray(gray), threshold, 1, cv2.THRESH_BINARY)
    else:
        mask = np.ascontiguousarray(np.greater(gray, threshold).view(np.uint8))
    cols = cv2.reduce(mask, 0, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
    area = int(cols.sum())
    if area <= 0:
        return 0.0, math.nan, math.nan
    rows = cv2.reduce(mask, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
    gu = float(cols @ np.arange(cols.size, dtype=np.float64)) / area
    gv = float(rows @ np.arange(rows.size, dtype=np.float64)) / area
    return float(area), gu, gv


def global_tolerances(radius: float, rcfg: RefineConfig) -> tuple[float, float]:
    """The global check's tolerances for a disc of ``radius`` px: (the area's relative
    change, the centroid's move px), each the larger of its floor and what a phase
    change from full to ``global_phase`` does to a sharp disc ((1 - cos a) / 2 of the
    area, 4 r (1 - cos a) / (3 pi) px). At the threshold the terminator's shading
    falls below it before the terminator, so a real gibbous Moon's binary centroid
    moves several times further (5 deg: 0.11 / 0.24 / 0.33 px at r = 20 / 40 / 80
    px, against 0.03 / 0.05 / 0.11 px for the sharp disc)."""
    c = 1.0 - math.cos(rcfg.global_phase)
    area = max(rcfg.global_area_floor, 0.5 * c)
    centroid = max(rcfg.global_centroid_floor_px, 4.0 * max(radius, 0.0) * c / (3.0 * math.pi))
    return area, centroid


def check_global(fit: DiscFit, lock: DiscLock, rcfg: RefineConfig) -> Refusal | None:
    """The global check of ``fit`` (measured at the lock's threshold) against the
    lock: :attr:`Refusal.AREA` when the thresholded area changed by more than its
    tolerance (:func:`global_tolerances`), :attr:`Refusal.CENTROID` when the binary
    centroid's offset from the refine's centre moved by more than its; None when it
    holds or was not measured."""
    if not (math.isfinite(fit.threshold) and lock.ref_area > 0):
        return None
    area_tol, centroid_tol = global_tolerances(lock.ref_radius, rcfg)
    if not abs(fit.area / lock.ref_area - 1.0) <= area_tol:
        return Refusal.AREA
    du = fit.gu - fit.u - lock.ref_offset[0]
    dv = fit.gv - fit.v - lock.ref_offset[1]
    if not math.hypot(du, dv) <= centroid_tol:
        return Refusal.CENTROID
    return None


def check(
    fit: DiscFit,
    lock: DiscLock,
    pred: tuple[float, float],
    config: DetectorConfig,
    rcfg: RefineConfig,
) -> Refusal | None:
    """The first check ``fit`` fails against ``lock`` (predicted centre ``pred``), or
    None when the refine may stand for the detector."""
    n = fit.kept.size
    if int(fit.kept.sum()) < rcfg.min_ray_fraction * n:
        return Refusal.FEW_RAYS
    sector = np.arange(n) * rcfg.sectors // n
    per = np.bincount(sector, weights=fit.kept, minlength=rcfg.sectors)
    if bool((per < rcfg.min_sector_fraction * np.bincount(sector)).any()):
        return Refusal.GAP
    if abs(fit.radius - lock.ref_radius) > max(
        rcfg.max_radius_change_px, rcfg.max_radius_change * lock.ref_radius
    ):
        return Refusal.RADIUS
    if math.hypot(fit.u - pred[0], fit.v - pred[1]) > rcfg.motion_px - 0.5:
        return Refusal.MOVED
    if not fit.spread <= rcfg.max_spread_ratio * lock.ref_spread + rcfg.spread_floor_px:
        return Refusal.SPREAD
    # a terminator entering the disc since the lock: the detector's gibbous test on
    # the change of each ray's residual (the maria's own pattern taken out)
    same = fit.kept & lock.ref_kept
    if int(same.sum()) < rcfg.min_ray_fraction * n:
        return Refusal.FEW_RAYS
    diff = np.where(same, fit.residuals - lock.ref_residuals, 0.0)
    deficit, deficit_sigma = ray_deficit(diff, same, rcfg.deficit_directions)
    if deficit > max(config.gibbous_min_deficit_px, config.gibbous_deficit_sigma * deficit_sigma):
        return Refusal.TERMINATOR
    both = fit.fitted & np.isfinite(lock.ref_levels) & (lock.ref_levels > 0)
    if int(both.sum()) < 8:
        return Refusal.FEW_RAYS
    change = np.abs(fit.levels[both] / lock.ref_levels[both] - 1.0)
    if float(np.mean(change > rcfg.max_level_change)) > rcfg.max_changed_fraction:
        return Refusal.LEVEL_CHANGE
    sky = np.isfinite(fit.outside) & np.isfinite(lock.ref_outside)
    if int(sky.sum()) < 8:
        return Refusal.FEW_RAYS
    drift = _median(fit.outside[sky] - lock.ref_outside[sky])
    if not abs(drift) <= max(1.0, rcfg.max_sky_drift_sigma * lock.noise):
        return Refusal.SKY
    if fit.saturated > rcfg.max_saturated_fraction:
        return Refusal.SATURATED
    return check_global(fit, lock, rcfg)


def arm(
    frame: NDArray[np.generic],
    det: Detection,
    config: DetectorConfig,
    rcfg: RefineConfig,
    previous: tuple[float, float] | None = None,
) -> DiscLock | Refusal:
    """A lock from a full ``detect()`` of ``frame`` (method ``"disc"``, with its sky and
    a step + ramp blur), or why not: the refine on the same frame must agree with it
    and pass the checks that need no reference. ``previous``: the centre (px) of the
    frame before, for the velocity."""
    blur = det.blur.edge_sigma if det.blur is not None else math.nan
    if not (det.found and det.method == "disc" and det.sky is not None and math.isfinite(blur)):
        return Refusal.BAD_FRAME
    if det.blur is not None and det.blur.directional is not None:
        return Refusal.DIRECTIONAL_BLUR
    fit = measure_disc(frame, (det.u, det.v), det.radius, blur, det.snr, config, rcfg, math.nan)
    if isinstance(fit, Refusal):
        return fit
    du, dv = (det.u - previous[0], det.v - previous[1]) if previous else (0.0, 0.0)
    lock = DiscLock(
        det.u,
        det.v,
        du,
        dv,
        det.radius,
        blur,
        det.sky,
        det.noise,
        det.snr,
        det.background,
        fit.radius,
        fit.spread,
        fit.levels,
        fit.outside,
        fit.residuals,
        fit.kept,
        fit.threshold,
        fit.area,
        (fit.gu - fit.u, fit.gv - fit.v),
        fit.slope,
    )
    why = check(fit, lock, (det.u, det.v), config, rcfg)
    if why is not None:
        return why
    if math.hypot(fit.u - det.u, fit.v - det.v) > max(rcfg.agree_px, 3.0 * fit.centre_sigma):
        return Refusal.DISAGREES
    return lock


def refine_disc(
    frame: NDArray[np.generic],
    lock: DiscLock,
    window: Window,
    config: DetectorConfig,
    rcfg: RefineConfig,
    global_check: bool = True,
) -> tuple[Detection, DiscLock] | Refusal:
    """The next frame of a locked full disc: (a normal found :class:`Detection` of
    method ``"disc_refine"``, the lock moved on) or the :class:`Refusal`. ``window``
    is the tracking window it stands for (``Detection.window``); ``global_check``:
    with the global check (:func:`check_global`) at the lock's threshold."""
    if check_frame(frame):
        return Refusal.BAD_FRAME
    pred = (lock.u + lock.du, lock.v + lock.dv)
    thr = lock.global_threshold if global_check and math.isfinite(lock.global_threshold) else None
    n_rays = lock.ref_kept.size  # the lock's rays (its references are per ray)
    fit = measure_disc(
        frame, pred, lock.radius, lock.sigma, lock.snr, config, rcfg, thr, n_rays, lock.slope
    )
    if isinstance(fit, Refusal):
        return fit
    why = check(fit, lock, pred, config, rcfg)
    if why is not None:
        return why
    det = Detection(
        found=True,
        u=fit.u,
        v=fit.v,
        radius=fit.radius,
        reason=Reason.OK,
        method="disc_refine",
        snr=lock.snr,
        background=lock.background,
        noise=lock.noise,
        window=window,
        used_roi=True,
        limb_points=int(fit.kept.sum()),
        sky=lock.sky,
        blur=BlurHint(lock.sigma),
    )
    moved = replace(lock, u=fit.u, v=fit.v, du=fit.u - lock.u, dv=fit.v - lock.v, radius=fit.radius)
    return det, moved
