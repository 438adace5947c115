"""Shared test fixtures: free loopback ports and real Zenoh bus options."""

from __future__ import annotations

import pytest

from skyhold.bus import BusOptions
from skyhold.ports import free_port


def listening_options(port: int, unit: str = "test") -> BusOptions:
    """A peer that listens on tcp/127.0.0.1:port (multicast scouting off by default)."""
    return BusOptions(listen=[f"tcp/127.0.0.1:{port}"], unit=unit)


def connecting_options(port: int, unit: str = "test") -> BusOptions:
    """A peer that connects to tcp/127.0.0.1:port."""
    return BusOptions(connect=[f"tcp/127.0.0.1:{port}"], unit=unit)


@pytest.fixture
def bus_port() -> int:
    """A free port for one test's Zenoh endpoint."""
    return free_port()


#: the skyhold firmware elements switched off (friction and dead-time compensation,
#: base-rate feed-forward, gyro-aided tracking, its integral and braking curve), the skyhold gains
#: kept: the linear control laws alone, for tests that check them or one element
ELEMENTS_OFF: dict[str, float] = {
    "fric_comp_yaw_duty": 0.0,
    "fric_comp_pitch_duty": 0.0,
    "deadtime_comp_duty": 0.0,
    "base_ff_gain": 0.0,
    "gyro_aid": 0,
    "track_yaw_ki": 0.0,
    "track_pitch_ki": 0.0,
    "track_yaw_decel_rad_s2": 0.0,
    "track_pitch_decel_rad_s2": 0.0,
}
