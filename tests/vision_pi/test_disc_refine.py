"""The disc refine (tracking a full Moon without the detector's search) through the
Tracker, on moving full-Moon sequences of tests/vision_pi/render.py (a renderer
independent of the fit model) at 640x480, 1296x972 and 2592x1944: accuracy held, the
refine used on most frames, and the fallback to ``detect()`` when the scene changes.

The sequences are the robustness classes' full-Moon scenes (test_robustness.scene:
random law, position, limb direction, 0.7-1.5 px blur, then the class), the disc moving
by 0.05 r a frame. Bound on every frame 0.1 px (issue 14); a case that misses it is a
strict xfail naming the errors measured, the refine's and ``detect()``'s on the same
frames (``python -m tests.vision_pi.test_disc_refine`` prints them all).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from numpy.typing import NDArray

from skyhold.vision_pi import disc_refine
from skyhold.vision_pi.circle_fit import robust_circle
from skyhold.vision_pi.detector import DetectorConfig, Reason
from skyhold.vision_pi.disc_refine import (
    RefineConfig,
    Refusal,
    _directions,
    ray_circle,
    ray_deficit,
)
from skyhold.vision_pi.lit_part import terminator_deficit
from skyhold.vision_pi.tracker import Tracker

from .render import Cloud, Scene, random_maria, render
from .test_robustness import scene as class_scene

MODES = ("640x480", "1296x972", "2592x1944")
CLASSES = ("maria", "blur", "gradient", "under")
FRAMES = 10
BOUND = 0.1

#: (class, mode) -> (the refine's worst error, detect()'s worst on the same frames) px,
#: where the bound is missed: ``python -m tests.vision_pi.test_disc_refine``,
#: 2026-12-16, these seeds. None now: the under-exposed 1296x972 case (0.107 px with
#: ``detect()`` every 8th frame) was its frame 9's ``detect()`` (0.145 px); with
#: ``detect()`` every 32nd that frame is refined, 0.069 px at worst.
NOT_MET: dict[tuple[str, str], tuple[float, float]] = {}
#: detect() itself, through the tracker's ROI, loses the under-exposed 2592x1944 full
#: Moon (a 'limb' fit 8.5 px off, then size_jump; the whole frame finds it within 0.1
#: px): the refine is never armed there, so this case tests the detector only.
DETECT_LOSES = {("under", "2592x1944")}


def sequence(mode: str, cls: str, frames: int = FRAMES) -> tuple[Scene, float, float]:
    """The first scene of a class's moving full Moon and its motion (px per frame, rad)."""
    rng = np.random.default_rng(1000 + len(cls) + len(mode))
    sc = class_scene(mode, cls, "full", 1, rng)
    return sc, 0.05 * sc.radius, float(rng.uniform(0, 2 * math.pi))


def run(mode: str, cls: str, frames: int = FRAMES) -> tuple[list[float], list[float], list[float]]:
    """The tracker's error on every frame, the refine's on the frames it measured and
    detect()'s (a tracker without the refine) on those same frames, px."""
    sc, speed, ang = sequence(mode, cls)
    rng = np.random.default_rng(7 + len(cls))
    tr, plain = Tracker(), Tracker(refine_every=0)
    errs: list[float] = []
    ref_errs: list[float] = []
    det_errs: list[float] = []
    for k in range(frames):
        s = replace(sc, u=sc.u + speed * k * math.cos(ang), v=sc.v + speed * k * math.sin(ang))
        img = render(s, rng)
        d, p = tr.process(img), plain.process(img)
        errs.append(math.hypot(d.u - s.u, d.v - s.v) if d.found else math.inf)
        if d.method == "disc_refine":
            ref_errs.append(errs[-1])
            det_errs.append(math.hypot(p.u - s.u, p.v - s.v) if p.found else math.inf)
    return errs, ref_errs, det_errs


