"""A Unix-epoch clock (ns) that a step of the wall clock does not move."""

from __future__ import annotations

import time
from collections.abc import Callable


class SteadyWallClock:
    """Unix time (ns) read once from the wall clock, then advanced by the monotonic clock.

    For receive times and durations on a host whose wall clock may be stepped mid-run (NTP
    setting a Raspberry Pi's clock, which has no RTC): its readings stay within the wall
    clock's value at construction plus the monotonic time since, so intervals between them
    are true intervals. Calling it returns the time (ns).
    """

    def __init__(
        self,
        wall_ns: Callable[[], int] = time.time_ns,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self._mono = monotonic_ns
        self._offset = wall_ns() - monotonic_ns()

    def __call__(self) -> int:
        return self._mono() + self._offset


#: the process's steady Unix clock: the bus stamps receive times with it
#: (``RawSample.receive_ns``), so ages against those times must read "now" from it too
steady_wall_ns = SteadyWallClock()
