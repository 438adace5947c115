"""ROI tracking: uses the window when locked, falls back to the full frame when lost."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from skyhold.vision_pi import detector, phase_bias, phase_correction, step_ramp
from skyhold.vision_pi.detector import Reason
from skyhold.vision_pi.synthetic_sky import SkyScene, render
from skyhold.vision_pi.tracker import Tracker


def test_tracks_in_window_and_recovers_after_a_jump() -> None:
    rng = np.random.default_rng(4)
    tr = Tracker()
    a = tr.process(render(SkyScene(u=200.0, v=200.0), rng))
    assert a.found and not a.used_roi
    b = tr.process(render(SkyScene(u=205.0, v=198.0), rng))
    assert b.found and b.used_roi and abs(b.u - 205.0) < 0.1
    c = tr.process(render(SkyScene(u=500.0, v=100.0), rng))  # far outside the window
    assert c.found and not c.used_roi and abs(c.u - 500.0) < 0.1
    empty = tr.process(render(SkyScene(radius=0.0), rng))
    assert empty.reason is Reason.NO_CANDIDATE and not empty.found


def test_size_jump_is_rejected_then_accepted_after_lost_after_misses() -> None:
    rng = np.random.default_rng(5)
    tr = Tracker(lost_after=2)
    assert tr.process(render(SkyScene(radius=20.0), rng)).found
    big = SkyScene(radius=35.0)
    assert tr.process(render(big, rng)).reason is Reason.SIZE_JUMP
    assert tr.process(render(big, rng)).reason is Reason.SIZE_JUMP
    assert tr.process(render(big, rng)).found  # the tracker forgot the old size


def test_sky_is_reused_between_refits_and_refitted_when_it_no_longer_fits() -> None:
    rng = np.random.default_rng(6)
    tr = Tracker(sky_refit_every=3, refine_every=0)  # detect() on every frame (the
    # disc refine would stand for it on this full Moon: tests/vision_pi/test_disc_refine.py)
    assert tr.process(render(SkyScene(u=200.0, v=200.0), rng)).found  # lock, whole frame
    skies = []
    for k in range(5):
        d = tr.process(render(SkyScene(u=200.0 + 0.5 * k, v=200.0), rng))
        assert d.found and d.used_roi and abs(d.u - (200.0 + 0.5 * k)) < 0.1
        skies.append(d.sky)
    # fitted on the first window, reused 3 times, then refitted
    assert skies[1] is skies[0] and skies[2] is skies[0] and skies[3] is skies[0]
    assert skies[4] is not skies[0]
    # a sky 20 DN brighter (a cloud's glow) no longer fits the window's ring: refitted
    bright = render(SkyScene(u=202.5, v=200.0), rng).astype(np.int32) + 20
    d = tr.process(np.clip(bright, 0, 255).astype(np.uint8))
    assert d.found and d.sky is not skies[4] and abs(d.u - 202.5) < 0.1


def test_blur_is_reused_between_searches_and_dropped_after_a_miss(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(7)
    blurs: list[int] = []
    real = step_ramp.step_ramp_edges  # patched where the detector's stages look it up

    def spy(*a: object, **kw: object) -> object:
        if "search_on" in kw:  # the limb's edges (not the phase-bias circle's re-fits)
            blurs.append(len(a[3]))  # type: ignore[arg-type]
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(detector, "step_ramp_edges", spy)
    tr = Tracker(blur_refit_every=3)
    half = SkyScene(u=200.0, v=200.0, phase_angle=math.pi / 2, bright_limb_angle=0.3)
    assert tr.process(render(half, rng)).found  # lock: whole frame, blurs searched
    for k in range(5):
        d = tr.process(render(replace(half, u=200.0 + 0.5 * k), rng))
        assert d.found and d.used_roi and abs(d.u - (200.0 + 0.5 * k)) < 0.3
    # searched at the lock, the last blur reused 3 times (checked on each frame first:
    # the next test), searched, reused
    assert blurs[0] > 1 and blurs[1:4] == [1, 1, 1] and blurs[4] > 1 and blurs[5] == 1
    assert tr.process(render(SkyScene(radius=0.0), rng)).reason is Reason.NO_CANDIDATE
    assert tr._blur is None  # a miss forgets it: the next detection searches
    del blurs[:]
    assert tr.process(render(half, rng)).found and blurs[0] > 1


def test_a_carried_blur_is_checked_against_the_frame_and_a_wrong_one_replaced() -> None:
    """A blur carried from the last frame is a hint, not a fact: one that does not fit
    this frame's limb (here 0.7 px on a 1.5 px limb, within the range searched: a
    mare on the limb once measured 0.31 on 1.04) is searched afresh on this frame, not
    echoed back (echoed: 0.59 px off on the next frame, and held)."""
    rng = np.random.default_rng(8)
    tr = Tracker(blur_refit_every=100)
    half = SkyScene(u=200.0, v=200.0, radius=40.0, phase_angle=math.pi / 2, blur_sigma=1.5)
    assert tr.process(render(half, rng)).found
    right = tr._blur
    assert right is not None and 1.0 < right.edge_sigma < 2.0
    tr._blur = detector.BlurHint(0.7)
    d = tr.process(render(half, rng))
    assert d.found and d.used_roi and math.hypot(d.u - 200.0, d.v - 200.0) < 0.3
    assert d.blur is not None and abs(d.blur.edge_sigma - right.edge_sigma) < 0.3
    assert not d.blur.checked  # a fresh search's: checked on the next frame
    d = tr.process(render(half, rng))
    assert d.found and d.blur is not None and d.blur.checked  # kept by its check
    kept = d.blur.edge_sigma
    for _ in range(2):  # then carried as it is (until the tracker's refit)
        d = tr.process(render(half, rng))
        assert d.found and d.blur is not None and d.blur.checked
        assert d.blur.edge_sigma == kept and math.hypot(d.u - 200.0, d.v - 200.0) < 0.3


def _newton_spy(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Count the phase refinement's renders of the whole lit disc (phase_correction's
    ``lit_disc_patch`` calls without a band; the correction's own renders take one)."""
    calls: list[int] = []
    real = phase_bias.lit_disc_patch  # phase_correction's, looked up there

    def spy(*a: object, **kw: object) -> object:
        if "band" not in kw:
            calls.append(1)
        return real(*a, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(phase_correction, "lit_disc_patch", spy)
    return calls


def test_a_partial_moons_phase_is_carried_and_refitted_on_schedule(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The first tracked frame measures the phase (two Newton renders; the whole-frame
    lock's is not carried), the next frames use it as it is (none) and stay within the
    half Moon's 0.3 px, until ``phase_refit_every`` detect() calls; a miss forgets it."""
    calls = _newton_spy(monkeypatch)
    rng = np.random.default_rng(9)
    tr = Tracker(phase_refit_every=3)
    half = SkyScene(u=200.0, v=200.0, radius=40.0, phase_angle=math.pi / 2, bright_limb_angle=0.3)
    lock = tr.process(render(half, rng))
    assert lock.found and lock.method == "limb_phase" and lock.phase is not None
    assert len(calls) == 2 and tr._phase is None
    renders, hints = [], []
    for k in range(6):
        del calls[:]
        d = tr.process(render(replace(half, u=200.0 + 0.5 * k), rng))
        assert d.found and d.used_roi and d.method == "limb_phase" and d.phase is not None
        assert math.hypot(d.u - (200.0 + 0.5 * k), d.v - 200.0) < 0.3
        renders.append(len(calls))
        hints.append(d.phase)
    assert abs(hints[0].phase - math.pi / 2) < math.radians(3.0)
    assert renders == [2, 0, 0, 0, 2, 0]  # measured, carried 3 times, afresh, carried
    assert all(h is hints[0] for h in hints[1:4]) and hints[4] is not hints[0]
    assert tr.process(render(SkyScene(radius=0.0), rng)).reason is Reason.NO_CANDIDATE
    assert tr._phase is None


def test_a_carried_phase_is_measured_afresh_where_the_lit_area_departs_from_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A frame whose lit fill is not the carried phase's (here the hint says 0.1 more:
    a cloud's or an exposure step's change of area) refines its phase again; without
    a hint detect() is the same as before (the lock's)."""
    calls = _newton_spy(monkeypatch)
    rng = np.random.default_rng(10)
    tr = Tracker(phase_refit_every=100)
    half = SkyScene(u=200.0, v=200.0, radius=40.0, phase_angle=math.pi / 2, bright_limb_angle=0.3)
    tr.process(render(half, rng))
    lock = tr.process(render(half, rng))  # the first windowed frame's phase
    assert lock.phase is not None and tr._phase is lock.phase
    stale = detector.PhaseHint(lock.phase.phase, lock.phase.fill + 0.1)
    tr._phase = stale
    del calls[:]
    d = tr.process(render(half, rng))
    assert d.found and d.method == "limb_phase" and len(calls) == 2 and d.phase is not stale
    assert d.phase is not None and abs(d.phase.fill - lock.phase.fill) < 0.02
    assert math.hypot(d.u - 200.0, d.v - 200.0) < 0.3
    # a wrong phase with the right fill is used as it is: the check is on the area
    tr._phase = detector.PhaseHint(lock.phase.phase + 0.3, d.phase.fill)
    del calls[:]
    assert tr.process(render(half, rng)).found and calls == []