def _marks(cls: str, mode: str) -> list[pytest.MarkDecorator]:
    if (cls, mode) in DETECT_LOSES:
        return [pytest.mark.skip(reason="detect() loses this Moon through the ROI")]
    if (cls, mode) in NOT_MET:
        ref, det = NOT_MET[(cls, mode)]
        why = f"refine {ref:.3f} px (detect() {det:.3f} px on the same frames) > {BOUND}"
        return [pytest.mark.xfail(strict=True, reason=why)]
    return []


CASES = [
    pytest.param(mode, cls, marks=_marks(cls, mode), id=f"{cls}-{mode}")
    for cls in CLASSES
    for mode in MODES
]


@pytest.mark.parametrize("mode,cls", CASES)
def test_refine_holds_the_bound_on_moving_full_moons(mode: str, cls: str) -> None:
    errs, ref_errs, _ = run(mode, cls)
    refined = len(ref_errs)
    # frame 0 is the whole-frame lock, frame 1 the first ROI detect (arms the refine),
    # then detect() every 32nd frame: 8 of the 10 can be refined (the global check
    # refusing none of them: its tolerances are ~4 sigmas of its scatter here)
    assert refined >= 7, (refined, errs)
    assert max(errs) <= BOUND, errs


@pytest.mark.parametrize("mode", MODES)
def test_refine_is_as_accurate_as_detect_on_the_same_frames(mode: str) -> None:
    """Over the classes, the refine's RMS error on its frames is within 25 % (+ 0.01 px)
    of detect()'s on those frames: it measures the same limb with the same model. At
    2592x1944 this holds by a hair (session 20: 0.03331 against 0.03335 px; 0.03308
    against 0.03330 before the conditional weights): the refine's 96 rays against
    detect()'s ~250 at r = 80 px give it ~1.8x detect()'s RMS there."""
    ref, det = [], []
    for cls in CLASSES:
        if (cls, mode) in DETECT_LOSES:
            continue
        errs, ref_errs, det_errs = run(mode, cls)
        assert len(ref_errs) >= 4, (cls, errs)
        ref += ref_errs
        det += det_errs
    r, d = (math.sqrt(float(np.mean(np.square(x)))) for x in (ref, det))
    assert r <= 1.25 * d + 0.01, (r, d)


def _locked(mode: str, seed: int = 3) -> tuple[Tracker, Scene, np.random.Generator]:
    """A tracker whose last frame was measured by the refine, on a maria full Moon."""
    rng = np.random.default_rng(seed)
    base = Scene.for_mode(mode, limb_angle=0.4, blur=1.0, maria=random_maria(rng))
    tr = Tracker()
    for k in range(4):
        d = tr.process(render(replace(base, u=base.u + 0.5 * k), rng))
    assert d.method == "disc_refine", tr.last_refusal
    return tr, replace(base, u=base.u + 2.0), rng


@pytest.mark.parametrize(
    "mode,phase",
    [
        pytest.param(
            m,
            p,
            marks=[
                pytest.mark.xfail(
                    strict=True,
                    reason="the detector takes a 20 deg gibbous at r = 20 px for a disc: "
                    "its lit centroid (0.51 px off centre) is within the full disc's "
                    "maria tolerance (0.5 px + 0.25 blur); 0.615 px off",
                )
            ]
            if (m, p) == ("640x480", 20.0)
            else [],
            id=f"{m}-{p:g}deg",
        )
        for m in MODES
        for p in (20.0, 90.0)
    ],
)
def test_phase_change_falls_back_to_detect(mode: str, phase: float) -> None:
    """A 20 deg gibbous or a half Moon: refused, and the detector's limb fit is the
    result (within 0.5 px here: the detector's own half-Moon accuracy is
    test_robustness's; a circle through a half Moon's edges would be px off)."""
    tr, sc, rng = _locked(mode)
    sc = replace(sc, phase=math.radians(phase))
    d = tr.process(render(sc, rng))
    assert tr.last_refusal is not None and d.method in ("limb", "limb_model", "limb_phase"), d
    assert math.hypot(d.u - sc.u, d.v - sc.v) <= 0.5, d


