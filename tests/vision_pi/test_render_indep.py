"""The independent renderer's truth, and the detector on its frames (session 18, issue 14).

The renderer (tests/vision_pi/render_indep.py) was written from physics without reading
our own two: its truth is checked against OpenCV's moments on a uniform disc, and its PSFs
keep the centroid. The detector's cases (one switch each on a linear Lommel-Seeliger
baseline) are held to the issue's bounds on every frame; a case out of bound is a strict
xfail naming the worst error measured (``python -m tests.vision_pi.indep`` prints the
table with more frames).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from skyhold.camera_model import CameraModel
from skyhold.vision_pi.detector import DetectorConfig, Reason, detect

from .indep import BOUND, LUTS, PHASES, run_case, seed_of
from .indep import CASES as CASES_INDEP
from .render_indep import Switches, moments_centre, reflectance, render, truth_check
from .robustness_cases import case_params

MODES = ("640x480", "1296x972", "2592x1944")
FRAMES = {"640x480": 4, "1296x972": 3, "2592x1944": 2}
KINDS = (
    "baseline", "gamma", "sharpen", "maria", "rays", "seeing", "astig", "hapke", "jpeg", "cloud",
)  # fmt: skip
#: cases out of bound: the worst error (px) measured on the test's own frames
NOT_MET: dict[tuple[str, str, str], float] = {
    # an asymmetric PSF: 0.30017 px (its second frame's anisotropy 3.5 standard errors,
    # under the outer-fall measure's gate: docs/vision.md, session 22)
    ("seeing", "half", "2592x1944"): 0.3002,
}


@pytest.mark.parametrize("mode", MODES)
def test_truth_is_the_moments_centre_of_a_uniform_disc(mode: str) -> None:
    """Anti-aliased limb (8x8 samples a px): OpenCV's moments within 0.01 px."""
    for seed in range(3):
        assert truth_check(mode, seed) < 0.01


@pytest.mark.parametrize("psf", ["gauss", "astig", "defocus", "seeing"])
def test_psfs_keep_the_centroid(psf: str) -> None:
    """A blurred uniform disc keeps its moments centre (seeing's image motion is removed)."""
    sw = Switches(photometry="uniform", psf=psf, noise=False, depth="10")
    for seed in range(3):
        frame, t = render("1296x972", 0.0, sw, seed)
        f = frame.astype(np.float64) - np.median(frame)
        u, v = moments_centre(np.where(f > 0, f, 0.0))
        assert math.hypot(u - t.u, v - t.v) < 0.01


def test_lommel_seeliger_full_moon_is_flat_and_hapke_darkens_the_limb_a_little() -> None:
    mu = np.array([1.0, 0.5, 0.05])
    ls = reflectance(mu, mu, 0.0, "lommel")
    assert np.allclose(ls, ls[0])
    hk = reflectance(mu, mu, 0.0, "hapke")
    assert 0.85 < hk[-1] / hk[0] < 0.98


def test_srgb_frame_is_brighter_and_same_geometry() -> None:
    """The gamma switch changes only the levels: same truth, brighter sky and limb."""
    lin, t1 = render("640x480", 90.0, Switches(noise=False), 5)
    gam, t2 = render("640x480", 90.0, Switches(noise=False, gamma=True), 5)
    assert (t1.u, t1.v, t1.radius) == (t2.u, t2.v, t2.radius)
    assert np.median(gam) > 2 * np.median(lin)


@pytest.mark.parametrize("phase", [0.0, 90.0])
def test_left_aligned_10_bit_frame_is_measured_as_its_counts(phase: float) -> None:
    """10-bit data scaled to 16 bits (x64), as a raw frame saved left-justified: the
    detector shifts it back (``frame.to_gray``, ``right_justified``) and measures exactly what it
    measures on the 10-bit counts (it refused every such frame as saturated before)."""
    frame, t = render("1296x972", phase, Switches(depth="16"), 3)
    counts, _ = render("1296x972", phase, Switches(depth="10"), 3)
    assert np.array_equal(frame, counts.astype(np.uint16) * 64)
    det, ref = detect(frame), detect(counts)
    assert det.found and det.reason is Reason.OK
    assert (det.u, det.v, det.radius) == (ref.u, ref.v, ref.radius)
    assert math.hypot(det.u - t.u, det.v - t.v) < BOUND["full" if phase == 0.0 else "half"]


