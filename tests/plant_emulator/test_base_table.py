"""The real-time base-motion table: prefetched rows equal rows filled on demand, and the
phasor rows (``SineRows``) equal the direct evaluation over an hour without drifting."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from skyhold.plant_emulator.base_motion import CsvReplay, MultiSine, RandomVehicle, Ship
from skyhold.plant_emulator.base_table import BaseTable, SineRows, base_profile, sine_lines
from skyhold.plant_emulator.twin import Twin


def _rows(table: BaseTable, ticks: range, prefetch: bool) -> np.ndarray:
    out_w, out_dw = np.zeros((4, 3)), np.zeros((4, 3))
    rows = []
    for k in ticks:
        if prefetch:
            table.prefetch(k)
        table.rows(k, out_w, out_dw)
        rows.append(np.concatenate([out_w.ravel(), out_dw.ravel()]))
    return np.array(rows)


def test_prefetched_rows_are_the_rows_filled_on_demand() -> None:
    profile = RandomVehicle(seed=3, duration_s=5.0)
    lazy = _rows(BaseTable(profile, 1000.0, period_s=1.0), range(1500), prefetch=False)
    ahead = _rows(BaseTable(profile, 1000.0, period_s=1.0), range(1500), prefetch=True)
    np.testing.assert_array_equal(lazy, ahead)  # also across the table's wrap at 1 s


def test_prefetch_stays_a_bounded_step_ahead_and_stops_at_the_end() -> None:
    table = BaseTable(MultiSine([("y", 0.1, 2.0, 0.0)]), 1000.0, period_s=0.5)
    steps = 0
    while table.prefetch(0):
        steps += 1
        assert table._done <= BaseTable.LOOKAHEAD + BaseTable.PREFETCH_ROWS
    assert table._done >= BaseTable.LOOKAHEAD
    assert steps == -(-BaseTable.LOOKAHEAD // BaseTable.PREFETCH_ROWS)
    for k in range(0, table.n, 50):
        while table.prefetch(k):
            pass
    assert table._done == table.n and not table.prefetch(table.n - 1)


def test_many_line_profiles_build_their_arrays_once() -> None:
    profile = RandomVehicle(seed=1, duration_s=2.0)
    t = np.arange(5) / 1000.0
    w1, dw1 = profile.rates(t)
    w2, dw2 = profile.rates(t)
    np.testing.assert_array_equal(w1, w2)
    np.testing.assert_array_equal(dw1, dw2)
    assert profile.sines is profile.sines  # cached, not rebuilt per call


# ---------------------------------------------------------------------- phasor rows
#: |z| of every line's phasor stays within this of 1: the direct cos and sin give 1 to a
#: few 1e-16, ANCHOR_BLOCKS (100) products at most ~100 x 1.1e-16 more; one hour of
#: products without re-anchoring drifts to ~2e-11 (car and ship, measured)
MODULUS_TOL = 1e-13
HOUR_BLOCKS = 3600 * 1000 // SineRows.BLOCK  # 1 h of 1 kHz rows


def _phase_tol(lines: SineRows, t: float) -> float:
    """Phase tolerance (rad) at ``t`` (s): 4 rounding units of the largest argument
    omega t + phase, the float64 rounding the direct evaluation itself carries there."""
    return 4 * float(np.finfo(np.float64).eps) * (float(lines.omega.max()) * t + 2 * math.pi)


def _rate_tols(lines: SineRows, line_tol: float) -> tuple[float, float]:
    """(rad/s, rad/s^2) that a per-line phasor error ``line_tol`` allows: the sum of the
    lines' amplitudes times it (and of amp * (omega + the ramp's largest slope))."""
    amp = np.abs(lines._gain[:3].real).sum(axis=1).max()
    amp_om = np.abs(lines._gain[3:].real).sum(axis=1).max()
    slope = math.pi / (2 * lines.ramp_s) if lines.ramp_s > 0 else 0.0
    return float(amp) * line_tol, float(amp_om + amp * slope) * line_tol


def _hour_of_phasors(lines: SineRows) -> tuple[float, float, float, float]:
    """One hour of blocks in sequence: the worst (|z| - 1, phase error / its tolerance,
    rate error / its tolerance, derivative error / its tolerance) against the direct
    evaluation, checked at every block before a re-anchoring, the re-anchored block and
    the first blocks (start ramp) for the phasors, and every 60 s for the rows."""
    worst_mod = worst_ph = worst_w = worst_dw = 0.0
    n = SineRows.ANCHOR_BLOCKS
    for q in range(HOUR_BLOCKS):
        z = lines.phasors(q)
        if q % n in (0, n - 1) or q < 60:
            t = q * SineRows.BLOCK / lines.rate_hz
            worst_mod = max(worst_mod, float(np.abs(np.abs(z) - 1.0).max()))
            tol = _phase_tol(lines, t + SineRows.BLOCK / lines.rate_hz)
            worst_ph = max(worst_ph, float(np.abs(np.angle(z / lines.exact(q))).max()) / tol)
            if q % 6000 in (0, n - 1, 1) or q < 60:
                w, dw = lines.block(q)
                ts = np.arange(q * SineRows.BLOCK, (q + 1) * SineRows.BLOCK) / lines.rate_hz
                w0, dw0 = _direct(lines, ts)
                tol_w, tol_dw = _rate_tols(lines, tol + MODULUS_TOL)
                worst_w = max(worst_w, float(np.abs(w - w0).max()) / tol_w)
                worst_dw = max(worst_dw, float(np.abs(dw - dw0).max()) / tol_dw)
    return worst_mod, worst_ph, worst_w, worst_dw


def _lines(name: str, anchor_blocks: int | None = SineRows.ANCHOR_BLOCKS) -> SineRows:
    sines = sine_lines(base_profile(name, 0))
    assert sines is not None
    return SineRows(sines, 1000.0, anchor_blocks)


def _direct(lines: SineRows, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The profile's own (direct) evaluation, ``MultiSine.rates``."""
    return lines.sines.rates(t)


