"""The real-time base-motion table: prefetched rows equal rows filled on demand."""

from __future__ import annotations

import numpy as np

from skyhold.plant_emulator.base_motion import MultiSine, RandomVehicle
from skyhold.plant_emulator.base_table import BaseTable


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
