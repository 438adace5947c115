"""Quality gates: ruff (lint and format) and mypy (strict) over the whole tree, in the suite."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def tool(name: str) -> str:
    path = BIN / name
    found = str(path) if path.exists() else shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed: pip install -e '.[test]'")
    return found


def assert_clean(args: list[str], timeout_s: float) -> None:
    """Run a checker from the project root; fail with its output unless it exits 0."""
    out = subprocess.run(
        args, cwd=ROOT, capture_output=True, text=True, timeout=timeout_s, check=False
    )
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.timeout(120)
def test_ruff_is_clean() -> None:
    assert_clean([tool("ruff"), "check", "."], 110)


@pytest.mark.timeout(120)
def test_ruff_format_is_clean() -> None:
    """One layout for the whole tree (``ruff format .`` fixes it)."""
    assert_clean([tool("ruff"), "format", "--check", "."], 110)


@pytest.mark.timeout(600)
def test_mypy_strict_is_clean() -> None:
    assert_clean([tool("mypy")], 590)