@pytest.mark.parametrize("name", ["car", "ship"])
def test_phasor_rows_match_the_direct_evaluation_over_an_hour(name: str) -> None:
    mod, ph, w, dw = _hour_of_phasors(_lines(name))
    assert mod < MODULUS_TOL
    assert ph < 1.0 and w < 1.0 and dw < 1.0, (ph, w, dw)


@pytest.mark.parametrize("name", ["car", "ship"])
def test_the_hour_check_fails_without_re_anchoring(name: str) -> None:
    """The check above has teeth: the same recurrence never re-anchored drifts out."""
    mod, _, _, _ = _hour_of_phasors(_lines(name, anchor_blocks=None))
    assert mod > 10 * MODULUS_TOL


def test_a_block_is_the_same_reached_in_any_order() -> None:
    """Deterministic replay: a block's rows depend on its index only."""
    lines = _lines("car")
    seq = {q: lines.block(q) for q in range(351)}
    other = _lines("car")
    for q in (250, 120, 99, 100, 350, 0, 199, 200, 201):
        w, dw = other.block(q)
        np.testing.assert_array_equal(w, seq[q][0])
        np.testing.assert_array_equal(dw, seq[q][1])


@pytest.mark.parametrize(
    "profile",
    [
        RandomVehicle(seed=3, duration_s=5.0),
        Ship(seed=2),
        MultiSine([("y", 0.1, 2.0, 0.3), ("z", 0.05, 7.0, 1.0)], ramp_s=0.0),
    ],
    ids=["vehicle", "ship", "two-sines-no-ramp"],
)
def test_phasor_table_equals_the_direct_table_across_the_ramp_and_the_wrap(
    profile: object,
) -> None:
    ticks = range(0, 2600, 7)
    direct = _rows(BaseTable(profile, 1000.0, period_s=2.0, phasor=False), ticks, True)
    table = BaseTable(profile, 1000.0, period_s=2.0)
    assert table._sines is not None
    fast = _rows(table, ticks, True)
    np.testing.assert_allclose(fast, direct, rtol=0, atol=1e-13)


def test_a_csv_profile_keeps_the_direct_evaluation(tmp_path: Path) -> None:
    path = tmp_path / "base.csv"
    path.write_text("t,wx,wy,wz\n0,0,0,0\n1,0.1,0,0\n2,0,0,0\n")
    table = BaseTable(CsvReplay.load(path), 1000.0, period_s=2.0)
    assert table._sines is None
    w, _ = table.at(500)
    assert w[0] == pytest.approx(0.05)


def test_twins_replay_the_same_base_whatever_the_prefetch_cadence() -> None:
    """Same seed, same rows: a twin prefetching after every tick and one never
    prefetching (rows filled on demand) see the same base rate and attitude."""
    a, b = Twin(base=base_profile("car", 4)), Twin(base=base_profile("car", 4))
    for _ in range(1200):
        a.step()
        a.prefetch()
        b.step()
        assert a.w_base == b.w_base
    assert a.q_base == b.q_base
