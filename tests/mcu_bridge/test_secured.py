"""One bridge per unit on the shipped secured bus (TLS, mTLS, access control).

The router's ACL must let the bridge identity declare its per-instance liveliness tokens
(``skyhold/*/bridge/alive/**``): if it dropped them, each bridge would see only itself and
a second one would start. Certificates come from deploy/certs/make-certs.sh.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from .procs import PY, ROOT, Proc, bridge_instance, free_port

SECURE = ROOT / "deploy" / "zenoh" / "secure"
TLS = "transport/link/tls/"

pytestmark = pytest.mark.timeout(90)


def _bridge(endpoint: str, certs: Path, serial_port: int) -> Proc:
    """A real bridge as the ``bridge`` identity, a client of the secured router."""
    return Proc(
        [
            PY,
            "-m",
            "skyhold",
            "bridge",
            "--port",
            f"socket://127.0.0.1:{serial_port}",
            "--retry-max",
            "0.5",
            "--alive-check",
            "1.0",
            "--mode",
            "client",
            "--config",
            str(SECURE / "bridge.json5"),
            "--cfg",
            f"connect/endpoints:{json.dumps([endpoint])}",
            "--cfg",
            f"{TLS}root_ca_certificate:{json.dumps(str(certs / 'ca.pem'))}",
            "--cfg",
            f"{TLS}connect_certificate:{json.dumps(str(certs / 'bridge.pem'))}",
            "--cfg",
            f"{TLS}connect_private_key:{json.dumps(str(certs / 'bridge.key'))}",
        ]
    )


def test_a_second_bridge_is_refused_on_the_secured_bus(tmp_path: Path) -> None:
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed")
    certs = tmp_path / "certs"
    script = ROOT / "deploy" / "certs" / "make-certs.sh"
    subprocess.run(
        [str(script), str(certs), "router=localhost,127.0.0.1", "bridge"],
        check=True,
        capture_output=True,
        timeout=60,
    )
    port = free_port()
    router = Proc(
        [
            PY,
            "-m",
            "skyhold",
            "router",
            "--config",
            str(SECURE / "router.json5"),
            "--listen",
            f"tls/127.0.0.1:{port}",
            "--cfg",
            f"{TLS}root_ca_certificate:{json.dumps(str(certs / 'ca.pem'))}",
            "--cfg",
            f"{TLS}listen_certificate:{json.dumps(str(certs / 'router.pem'))}",
            "--cfg",
            f"{TLS}listen_private_key:{json.dumps(str(certs / 'router.key'))}",
        ]
    )
    endpoint = f"tls/localhost:{port}"
    serial_port = free_port()  # nobody listens: the bridges only need to run
    procs = [router]
    try:
        router.wait_line("listening on tls/", 20)
        first = _bridge(endpoint, certs, serial_port)
        procs.append(first)
        instance = bridge_instance(first, 30)
        second = _bridge(endpoint, certs, serial_port)
        procs.append(second)
        assert second.p.wait(30) == 3, second.output()
        refusal = second.wait_line("another bridge is already running", 5)
        assert instance in refusal, (instance, refusal)
        assert first.p.poll() is None, first.output()
    finally:
        for proc in reversed(procs):
            proc.stop()