@pytest.mark.parametrize("mode", MODES)
def test_cloud_jump_and_exposure_fall_back_to_detect(mode: str) -> None:
    cases: dict[str, Callable[[Scene], Scene]] = {
        "cloud": lambda s: replace(s, cloud=Cloud(s.u, s.v, 0.3, 0.4 * s.radius, 0.5, 5.0)),
        "jump": lambda s: replace(s, u=s.u + 0.3 * s.radius),
        "exposure": lambda s: replace(s, exposure=0.7),
    }
    for name, change in cases.items():
        tr, sc, rng = _locked(mode)
        sc = change(sc)
        d = tr.process(render(sc, rng))
        assert tr.last_refusal is not None, name
        assert d.found and d.method == "disc", (name, d)
        assert math.hypot(d.u - sc.u, d.v - sc.v) <= BOUND, (name, d)


def _occluded(sc: Scene, rng: np.random.Generator) -> NDArray[np.uint8]:
    """The scene's frame with a dark silhouette (sky level) over the middle of the disc,
    0.3 r across, clear of the limb (a bird or an aircraft crossing the Moon)."""
    img = render(sc, rng)
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    img[(xx - sc.u) ** 2 + (yy - sc.v) ** 2 <= (0.3 * sc.radius) ** 2] = int(sc.sky_dn)
    return img


#: what the global check must see between two full detects, at each mode: a
#: silhouette over the middle of the disc (no limb ray crosses it) and a 10 deg
#: gibbous (the limb's checks let it pass at 640x480 and 1296x972, 0.25 / 0.40 px off)
GLOBAL_CASES: dict[str, Callable[[Scene, np.random.Generator], NDArray[np.uint8]]] = {
    "occlusion": _occluded,
    "gibbous": lambda s, rng: render(replace(s, phase=math.radians(10.0)), rng),
}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", list(GLOBAL_CASES))
def test_global_check_fires_between_full_detects(mode: str, case: str) -> None:
    """Locked on a refined full Moon, the change comes on a frame between two full
    ``detect()`` frames: refused (by the global check wherever the limb's checks pass,
    as the same refine without it shows), and the result is ``detect()``'s on that
    frame, never a refine."""
    tr, sc, rng = _locked(mode)
    win, lock = tr.window(sc.width, sc.height), tr._lock
    assert win is not None and lock is not None
    assert tr._refine_age + 1 < tr.refine_every  # the next frame is not a full detect
    img = GLOBAL_CASES[case](sc, rng)
    blind = disc_refine.refine_disc(img, lock, win, tr.config, tr.refine, global_check=False)
    d = tr.process(img)
    assert tr.last_refusal is not None and d.method != "disc_refine", (case, d)
    if not isinstance(blind, Refusal):  # the limb's checks alone let it pass
        assert tr.last_refusal in (Refusal.AREA, Refusal.CENTROID), tr.last_refusal
    if case == "occlusion":  # the limb is whole: detect()'s disc within the bound
        assert blind is not None and not isinstance(blind, Refusal), blind
        assert tr.last_refusal is Refusal.AREA
        assert d.found and math.hypot(d.u - sc.u, d.v - sc.v) <= BOUND, d
    else:  # detect()'s own accuracy on a 10 deg gibbous is test_robustness's
        assert d.found and math.hypot(d.u - sc.u, d.v - sc.v) <= 0.5, d


def test_global_every_zero_leaves_the_limb_checks_alone() -> None:
    """``Tracker(global_every=0)``: no global check, so the silhouette over the middle
    of the disc (invisible to the rays) is refined; the default refuses it."""
    methods = []
    for every in (0, 1):
        tr, sc, rng = _locked("1296x972")
        tr.global_every = every
        d = tr.process(_occluded(sc, rng))
        methods.append((d.method, tr.last_refusal))
    assert methods == [("disc_refine", None), ("disc", Refusal.AREA)], methods


