"""The detector's settings (:class:`DetectorConfig`; pixel quantities in px of the frame)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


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
        limb_half_arc_deg: for a partial Moon, the fit uses edge points within this angle
            of the lit limb's direction (90 deg = cusp to cusp).
        lit_direction_check: a partial Moon's lit direction (from its centroid) more
            than 90 deg from the edges' bright side (the edge points weighted by their
            inside level) is replaced by that side (False: as before session 18), where
            the circle is narrower than ``lit_check_enclosing`` of the lit part's
            enclosing circle (the lit part of any phase spans the disc's diameter
            through the cusps: a narrower circle runs between limb and terminator).
            It mends JPEG's flipped gibbous Moons at 640x480 (7.3-7.8 px -> 0.04-0.06);
            on a dense aureole, a case already grossly off (20.5 px), it flips one more
            frame (0.22 -> 14.9 px), whose edges lie on the glow; no suite case changes
            verdict (docs/vision.md, session 18, branch ``indep``).
        glow_core: the checks for a glow round the Moon (an aureole: dew or dust on
            the lens; :mod:`skyhold.vision_pi.glow`). A candidate whose contour lies in
            a glow on at least ``glow_ray_fraction`` of its rays (the limb's step more
            than max(``glow_min_depth_px``, ``glow_min_depth_fraction`` x the
            candidate's half size) inside it, over a smooth rise) is cut above the
            glow's foot plus ``glow_core_fraction`` of the step: a full Moon's aureole
            (session 19: radius 16-58 px too large, centre up to 1.7 px off; 64 of 64
            such rays, where the suites' and the independent renderer's other frames
            have at most 0.77, on sharpened crescents). A partial Moon's circle with the
            limb's step well inside it on at least ``glow_lit_fraction`` of its lit
            side's rays is fitted again on the candidate cut above that glow, once, and
            refused if still so or if there is no glow (session 19: 6-27 px off at
            gibbous and half phase under a dense aureole, then 0.02-0.24 px).
        disc_conditional_weights: a full disc's limb points (the detector's Tukey
            circle and the tracking refine's) weighted a second time, by the inverse of
            each one's expected squared residual given its step height
            (:func:`~skyhold.vision_pi.disc_limb.conditional_weights`: the edge and
            the height a ray's fit finds move together with the noise, and a mare's
            rim under the blur lowers both), the slope and spread measured on the
            frame's own points about the first circle (session 20: RMS centre error of
            full Moons with maria and blur 0.057 -> 0.053 px on the suite's frames,
            0.034 -> 0.031 and 0.043 -> 0.038 on two held-out draws of every class).
        limb_model: for a partial Moon, refine the limb circle by
            :func:`~skyhold.vision_pi.limb_model.fit_limb_model` (False: the limb circle fit only,
            ``--limb-fit fast``).
        phase_bias: for a partial Moon (no radius prior), the circle through the step +
            ramp limb points corrected by their bias on a noise-free model of the lit
            part (:func:`~skyhold.vision_pi.phase_correction._phase_corrected_circle`), method
            ``"limb_phase"``, instead of the limb model (False: as before).
        limb_model_half_arc_deg: the model fit's arc around the lit limb's direction.
        limb_model_max_pixels: > 0 fits an evenly spread subset of that many band pixels.
        limb_model_tol_px: the fit stops when a step moves centre, radius and sigma less.
        limb_model_passes: at most this many fits, each on the band around the last circle.
        limb_model_repass_px: ... a further pass only if the last moved by at least this.
        limb_model_max_move_px, limb_model_max_move_sigma: the model fit's centre is
            kept within max(this px, 1.5 % of r) of the limb circle's, or, from a fit
            not pinned at a bound, within this many of the circle's own (correlated)
            centre sigmas (else the circle is the result;
            :func:`~skyhold.vision_pi.detector._model_agrees`).
        full_disc_coverage: a disc whose limb points cover more than this fraction of
            the turn (36 bins) is full: its centre is the circle through all of them.
        full_disc_fill: ... or whose lit part fills more than this fraction of it
            (:func:`~skyhold.vision_pi.lit_part.disc_fill`; a Moon 25 deg from full fills 0.95),
            with its lit centroid at the centre in either case.
        gibbous_deficit_sigma, gibbous_min_deficit_px: a disc with limb points all
            round is still gibbous when its edge points dip inside the circle as a
            terminator does (:func:`~skyhold.vision_pi.lit_part.terminator_deficit`) by more than
            max(this px, this many sigmas), and its limb points' step heights fall towards the
            deficit by more than ``gibbous_shading_sigma`` of their own fit's sigma
            (:func:`~skyhold.vision_pi.disc_limb.shading_fall`).
        sky_tile_samples, sky_quadratic_min_tiles: :func:`~skyhold.vision_pi.sky_model.fit_sky`'s
            tiles.
        sky_reuse_drift_sigma: a sky passed to :func:`~skyhold.vision_pi.detector.detect` is
            refitted when the window's outer ring is off it by more than this many noise sigmas.
        edge_points: the contour is decimated to about this many rays for the edge fit.
        edge_points_low_snr, low_snr: ... and to this many for a Moon whose peak is
            below ``low_snr`` noise sigmas (under-exposed: noisier edges).
        edge_ray_spacing_px: ... and at least one ray per this many of the contour's
            pixels (a large Moon's limb averaged over its pixels, not over 96 of them:
            rays 2 px apart sample disjoint 2x2 bilinear footprints, so each adds
            independent noise; closer ones share pixels). 0: the counts alone. At 2
            a contour under 192 px (r < ~34 px: 640x480) keeps its 96 rays.
        edge_reach_px: the rays' half-length (px) on the first pass (the second follows
            the measured blur).
        step_ramp_edges: the limb points by :func:`~skyhold.vision_pi.step_ramp.step_ramp_edges`
            after the first-moment passes (the step alone below ``low_snr``), a full disc's
            circle by :func:`~skyhold.vision_pi.circle_fit.robust_circle` through them, a partial
            Moon's (above ``low_snr``) through those within ``step_ramp_half_arc_deg`` of the lit
            direction whose model window is lit (False: the first-moment edges only).
        blur_median: the step + ramp search's blur is the one most rays fit best
            (the median over rays of each ray's residual relative to its least:
            :mod:`skyhold.vision_pi.blur_median`);
            False: the least residual summed over the rays (a few rays with a mare
            within a blur width of the limb then choose it).
        step_ramp_recheck, step_ramp_recheck_px, step_ramp_recheck_passes: a
            partial Moon whose phase-bias correction declined (method ``limb`` or
            ``limb_model``) after its step + ramp circle was refused for lying more
            than max(1 px, 0.05 r) from the first-moment circle is fitted again from
            the step + ramp circle: its edges measured again on rays from its own
            centre (up to ``step_ramp_recheck_passes`` times) and kept once it moves
            by at most ``step_ramp_recheck_px`` (the first-moment circle was the one
            off: a window truncating a wide blur, a faint crescent's noise); below
            ``low_snr`` the first-moment edges are then measured from its centre
            (False: that frame's uncorrected circle, as before session 10).
        phase_mismatch_max: a circle whose lit part's centroid lies more than this
            fraction of r nearer its centre than the lit area implies
            (:func:`~skyhold.vision_pi.lit_part.phase_mismatch`) is refused (``no_candidate``).
        radius_prior_px, radius_prior_sigma_px: optional known radius and its sigma (px).
        phase_bias_clip: the phase-bias model clips where the frame's Moon clips
            (at its own level on the clipped region's boundary): a clipped limb's
            profile.
        phase_bias_law: for a faint partial Moon (below ``low_snr``: limb points by
            the step alone), the phase-bias model's lunar-Lambert L fitted per sector
            of position angle to the disc's interior
            (:mod:`~skyhold.vision_pi.law_sectors`) instead of the fixed 0.6.
        smear_psf: the phase-bias model's PSF is a straight smear (a segment over a
            round Gaussian) measured on the frame's lit limb where its blur differs
            by direction, the lit part's shape taken out
            (:func:`~skyhold.vision_pi.smear_estimate._smear_psf`); False: the elliptical Gaussian
            of the one-step shape correction, as before.
        outer_blur: a partial Moon's PSF blur by direction measured on the outer half
            of each lit-limb ray's fall (:mod:`~skyhold.vision_pi.outer_blur`) and,
            where its anisotropy is at least ``outer_blur_min_z`` standard errors,
            used as the phase-bias model's elliptical PSF (and the limb points' blur
            by direction) where the step + ramp search resolved none: an astigmatic
            or pinched PSF, below the search's ``ANISOTROPY_MIN``, moves half and
            gibbous Moons at 2592x1944 by up to 0.4 px (0.05-0.27 with it, docs/vision.md
            session 22). Not on a clipped limb (the model it compares with is not
            clipped), below ``low_snr`` (the step alone) or past
            ``outer_blur_max_phase_deg`` (crescents, measured worse), nor where the
            edge sigma is under ``outer_blur_min_sigma_px`` (the outer window, 2.5
            sigma, then spans under 2 px: the PSF's variance is no more than the
            pixel's and the samples' interpolation add, and at 640x480 the measure
            only moved round-PSF frames).
        smear_robust: the smear measure's harmonic a + b cos 2 phi + c sin 2 phi is
            fitted to the per-direction blurs robustly (Tukey's biweight,
            :func:`~skyhold.vision_pi.edge_blur.robust_harmonic_fit`; session 11,
            ``moth``), on the frame and on each model alike; False: least squares.
        smear_fall_mid: the smear measure's step + ramp search (frame and models) is
            centred on each ray's middle of the fall's half-maximum run, not its
            steepest sample (:func:`~skyhold.vision_pi.step_ramp._fall_mid`; session 11, ``moth2``:
            a smear's ramp under sharp optics has its steepest sample at a corner); False: as
            before.
        directional_low_snr: the step + ramp search also fits the blur by direction
            below ``low_snr`` (the step alone); False (session 10, ``cres``): a round
            blur there (the noise of the per-direction blurs reads a round PSF as
            anisotropic on faint crescents, and the phase-bias model's smear from it
            moved their circles 3-5 px).
        directional_pixel_floor: the step + ramp search's blur by direction is used only
            where its narrowest edge is at least the pixel's own box (variance 1/12
            px^2): a narrower one is no PSF but the maria's pattern in the per-direction
            best blurs (wider where a mare's rim lies in the window; session 11, a full
            Moon under 0.26 px blur read as a 1.4 px smear, 0.64 px off), and the round
            blur is used (False: any anisotropy above ``ANISOTROPY_MIN``, as before).
        crescent_smear: on a crescent (phase from the lit fill beyond
            ``crescent_smear_phase_deg``) at or above ``low_snr`` whose step + ramp
            search resolved no directional blur, the smear is still measured by
            :func:`~skyhold.vision_pi.smear_estimate._smear_psf` (its own wide search on every
            lit-limb ray, with its refusals) and, where found, the phase-bias model uses it and the
            limb points are measured again with its blur by direction (session 11,
            ``motc``: the detector's ~24-ray search reads 0.23-0.31 anisotropy on
            crescents under 4.5-6 px smears that the wide search reads 0.56-0.82); a
            wide measure along the lit direction is refused (``_smear_psf``'s
            ``off_lit_axis``). Not on a frame whose carried round blur was used as it
            came (no search ran there either): there the smear carried with it
            (:attr:`BlurHint.smear`) is used, if ``crescent_smear_carry``.
        crescent_smear_carry: a tracked crescent's smear found by ``crescent_smear``
            is carried to the next frames with its round blur, as a directional blur's
            smear is, until the tracker's refit (session 12, ``trk``: before, the frames
            whose carried blur was kept by its check dropped the smear).
        phase_carry_fill: a carried phase (``detect(phase=)``, a
            :class:`~skyhold.vision_pi.detection.PhaseHint`) is used without its
            refinement's renders while this frame's lit fill lies within this of the
            hint's (0-1 of the disc; 0.02 ~ 2.3 deg of phase at a half Moon, where
            df/da = sin(a) / 2: the Moon moves 0.5 deg an hour), else measured afresh
            (session 17, ``phc``).
        hull_start: where the first limb circle holds fewer than
            ``hull_start.CUSPS_ONLY_FRACTION`` of the edge points (the cusps alone:
            a crescent whose lit limb spans under 180 deg has an enclosing circle
            inside its limb), it is fitted again from the circle through the edge
            points' convex hull, and that one kept if it holds more points (session
            12, ``crem``: such frames were refused by the lit-part test or 10 px off).
        disagreed_sr_blur: on a crescent (phase from the lit fill beyond
            ``crescent_smear_phase_deg``) at or above ``low_snr`` (the full step + ramp
            model; the step alone's blur is low) whose step + ramp circle disagreed with the
            first moment's and was not kept, the phase-bias correction's step + ramp
            estimator still uses the round blur that search fitted, not the first
            moment's width (session 12, ``crem``: on crescents under 2.4-3.0 px
            blur the first moment's width was 1.55-1.92 px, the search's 2.5-3.1, and
            the correction left 1.2-1.3 px).
        hsv_low, hsv_high: colour mode range (H 0-179, S, V 0-255).
        bit_depth: significant bits of 16-bit frames (10 for the OV5647 raw); a frame with
            larger values is taken at the bits they need (:func:`frame.saturation_level`).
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
    full_disc_coverage: float = 0.85
    gibbous_deficit_sigma: float = 10.0
    gibbous_min_deficit_px: float = 0.3
    gibbous_shading_sigma: float = 3.0
    sky_tile_samples: int = 12
    sky_reuse_drift_sigma: float = 0.5
    sky_quadratic_min_tiles: int = 48
    edge_points: int = 96
    edge_points_low_snr: int = 300
    low_snr: float = 50.0
    edge_ray_spacing_px: float = 2.0
    edge_reach_px: float = 6.0
    step_ramp_edges: bool = True
    step_ramp_half_arc_deg: float = 85.0
    blur_median: bool = True
    step_ramp_recheck: bool = True
    step_ramp_recheck_px: float = 0.25
    step_ramp_recheck_passes: int = 3
    limb_half_arc_deg: float = 50.0
    lit_direction_check: bool = True
    lit_check_enclosing: float = 0.95
    glow_core: bool = True
    glow_ray_fraction: float = 0.9
    glow_min_depth_px: float = 8.0
    glow_min_depth_fraction: float = 0.08
    glow_core_fraction: float = 0.2
    glow_lit_fraction: float = 0.5
    disc_conditional_weights: bool = True
    limb_model: bool = True
    phase_bias: bool = True
    limb_model_half_arc_deg: float = 60.0
    limb_model_max_pixels: int = 0
    limb_model_tol_px: float = 0.005
    limb_model_passes: int = 2
    limb_model_repass_px: float = 0.3
    limb_model_max_move_px: float = 1.0
    limb_model_max_move_sigma: float = 3.0
    phase_mismatch_max: float = 0.25
    full_disc_fill: float = 0.95
    radius_prior_px: float | None = None
    radius_prior_sigma_px: float = 0.2
    phase_bias_clip: bool = True
    phase_bias_law: bool = True
    smear_psf: bool = True
    outer_blur: bool = True
    outer_blur_min_z: float = 4.0
    outer_blur_max_phase_deg: float = 100.0
    outer_blur_min_sigma_px: float = 0.8
    smear_robust: bool = True
    smear_fall_mid: bool = True
    directional_low_snr: bool = False
    directional_pixel_floor: bool = True
    crescent_smear: bool = True
    crescent_smear_phase_deg: float = 105.0
    crescent_smear_carry: bool = True
    phase_carry_fill: float = 0.02
    hull_start: bool = True
    disagreed_sr_blur: bool = True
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
        if not self.edge_ray_spacing_px >= 0:
            raise ValueError("edge_ray_spacing_px must be >= 0")

    def ray_count(self, snr: float, contour_px: float) -> int:
        """The limb rays for a Moon of peak ``snr`` (noise sigmas) whose outer contour
        has ``contour_px`` pixels: ``edge_points`` (``edge_points_low_snr`` below
        ``low_snr``), or one per ``edge_ray_spacing_px`` contour pixels if more."""
        n = self.edge_points if snr >= self.low_snr else self.edge_points_low_snr
        if self.edge_ray_spacing_px > 0:
            n = max(n, round(contour_px / self.edge_ray_spacing_px))
        return n


def _radius_prior(cfg: DetectorConfig) -> tuple[float, float] | None:
    """The known radius and its sigma (px), or None."""
    if cfg.radius_prior_px is None:
        return None
    return cfg.radius_prior_px, max(1e-3, cfg.radius_prior_sigma_px)
