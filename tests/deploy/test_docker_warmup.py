"""The background Docker set-up's own behaviour, without an engine: the order of the
tests, a step's log line, and a cancel that stops a running step at once."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from . import docker_warmup, dockerenv


@dataclass
class _Item:
    name: str
    docker: bool

    def get_closest_marker(self, name: str) -> object | None:
        return object() if name == "docker" and self.docker else None


def test_docker_tests_go_last_in_their_order() -> None:
    items = [_Item("a", True), _Item("b", False), _Item("c", True), _Item("d", False)]
    docker_warmup.docker_last(items)
    assert [i.name for i in items] == ["b", "d", "a", "c"]


def test_switched_off_by_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("os.geteuid", lambda: 0)
    monkeypatch.setenv("SKYHOLD_DOCKER_WARMUP", "0")
    assert not docker_warmup.enabled()
    monkeypatch.delenv("SKYHOLD_DOCKER_WARMUP")
    assert docker_warmup.enabled()
    monkeypatch.setattr("os.geteuid", lambda: 1000)
    assert not docker_warmup.enabled()


def test_a_step_logs_its_rc_and_last_line() -> None:
    w = docker_warmup.WarmUp(pi=False, image=False)
    assert w._step(["sh", "-c", "echo first; echo last line"], {}, 30)
    assert not w._step(["sh", "-c", "echo nope; exit 3"], {}, 30)
    assert w.log[0].startswith("sh -c echo first; echo last line: rc 0 in ")
    assert w.log[0].endswith(" last line")
    assert ": rc 3 in " in w.log[1] and w.log[1].endswith(" nope")


def test_cancel_stops_a_running_step_and_skips_the_rest() -> None:
    w = docker_warmup.WarmUp(pi=False, image=False)
    results: list[bool] = []
    t = threading.Thread(target=lambda: results.append(w._step(["sleep", "60"], {}, 90)))
    t.start()
    deadline = time.monotonic() + 10
    while w._proc is None and time.monotonic() < deadline:
        time.sleep(0.01)
    t0 = time.monotonic()
    w.cancel()
    t.join(10)
    assert results == [False] and time.monotonic() - t0 < 10
    assert not w._step(["true"], {}, 30)  # cancelled: nothing more runs
    assert len(w.log) == 1 and ": rc -9 in " in w.log[0]


def test_a_failing_set_up_ends_the_thread_with_a_log_line(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """An error in the thread (here the engine's folder cannot be made) is logged, not
    raised: the fixtures do the work in the foreground and report it there."""
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setattr(dockerenv, "SOCK_DIR", blocker / "docker")
    w = docker_warmup.WarmUp(pi=False, image=True)
    w.start()
    w.wait(30)
    assert len(w.log) == 1 and w.log[0].startswith("stopped: "), w.log
    assert w.take_image() is None
