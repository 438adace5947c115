"""The demo's child processes: start each in its own process group, watch, stop.

Every child runs in its own process group (killed as a group), and on Linux gets
``PR_SET_PDEATHSIG`` so that even a SIGKILL of the demo takes its children with it.
Its stdout and stderr go to a log file, whose tail a failure quotes.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from skyhold.stop_signals import stop_on_signals

#: Environment variables that would re-point a child's bus; the demo gives explicit flags.
_BUS_ENV = ("SKYHOLD_CONNECT", "SKYHOLD_LISTEN", "SKYHOLD_MODE", "SKYHOLD_ZENOH_CONFIG")

#: Runs a skyhold subcommand after asking the kernel to SIGTERM it when its parent dies
#: (Linux ``prctl(PR_SET_PDEATHSIG)``; kept across exec). Exits at once if the parent is
#: already gone. Elsewhere it just runs the subcommand.
_SHIM = (
    "import os, signal, sys\n"
    "parent = int(sys.argv[1])\n"
    "if sys.platform.startswith('linux'):\n"
    "    import ctypes\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)\n"
    "if os.getppid() != parent:\n"
    "    sys.exit(1)\n"
    "os.execv(sys.executable, [sys.executable, '-m', 'skyhold', *sys.argv[2:]])\n"
)


_T0 = time.monotonic()


def say(text: str, err: bool = False) -> None:
    """Print one demo line prefixed with the seconds since the demo started."""
    print(f"[{time.monotonic() - _T0:5.1f} s] {text}", file=sys.stderr if err else sys.stdout,
          flush=True)  # fmt: skip


class DemoError(RuntimeError):
    """The demo cannot go on; the message says why (with a child's log tail if relevant)."""


def log_tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of a log file (or a note that it is empty)."""
    try:
        text = path.read_text(errors="replace").rstrip().splitlines()
    except OSError:
        return f"  (no log at {path})"
    if not text:
        return f"  ({path} is empty)"
    return "\n".join("  | " + line for line in text[-lines:])


@dataclass
class Child:
    """One child process: its name, command line, log file and Popen."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    log_file: IO[bytes] | None = None
    stopped: bool = False  #: True once the demo asked it to stop

    def start(self) -> None:
        """Start in a new process group (session), stdout and stderr to the log file."""
        env = {k: v for k, v in os.environ.items() if k not in _BUS_ENV}
        env["PYTHONUNBUFFERED"] = "1"
        self.log_file = open(self.log_path, "wb")  # noqa: SIM115 - closed in close()
        cmd = [sys.executable, "-c", _SHIM, str(os.getpid()), *self.argv]
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=self.log_file,
                stderr=subprocess.STDOUT,
                env=env,
                start_new_session=True,
            )
        except OSError as exc:
            raise DemoError(f"cannot start {self.name}: {exc}") from exc

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def policy(self) -> str | None:
        """The running child's scheduling policy (its main thread's): ``normal``, ``fifo``
        or another policy's number; None once it has exited, or off Linux."""
        if not self.alive() or self.proc is None or not hasattr(os, "SCHED_FIFO"):
            return None
        try:
            code = os.sched_getscheduler(self.proc.pid)
        except OSError:
            return None
        return {os.SCHED_OTHER: "normal", os.SCHED_FIFO: "fifo"}.get(code, str(code))

    def exit_code(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the child's whole process group (it is the group leader)."""
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, sig)

    def failure(self, what: str) -> DemoError:
        """A :class:`DemoError` with the child's exit code and log tail."""
        code = self.exit_code()
        state = "is still running" if code is None else f"exited with code {code}"
        return DemoError(
            f"{self.name} {what} ({state}); last lines of {self.log_path}:\n"
            f"{log_tail(self.log_path)}"
        )

    def close(self) -> None:
        if self.log_file is not None:
            self.log_file.close()
            self.log_file = None