def test_global_check_tolerances_follow_the_phase() -> None:
    """The tolerances: the floors for a small disc, a sharp disc's phase shift
    4 r (1 - cos a) / (3 pi) for a large one; the measurement on a drawn disc."""
    rcfg = RefineConfig()
    assert disc_refine.global_tolerances(20.0, rcfg) == (0.015, 0.3)
    c = 1.0 - math.cos(rcfg.global_phase)
    big = 4.0 * 400.0 * c / (3.0 * math.pi)
    assert disc_refine.global_tolerances(400.0, rcfg)[1] == pytest.approx(big)
    img = np.zeros((100, 120), dtype=np.uint8)
    yy, xx = np.mgrid[0:100, 0:120]
    img[(xx - 70.0) ** 2 + (yy - 40.0) ** 2 <= 20.0**2] = 200
    area, gu, gv = disc_refine.binary_disc(img, 100.0)
    assert abs(area - math.pi * 400.0) < 0.01 * math.pi * 400.0
    assert abs(gu - 70.0) < 1e-9 and abs(gv - 40.0) < 1e-9
    a16, u16, v16 = disc_refine.binary_disc(img.astype(np.uint16) * 4, 400.0)
    assert (a16, u16, v16) == (area, gu, gv)
    assert disc_refine.binary_disc(img, 250.0)[0] == 0.0


@pytest.mark.parametrize("mode", MODES)
def test_saturation_gives_the_detectors_verdict(mode: str) -> None:
    tr, sc, rng = _locked(mode)
    d = tr.process(render(replace(sc, exposure=4.0), rng))
    assert tr.last_refusal is not None
    assert d.reason is Reason.SATURATED and not d.found, d


def test_detect_runs_every_refine_every_frames_and_half_moons_are_not_refined() -> None:
    rng = np.random.default_rng(11)
    base = Scene.for_mode("640x480", blur=1.0)
    tr = Tracker(refine_every=4)
    assert Tracker().refine_every == 32  # ~1 s at 30 Hz: the tracker's docstring
    methods = [tr.process(render(replace(base, u=base.u + 0.3 * k), rng)).method for k in range(11)]
    # whole frame, ROI detect (arms), 3 refines, detect (re-arms), 3 refines, ...
    assert methods == ["disc", "disc"] + ["disc_refine"] * 3 + ["disc"] + ["disc_refine"] * 3 + [
        "disc",
        "disc_refine",
    ], methods
    half = replace(base, phase=math.pi / 2)
    tr = Tracker()
    for k in range(5):
        d = tr.process(render(replace(half, u=half.u + 0.3 * k), rng))
        assert d.method != "disc_refine" and d.found
    assert tr.last_refusal is None or tr.last_refusal is Refusal.BAD_FRAME


def test_ten_bit_and_colour_frames_are_refined_alike() -> None:
    """A 10-bit frame (uint16, x4) and a BGR one of the same scene: refined like the
    8-bit gray frame (the BGR one to the same centres), within the bound."""
    rng = np.random.default_rng(13)
    base = Scene.for_mode("640x480", blur=1.0)
    trackers = (Tracker(), Tracker(), Tracker())
    for k in range(5):
        sc = replace(base, u=base.u + 0.4 * k)
        img = render(sc, rng)
        bgr = np.repeat(img[:, :, None], 3, axis=2)
        frames: list[NDArray[np.generic]] = [img, img.astype(np.uint16) * 4, bgr]
        dets = [t.process(f) for t, f in zip(trackers, frames, strict=True)]
        assert len({d.method for d in dets}) == 1, dets
        assert abs(dets[2].u - dets[0].u) < 1e-9 and abs(dets[2].v - dets[0].v) < 1e-9
        assert all(math.hypot(d.u - sc.u, d.v - sc.v) <= BOUND for d in dets), dets
    assert dets[0].method == "disc_refine"


