"""Free test ports come from below the kernel's ephemeral range and are bindable."""

from __future__ import annotations

import socket
from pathlib import Path

from skyhold import ports


def test_ports_are_free_distinct_and_below_the_ephemeral_range() -> None:
    low = ports.ephemeral_low()
    got = [ports.free_port() for _ in range(50)]
    assert len(set(got)) == 50
    assert all(ports.LOW <= p < low for p in got), got
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", got[-1]))  # still free: nothing took it meanwhile


def test_a_port_someone_listens_on_is_skipped() -> None:
    first = ports.free_port()
    with socket.create_server(("127.0.0.1", first + 1)):
        ports._cursor = first + 1 - ports.LOW  # the next try is the busy port
        got = ports.free_port()
        assert got != first + 1 and got > first, got


def test_the_ephemeral_range_is_read_from_proc_or_defaulted(tmp_path: Path) -> None:
    good = tmp_path / "range"
    good.write_text("40000\t60999\n")
    assert ports.ephemeral_low(good) == 40000
    bad = tmp_path / "bad"
    bad.write_text("")
    assert ports.ephemeral_low(bad) == ports.DEFAULT_EPHEMERAL_LOW
    assert ports.ephemeral_low(tmp_path / "missing") == ports.DEFAULT_EPHEMERAL_LOW
