"""Real processes for the bridge tests: the emulator, the bridge, a bus client, a proxy."""

from __future__ import annotations

import os
import random
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from skyhold import bus
from skyhold.ports import free_port as free_port  # re-exported for the tests
from skyhold.schemas import keys
from skyhold.schemas.serial_protocol import FrameDecoder, Telemetry

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable

#: A test client: listens to everything the bridge publishes and queries its commands.
CLIENT_ROLE = keys.Role(
    service="supervisor",
    subscribes=(
        keys.BRIDGE_TELEMETRY,
        keys.BRIDGE_LINK,
        keys.BRIDGE_ACKS,
        keys.BRIDGE_MCU_STATUS,
        keys.EMULATOR_TRUTH,
    ),
    queries=(keys.BRIDGE_COMMAND,),
)


#: Every :class:`Proc` and :class:`Client` made here: :func:`cleanup` ends those a failing
#: test left behind (an open Zenoh session keeps pytest from exiting).
LEFTOVERS: list[Proc | Client] = []


def cleanup() -> None:
    """Kill every child process and close every client session still open."""
    while LEFTOVERS:
        item = LEFTOVERS.pop()
        if isinstance(item, Proc):
            item.kill()
        else:
            item.close()


class Proc:
    """A child process whose output is collected by a thread."""

    def __init__(self, args: list[str]) -> None:
        self.args = args
        self.lines: list[str] = []
        self.p = subprocess.Popen(
            args,
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        LEFTOVERS.append(self)
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))

    def output(self) -> str:
        return "\n".join(self.lines)

    def wait_line(self, text: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if text in line:
                    return line
            if self.p.poll() is not None and not self._t.is_alive():
                break
            time.sleep(0.05)
        raise AssertionError(f"{text!r} not printed by {self.args[3:5]}:\n{self.output()}")

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGKILL)
        self.p.wait(5)

    def stop(self) -> int:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
            try:
                self.p.wait(5)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        return int(self.p.returncode)


def emulator(serial_port: int, zenoh_port: int, unit: str, *extra: str) -> Proc:
    """``skyhold emulator serve`` on TCP ``serial_port``, connected to the client's bus."""
    proc = Proc(
        [
            PY,
            "-m",
            "skyhold",
            "emulator",
            "serve",
            "--port",
            str(serial_port),
            "--connect",
            f"tcp/127.0.0.1:{zenoh_port}",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--unit",
            unit,
            *extra,
        ]
    )
    proc.wait_line("serving tcp", 30)
    return proc


def bridge(serial_url: str, zenoh_port: int, unit: str, *extra: str) -> Proc:
    """``skyhold bridge`` on ``serial_url``, connected to the client's bus."""
    return Proc(
        [
            PY,
            "-m",
            "skyhold",
            "bridge",
            "--port",
            serial_url,
            "--connect",
            f"tcp/127.0.0.1:{zenoh_port}",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
            "--unit",
            unit,
            "--retry-max",
            "0.5",
            "--alive-check",
            "1.0",
            *extra,
        ]
    )


def bridge_instance(proc: Proc, timeout_s: float) -> str:
    """The instance id a bridge prints once it runs (``... instance <start_ns>-<zid>``)."""
    line = proc.wait_line("skyhold bridge: unit", timeout_s)
    found = re.search(r" instance (\d{20}-[0-9a-f]+)", line)
    assert found, line
    return found.group(1)


def first_exit(procs: list[Proc], timeout_s: float) -> Proc:
    """The first of ``procs`` to exit (waits for its output to be read)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for proc in procs:
            if proc.p.poll() is not None:
                proc._t.join(5)
                return proc
        time.sleep(0.05)
    outputs = "\n---\n".join(proc.output() for proc in procs)
    raise AssertionError(f"none exited within {timeout_s} s:\n{outputs}")


class Client:
    """The test's own bus session, listening on ``tcp/127.0.0.1:port``."""

    def __init__(self, port: int, unit: str) -> None:
        self.bus = bus.Bus.open(
            bus.BusOptions(listen=[f"tcp/127.0.0.1:{port}"], unit=unit), CLIENT_ROLE
        )
        self._closed = False
        LEFTOVERS.append(self)
        self.telemetry: list[Any] = []
        self.links: list[Any] = []
        self.acks: list[Any] = []
        self.status: list[Any] = []
        self.bus.subscribe(keys.BRIDGE_MCU_STATUS, self.status.append)
        self.bus.subscribe(keys.BRIDGE_TELEMETRY, self.telemetry.append)
        self.bus.subscribe(keys.BRIDGE_LINK, self.links.append)
        self.bus.subscribe(keys.BRIDGE_ACKS, self.acks.append)

    def wait(self, what: Callable[[], bool], timeout_s: float, why: str) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if what():
                return
            time.sleep(0.05)
        raise AssertionError(f"timed out after {timeout_s} s waiting for {why}")

    def wait_telemetry(self, n: int, timeout_s: float) -> None:
        start = len(self.telemetry)
        self.wait(lambda: len(self.telemetry) >= start + n, timeout_s, f"{n} telemetry samples")

    def command(self, cmd: Any, timeout_s: float = 3.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ack = self.bus.query(keys.BRIDGE_COMMAND, cmd, timeout_s=deadline - time.monotonic())
            if ack is not None:
                return ack
            time.sleep(0.05)
        return None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.bus.close()


class CorruptingProxy:
    """TCP proxy between the emulator and the bridge that damages MCU->host bytes.

    Flips one random bit in a byte with probability ``ber_byte`` and inserts ``garbage``
    random bytes after a chunk with probability ``garbage_p``; host->MCU bytes pass clean.
    Every clean MCU->host byte is decoded here too: :attr:`sent` holds the true telemetry.
    """

    def __init__(
        self, upstream: int, ber_byte: float = 0.002, garbage_p: float = 0.02, seed: int = 1
    ) -> None:
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.listener.getsockname()[1])
        self.upstream = upstream
        self.rng = random.Random(seed)
        self.ber, self.garbage_p = ber_byte, garbage_p
        self.sent: dict[int, Telemetry] = {}
        self.flipped = 0
        self.garbage_bytes = 0
        self._decoder = FrameDecoder()
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _damage(self, data: bytes) -> bytes:
        out = bytearray(data)
        for i in range(len(out)):
            if self.rng.random() < self.ber:
                out[i] ^= 1 << self.rng.randrange(8)
                self.flipped += 1
        if self.rng.random() < self.garbage_p:
            n = self.rng.randrange(1, 80)
            out += bytes(self.rng.randrange(256) for _ in range(n))
            self.garbage_bytes += n
        return bytes(out)

    def _run(self) -> None:
        self.listener.settimeout(0.2)
        while not self._stop:
            try:
                down, _ = self.listener.accept()
            except TimeoutError:
                continue
            up = socket.create_connection(("127.0.0.1", self.upstream))
            while not self._stop:
                ready, _, _ = select.select([down, up], [], [], 0.2)
                try:
                    if up in ready:
                        data = up.recv(65536)
                        if not data:
                            break
                        for frame in self._decoder.feed(data):
                            if isinstance(frame.message, Telemetry):
                                self.sent[frame.message.mcu_time_us] = frame.message
                        down.sendall(self._damage(data))
                    if down in ready:
                        data = down.recv(65536)
                        if not data:
                            break
                        up.sendall(data)
                except OSError:
                    break
            down.close()
            up.close()

    def close(self) -> None:
        self._stop = True
        self._t.join(2)
        self.listener.close()