def test_refine_off_is_the_plain_tracker() -> None:
    rng = np.random.default_rng(12)
    base = Scene.for_mode("640x480", blur=1.0)
    frames = [render(replace(base, u=base.u + 0.3 * k), rng) for k in range(5)]
    a, b = Tracker(refine_every=0), Tracker(refine_every=1)
    for f in frames:
        da, db = a.process(f), b.process(f)
        assert da.method == db.method == "disc" and da.u == db.u and da.v == db.v


def test_ray_circle_matches_robust_circle() -> None:
    """The rays' own directions as the Jacobian: the same Tukey circle (start 1.5 px
    off, a few outliers)."""
    rng = np.random.default_rng(2)
    n, r = 96, 20.0
    c, s, jac = _directions(n)
    true = (100.3, 80.7)
    start = (true[0] + 1.2, true[1] - 0.9, r + 0.4)
    # where each ray from the start's centre meets the true circle, with noise
    du, dv = start[0] - true[0], start[1] - true[1]
    proj = du * c + dv * s
    dist = -proj + np.sqrt(proj**2 - (du * du + dv * dv - r * r))
    dist += 0.05 * rng.standard_normal(n)
    dist[::17] -= 2.0  # a mare rim pulling a few points inward
    pts = np.column_stack([start[0] + c * dist, start[1] + s * dist])
    u1, v1, r1, sel1, _ = ray_circle(pts, start, jac, iterations=8)
    u2, v2, r2, sel2 = robust_circle(pts, start)
    assert abs(u1 - u2) < 2e-3 and abs(v1 - v2) < 2e-3 and abs(r1 - r2) < 2e-3
    assert math.hypot(u1 - true[0], v1 - true[1]) < 0.03
    assert not sel1[::17].any() and bool(np.array_equal(sel1, sel2))
    # with per-point weights (the limb points' squared step heights): the same circle
    prior = 0.2 + 0.8 * rng.random(n)
    u1, v1, r1, sel1, _ = ray_circle(pts, start, jac, iterations=8, prior=prior)
    u2, v2, r2, sel2 = robust_circle(pts, start, prior=prior)
    assert abs(u1 - u2) < 2e-3 and abs(v1 - v2) < 2e-3 and abs(r1 - r2) < 2e-3
    u3, v3, r3, _, _ = disc_refine._ray_circle_numpy(pts, start, jac, 8, 4.0, prior)
    assert abs(u1 - u3) < 1e-9 and abs(v1 - v3) < 1e-9 and abs(r1 - r3) < 1e-9


def test_ray_deficit_finds_the_detectors_terminator() -> None:
    """A terminator's cos^2 deficit on equally spaced rays: the same depth and
    direction as the detector's terminator_deficit, and none on noise alone."""
    rng = np.random.default_rng(3)
    n, r, depth, dark = 96, 40.0, 0.6, 1.0
    c, s, _ = _directions(n)
    th = np.arange(n) * (2 * math.pi / n)
    res = 0.05 * rng.standard_normal(n) - depth * np.clip(np.cos(th - dark), 0, None) ** 2
    kept = np.ones(n, dtype=bool)
    d, sigma = ray_deficit(res, kept, 64)
    pts = np.column_stack([(r + res) * c, (r + res) * s])
    d_ref, sigma_ref, _, _ = terminator_deficit(pts, 0.0, 0.0, r, 64)
    assert abs(d - depth) < 0.05 and abs(d - d_ref) < 0.05 and d > 10 * sigma
    assert 0.5 < sigma / sigma_ref < 2.0
    d0, sigma0 = ray_deficit(0.05 * rng.standard_normal(n), kept)
    assert d0 < 5 * sigma0


