"""The systemd units: staged by deploy/install-pi.sh and checked by `systemd-analyze verify`."""

from __future__ import annotations

import configparser
import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from .helpers import DEPLOY, run

SERVICES = ("vision", "bridge", "emulator", "router")
UNITS = DEPLOY / "systemd"

pytestmark = pytest.mark.timeout(600)


def _systemd_analyze() -> str:
    """systemd-analyze, installed from Debian's packages if missing (CI installs it too)."""
    found = shutil.which("systemd-analyze")
    if found:
        return found
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.skip("systemd-analyze missing and cannot apt-get install systemd (not root/no apt)")
    env = {"DEBIAN_FRONTEND": "noninteractive"}
    run(["apt-get", "update", "-q"], timeout=300, env=env)
    run(
        ["apt-get", "install", "-y", "-q", "--no-install-recommends", "systemd"],
        timeout=300,
        env=env,
    )
    found = shutil.which("systemd-analyze")
    assert found, "apt-get install systemd did not provide systemd-analyze"
    return found


def _unit(name: str) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(strict=False, interpolation=None)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    parser.read(UNITS / f"skyhold-{name}.service")
    return parser


@pytest.fixture(scope="module")
def staged(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A root tree made by install-pi.sh --root, plus the OS units and a stub executable."""
    root = tmp_path_factory.mktemp("root")
    run([str(DEPLOY / "install-pi.sh"), "--root", str(root), "--no-venv", *SERVICES], timeout=60)
    for lib in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system")):
        if lib.is_dir():
            shutil.copytree(lib, root / "usr/lib/systemd/system", symlinks=True, dirs_exist_ok=True)
            break
    stub = root / "opt/skyhold/bin/skyhold"
    stub.parent.mkdir(parents=True, exist_ok=True)
    stub.write_text("#!/bin/sh\nexit 0\n")
    stub.chmod(0o755)
    return root


@pytest.mark.parametrize("service", SERVICES)
def test_unit_passes_systemd_analyze_verify(staged: Path, service: str) -> None:
    tool = _systemd_analyze()
    path = staged / "etc/systemd/system" / f"skyhold-{service}.service"
    assert path.read_text() == (UNITS / path.name).read_text()
    out = subprocess.run(
        [tool, "verify", f"--root={staged}", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    assert path.name not in text, f"warnings about the unit:\n{text}"


@pytest.mark.parametrize("service", SERVICES)
def test_unit_exposure_is_low(staged: Path, service: str) -> None:
    """`systemd-analyze security` scores the sandbox 0 (locked) .. 10 (exposed)."""
    tool = _systemd_analyze()
    out = subprocess.run(
        [
            tool,
            "security",
            "--offline=yes",
            f"--root={staged}",
            "--no-pager",
            f"skyhold-{service}.service",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    found = re.search(r"Overall exposure level for \S+: ([0-9.]+)", out.stdout + out.stderr)
    assert found, out.stdout + out.stderr
    assert float(found.group(1)) <= 2.5, out.stdout[-3000:]


@pytest.mark.parametrize("service", SERVICES)
def test_unit_runs_as_a_hardened_notify_service(service: str) -> None:
    s = _unit(service)["Service"]
    assert s["Type"] == "notify" and s["Restart"] == "on-failure"
    assert int(s["WatchdogSec"]) > 0 and s["User"] == "skyhold"
    for key, value in {
        "NoNewPrivileges": "yes",
        "ProtectSystem": "strict",
        "PrivateTmp": "yes",
        "ProtectHome": "yes",
        "CapabilityBoundingSet": "",
    }.items():
        assert s[key] == value, key
    assert "AF_INET" in s["RestrictAddressFamilies"], "Zenoh needs the network"
    assert s["ExecStart"].startswith(f"/opt/skyhold/bin/skyhold {service.split('-')[0]}")


def test_devices_and_groups_are_those_the_hardware_needs() -> None:
    vision, bridge = _unit("vision")["Service"], _unit("bridge")["Service"]
    assert vision["SupplementaryGroups"] == "video" and vision["PrivateDevices"] == "no"
    assert bridge["SupplementaryGroups"] == "dialout" and bridge["PrivateDevices"] == "no"
    text = (UNITS / "skyhold-vision.service").read_text()
    assert "DeviceAllow=char-video4linux rw" in text and "DevicePolicy=closed" in text
    text = (UNITS / "skyhold-bridge.service").read_text()
    assert "DeviceAllow=char-ttyACM rw" in text and "DevicePolicy=closed" in text
    for other in ("emulator", "router"):
        assert _unit(other)["Service"]["PrivateDevices"] == "yes"
    sysusers = (UNITS / "skyhold.sysusers.conf").read_text()
    assert "m skyhold video" in sysusers and "m skyhold dialout" in sysusers


def test_environment_file_defines_what_the_units_use() -> None:
    env = dict(
        line.split("=", 1)
        for line in (UNITS / "skyhold.env").read_text().splitlines()
        if line and not line.startswith("#")
    )
    for var in ("SKYHOLD_UNIT", "SKYHOLD_CONNECT", "SKYHOLD_MODE"):
        assert env.get(var), var  # read by skyhold/bus.py
    for service in SERVICES:
        s = _unit(service)["Service"]
        text = (UNITS / f"skyhold-{service}.service").read_text()
        assert "EnvironmentFile=/etc/skyhold/skyhold.env\n" in text
        assert f"EnvironmentFile=-/etc/skyhold/{service}.env\n" in text
        for var in re.findall(r"\$\{?([A-Z_]+)", s["ExecStart"]):
            assert env.get(var), f"{service}: ${var} is not set in skyhold.env"
