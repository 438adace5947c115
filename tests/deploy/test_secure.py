"""The secured Zenoh configs, for real: TLS + mTLS + access control by certificate CN.

A router (``skyhold router`` with deploy/zenoh/secure/router.json5) and clients (the
shipped deploy/zenoh/secure/<identity>.json5) run as separate processes on loopback,
with certificates made by deploy/certs/make-certs.sh at test time. Only the file paths
and the port are overridden.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import pytest

from .helpers import DEPLOY, PYTHON, Proc, Procs, free_port, zclient

SECURE = DEPLOY / "zenoh" / "secure"
COMMAND = "skyhold/isp1/bridge/command"
TELEMETRY = "skyhold/isp1/bridge/telemetry"

pytestmark = pytest.mark.timeout(120)


def _q(value: str) -> str:
    return json.dumps(value)


def start_router(procs: Procs, certs: Path) -> str:
    port = free_port()
    tls = "transport/link/tls/"
    router = procs.start(
        [
            PYTHON,
            "-m",
            "skyhold",
            "router",
            "--config",
            str(SECURE / "router.json5"),
            "--listen",
            f"tls/127.0.0.1:{port}",
            "--cfg",
            f"{tls}root_ca_certificate:{_q(str(certs / 'ca.pem'))}",
            "--cfg",
            f"{tls}listen_certificate:{_q(str(certs / 'router.pem'))}",
            "--cfg",
            f"{tls}listen_private_key:{_q(str(certs / 'router.key'))}",
        ],
        "router",
    )
    router.wait_for(lambda x: x.startswith("listening on tls/"), 20)
    return f"tls/localhost:{port}"


def client_cfg(endpoint: str, who: str, certs: Path) -> list[str]:
    """``--cfg`` values of identity ``who``'s client: the router endpoint and its TLS files."""
    tls = "transport/link/tls/"
    return [
        f"connect/endpoints:{json.dumps([endpoint])}",
        f"{tls}root_ca_certificate:{_q(str(certs / 'ca.pem'))}",
        f"{tls}connect_certificate:{_q(str(certs / (who + '.pem')))}",
        f"{tls}connect_private_key:{_q(str(certs / (who + '.key')))}",
    ]


def client(
    endpoint: str, who: str, certs: Path, *action: str, count: int = 0, timeout_ms: int = 5000
) -> list[str]:
    cfg = [*client_cfg(endpoint, who, certs), f"connect/timeout_ms:{{client: {timeout_ms}}}"]
    argv = zclient(*action, config=SECURE / f"{who}.json5", cfg=cfg)
    return [*argv[:2], "--count", str(count), *argv[2:]] if count else argv


def run_client(procs: Procs, argv: list[str], timeout: float = 30) -> Proc:
    """Run a process to its end (bounded); its output is in ``lines``."""
    proc = procs.start(argv)
    proc.popen.wait(timeout)
    proc.drain()  # the reader thread takes the last lines (bounded, not a fixed pause)
    return proc


@pytest.fixture
def secured(procs: Procs, certs: dict[str, Path]) -> tuple[str, Proc, Proc]:
    """A secured router, the bridge serving commands, the supervisor recording."""
    good = certs["good"]
    endpoint = start_router(procs, good)
    bridge = procs.start(client(endpoint, "bridge", good, "queryable", COMMAND), "bridge")
    recorder = procs.start(client(endpoint, "supervisor", good, "sub", "skyhold/**"), "rec")
    bridge.wait_for(lambda x: x.startswith("READY"), 20)
    recorder.wait_for(lambda x: x.startswith("READY"), 20)
    time.sleep(0.5)  # let the declarations reach the router
    return endpoint, bridge, recorder


def test_only_the_supervisor_can_command(
    secured: tuple[str, Proc, Proc], procs: Procs, certs: dict[str, Path]
) -> None:
    endpoint, bridge, recorder = secured
    good = certs["good"]
    for who in ("vision", "viewer"):
        q = run_client(procs, client(endpoint, who, good, "get", COMMAND, f"from-{who}", count=3))
        assert q.matching("READY"), q.lines  # it is connected: the ACL, not TLS, refuses
        assert q.matching("NOREPLY") and not q.matching("REPLY "), q.lines
        p = run_client(procs, client(endpoint, who, good, "put", COMMAND, f"put-{who}", count=5))
        assert p.matching("READY"), p.lines
    sup = run_client(
        procs, client(endpoint, "supervisor", good, "get", COMMAND, "from-sup", count=3)
    )
    assert sup.matching("REPLY ack:from-sup-"), sup.lines
    # the bridge printed the query it answered; its line may still be in the pipe
    bridge.wait_for(lambda x: x.startswith("QUERY ") and "from-sup" in x, 10)
    queries = bridge.matching("QUERY ")
    assert queries and all("from-sup" in q for q in queries), bridge.lines
    assert not [x for x in recorder.lines if "from-" in x or "put-" in x], recorder.lines


def test_only_the_bridge_publishes_telemetry(
    secured: tuple[str, Proc, Proc], procs: Procs, certs: dict[str, Path]
) -> None:
    endpoint, _, recorder = secured
    good = certs["good"]
    for who in ("vision", "supervisor"):
        run_client(procs, client(endpoint, who, good, "put", TELEMETRY, f"fake-{who}", count=5))
    run_client(procs, client(endpoint, "bridge", good, "put", TELEMETRY, "real", count=5))
    run_client(
        procs, client(endpoint, "vision", good, "put", "skyhold/isp1/vision/target", "vt", count=5)
    )
    recorder.wait_for(lambda x: x.startswith(f"SAMPLE {TELEMETRY} real-"), 10)
    recorder.wait_for(lambda x: x.startswith("SAMPLE skyhold/isp1/vision/target vt-"), 10)
    assert not [x for x in recorder.lines if "fake-" in x], recorder.lines


