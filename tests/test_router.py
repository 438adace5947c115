"""`skyhold router` takes the shared bus flags and their environment variables (real processes)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from skyhold import router
from skyhold.ports import free_port

pytestmark = pytest.mark.timeout(60)


def _first_lines(env: dict[str, str], *args: str, count: int = 2) -> list[str]:
    """Start the router, read its first ``count`` stdout lines, stop it with SIGTERM."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "skyhold", "router", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **env},
    )
    lines: list[str] = []
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 20.0
        while len(lines) < count and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line.strip())
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=15)
    assert proc.returncode == 0, (lines, err)
    return lines


def test_listen_and_unit_come_from_the_environment() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    lines = _first_lines({"SKYHOLD_LISTEN": endpoint, "SKYHOLD_UNIT": "bench3"})
    assert lines[0].startswith("skyhold router bench3: zid "), lines
    assert lines[1] == f"listening on {endpoint}", lines


def test_the_clients_mode_and_connect_in_a_shared_env_file_do_not_apply() -> None:
    """skyhold.env sets SKYHOLD_MODE=client and SKYHOLD_CONNECT=<the router> for the
    router's clients; the router that reads the same file stays a router."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = {"SKYHOLD_MODE": "client", "SKYHOLD_CONNECT": "tcp/127.0.0.1:1"}
    lines = _first_lines(env, "--listen", endpoint)
    assert lines[1] == f"listening on {endpoint}", lines
    args = router.build_parser().parse_args([])
    assert args.mode == "router"


def test_a_bad_mode_or_cfg_is_a_usage_error() -> None:
    for env, args, needle in (
        ({"SKYHOLD_MODE": "warp"}, (), "SKYHOLD_MODE must be one of"),
        ({}, ("--mode", "client"), "invalid choice"),
        ({}, ("--cfg", "novalue"), "--cfg expects KEY:VALUE"),
    ):
        out = subprocess.run(
            [sys.executable, "-m", "skyhold", "router", *args],
            capture_output=True,
            text=True,
            timeout=30,
            env={**os.environ, **env},
            check=False,
        )
        assert out.returncode == 2, (args, out.stderr)
        assert needle in out.stderr and "Traceback" not in out.stderr, out.stderr
