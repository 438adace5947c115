"""No bridge test leaves a process or a Zenoh session behind, even when it fails."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from .procs import cleanup


@pytest.fixture(autouse=True, scope="module")
def _no_leftovers() -> Iterator[None]:
    """After each module (its module-scoped fixtures included): end what is still open."""
    yield
    cleanup()
