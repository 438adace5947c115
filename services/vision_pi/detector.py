"""Pure target detector: one frame (numpy) -> one :class:`Detection`. No I/O.

Pixel convention (shared with :mod:`skyhold.camera_model`): the centre of the top-left
pixel is (0, 0), ``u`` to the right, ``v`` down; all positions and radii are in pixels.

Moon mode (bright object on a dark sky)
    1. background level and noise from the border ring of the search window
       (median and 1.4826 x MAD), so a sky gradient is followed locally;
    2. threshold at ``background + detect_sigma x noise``, keep the largest connected
       component;
    3. sub-pixel edge points: along rays from the component's centroid through its
       contour points, the half-way crossing between the inside level and the sky
       (for a blurred step this is the true edge, whatever the blur);
    4. the disc: a least-squares circle fitted to the *limb*. The lit part of any phase
       is bounded by the limb (a half circle from cusp to cusp) and the terminator,
       which always lies *inside* the disc; so the fit starts from the minimum
       enclosing circle and iteratively keeps only edge points on or outside the
       current circle, rejecting the terminator;
    5. for a full disc (limb points all the way round and background-subtracted
       intensity moments agreeing with the fit) the centre is the intensity moments,
       which use every pixel; otherwise the limb fit (the lit-part centroid of a half
       Moon is off by about 0.4 R).

Colour mode (the paper's laboratory targets): the centroid (binary moments) of the
largest blob inside a configured HSV range (OpenCV ranges: H 0-179, S and V 0-255; a
hue range with ``low > high`` wraps through red).

Not-found reasons follow PHD2's rejection codes (:class:`Reason`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

Frame = NDArray[np.uint8] | NDArray[np.uint16]
FloatArray = NDArray[np.float64]


class Reason(StrEnum):
    """Why an observation carries no position (``OK`` when it does); the bus's
    ``ObservationReason`` values. A frame the detector cannot use is a camera error."""

    OK = "ok"
    SATURATED = "saturated"
    TOO_FAINT = "too_faint"
    TOO_SMALL = "too_small"
    TOUCHING_EDGE = "touching_edge"
    SIZE_JUMP = "size_jump"
    NO_CANDIDATE = "no_candidate"
    CAMERA_ERROR = "camera_error"
    UNREADABLE = "unreadable"


@dataclass(frozen=True)
class Window:
    """A rectangle of the frame: columns ``x0 <= u < x1``, rows ``y0 <= v < y1`` (px)."""

    x0: int
    y0: int
    x1: int
    y1: int

    @property
    def width(self) -> int:
        return self.x1 - self.x0

    @property
    def height(self) -> int:
        return self.y1 - self.y0

    @staticmethod
    def around(u: float, v: float, half: float, width: int, height: int) -> Window:
        """The window of half-size ``half`` px centred on (u, v), clipped to the frame."""
        return Window(
            max(0, math.floor(u - half)),
            max(0, math.floor(v - half)),
            min(width, math.ceil(u + half) + 1),
            min(height, math.ceil(v + half) + 1),
        )


@dataclass(frozen=True)
class DetectorConfig:
    """Detector settings (pixel quantities in px of the frame being processed).

    Attributes:
        mode: ``"moon"`` or ``"colour"``.
        detect_sigma: threshold above the background, in background noise sigmas.
        min_snr: a candidate whose peak is below ``background + min_snr x noise`` is too faint.
        min_contrast: ... or whose peak is less than this many DN above the background.
        noise_floor_dn: lower bound on the noise estimate (DN); quantisation makes MAD 0.
        min_radius_px: smaller candidates are ``too_small``.
        min_area_px: components smaller than this are noise, not candidates.
        edge_margin_px: a candidate within this distance of the frame border is
            ``touching_edge`` (its centre would be biased).
        saturation_dn: the saturated level; None = the dtype maximum (255 or 1023/65535).
        max_saturated_fraction: reject as ``saturated`` above this fraction of the
            candidate's pixels at the saturated level.
        size_jump_ratio: with an expected radius, a relative change beyond this is a
            ``size_jump``.
        roi_factor: the tracking window's side in disc diameters.
        method: ``"auto"`` (moments for a full disc, limb fit otherwise), ``"limb"`` or
            ``"moments"``.
        full_disc_agreement_px: in ``auto``, moments are used only when they agree with
            the limb fit within this many px.
        limb_half_arc_deg: for a partial Moon, the fit uses edge points within this angle
            of the lit limb's direction (90 deg = cusp to cusp).
        limb_model: for a partial Moon, refine the limb circle by :func:`fit_limb_model`
            (False: the limb circle fit only, ``--limb-fit fast``).
        limb_model_half_arc_deg: the model fit's arc around the lit limb's direction.
        limb_model_max_pixels: > 0 fits an evenly spread subset of that many band pixels.
        limb_model_tol_px: the fit stops when a step moves centre, radius and sigma less.
        limb_model_passes: at most this many fits, each on the band around the last circle.
        limb_model_repass_px: ... a further pass only if the last moved by at least this.
        radius_prior_px, radius_prior_sigma_px: optional known radius and its sigma (px).
        hsv_low, hsv_high: colour mode range (H 0-179, S, V 0-255).
        bit_depth: significant bits of 16-bit frames (10 for the OV5647 raw).
    """

    mode: Literal["moon", "colour"] = "moon"
    detect_sigma: float = 6.0
    min_snr: float = 10.0
    min_contrast: float = 8.0
    noise_floor_dn: float = 0.5
    min_radius_px: float = 3.0
    min_area_px: int = 12
    edge_margin_px: int = 1
    saturation_dn: float | None = None
    max_saturated_fraction: float = 0.5
    size_jump_ratio: float = 0.3
    roi_factor: float = 2.0
    method: Literal["auto", "limb", "moments"] = "auto"
    full_disc_agreement_px: float = 0.3
    limb_half_arc_deg: float = 50.0
    limb_model: bool = True
    limb_model_half_arc_deg: float = 60.0
    limb_model_max_pixels: int = 0
    limb_model_tol_px: float = 0.005
    limb_model_passes: int = 2
    limb_model_repass_px: float = 0.3
    radius_prior_px: float | None = None
    radius_prior_sigma_px: float = 0.2
    hsv_low: tuple[int, int, int] = (35, 80, 80)
    hsv_high: tuple[int, int, int] = (85, 255, 255)
    bit_depth: int = 10

    def __post_init__(self) -> None:
        if self.mode not in ("moon", "colour"):
            raise ValueError(f"mode must be 'moon' or 'colour', not {self.mode!r}")
        if self.method not in ("auto", "limb", "moments"):
            raise ValueError(f"method must be auto, limb or moments, not {self.method!r}")
        if self.detect_sigma <= 0 or self.roi_factor < 1.0:
            raise ValueError("detect_sigma must be > 0 and roi_factor >= 1")


@dataclass(frozen=True)
class Detection:
    """The result for one frame. ``u, v, radius`` are NaN unless ``found``.

    Attributes:
        found: a target position is given.
        u, v: disc centre (px).
        radius: disc radius (px).
        reason: :class:`Reason` (``OK`` when found).
        method: ``"moments"``, ``"limb"``, ``"colour"`` or ``""``.
        snr: candidate peak above background in noise sigmas (0 if none).
        background: background level (DN).
        noise: background noise (DN).
        window: the searched window (the whole frame when not tracking).
        used_roi: the window was a tracking window, not the whole frame.
        limb_points: edge points used by the circle fit.
    """

    found: bool
    u: float = math.nan
    v: float = math.nan
    radius: float = math.nan
    reason: Reason = Reason.NO_CANDIDATE
    method: str = ""
    snr: float = 0.0
    background: float = math.nan
    noise: float = math.nan
    window: Window | None = None
    used_roi: bool = False
    limb_points: int = 0
    detail: str = field(default="", compare=False)


def not_found(reason: Reason, detail: str = "", **kw: object) -> Detection:
    """A not-found detection with its reason."""
    return Detection(found=False, reason=reason, detail=detail, **kw)  # type: ignore[arg-type]


def to_gray(frame: NDArray[np.generic]) -> Frame:
    """Gray (H, W) view of a gray or BGR/BGRA frame (uint8 or uint16)."""
    img: Any = frame
    if img.ndim == 2:
        return img  # type: ignore[no-any-return]
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)  # type: ignore[no-any-return]
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)  # type: ignore[no-any-return]
    if img.ndim == 3 and img.shape[2] == 1:
        return img[:, :, 0]  # type: ignore[no-any-return]
    raise ValueError(f"frame must be (H, W) or (H, W, 1|3|4), got shape {frame.shape}")


def check_frame(frame: object) -> str:
    """An error message for a frame the detector cannot use, or ``""``."""
    if not isinstance(frame, np.ndarray):
        return f"frame is a {type(frame).__name__}, not a numpy array"
    if frame.dtype not in (np.uint8, np.uint16):
        return f"frame dtype must be uint8 or uint16, got {frame.dtype}"
    if frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] not in (1, 3, 4)):
        return f"frame must be (H, W) or (H, W, 1|3|4), got shape {frame.shape}"
    if frame.shape[0] < 8 or frame.shape[1] < 8:
        return f"frame too small: {frame.shape}"
    return ""


def saturation_level(dtype: np.dtype[np.generic], config: DetectorConfig) -> float:
    """The saturated level (DN) of frames of this dtype."""
    if config.saturation_dn is not None:
        return config.saturation_dn
    return 255.0 if dtype == np.uint8 else float(2**config.bit_depth - 1)


def border_stats(image: NDArray[np.generic], ring: int = 3) -> tuple[float, float]:
    """Background level and noise (DN) from the border ring of ``image``: median, 1.4826 MAD."""
    h, w = image.shape[:2]
    r = max(1, min(ring, h // 4, w // 4))
    edge = np.concatenate(
        [
            image[:r, :].ravel(),
            image[h - r :, :].ravel(),
            image[r : h - r, :r].ravel(),
            image[r : h - r, w - r :].ravel(),
        ]
    ).astype(np.float32)
    med = float(np.median(edge))
    mad = float(np.median(np.abs(edge - med)))
    return med, 1.4826 * mad


# ---------------------------------------------------------------- circle geometry


def fit_circle(points: FloatArray) -> tuple[float, float, float]:
    """Least-squares circle through (N, 2) points: algebraic (Kasa) start, then
    Gauss-Newton on the geometric distances. Returns (u, v, r) px."""
    x, y = points[:, 0], points[:, 1]
    mx, my = float(x.mean()), float(y.mean())
    xc, yc = x - mx, y - my
    a = np.column_stack([xc, yc, np.ones_like(xc)])
    b = xc * xc + yc * yc
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    cu, cv = sol[0] / 2.0, sol[1] / 2.0
    r = math.sqrt(max(sol[2] + cu * cu + cv * cv, 1e-12))
    for _ in range(5):
        dx, dy = xc - cu, yc - cv
        d = np.hypot(dx, dy)
        d[d < 1e-9] = 1e-9
        res = d - r
        jac = np.column_stack([-dx / d, -dy / d, -np.ones_like(d)])
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        cu, cv, r = cu + step[0], cv + step[1], r + step[2]
        if abs(step[0]) + abs(step[1]) + abs(step[2]) < 1e-6:
            break
    return float(cu + mx), float(cv + my), float(abs(r))


def angular_coverage(points: FloatArray, cu: float, cv: float, bins: int = 72) -> float:
    """Fraction of the full turn around (cu, cv) covered by the points (0-1)."""
    ang = np.arctan2(points[:, 1] - cv, points[:, 0] - cu)
    idx = ((ang + math.pi) / (2 * math.pi) * bins).astype(np.int64) % bins
    return float(np.unique(idx).size) / bins


def subpixel_edges(
    image: NDArray[np.float32],
    contour: FloatArray,
    centre: tuple[float, float],
    background: float,
    reach: float = 6.0,
    step: float = 0.5,
    min_inner_fraction: float = 0.6,
    half_window: float = 3.0,
) -> FloatArray:
    """Sub-pixel edge points: along the ray from ``centre`` through each contour point
    (sampled every ``step`` px within ``reach`` px), where the profile falls: the first
    moment of its fall within ``half_window`` px of the steepest point (for a blurred
    step, the true edge).

    Points whose fastest fall is at the end of the ray are dropped, and so are points
    whose inside level (brightest inner sample) is below ``min_inner_fraction`` of the
    brightest edges' (the thin cusps and the dim terminator). Returns (M, 2) px.
    """
    cu, cv = centre
    d = contour - np.array([cu, cv])
    dist = np.hypot(d[:, 0], d[:, 1])
    keep = dist > 1.0
    contour, d, dist = contour[keep], d[keep], dist[keep]
    if contour.shape[0] == 0:
        return np.empty((0, 2))
    unit = d / dist[:, None]
    offsets = np.arange(-reach, reach + step / 2, step)  # along the outward ray
    xs = (contour[:, 0:1] + unit[:, 0:1] * offsets[None, :]).astype(np.float32)
    ys = (contour[:, 1:2] + unit[:, 1:2] * offsets[None, :]).astype(np.float32)
    prof = cv2.remap(image, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.astype(np.float64) - background
    inner = prof[:, : offsets.size // 2 + 1].max(axis=1)
    # the edge of a blurred step is where the profile falls fastest
    fall = prof[:, :-1] - prof[:, 1:]
    k = np.argmax(fall, axis=1)
    n = fall.shape[1]
    ok = (inner > 0) & (k > 0) & (k < n - 1)
    if ok.any():
        ok &= inner >= min_inner_fraction * float(np.percentile(inner[ok], 90))
    rows = np.nonzero(ok)[0]
    # edge = first moment of the fall (the line spread function) within +-half_window
    # of its peak: unbiased for a symmetric PSF, and insensitive to the bilinear
    # interpolation's kinks, unlike a parabolic peak
    half = max(1, round(half_window / step))
    idx = k[rows, None] + np.arange(-half, half + 1)[None, :]
    valid = (idx >= 0) & (idx < n)
    f = np.where(valid, fall[rows[:, None], np.clip(idx, 0, n - 1)], 0.0)
    f = np.clip(f, 0.0, None)
    mid = offsets[np.clip(idx, 0, n - 1)] + 0.5 * step  # fall[j] is between samples j, j+1
    t = (f * mid).sum(axis=1) / np.maximum(f.sum(axis=1), 1e-12)
    pts = contour[rows] + unit[rows] * t[:, None]
    return np.asarray(pts, dtype=np.float64)


def limb_circle(
    edges: FloatArray, start: tuple[float, float, float], iterations: int = 12
) -> tuple[float, float, float, int]:
    """Circle through the limb, rejecting the terminator (edge points inside the disc).

    From ``start``, keep the points no more than a tolerance inside (and three
    tolerances outside) the current circle and refit. The tolerance starts at
    max(1 px, 2 % of r) and then shrinks to three times the RMS of the outward
    residuals, which are limb noise only (the terminator is always inward).
    Returns (u, v, r, n_points used).
    """
    cu, cv, r = start
    used = edges
    tol = max(1.0, 0.02 * r)
    for it in range(iterations):
        res = np.hypot(edges[:, 0] - cu, edges[:, 1] - cv) - r
        sel = (res > -tol) & (res < 3.0 * tol)
        if int(sel.sum()) < 8:
            break
        used = edges[sel]
        ncu, ncv, nr = fit_circle(used)
        moved = abs(ncu - cu) + abs(ncv - cv) + abs(nr - r)
        cu, cv, r = ncu, ncv, nr
        res_used = np.hypot(used[:, 0] - cu, used[:, 1] - cv) - r
        if it >= 1 and res_used.size >= 8:
            tol = max(0.25, 3.0 * 1.4826 * float(np.median(np.abs(res_used))))
        if moved < 1e-3 and it >= 2:
            break
    return cu, cv, r, int(used.shape[0])


# ---------------------------------------------------------------- detection


@dataclass(frozen=True)
class _Candidate:
    label: int
    x0: int
    y0: int
    w: int
    h: int
    area: int


def _largest_component(
    mask: NDArray[np.uint8], min_area: int
) -> tuple[NDArray[np.int32], _Candidate | None]:
    n, labels_any, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    labels: NDArray[np.int32] = np.asarray(labels_any, dtype=np.int32)
    if n <= 1:
        return labels, None
    areas = stats[1:, cv2.CC_STAT_AREA]
    k = int(np.argmax(areas)) + 1
    if int(stats[k, cv2.CC_STAT_AREA]) < min_area:
        return labels, None
    s = stats[k]
    cand = _Candidate(
        k,
        int(s[cv2.CC_STAT_LEFT]),
        int(s[cv2.CC_STAT_TOP]),
        int(s[cv2.CC_STAT_WIDTH]),
        int(s[cv2.CC_STAT_HEIGHT]),
        int(s[cv2.CC_STAT_AREA]),
    )
    return labels, cand


def _touches(c: _Candidate, win: Window, width: int, height: int, margin: int) -> tuple[bool, bool]:
    """(touches the frame border, touches the window border)."""
    x0, y0 = win.x0 + c.x0, win.y0 + c.y0
    x1, y1 = x0 + c.w, y0 + c.h
    frame = x0 < margin or y0 < margin or x1 > width - margin or y1 > height - margin
    window = c.x0 == 0 or c.y0 == 0 or c.x0 + c.w >= win.width or c.y0 + c.h >= win.height
    return frame, window and not frame


def detect(
    frame: NDArray[np.generic],
    config: DetectorConfig = DetectorConfig(),
    window: Window | None = None,
    expected_radius: float | None = None,
) -> Detection:
    """Find the target in ``frame`` (gray or BGR, uint8/uint16), searching ``window``
    (whole frame if None). ``expected_radius`` (px) enables the size-jump check."""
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
    return _detect_moon(to_gray(crop), config, win, used_roi, width, height, expected_radius)


def _detect_moon(
    gray: Frame,
    cfg: DetectorConfig,
    win: Window,
    used_roi: bool,
    width: int,
    height: int,
    expected_radius: float | None,
) -> Detection:
    bg, noise = border_stats(gray)
    noise = max(noise, cfg.noise_floor_dn)
    common: dict[str, object] = {
        "background": bg,
        "noise": noise,
        "window": win,
        "used_roi": used_roi,
    }
    level = bg + cfg.detect_sigma * noise
    sat = saturation_level(gray.dtype, cfg)
    if level >= sat:
        return not_found(Reason.SATURATED, "background at the saturated level", **common)
    mask = (gray > level).view(np.uint8)
    labels, cand = _largest_component(mask, cfg.min_area_px)
    if cand is None:
        return not_found(Reason.NO_CANDIDATE, f"nothing above {level:.1f} DN", **common)
    sub = gray[cand.y0 : cand.y0 + cand.h, cand.x0 : cand.x0 + cand.w]
    inside = labels[cand.y0 : cand.y0 + cand.h, cand.x0 : cand.x0 + cand.w] == cand.label
    peak = float(sub[inside].max())
    snr = (peak - bg) / noise
    common["snr"] = snr
    if snr < cfg.min_snr or peak - bg < cfg.min_contrast:
        return not_found(Reason.TOO_FAINT, f"peak {peak - bg:.1f} DN, snr {snr:.1f}", **common)
    on_frame_edge, on_window_edge = _touches(cand, win, width, height, cfg.edge_margin_px)
    if on_frame_edge:
        return not_found(Reason.TOUCHING_EDGE, "candidate touches the frame border", **common)
    if on_window_edge:
        return not_found(Reason.TOUCHING_EDGE, "candidate touches the tracking window", **common)
    n_sat = int(np.count_nonzero(sub[inside] >= sat))
    if n_sat > cfg.max_saturated_fraction * cand.area:
        return not_found(Reason.SATURATED, f"{n_sat} of {cand.area} px saturated", **common)
    if 0.5 * max(cand.w, cand.h) < cfg.min_radius_px:
        return not_found(Reason.TOO_SMALL, f"{cand.w}x{cand.h} px", **common)

    # sub-pixel centre, in crop coordinates, then shifted to the frame
    comp = inside.view(np.uint8)
    contours, _ = cv2.findContours(comp, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=len).reshape(-1, 2).astype(np.float64)
    contour += (cand.x0, cand.y0)
    mom = cv2.moments(comp, binaryImage=True)
    centroid = (mom["m10"] / mom["m00"] + cand.x0, mom["m01"] / mom["m00"] + cand.y0)
    (eu, ev), _ = cv2.minEnclosingCircle(contour.astype(np.float32))
    fimg = gray.astype(np.float32)
    edges = subpixel_edges(fimg, contour, centroid, bg)
    if edges.shape[0] < 8:
        edges = contour
    # start: the enclosing circle's centre, and a radius that ignores the outermost
    # 10 % of edge points (noise); the limb is at least half of the edge points
    er = float(np.percentile(np.hypot(edges[:, 0] - eu, edges[:, 1] - ev), 90))
    cu, cv, r, n_limb = limb_circle(edges, (float(eu), float(ev), er))
    # second pass: rays from the disc centre cross the limb at right angles
    edges2 = subpixel_edges(fimg, contour, (cu, cv), bg)
    if edges2.shape[0] >= 8:
        edges = edges2
        cu, cv, r, n_limb = limb_circle(edges, (cu, cv, r))
    # the lit limb is the half circle centred on the direction of the lit part's
    # intensity centroid; beyond +-90 deg lies the terminator (close to the limb for a
    # gibbous Moon, so the residual test alone cannot reject it near the cusps)
    method = "limb"
    mu, mv = _intensity_moments(fimg, cu, cv, r, bg, noise)
    theta: float | None = None
    for _ in range(2):
        off = math.hypot(mu - cu, mv - cv)
        if not off > max(0.05, 0.003 * r):
            break
        theta = math.atan2(mv - cv, mu - cu)
        ang = np.arctan2(edges[:, 1] - cv, edges[:, 0] - cu) - theta
        ang = (ang + math.pi) % (2.0 * math.pi) - math.pi
        arc = edges[np.abs(ang) < math.radians(cfg.limb_half_arc_deg)]
        if arc.shape[0] < 8:
            break
        cu, cv, r, n_limb = limb_circle(arc, (cu, cv, r))
    if cfg.method != "limb":
        full = angular_coverage(edges[_on_circle(edges, cu, cv, r)], cu, cv) > 0.95
        agree = math.hypot(mu - cu, mv - cv) <= cfg.full_disc_agreement_px
        if cfg.method == "moments" or (full and agree):
            cu, cv, method = mu, mv, "moments"
    if method == "limb" and cfg.limb_model and theta is not None:
        prior = None
        if cfg.radius_prior_px is not None:
            prior = (cfg.radius_prior_px, max(1e-3, cfg.radius_prior_sigma_px))
        lit = labels == cand.label
        su, sv, sr = cu, cv, r
        blur = (1.0, 0.3)
        for _ in range(cfg.limb_model_passes):  # a second pass selects the band around
            fit = fit_limb_model(  # the first's circle
                fimg,
                (su, sv, sr),
                theta,
                math.radians(cfg.limb_model_half_arc_deg),
                lit,
                prior,
                blur=blur,
                max_pixels=cfg.limb_model_max_pixels,
                tol_px=cfg.limb_model_tol_px,
            )
            if fit is None or math.hypot(fit.u - cu, fit.v - cv) > max(3.0, 0.15 * r):
                break
            moved = max(math.hypot(fit.u - su, fit.v - sv), abs(fit.radius - sr))
            su, sv, sr = fit.u, fit.v, fit.radius
            blur = (fit.sigma, fit.limb_darkening)
            cu, cv, r, method = fit.u, fit.v, fit.radius, "limb_model"
            if moved < cfg.limb_model_repass_px:
                break  # the band would hardly change
    if not (math.isfinite(cu) and math.isfinite(cv) and math.isfinite(r)):
        return not_found(Reason.NO_CANDIDATE, "circle fit failed", **common)
    if r < cfg.min_radius_px:
        return not_found(Reason.TOO_SMALL, f"radius {r:.2f} px", **common)
    if expected_radius is not None and expected_radius > 0:
        jump = abs(r - expected_radius) / expected_radius
        if jump > cfg.size_jump_ratio:
            return not_found(
                Reason.SIZE_JUMP, f"radius {r:.1f} px, expected {expected_radius:.1f}", **common
            )
    return Detection(
        found=True,
        u=cu + win.x0,
        v=cv + win.y0,
        radius=r,
        reason=Reason.OK,
        method=method,
        limb_points=n_limb,
        **common,  # type: ignore[arg-type]
    )


def _on_circle(points: FloatArray, cu: float, cv: float, r: float) -> NDArray[np.bool_]:
    res = np.hypot(points[:, 0] - cu, points[:, 1] - cv) - r
    return np.asarray(np.abs(res) < max(1.0, 0.02 * r))


def _intensity_moments(
    image: NDArray[np.float32], cu: float, cv: float, r: float, bg: float, noise: float
) -> tuple[float, float]:
    """Background-subtracted intensity centroid inside a box of half-size r + 4 px."""
    h, w = image.shape
    half = r + 4.0
    x0, y0 = max(0, math.floor(cu - half)), max(0, math.floor(cv - half))
    x1, y1 = min(w, math.ceil(cu + half) + 1), min(h, math.ceil(cv + half) + 1)
    patch = image[y0:y1, x0:x1] - np.float32(bg)
    # pixels within 3 sigma of the sky carry only noise: drop them (symmetric, unbiased)
    patch[patch < 3.0 * noise] = 0.0
    m = cv2.moments(patch)
    if m["m00"] <= 0:
        return math.nan, math.nan
    return m["m10"] / m["m00"] + x0, m["m01"] / m["m00"] + y0


def _detect_colour(
    crop: NDArray[np.generic],
    cfg: DetectorConfig,
    win: Window,
    used_roi: bool,
    width: int,
    height: int,
    expected_radius: float | None,
) -> Detection:
    img: Any = crop[:, :, :3]
    if img.dtype != np.uint8:
        img = (img >> max(0, cfg.bit_depth - 8)).clip(0, 255).astype(np.uint8)
    hsv = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_BGR2HSV)
    lo, hi = cfg.hsv_low, cfg.hsv_high
    if lo[0] <= hi[0]:
        mask = cv2.inRange(hsv, np.array(lo), np.array(hi))
    else:  # hue wraps through red
        a = cv2.inRange(hsv, np.array(lo), np.array((179, hi[1], hi[2])))
        b = cv2.inRange(hsv, np.array((0, lo[1], lo[2])), np.array(hi))
        mask = cv2.bitwise_or(a, b)
    common: dict[str, object] = {"window": win, "used_roi": used_roi}
    labels, cand = _largest_component((mask > 0).view(np.uint8), cfg.min_area_px)
    if cand is None:
        return not_found(Reason.NO_CANDIDATE, "no pixel in the colour range", **common)
    on_frame_edge, on_window_edge = _touches(cand, win, width, height, cfg.edge_margin_px)
    if on_frame_edge or on_window_edge:
        return not_found(Reason.TOUCHING_EDGE, "blob touches the border", **common)
    comp = labels[cand.y0 : cand.y0 + cand.h, cand.x0 : cand.x0 + cand.w] == cand.label
    m = cv2.moments(comp.view(np.uint8), binaryImage=True)
    r = math.sqrt(cand.area / math.pi)
    if r < cfg.min_radius_px:
        return not_found(Reason.TOO_SMALL, f"area {cand.area} px", **common)
    if expected_radius and abs(r - expected_radius) / expected_radius > cfg.size_jump_ratio:
        return not_found(
            Reason.SIZE_JUMP, f"radius {r:.1f} px, expected {expected_radius:.1f}", **common
        )
    return Detection(
        found=True,
        u=m["m10"] / m["m00"] + cand.x0 + win.x0,
        v=m["m01"] / m["m00"] + cand.y0 + win.y0,
        radius=r,
        reason=Reason.OK,
        method="colour",
        snr=math.inf,
        window=win,
        used_roi=used_roi,
    )


# ---------------------------------------------------------------- limb model fit


@dataclass(frozen=True)
class LimbModelFit:
    """Result of :func:`fit_limb_model`: centre and radius (px), blur sigma (px, PSF and
    pixel together), limb-darkening coefficient, pixels used, RMS residual (DN)."""

    u: float
    v: float
    radius: float
    sigma: float
    limb_darkening: float
    pixels: int
    rms_dn: float


_GRID = 0.05  # px, the 1-D edge profile's sampling


def _grid(lo: float, hi: float, sigma: float) -> FloatArray:
    """A fixed grid (multiples of 0.05 px, so the profile is smooth in d) covering
    [lo, hi] plus the blur kernel's reach."""
    reach = 5.0 * sigma + 2.0 * _GRID
    x0 = _GRID * math.floor((lo - reach) / _GRID)
    return np.asarray(
        x0 + _GRID * np.arange(math.ceil((hi + reach - x0) / _GRID) + 1), dtype=np.float64
    )


