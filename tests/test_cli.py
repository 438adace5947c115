"""The `skyhold` command and `python -m skyhold.<service>` as real processes."""

from __future__ import annotations

import subprocess
import sys

import pytest

from skyhold import __version__
from skyhold.cli import SUBCOMMANDS


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, capture_output=True, text=True, timeout=60, check=False)


def test_version() -> None:
    out = run(sys.executable, "-m", "skyhold", "--version")
    assert out.returncode == 0
    assert out.stdout.strip() == f"skyhold {__version__}"


def test_help_lists_every_command_and_unknown_is_an_error() -> None:
    out = run(sys.executable, "-m", "skyhold", "--help")
    assert out.returncode == 0
    for name in SUBCOMMANDS:
        assert name in out.stdout
    bad = run(sys.executable, "-m", "skyhold", "warp-drive")
    assert bad.returncode == 2 and "unknown command" in bad.stderr


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_every_subcommand_has_help(name: str) -> None:
    out = run(sys.executable, "-m", "skyhold", name, "--help")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout.lower()


@pytest.mark.parametrize("service", ["vision_pi", "mcu_bridge", "supervisor", "plant_emulator"])
def test_services_run_as_modules(service: str) -> None:
    out = run(sys.executable, "-m", f"skyhold.{service}", "--help")
    assert out.returncode == 0, out.stderr
    assert "usage:" in out.stdout.lower()