def test_a_client_without_the_ca_cannot_connect(
    secured: tuple[str, Proc, Proc], procs: Procs, certs: dict[str, Path]
) -> None:
    endpoint, bridge, _ = secured
    # a certificate with the right CN, signed by another CA, trusting only that CA
    rogue = run_client(
        procs,
        client(
            endpoint,
            "supervisor",
            certs["rogue"],
            "get",
            COMMAND,
            "rogue",
            count=1,
            timeout_ms=3000,
        ),
    )
    assert rogue.matching("OPEN-FAILED") and not rogue.matching("READY"), rogue.lines
    # the right CA to check the router, but its own certificate from the rogue CA
    argv = client(
        endpoint, "supervisor", certs["rogue"], "get", COMMAND, "mixed", count=1, timeout_ms=3000
    )
    good_ca = json.dumps(str(certs["good"] / "ca.pem"))
    argv += ["--cfg", f"transport/link/tls/root_ca_certificate:{good_ca}"]
    argv = argv[:2] + argv[-2:] + argv[2:-2]  # options before the action
    mixed = run_client(procs, argv)
    assert mixed.matching("OPEN-FAILED") and not mixed.matching("READY"), mixed.lines
    # plain TCP to a TLS-only router
    plain = run_client(
        procs,
        zclient(
            "--count",
            "1",
            "get",
            COMMAND,
            "plain",
            cfg=[
                'mode:"client"',
                f"connect/endpoints:{json.dumps([endpoint.replace('tls/', 'tcp/')])}",
                "connect/timeout_ms:3000",
            ],
        ),
    )
    assert plain.matching("OPEN-FAILED"), plain.lines
    assert not [x for x in bridge.lines if "rogue" in x or "mixed" in x or "plain" in x]


def _service(endpoint: str, who: str, certs: Path, *args: str) -> list[str]:
    """A real skyhold service on the secured bus as identity ``who`` (bus.py flags)."""
    tls = "transport/link/tls/"
    return [
        PYTHON,
        "-m",
        "skyhold",
        *args,
        "--mode",
        "client",
        "--config",
        str(SECURE / f"{who}.json5"),
        "--cfg",
        f"connect/endpoints:{json.dumps([endpoint])}",
        "--cfg",
        f"{tls}root_ca_certificate:{_q(str(certs / 'ca.pem'))}",
        "--cfg",
        f"{tls}connect_certificate:{_q(str(certs / (who + '.pem')))}",
        "--cfg",
        f"{tls}connect_private_key:{_q(str(certs / (who + '.key')))}",
    ]


@pytest.mark.timeout(240)
def test_real_services_on_the_secured_bus(procs: Procs, certs: dict[str, Path]) -> None:
    """The shipped ACL lets the real bridge and emulator work, the real supervisor command
    them, and refuses the same command from the vision identity."""
    good = certs["good"]
    endpoint = start_router(procs, good)
    emu = procs.start(
        _service(endpoint, "emulator", good, "emulator", "serve", "--port", "0"), "emulator"
    )
    serial = emu.wait_for(lambda x: x.startswith("serving tcp "), 120).rsplit(":", 1)[1]
    procs.start(
        _service(endpoint, "bridge", good, "bridge", "--port", f"socket://127.0.0.1:{serial}"),
        "bridge",
    )

    def command(who: str) -> Proc:
        return run_client(
            procs,
            _service(endpoint, who, good, "supervisor", "stabilise", "--timeout", "2"),
            timeout=60,
        )

    deadline = time.monotonic() + 120
    while (sup := command("supervisor")).popen.returncode != 0:
        assert time.monotonic() < deadline, "\n".join(sup.lines)
        time.sleep(1.0)
    intruder = command("vision")
    assert intruder.popen.returncode == 3, "\n".join(intruder.lines)  # no answer at all
    assert command("supervisor").popen.returncode == 0


def secured_bridge(endpoint: str, certs: Path, serial_port: int) -> list[str]:
    """A real ``skyhold bridge`` as the ``bridge`` identity, a client of the secured router."""
    argv = [PYTHON, "-m", "skyhold", "bridge", "--port", f"socket://127.0.0.1:{serial_port}"]
    argv += ["--retry-max", "0.5", "--alive-check", "1.0", "--mode", "client"]
    argv += ["--config", str(SECURE / "bridge.json5")]
    for cfg in client_cfg(endpoint, "bridge", certs):
        argv += ["--cfg", cfg]
    return argv


def test_a_second_bridge_is_refused_on_the_secured_bus(
    procs: Procs, certs: dict[str, Path]
) -> None:
    """The router's ACL lets the bridge identity declare its per-instance liveliness tokens
    (``skyhold/*/bridge/alive/**``): if it dropped them, each bridge would see only itself
    and a second one would start."""
    good = certs["good"]
    endpoint = start_router(procs, good)
    serial_port = free_port()  # nobody listens: the bridges only need to run
    first = procs.start(secured_bridge(endpoint, good, serial_port), "bridge-1")
    line = first.wait_for(lambda x: x.startswith("skyhold bridge: unit"), 30)
    found = re.search(r" instance (\d{20}-[0-9a-f]+)", line)
    assert found, line
    second = procs.start(secured_bridge(endpoint, good, serial_port), "bridge-2")
    assert second.popen.wait(30) == 3, second.lines
    refusal = second.wait_for(lambda x: "another bridge is already running" in x, 5)
    assert found.group(1) in refusal, (found.group(1), refusal)
    assert first.popen.poll() is None, first.lines
