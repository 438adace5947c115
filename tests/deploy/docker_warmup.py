"""The Docker engine, base images and skyhold image made in the background, at the start
of a test session, while the tests that need none of them run.

On the vfs storage driver (the only one on these machines) this set-up is mostly disk
and daemon time: ~4-5 min for the image alone, with the test process idle. The tests
marked ``docker`` are moved to the end of the session (``tests/deploy/conftest.py``), so
the set-up overlaps the rest of the suite, and their fixtures take what is ready.

Nothing here fails a test: a step that fails or is cancelled is left to the fixtures,
which do it again in the foreground and report its error as before. ``SKYHOLD_DOCKER_WARMUP=0``
turns this off (the fixtures then do everything in the foreground, in order).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from . import dockerenv
from .helpers import DEPLOY

#: a warm-up still running this long after it started is given up (s)
WARMUP_TIMEOUT_S = 1800.0


def docker_last(items: list[Any]) -> None:
    """Move the items marked ``docker`` to the end, each group in its order (in place)."""
    items.sort(key=lambda item: item.get_closest_marker("docker") is not None)


def enabled() -> bool:
    """Whether a session may warm the engine up: root, and not switched off."""
    return os.geteuid() == 0 and os.environ.get("SKYHOLD_DOCKER_WARMUP", "1") != "0"


class WarmUp:
    """Engine up, then (as asked) the Pi base image and the skyhold image, in a thread.

    ``wait()`` blocks until the thread is done (a fixture calls it before it touches the
    engine, so the fixture and the warm-up never run docker-up.sh at the same time).
    """

    def __init__(self, *, pi: bool, image: bool) -> None:
        self.pi, self.want_image = pi, image
        self.image: str | None = None  # the tag built, until a fixture takes it
        self.log: list[str] = []  # one line per step: what ran, how it ended, how long
        self._proc: subprocess.Popen[str] | None = None
        self._cancelled = threading.Event()
        self._lock = threading.Lock()
        self._workdir = Path(tempfile.mkdtemp(prefix="skyhold-warmup-"))
        self._thread = threading.Thread(target=self._run, name="docker-warmup", daemon=True)

    def start(self) -> None:
        """Begin in the background."""
        self._thread.start()

    def wait(self, timeout: float = WARMUP_TIMEOUT_S) -> None:
        """Block until the warm-up is done, or cancel it after ``timeout`` (s)."""
        if self._thread.ident is None:  # never started
            return
        self._thread.join(timeout)
        if self._thread.is_alive():
            self.cancel()

    def take_image(self) -> str | None:
        """The image built, now owned by the caller (who removes it), or None."""
        self.wait()
        with self._lock:
            image, self.image = self.image, None
        return image

    def cancel(self) -> None:
        """Stop the running step and skip the rest (the session is ending)."""
        self._cancelled.set()
        with self._lock:
            proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
        if self._thread.ident is not None:
            self._thread.join(60)

    def close(self, docker: dockerenv.Docker) -> None:
        """Cancel if still running; remove an image no fixture took, and the workdir."""
        self.cancel()
        image = self.take_image()
        if image is not None:
            with contextlib.suppress(OSError, subprocess.SubprocessError):
                docker("rmi", "-f", image, check=False, timeout=300)
        shutil.rmtree(self._workdir, ignore_errors=True)

    def _step(self, argv: list[str], env: dict[str, str], timeout: float) -> bool:
        """Run one command (output kept for the log); False if it failed or was cancelled."""
        if self._cancelled.is_set():
            return False
        t0 = time.monotonic()
        with self._lock:
            self._proc = subprocess.Popen(
                argv,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                text=True,
                env=dict(os.environ, **env),
            )
            proc = self._proc
        try:
            out, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        with self._lock:
            self._proc = None
        ok = proc.returncode == 0 and not self._cancelled.is_set()
        tail = (out or "").strip().splitlines()[-1:] or [""]
        self.log.append(
            f"{' '.join(argv[:3])}: rc {proc.returncode} in {time.monotonic() - t0:.0f} s {tail[0]}"
        )
        return ok

    def _run(self) -> None:
        try:
            self._set_up()
        except Exception as exc:  # any: left to the fixtures, which redo the step and report it
            self.log.append(f"stopped: {type(exc).__name__}: {exc}")

    def _set_up(self) -> None:
        env = {"DOCKER_HOST": dockerenv.DOCKER_HOST}
        script = str(DEPLOY / "ci" / "docker-up.sh")
        dockerenv.SOCK_DIR.mkdir(parents=True, exist_ok=True)
        # a shared hold on the users' lock, as a test session using the engine keeps, so
        # that a concurrent session ending now does not stop the engine under the build
        with dockerenv.USERS_LOCK.open("a") as lock:
            fcntl.flock(lock, fcntl.LOCK_SH)
            was_up = dockerenv.engine_answers()
            if not self._step([script, "pi" if self.pi else "up"], {}, 1500):
                return
            if not was_up:
                dockerenv.STARTED_MARK.touch()
            if self.want_image:
                docker = dockerenv.Docker(env, dockerenv.docker_binary())  # installed by now
                ctx = dockerenv.stage_context(self._workdir / "context")
                tag = dockerenv.new_image_tag()
                if self._step([docker.docker, *dockerenv.build_args(ctx, tag)], env, 1500):
                    with self._lock:
                        self.image = tag
                else:  # a tag of a cancelled build, if any, is not kept
                    with contextlib.suppress(OSError, subprocess.SubprocessError):
                        docker("rmi", "-f", tag, check=False, timeout=300)
