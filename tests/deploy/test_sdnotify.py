"""skyhold.sdnotify against real unix datagram sockets, and the router feeding one."""

from __future__ import annotations

import os
import socket
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from skyhold import sdnotify

from .helpers import PYTHON, Procs, free_port

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def notify_socket(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = tmp_path / "notify.sock"
    sock.bind(str(path))
    sock.settimeout(5)
    monkeypatch.setenv("NOTIFY_SOCKET", str(path))
    try:
        yield sock
    finally:
        sock.close()


def test_ready_status_watchdog_stopping(notify_socket: socket.socket) -> None:
    assert sdnotify.notify_ready("on the bus")
    assert notify_socket.recv(4096) == b"READY=1\nSTATUS=on the bus"
    assert sdnotify.notify_watchdog()
    assert notify_socket.recv(4096) == b"WATCHDOG=1"
    assert sdnotify.notify_status("degraded")
    assert notify_socket.recv(4096) == b"STATUS=degraded"
    assert sdnotify.notify_stopping()
    assert notify_socket.recv(4096) == b"STOPPING=1"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="abstract sockets are Linux")
def test_abstract_socket(monkeypatch: pytest.MonkeyPatch) -> None:
    name = f"skyhold-test-{uuid.uuid4().hex}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(b"\0" + name.encode())
        sock.settimeout(5)
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        assert sdnotify.notify_ready()
        assert sock.recv(4096) == b"READY=1"


def test_no_socket_is_a_no_op(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert not sdnotify.notify_ready()
    monkeypatch.setenv("NOTIFY_SOCKET", str(tmp_path / "nobody-listens"))
    assert not sdnotify.notify_watchdog()  # a missing socket must not raise


def test_watchdog_interval_and_rate_limit() -> None:
    pid = str(os.getpid())
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "10000000"}) == 5.0
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": pid}) == 5
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "10000000", "WATCHDOG_PID": "1"}) is None
    assert sdnotify.watchdog_interval_s({}) is None
    assert sdnotify.watchdog_interval_s({"WATCHDOG_USEC": "junk"}) is None
    assert not sdnotify.Watchdog(interval_s=None).enabled
    assert not sdnotify.Watchdog(interval_s=None).kick()


def test_watchdog_kicks_reach_the_socket(notify_socket: socket.socket) -> None:
    now = [0.0]
    dog = sdnotify.Watchdog(interval_s=1.0, clock=lambda: now[0])
    results = []
    for t in (0.0, 0.4, 1.0, 1.5, 2.2):
        now[0] = t
        results.append(dog.kick())
    assert results == [True, False, True, False, True]
    got = [notify_socket.recv(64) for _ in range(3)]
    assert got == [b"WATCHDOG=1"] * 3
    notify_socket.settimeout(0.2)
    with pytest.raises(TimeoutError):
        notify_socket.recv(64)


def test_router_signals_ready_and_feeds_the_watchdog(
    notify_socket: socket.socket, procs: Procs
) -> None:
    env = {"NOTIFY_SOCKET": os.environ["NOTIFY_SOCKET"], "WATCHDOG_USEC": "400000"}
    router = procs.start(
        [PYTHON, "-m", "skyhold", "router", "--listen", "tcp/127.0.0.1:0"], "router", env=env
    )
    notify_socket.settimeout(20)
    first = notify_socket.recv(4096)
    assert first.startswith(b"READY=1"), first
    assert router.wait_for(lambda x: x.startswith("listening on tcp/127.0.0.1:"), 5)
    kicks = [notify_socket.recv(64) for _ in range(3)]
    assert kicks == [b"WATCHDOG=1"] * 3
    assert router.stop() == 0
    assert router.matching("skyhold router: stopped")


def _socket(path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(0.5)
    return sock


def _messages(sock: socket.socket, until: float) -> list[bytes]:
    got: list[bytes] = []
    while time.monotonic() < until:
        try:
            got.append(sock.recv(4096))
        except TimeoutError:
            continue
        if got[0].startswith(b"READY=1") and got.count(b"WATCHDOG=1") >= 2:
            break
    return got


@pytest.mark.timeout(180)
def test_notify_units_services_send_ready_and_feed_the_watchdog(
    tmp_path: Path, procs: Procs
) -> None:
    """What Type=notify + WatchdogSec in the units rely on: emulator, bridge and vision."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = procs.start([PYTHON, "-m", "skyhold", "router", "--listen", endpoint], "router")
    router.wait_for(lambda x: x.startswith("listening on"), 20)
    bus = ["--mode", "client", "--connect", endpoint]
    socks = {name: _socket(tmp_path / f"{name}.sock") for name in ("emulator", "bridge", "vision")}
    try:

        def env(name: str) -> dict[str, str]:
            return {"NOTIFY_SOCKET": str(tmp_path / f"{name}.sock"), "WATCHDOG_USEC": "2000000"}

        emu = procs.start(
            [PYTHON, "-m", "skyhold", "emulator", "serve", "--port", "0", *bus],
            "emulator",
            env=env("emulator"),
        )
        serial = emu.wait_for(lambda x: x.startswith("serving tcp "), 120).rsplit(":", 1)[1]
        procs.start(
            [PYTHON, "-m", "skyhold", "bridge", "--port", f"socket://127.0.0.1:{serial}", *bus],
            "bridge",
            env=env("bridge"),
        )
        procs.start(
            [
                PYTHON,
                "-m",
                "skyhold",
                "vision",
                "--camera",
                "synthetic",
                "--mode-size",
                "640x480",
                *bus,
            ],
            "vision",
            env=env("vision"),
        )
        for name, sock in socks.items():
            got = _messages(sock, time.monotonic() + 60)
            assert got and got[0].startswith(b"READY=1"), (name, got)
            assert got.count(b"WATCHDOG=1") >= 2, (name, got)
    finally:
        for sock in socks.values():
            sock.close()
