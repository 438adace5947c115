"""Process helpers for the deploy tests: start, read lines, wait, stop for sure."""

from __future__ import annotations

import contextlib
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from skyhold.ports import free_port as free_port  # re-exported for the deploy tests

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
ZCLIENT = Path(__file__).with_name("zclient.py")
PYTHON = sys.executable


class Proc:
    """A child process whose stdout+stderr lines are collected by a thread."""

    def __init__(
        self, argv: Sequence[str], name: str = "", env: dict[str, str] | None = None
    ) -> None:
        self.name = name or Path(argv[0]).name
        self.argv = list(argv)
        self.lines: list[str] = []
        self.times: list[float] = []  # time.monotonic() at which each line arrived
        self._new: queue.Queue[str] = queue.Queue()
        full_env = dict(os.environ, PYTHONUNBUFFERED="1")
        full_env.update(env or {})
        self.popen: subprocess.Popen[str] = subprocess.Popen(
            self.argv,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
            env=full_env,
        )
        self._pump_thread = threading.Thread(target=self._pump, daemon=True)
        self._pump_thread.start()

    def _pump(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            line = line.rstrip("\n")
            self.times.append(time.monotonic())
            self.lines.append(line)
            self._new.put(line)

    def wait_for(self, pred: Callable[[str], bool], timeout: float) -> str:
        """The first line (old or new) matching ``pred``; AssertionError on timeout."""
        for line in list(self.lines):
            if pred(line):
                return line
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._new.get(timeout=min(left, 0.2))
            except queue.Empty:
                if self.popen.poll() is not None and self._new.empty():
                    self.drain()  # the pump takes the last lines, then sees EOF
                    if self._new.empty():
                        break
                continue
            if pred(line):
                return line
        raise AssertionError(
            f"{self.name}: no matching line within {timeout} s; "
            f"rc={self.popen.poll()} output:\n" + "\n".join(self.lines[-40:])
        )

    def drain(self, timeout: float = 5.0) -> None:
        """Once the process has exited: wait (bounded) until its last lines are read."""
        self._pump_thread.join(timeout)

    def timed(self, prefix: str) -> list[tuple[float, str]]:
        """``(arrival time, line)`` of the lines that start with ``prefix``."""
        return [
            (t, x) for t, x in zip(self.times, self.lines, strict=False) if x.startswith(prefix)
        ]

    def matching(self, prefix: str) -> list[str]:
        """All lines so far that start with ``prefix``."""
        return [x for x in self.lines if x.startswith(prefix)]

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGTERM the process group, then SIGKILL after ``timeout``; the return code."""
        if self.popen.poll() is None:
            try:
                os.killpg(self.popen.pid, signal.SIGTERM)
                self.popen.wait(timeout)
            except (ProcessLookupError, subprocess.TimeoutExpired):
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait(5)
        return self.popen.returncode


class Procs:
    """Every process a test starts, stopped in reverse order by the fixture's finalizer."""

    def __init__(self) -> None:
        self.all: list[Proc] = []

    def start(self, argv: Sequence[str], name: str = "", env: dict[str, str] | None = None) -> Proc:
        """Start and remember one process."""
        proc = Proc(argv, name, env)
        self.all.append(proc)
        return proc

    def stop_all(self) -> None:
        for proc in reversed(self.all):
            proc.stop()


def zclient(*args: str, config: Path | None = None, cfg: Sequence[str] = ()) -> list[str]:
    """argv for tests/deploy/zclient.py."""
    argv = [PYTHON, str(ZCLIENT)]
    if config is not None:
        argv += ["--config", str(config)]
    for item in cfg:
        argv += ["--cfg", item]
    return argv + list(args)


def run(
    argv: Sequence[str],
    timeout: float,
    check: bool = True,
    env: dict[str, str] | None = None,
    cwd: Path | None = None,
) -> subprocess.CompletedProcess[str]:
    """Run to completion with a bound; output captured as text (env adds to os.environ)."""
    full_env = dict(os.environ, **(env or {}))
    out = subprocess.run(
        list(argv),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env=full_env,
        cwd=cwd,
    )
    if check and out.returncode != 0:
        raise AssertionError(
            f"{' '.join(argv)} exited {out.returncode}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
        )
    return out
