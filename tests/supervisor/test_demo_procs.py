"""The demo's children as real processes: start, wait for a line, stop, quote the log."""

from __future__ import annotations

from pathlib import Path

import pytest

from skyhold.ports import free_port
from skyhold.supervisor.demo_procs import (
    Child,
    DemoError,
    KernelWarmUp,
    log_tail,
    stop_children,
    wait_for_line,
)

pytestmark = pytest.mark.timeout(60)


def test_a_child_starts_says_its_line_and_stops_on_sigterm(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    child = Child("router", ["router", "--listen", endpoint], tmp_path / "router.log")
    child.start()
    try:
        assert wait_for_line(child, "listening on ", 20.0) == f"listening on {endpoint}"
        assert child.alive()
    finally:
        codes = stop_children([child], grace_s=10.0)
    assert codes == {"router": 0} and child.stopped and not child.alive()
    assert "skyhold router: stopped" in log_tail(child.log_path)


def test_a_slow_line_gets_one_progress_note(tmp_path: Path) -> None:
    """``on_slow`` is called once while the line has not come (here at once: the child
    has not even started Python), and never when the line comes first."""
    notes: list[str] = []
    for after_s, want in ((0.0, ["slow"]), (30.0, [])):
        notes.clear()
        child = Child("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"],
                      tmp_path / f"r{after_s:g}.log")  # fmt: skip
        child.start()
        try:
            wait_for_line(child, "listening on ", 20.0, lambda: notes.append("slow"), after_s)
        finally:
            stop_children([child], grace_s=10.0)
        assert notes == want


def test_a_childs_policy_is_read_while_it_runs(tmp_path: Path) -> None:
    """``policy()`` names the child's scheduling policy while it runs, None once gone."""
    child = Child("router", ["router", "--listen", f"tcp/127.0.0.1:{free_port()}"],
                  tmp_path / "r.log")  # fmt: skip
    child.start()
    try:
        wait_for_line(child, "listening on ", 20.0)
        assert child.policy() == "normal"
    finally:
        stop_children([child], grace_s=10.0)
    assert child.policy() is None


def test_a_child_that_fails_to_start_is_reported_with_its_log(tmp_path: Path) -> None:
    child = Child("router", ["router", "--listen", "bogus"], tmp_path / "bad.log")
    child.start()
    try:
        with pytest.raises(DemoError) as exc:
            wait_for_line(child, "listening on ", 20.0)
    finally:
        codes = stop_children([child], grace_s=5.0)
    text = str(exc.value)
    assert "router failed to start (exited with code 2)" in text, text
    assert "not a Zenoh endpoint" in text  # the log tail is quoted
    assert codes == {"router": 2}


def test_log_tail_of_a_missing_or_empty_log(tmp_path: Path) -> None:
    assert "no log at" in log_tail(tmp_path / "none.log")
    (tmp_path / "empty.log").write_text("")
    assert "is empty" in log_tail(tmp_path / "empty.log")
    (tmp_path / "long.log").write_text("".join(f"line {i}\n" for i in range(40)))
    tail = log_tail(tmp_path / "long.log", lines=3).splitlines()
    assert tail == ["  | line 37", "  | line 38", "  | line 39"]


def test_kernel_warm_up_loads_vision_kernels_in_this_process() -> None:
    """The demo's warm-up leaves vision's compiled kernels loaded (so numba has them
    cached for the vision child); without numba it is a no-op that succeeds."""
    from skyhold.vision_pi import disc_refine, step_ramp

    warm = KernelWarmUp()
    warm.start()
    assert warm.done.wait(120.0)
    assert warm.error is None
    if step_ramp.COMPILED_SEARCH is not None:
        assert step_ramp.COMPILED_SEARCH.signatures  # compiled (or loaded from the cache)
    if disc_refine._COMPILED is not None:
        assert all(k.signatures for k in disc_refine._COMPILED)


def test_kernel_warm_up_failure_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    from skyhold.vision_pi import detector

    def broken() -> None:
        raise RuntimeError("no LLVM here")

    monkeypatch.setattr(detector, "warm_up", broken)
    warm = KernelWarmUp()
    warm.start()
    assert warm.done.wait(30.0)  # ended, not hanging
    assert warm.error == "RuntimeError: no LLVM here"