def stop_children(children: Sequence[Child], grace_s: float) -> dict[str, int | None]:
    """SIGTERM every running child's group, wait up to ``grace_s``, then SIGKILL the rest.

    Returns each child's exit code (negative: killed by that signal). Also SIGKILLs what
    is left of each group afterwards, so no grandchild survives.
    """
    for c in children:
        if c.alive():
            c.stopped = True
            c.signal_group(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    codes: dict[str, int | None] = {}
    for c in children:
        if c.proc is None:
            codes[c.name] = None
            continue
        try:
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            say(f"demo: {c.name} did not stop in {grace_s:g} s: SIGKILL", err=True)
            c.signal_group(signal.SIGKILL)
            c.proc.wait()
        c.signal_group(signal.SIGKILL)  # stragglers in its group, if any
        codes[c.name] = c.proc.returncode
        c.close()
    return codes


def wait_event(
    event: threading.Event,
    timeout_s: float,
    children: Sequence[Child],
    stop: threading.Event,
) -> bool:
    """Wait for ``event``; raises if a child dies meanwhile; False on timeout or stop."""
    deadline = time.monotonic() + timeout_s
    while not event.is_set():
        if stop.is_set() or time.monotonic() >= deadline:
            return False
        for c in children:
            if not c.alive():
                raise c.failure("stopped unexpectedly")
        event.wait(0.05)
    return True


def wait_for_line(
    child: Child,
    prefix: str,
    timeout_s: float,
    on_slow: Callable[[], None] | None = None,
    slow_after_s: float = 3.0,
) -> str:
    """The first line of the child's log starting with ``prefix`` (raises on timeout/exit);
    ``on_slow`` is called once if the line has not come after ``slow_after_s`` (s), for a
    progress note."""
    start = time.monotonic()
    deadline = start + timeout_s
    while time.monotonic() < deadline:
        with contextlib.suppress(OSError):
            for line in child.log_path.read_text(errors="replace").splitlines():
                if line.startswith(prefix):
                    return line
        if not child.alive():
            raise child.failure("failed to start")
        if on_slow is not None and time.monotonic() - start >= slow_after_s:
            on_slow()
            on_slow = None
        time.sleep(0.05)
    raise child.failure(f"did not print {prefix!r} within {timeout_s:g} s")


def wait_matching(publisher: Any, timeout_s: float, child: Child) -> None:
    """Wait until the recorder's subscription reaches ``publisher`` (it is connected)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if publisher.matching_status.matching:
            return
        if not child.alive():
            raise child.failure("failed to start")
        time.sleep(0.05)
    raise child.failure(f"did not join the bus within {timeout_s:g} s")


def install_signals(stop: threading.Event) -> Callable[[], None]:
    """SIGINT/SIGTERM set ``stop``; returns a function restoring the old handlers."""
    interrupted: list[int] = []

    def announce(signum: int) -> None:
        if interrupted:  # already stopping: the grace periods bound the wait
            say("demo: still stopping the children, please wait", err=True)
            return
        interrupted.append(signum)
        say(f"demo: signal {signum}: stopping", err=True)

    return stop_on_signals(stop, announce)


class KernelWarmUp:
    """Vision's compiled kernels (:func:`skyhold.vision_pi.kernels.warm_up`) loaded in
    this process on a thread, started before the children.

    numba caches what it compiles, so the vision child then loads them in ~1.7 s. On a
    fresh install the compile takes ~15 s of one core; in the vision child it ran during
    the demo's run, beside the real-time emulator (with numba's cache emptied: 5.2-5.5 %
    of the control ticks overran, 3.1-3.2 % with this). Here it runs alongside the
    emulator's own start-up compile.
    ``done`` is set when it ends; ``error`` then says why it failed, if it did (the child
    falls back to numpy as it would anyway).
    """

    def __init__(self) -> None:
        self.error: str | None = None
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="demo-kernels", daemon=True)

    def _run(self) -> None:
        try:
            from skyhold.vision_pi import kernels

            kernels.warm_up()
        except Exception as exc:  # any failure: the child uses numpy, as it would anyway
            self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.done.set()

    def start(self) -> None:
        """Begin compiling (or loading) the kernels."""
        self._thread.start()
