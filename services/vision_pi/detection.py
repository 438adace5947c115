"""What the detector returns: a :class:`Detection` per frame, its :class:`Reason` when
nothing is found, and the :class:`BlurHint` and :class:`PhaseHint` a tracker carries to
the next frame."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

from skyhold.vision_pi.edge_blur import DirectionalBlur
from skyhold.vision_pi.frame import Window
from skyhold.vision_pi.sky_model import SkyModel
from skyhold.vision_pi.smear_psf import Smear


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
        detail: why not found, in words.
        sky: the sky model used (Moon mode), for the next frame's ``detect(sky=)``.
        blur: the blur found (Moon mode, found), for the next frame's ``detect(blur=)``.
        phase: a partial Moon's phase angle used by its phase-bias correction (Moon
            mode, ``limb_phase``), for the next frame's ``detect(phase=)``; the carried
            hint itself where it was used.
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
    sky: SkyModel | None = field(default=None, compare=False, repr=False)
    blur: BlurHint | None = field(default=None, compare=False, repr=False)
    phase: PhaseHint | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class PhaseHint:
    """A partial Moon's phase angle measured on one frame, for the next ones (a
    tracker's: it changes by ~0.5 deg an hour): ``phase`` (rad), the value after the
    phase-bias model's refinement through the lit area
    (:func:`~skyhold.vision_pi.phase_correction._phase_corrected_circle`), and the lit
    part's ``fill`` of its circle on that frame (:func:`~skyhold.vision_pi.lit_part.disc_fill`,
    0-1). A frame whose fill departs from it by more than ``DetectorConfig.phase_carry_fill``
    (a cloud, an exposure step, another target) measures its phase afresh."""

    phase: float
    fill: float


@dataclass(frozen=True)
class OuterBlur:
    """A partial Moon's PSF blur by direction from the outer half of its lit limb's
    fall (:func:`~skyhold.vision_pi.outer_blur.measure_outer_blur`): ``blur``
    (sigma^2(phi), px^2, its rms the step + ramp estimator's; None where not
    significant or not measurable), the anisotropy's significance ``z`` (standard
    errors: the larger of the residuals' and a block jackknife's, the residuals' alone
    where they already put it under the gate; NaN where not measurable) and the
    lit-limb ``points`` it was measured on."""

    blur: DirectionalBlur | None
    z: float
    points: int = 0


@dataclass(frozen=True)
class BlurHint:
    """The blur found on one frame, for the next frame (a tracker's: the PSF and the
    seeing change over seconds, not from frame to frame): the step + ramp edges' sigma
    (px, NaN if not used), used instead of the search over
    :func:`~skyhold.vision_pi.step_ramp.step_ramp_blurs` when it lies within their range, and the
    blur by direction where it was resolved (``directional``: a smear or an astigmatic PSF), then
    used with it. ``checked``: the sigma was carried to this frame and its check
    (:func:`~skyhold.vision_pi.carried_blur._blur_trials`) kept it, so it is one measurement
    confirmed on a second frame's noise: the next frame uses it unchecked (the tracker's refit,
    every few frames, searches afresh for a PSF that drifted); a sigma found by a search or changed
    by a check is checked on the next frame. ``smear``: the straight smear the phase-bias model
    measured with that directional blur (:func:`~skyhold.vision_pi.smear_estimate._smear_psf`),
    carried with it (its estimate costs five model renders and searches, ~10-40 ms; the directional
    blur it goes with is carried as measured until the refit too), or the crescent's smear
    (``DetectorConfig.crescent_smear``) found with the round sigma, used with it where
    the next frame's check keeps that sigma (``crescent_smear_carry``). ``outer``: the
    PSF's blur by direction from the lit limb's outer fall (``DetectorConfig.outer_blur``,
    ~10 ms at 2592x1944), its outcome carried (round too; a shape b / a, c / a at the
    next frame's sigma) until the tracker's blur refit (None: not measured)."""

    edge_sigma: float = math.nan
    directional: DirectionalBlur | None = None
    checked: bool = False
    smear: Smear | None = None
    outer: OuterBlur | None = None


def not_found(reason: Reason, detail: str = "", **kw: object) -> Detection:
    """A not-found detection with its reason."""
    return Detection(found=False, reason=reason, detail=detail, **kw)  # type: ignore[arg-type]
