"""Real Zenoh sessions on explicit loopback ports (no multicast scouting)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from skyhold import bus
from skyhold.ports import free_port as free_port  # re-exported for the tests
from skyhold.schemas import keys


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def open_bus(
    role: keys.Role, *, listen: str | None = None, connect: str | None = None, unit: str = "t1"
) -> bus.Bus:
    options = bus.BusOptions(
        listen=[listen] if listen else [], connect=[connect] if connect else [], unit=unit
    )
    return bus.Bus.open(options, role)


@pytest.fixture
def bus_factory() -> Iterator[type]:
    opened: list[bus.Bus] = []

    class Factory:
        @staticmethod
        def open(role: keys.Role, **kw: str) -> bus.Bus:
            b = open_bus(role, **kw)
            opened.append(b)
            return b

    yield Factory
    for b in opened:
        b.close()