def _edge_tables(
    x: FloatArray, r: float, sigma: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The 1-D convolutions across a locally straight limb at the grid ``x`` (signed
    distance, negative inside): the disc (1 inside), its limb-darkening part (1 - mu
    inside, mu of a sphere of radius ``r``) and the inward ramp (-x inside), each
    blurred by a Gaussian of ``sigma`` px."""
    s = np.clip(1.0 + np.minimum(x, 0.0) / r, 0.0, 1.0)
    mu = np.sqrt(np.clip(1.0 - s * s, 0.0, 1.0))
    inside = x < 0.0
    n = math.ceil(5.0 * sigma / _GRID)
    k = _GRID * np.arange(-n, n + 1)  # symmetric, so "same" keeps it centred
    g = np.exp(-0.5 * (k / sigma) ** 2)
    g /= g.sum()
    disc = np.convolve(inside.astype(np.float64), g, mode="same")
    dark = np.convolve(np.where(inside, 1.0 - mu, 0.0), g, mode="same")
    ramp = np.convolve(np.where(inside, -x, 0.0), g, mode="same")
    return disc, dark, ramp


def _edge_profile(
    d: FloatArray, r: float, sigma: float, ld: float
) -> tuple[FloatArray, FloatArray]:
    """Blurred radial profile of a limb-darkened disc edge at signed distance ``d`` px
    from the limb (negative inside), inside level 1 at the centre's law
    1 - ld (1 - mu), shifted inwards by sigma^2 / 2r for the limb's curvature; and the
    blurred inward ramp."""
    dd = d + sigma * sigma / (2.0 * r)
    x = _grid(float(dd.min()), float(dd.max()), sigma)
    disc, dark, ramp = _edge_tables(x, r, sigma)
    return np.asarray(np.interp(dd, x, disc - ld * dark)), np.asarray(np.interp(dd, x, ramp))


class _Lerp:
    """Linear interpolation of tables on one uniform grid (start ``x0``, ``n`` points)
    at fixed points ``q``, and the interpolant's slope there."""

    def __init__(self, x0: float, n: int, q: FloatArray) -> None:
        f = (q - x0) / _GRID
        i = np.clip(np.floor(f).astype(np.int64), 0, n - 2)
        self.i, self.w = i, f - i

    def value(self, table: FloatArray) -> FloatArray:
        a, b = table[self.i], table[self.i + 1]
        return np.asarray(a + self.w * (b - a))

    def slope(self, table: FloatArray) -> FloatArray:
        return np.asarray((table[self.i + 1] - table[self.i]) / _GRID)


def fit_limb_model(
    image: NDArray[np.float32],
    start: tuple[float, float, float],
    lit_direction: float,
    half_arc: float,
    lit_mask: NDArray[np.bool_],
    radius_prior: tuple[float, float] | None = None,
    band_in: float = 4.0,
    band_out: float = 4.0,
    blur: tuple[float, float] = (1.0, 0.3),
    max_pixels: int = 0,
    tol_px: float = 1e-3,
    max_iter: int = 25,
) -> LimbModelFit | None:
    """Least-squares fit of a blurred, limb-darkened disc edge to the pixels of the lit
    limb (within ``half_arc`` rad of ``lit_direction``, ``band_in`` px inside to
    ``band_out`` px outside the ``start`` circle (u, v, r) px).

    Model per pixel: ``sky + B(t) x P(d) + C(t) x Q(d)``, d the pixel's distance from
    the limb, P :func:`_edge_profile` (free: centre, radius, blur sigma, limb darkening;
    started at ``blur`` = (sigma, ld)), Q the blurred inward ramp, B and C quadratics in
    the position angle t (so albedo that varies along the limb does not move the
    centre) and sky a constant; the linear ones are solved at each step (variable
    projection). Solver: Levenberg-Marquardt on the 5 nonlinear parameters with the
    analytic Jacobian (Kaufman's projection; the chain rule through the tabulated
    profile, whose radius and sigma derivatives are differences of 1-D tables), stopped
    when a step moves the centre and radius by less than ``tol_px``. Pixels whose ray
    ``band_in + 2`` px further inside leaves ``lit_mask`` (a thin horn, the terminator)
    are left out; ``max_pixels`` > 0 keeps an evenly spread subset of that many.
    ``radius_prior`` (r0, sigma_r) px adds (r - r0) / sigma_r, in units of the residual
    noise, to the cost. Returns None when too few pixels or the fit fails.
    """
    cu, cv, r = start
    h, w = image.shape
    half = r + band_out + 1.0
    x0, y0 = max(0, math.floor(cu - half)), max(0, math.floor(cv - half))
    x1, y1 = min(w, math.ceil(cu + half) + 1), min(h, math.ceil(cv + half) + 1)
    gx = np.arange(x0, x1, dtype=np.float64) - cu
    gy = np.arange(y0, y1, dtype=np.float64) - cv
    dist = np.hypot(gx[None, :], gy[:, None])
    sel = (dist > r - band_in) & (dist < r + band_out)
    iy, ix = np.nonzero(sel)
    ex, ey = gx[ix], gy[iy]
    ang = np.arctan2(ey, ex) - lit_direction
    ang = (ang + math.pi) % (2.0 * math.pi) - math.pi
    keep = np.abs(ang) < half_arc
    ix, iy, ang, rr = ix[keep], iy[keep], ang[keep], dist[iy[keep], ix[keep]]
    # the inner end of the band must be lit: no horn, no terminator
    depth = (r - band_in - 2.0) / np.maximum(rr, 1e-9)
    jx = np.rint(cu + (ix + x0 - cu) * depth).astype(np.int64)
    jy = np.rint(cv + (iy + y0 - cv) * depth).astype(np.int64)
    ok = (jx >= 0) & (jx < w) & (jy >= 0) & (jy < h)
    lit = np.zeros(ok.shape, dtype=bool)
    lit[ok] = lit_mask[jy[ok], jx[ok]]
    ix, iy, ang = ix[lit], iy[lit], ang[lit]
    if max_pixels > 0 and ix.size > max_pixels:
        pick = np.linspace(0, ix.size - 1, max_pixels).round().astype(np.int64)
        ix, iy, ang = ix[pick], iy[pick], ang[pick]
    n = int(ix.size)
    if n < 30:
        return None
    xs, ys, t = (ix + x0).astype(np.float64), (iy + y0).astype(np.float64), ang / half_arc
    y = image[iy + y0, ix + x0].astype(np.float64)
    tt = np.column_stack([np.ones(n), t, t * t])
    lo = np.array([cu - 3.0, cv - 3.0, 0.8 * r, 0.3, 0.0])
    hi = np.array([cu + 3.0, cv + 3.0, 1.2 * r, 4.0, 0.95])

    def evaluate(p: FloatArray) -> tuple[FloatArray, dict[str, Any]] | None:
        u, v, rad, sig, ld = (float(q) for q in p)
        dx, dy = xs - u, ys - v
        dst = np.hypot(dx, dy)
        dd = dst - rad + sig * sig / (2.0 * rad)
        grid = _grid(float(dd.min()), float(dd.max()), sig)
        disc, dark, ramp = _edge_tables(grid, rad, sig)
        lerp = _Lerp(float(grid[0]), grid.size, dd)
        ptab = disc - ld * dark
        prof, rmp = lerp.value(ptab), lerp.value(ramp)
        a = np.empty((n, 7))
        a[:, 0] = 1.0
        a[:, 1:4] = prof[:, None] * tt
        a[:, 4:7] = rmp[:, None] * tt
        q, rq = np.linalg.qr(a)
        try:
            coef = np.linalg.solve(rq, q.T @ y)
        except np.linalg.LinAlgError:
            return None
        res = np.asarray(a @ coef - y)
        if not np.all(np.isfinite(res)):
            return None
        state = {
            "dx": dx,
            "dy": dy,
            "dst": dst,
            "grid": grid,
            "dark": dark,
            "ptab": ptab,
            "ramp": ramp,
            "lerp": lerp,
            "q": q,
            "coef": coef,
        }
        return res, state

    def jacobian(p: FloatArray, st: dict[str, Any]) -> FloatArray:
        _, _, rad, sig, ld = (float(q) for q in p)
        lerp: _Lerp = st["lerp"]
        coef = st["coef"]
        b, c = tt @ coef[1:4], tt @ coef[4:7]
        m_dd = b * lerp.slope(st["ptab"]) + c * lerp.slope(st["ramp"])
        er, es = 1e-3 * rad, 1e-3
        _, dark_r, _ = _edge_tables(st["grid"], rad + er, sig)
        disc_s, dark_s, ramp_s = _edge_tables(st["grid"], rad, sig + es)
        jac = np.empty((n, 5))
        jac[:, 0] = -m_dd * st["dx"] / st["dst"]
        jac[:, 1] = -m_dd * st["dy"] / st["dst"]
        jac[:, 2] = m_dd * (-1.0 - sig * sig / (2.0 * rad * rad)) - b * ld * lerp.value(
            (dark_r - st["dark"]) / er
        )
        jac[:, 3] = (
            m_dd * sig / rad
            + b * lerp.value((disc_s - ld * dark_s - st["ptab"]) / es)
            + c * lerp.value((ramp_s - st["ramp"]) / es)
        )
        jac[:, 4] = -b * lerp.value(st["dark"])
        q = st["q"]
        return np.asarray(jac - q @ (q.T @ jac))  # Kaufman: project out the linear part

    def prior_res(p: FloatArray, scale: float) -> float:
        if radius_prior is None:
            return 0.0
        return scale * (float(p[2]) - radius_prior[0]) / radius_prior[1]

    p = np.clip(np.array([cu, cv, r, blur[0], blur[1]]), lo, hi)
    ev = evaluate(p)
    if ev is None:
        return None
    res, st = ev
    lam = 1e-3
    for _ in range(max_iter):
        scale = max(1e-6, float(np.std(res)))
        cost = float(res @ res) + prior_res(p, scale) ** 2
        jac = jacobian(p, st)
        jtj = jac.T @ jac
        grad = jac.T @ res
        if radius_prior is not None:
            pr = scale / radius_prior[1]
            jtj[2, 2] += pr * pr
            grad[2] += pr * prior_res(p, scale)
        diag = np.maximum(np.diag(jtj), 1e-12)
        step_px = math.inf
        for _ in range(8):
            try:
                delta = -np.linalg.solve(jtj + lam * np.diag(diag), grad)
            except np.linalg.LinAlgError:
                return None
            cand = np.clip(p + delta, lo, hi)
            ev = evaluate(cand)
            if ev is not None:
                new_cost = float(ev[0] @ ev[0]) + prior_res(cand, scale) ** 2
                if new_cost <= cost:
                    step_px = float(np.max(np.abs(cand - p)[:4]))
                    p, (res, st) = cand, ev
                    lam = max(1e-7, 0.1 * lam)
                    break
            lam *= 10.0
        else:
            break  # no step lowers the cost: at the minimum (or stuck)
        if step_px < tol_px:
            break
    if not np.all(np.isfinite(p)):
        return None
    rms = float(np.sqrt(np.mean(res**2)))
    return LimbModelFit(float(p[0]), float(p[1]), float(p[2]), float(p[3]), float(p[4]), n, rms)