def test_compiled_and_numpy_refine_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    """The numba circle and terminator test (disc_refine_kernel) and their numpy
    versions (a Pi without numba) give the same refine."""
    if disc_refine._CIRCLE is None:
        pytest.skip("numba missing: only the numpy path exists here")
    rng = np.random.default_rng(4)
    base = Scene.for_mode("1296x972", blur=1.2, maria=random_maria(rng))
    frames = [render(replace(base, u=base.u + 0.7 * k), rng) for k in range(5)]
    out = []
    for numpy_only in (False, True):
        if numpy_only:
            monkeypatch.setattr(disc_refine, "_CIRCLE", None)
            monkeypatch.setattr(disc_refine, "_DEFICIT", None)
        tr = Tracker()
        out.append([tr.process(f) for f in frames])
    assert [d.method for d in out[0]] == [d.method for d in out[1]]
    assert "disc_refine" in [d.method for d in out[0]]
    for a, b in zip(*out, strict=True):
        assert abs(a.u - b.u) < 1e-9 and abs(a.v - b.v) < 1e-9 and abs(a.radius - b.radius) < 1e-9
    res = 0.05 * rng.standard_normal(96)
    kept = rng.random(96) > 0.1
    res[~kept] = 0.0
    d1, s1 = disc_refine.ray_deficit(res, kept)
    d2, s2 = disc_refine._ray_deficit_numpy(res, kept)
    assert abs(d1 - d2) < 1e-12 and abs(s1 - s2) < 1e-12


def test_config_is_checked() -> None:
    with pytest.raises(ValueError):
        RefineConfig(rays=8)
    assert RefineConfig().ray_count(100.0, DetectorConfig()) == DetectorConfig().edge_points
    assert RefineConfig().ray_count(20.0, DetectorConfig()) == 300
    assert RefineConfig(rays=64).ray_count(20.0, DetectorConfig()) == 64


def main() -> int:
    """Print each case's worst error, the refine's share and detect()'s worst."""
    print(f"{'class':>9} {'mode':>10} {'max px':>7} {'refined':>7} {'detect max px':>13}")
    for cls in CLASSES:
        for mode in MODES:
            errs, ref_errs, det_errs = run(mode, cls)
            print(
                f"{cls:>9} {mode:>10} {max(errs):7.3f} {len(ref_errs):4d}/{len(errs)} "
                f"{max(det_errs, default=math.nan):13.3f}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())


@pytest.mark.parametrize("mode", ["640x480", "2592x1944"])
def test_the_lock_carries_the_height_slope_the_next_frames_weight_with(mode: str) -> None:
    """The lock's conditional-weight slope (disc_limb.height_slope) is measured on the
    detect() frame it is armed on; a refined frame weights its points with that slope
    (one Tukey circle) instead of measuring it again: its circle is the measurement's
    at the lock's slope, and without the weights it is another one."""
    tr, sc, rng = _locked(mode)
    lock = tr._lock
    assert lock is not None and math.isfinite(lock.slope) and lock.slope != 0.0, lock
    img = render(replace(sc, u=sc.u + 0.3), rng)
    pred = (lock.u + lock.du, lock.v + lock.dv)
    n = lock.ref_kept.size
    args = (img, pred, lock.radius, lock.sigma, lock.snr)
    carried = disc_refine.measure_disc(*args, tr.config, tr.refine, None, n, lock.slope)
    measured = disc_refine.measure_disc(*args, tr.config, tr.refine, None, n, None)
    plain = disc_refine.measure_disc(*args, tr.config, tr.refine, None, n, math.nan)
    assert not isinstance(carried, Refusal) and not isinstance(measured, Refusal)
    assert not isinstance(plain, Refusal)
    assert math.isnan(carried.slope) and math.isfinite(measured.slope)
    assert (carried.u, carried.v) != (plain.u, plain.v)
    win = tr.window(sc.width, sc.height)
    assert win is not None
    out = disc_refine.refine_disc(img, lock, win, tr.config, tr.refine, global_check=False)
    assert not isinstance(out, Refusal), out
    det, moved = out
    assert (det.u, det.v) == (carried.u, carried.v) and moved.slope == lock.slope
