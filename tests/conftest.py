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