@pytest.mark.parametrize("phase", [0.0, 90.0])
def test_a_full_range_16_bit_frame_is_measured(phase: float) -> None:
    """A 16-bit camera's frame (the 10-bit counts x 64 plus 0-63: odd values above the
    10-bit range) was refused as saturated at ``bit_depth`` 10's 1023 DN; its saturated
    level now follows its values (``frame.saturation_level``)."""
    counts, t = render("1296x972", phase, Switches(depth="10"), 3)
    rng = np.random.default_rng(1)
    frame = (counts.astype(np.uint32) * 64 + rng.integers(0, 64, counts.shape)).astype(np.uint16)
    det = detect(frame)
    assert det.found and det.reason is Reason.OK
    assert math.hypot(det.u - t.u, det.v - t.v) < BOUND["full" if phase == 0.0 else "half"]


def _jpeg_gibbous(i: int) -> tuple[np.ndarray, float, float]:
    frame, t = render(
        "640x480", 45.0, Switches(jpeg=True), seed_of("640x480", "gibbous", "jpeg", i)
    )
    return frame, t.u, t.v


def test_jpeg_gibbous_in_bound_with_the_default_config() -> None:
    """The minimal frames of the JPEG failure (640x480, 45 deg, q85): a first circle 10 %
    narrower than the lit part's enclosing one, between limb and terminator, puts the
    centroid's lit direction on the dark side; ``lit_direction_check`` (on) takes the
    edges' bright side instead."""
    for i in (1, 3):
        frame, u, v = _jpeg_gibbous(i)
        det = detect(frame)
        assert math.hypot(det.u - u, det.v - v) <= BOUND["gibbous"]


def test_jpeg_gibbous_lit_direction_flips_without_the_check() -> None:
    """Without ``lit_direction_check`` the same frames are 7.3-7.8 px off (the phase-bias
    correction applied towards the dark side doubles the error)."""
    cfg = DetectorConfig(lit_direction_check=False, glow_core=False)
    for i in (1, 3):
        frame, u, v = _jpeg_gibbous(i)
        det = detect(frame, cfg)
        assert math.hypot(det.u - u, det.v - v) > 3 * BOUND["gibbous"]


def test_a_psf_sharper_than_the_pixel_both_ways_does_not_raise() -> None:
    """The dense-aureole frame whose directional blur fell below the pixel's 1/12 px^2
    on both axes (a ValueError in the phase correction before session 18)."""
    sw = Switches(cloud="dense")
    frame, _ = render("1296x972", 45.0, sw, seed_of("1296x972", "gibbous", "aureole_dense", 5))
    det = detect(frame, DetectorConfig(lit_direction_check=True))
    assert det.found  # 21.7 px off (the glow's edge), but no exception


def _isp_half_moon() -> tuple[np.ndarray, float, float]:
    """The Pi ISP stack's half Moon at 2592x1944 under seeing (FWHM 3.3 px) of the
    Tracker run: frame 0 of ``indep.tracker_run("2592x1944", "half", "pi_isp")``."""
    mode, sw = "2592x1944", CASES_INDEP["pi_isp"]
    seed = seed_of("track", mode, "half", "pi_isp")
    _, t0 = render(mode, 90.0, sw, seed)
    frame, t = render(
        mode,
        90.0,
        sw,
        seed,
        radius_scale=t0.radius / CameraModel.for_mode(mode).moon_radius_px,
        centre=(t0.u, t0.v),
        bright_pa=t0.bright_pa,
        noise_seed=seed + 1,
    )
    return frame, t.u, t.v


@pytest.mark.xfail(strict=True, reason="measured 0.866 px: sRGB + sharpening under seeing")
def test_isp_half_moon_under_seeing_in_bound() -> None:
    frame, u, v = _isp_half_moon()
    det = detect(frame)
    assert math.hypot(det.u - u, det.v - v) <= BOUND["half"]


def test_isp_half_moon_under_seeing_in_bound_once_linearised() -> None:
    """The same frame through the sRGB curve's inverse (0.201 px): the encoding's error."""
    frame, u, v = _isp_half_moon()
    det = detect(LUTS["lut"][frame])
    assert math.hypot(det.u - u, det.v - v) <= BOUND["half"]


CASES = case_params(KINDS, list(PHASES), MODES, BOUND, NOT_MET)


@pytest.mark.parametrize("mode,kind,phase", CASES)
def test_case_within_bound_on_every_frame(mode: str, kind: str, phase: str) -> None:
    res = run_case(mode, phase, kind, FRAMES[mode])
    errs = [r.err for r in res]
    assert max(errs) <= BOUND[phase], errs


def main() -> int:
    """The worst error of every test case on the test's own frames (for NOT_MET)."""
    for kind in KINDS:
        for phase in PHASES:
            for mode in MODES:
                worst = max(r.err for r in run_case(mode, phase, kind, FRAMES[mode]))
                flag = "" if worst <= BOUND[phase] else "  NOT MET"
                print(f'    ("{kind}", "{phase}", "{mode}"): {worst:.3f},{flag}', flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
