"""Three hosts and a router as Linux network namespaces, for the deploy tests.

Namespaces ``<tag>-pi``, ``<tag>-bh`` (bridge host), ``<tag>-lap`` (laptop) each have one
veth ``eth0`` whose other end sits in ``<tag>-rt``, enslaved to a Linux bridge ``br0``
that carries the router's address. Every address lives only inside these namespaces
(10.201.0.0/24 on the test's own veths). :meth:`Hosts.cut` downs a host's link.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import pytest

from .helpers import run

SUBNET_PREFIX = "10.201.0"
ROUTER_ADDR = f"{SUBNET_PREFIX}.1"
HOSTS = {"pi": 11, "bh": 12, "lap": 13}


def _ip(*args: str) -> None:
    run(["ip", *args], timeout=30)


def require_netns() -> None:
    """Skip unless root with `ip netns`."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    if shutil.which("ip") is None:
        pytest.skip("no `ip` (apt-get install iproute2)")
    probe = f"skh-probe-{uuid.uuid4().hex[:6]}"
    out = subprocess.run(
        ["ip", "netns", "add", probe], capture_output=True, text=True, timeout=30, check=False
    )
    if out.returncode != 0:
        pytest.skip(f"cannot create a network namespace here: {out.stderr.strip()}")
    subprocess.run(["ip", "netns", "del", probe], timeout=30, check=False)


@dataclass
class Hosts:
    """The namespaces of one test."""

    tag: str
    made: list[str] = field(default_factory=list)

    def ns(self, host: str) -> str:
        """Namespace name of ``pi``, ``bh``, ``lap`` or ``rt``."""
        return f"{self.tag}-{host}"

    def addr(self, host: str) -> str:
        """IPv4 address of a host (the router's for ``rt``)."""
        return ROUTER_ADDR if host == "rt" else f"{SUBNET_PREFIX}.{HOSTS[host]}"

    def argv(self, host: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside the host's namespace."""
        return ["ip", "netns", "exec", self.ns(host), *argv]

    def build(self) -> None:
        """Make the namespaces, veths, the bridge and the addresses."""
        for host in ("rt", *HOSTS):
            _ip("netns", "add", self.ns(host))
            self.made.append(self.ns(host))
            _ip("-n", self.ns(host), "link", "set", "lo", "up")
        rt = self.ns("rt")
        _ip("-n", rt, "link", "add", "br0", "type", "bridge")
        _ip("-n", rt, "addr", "add", f"{ROUTER_ADDR}/24", "dev", "br0")
        _ip("-n", rt, "link", "set", "br0", "up")
        for host, octet in HOSTS.items():
            _ip(
                "link",
                "add",
                "name",
                "eth0",
                "netns",
                self.ns(host),
                "type",
                "veth",
                "peer",
                "name",
                f"to-{host}",
                "netns",
                rt,
            )
            _ip("-n", self.ns(host), "addr", "add", f"{SUBNET_PREFIX}.{octet}/24", "dev", "eth0")
            _ip("-n", self.ns(host), "link", "set", "eth0", "up")
            _ip("-n", rt, "link", "set", f"to-{host}", "master", "br0")
            _ip("-n", rt, "link", "set", f"to-{host}", "up")

    def cut(self, host: str, up: bool = False) -> None:
        """Down (or up again) the host's only link."""
        _ip("-n", self.ns(host), "link", "set", "eth0", "up" if up else "down")

    def destroy(self) -> None:
        """Kill what still runs inside, then delete the namespaces (their veths go too)."""
        for name in reversed(self.made):
            pids = subprocess.run(
                ["ip", "netns", "pids", name],
                capture_output=True,
                text=True,
                timeout=30,
                check=False,
            ).stdout.split()
            for pid in pids:
                with contextlib.suppress(ProcessLookupError, ValueError):
                    os.kill(int(pid), signal.SIGKILL)
            subprocess.run(
                ["ip", "netns", "del", name], capture_output=True, timeout=30, check=False
            )
        self.made.clear()


@contextlib.contextmanager
def hosts() -> Iterator[Hosts]:
    """Built namespaces, always destroyed."""
    require_netns()
    h = Hosts(f"skh{uuid.uuid4().hex[:6]}")
    try:
        h.build()
        yield h
    finally:
        h.destroy()
