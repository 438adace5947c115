"""The steady Unix clock: a step of the wall clock does not move it."""

from __future__ import annotations

import time

from skyhold.steady_clock import SteadyWallClock, steady_wall_ns


def test_a_wall_clock_step_does_not_move_the_steady_clock() -> None:
    wall = [1_800_000_000_000_000_000]
    mono = [5_000_000_000]
    clock = SteadyWallClock(lambda: wall[0], lambda: mono[0])
    assert clock() == wall[0]
    mono[0] += 1_000_000_000
    wall[0] += 1_000_000_000 + 24_000_000_000  # 1 s passes, NTP steps the clock +24 s
    assert clock() == 1_800_000_001_000_000_000  # 1 s later, not 25 s
    mono[0] += 500_000_000
    wall[0] -= 60_000_000_000  # and a step back
    assert clock() == 1_800_000_001_500_000_000


def test_the_process_clock_reads_unix_time() -> None:
    """Unix time, not the monotonic clock's count since boot (days at most, against
    1.8e18 ns): a fresh clock within 5 s of the wall clock; the process's own within a
    day of it, since by design it departs from the wall clock by every step of that
    clock since the process started (32 s once, in a 16-minute CI run here)."""
    assert abs(SteadyWallClock()() - time.time_ns()) < 5_000_000_000
    assert abs(steady_wall_ns() - time.time_ns()) < 86_400 * 1_000_000_000
    a = steady_wall_ns()
    assert steady_wall_ns() >= a
