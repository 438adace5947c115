"""The private Docker engine and the skyhold image, as the deploy tests need them.

Set up by deploy/ci/docker-up.sh (engine installed from Debian if missing, private
dockerd with vfs and no iptables, base image by debootstrap cached under
/var/cache/skyhold). The daemon is stopped at the end only if these tests started it.
"""

from __future__ import annotations

import contextlib
import fcntl
import ipaddress
import json
import os
import random
import shutil
import subprocess
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from .helpers import DEPLOY, REPO, run

if TYPE_CHECKING:
    from .docker_warmup import WarmUp

SOCK_DIR = Path(os.environ.get("SKYHOLD_DOCKER_DIR", "/tmp/skyhold-docker"))
DOCKER_HOST = f"unix://{SOCK_DIR / 'docker.sock'}"
BASE_IMAGE = "skyhold-base:bookworm-cc"
#: BASE_IMAGE plus apt's python3-numpy and python3-opencv, standing in for Raspberry Pi OS
PI_BASE_IMAGE = "skyhold-base:bookworm-pi"
USERS_LOCK = SOCK_DIR / "test-users.lock"  # shared by every test session using the engine
STARTED_MARK = SOCK_DIR / "started-by-tests"
STAGED = (
    "pyproject.toml", "setup.py", "MANIFEST.in", "README.md",
    "skyhold", "schemas", "services", "firmware",
)  # fmt: skip


@dataclass(frozen=True)
class Docker:
    """How to reach the test's engine."""

    env: dict[str, str]
    docker: str

    def __call__(
        self, *args: str, timeout: float = 120, check: bool = True
    ) -> subprocess.CompletedProcess[str]:
        """Run one docker command against the private engine."""
        return run([self.docker, *args], timeout=timeout, check=check, env=self.env)


def docker_binary() -> str:
    """The CLI that matches Debian's engine if present, else any docker on PATH."""
    for cand in ("/usr/bin/docker", shutil.which("docker") or ""):
        if cand and os.access(cand, os.X_OK):
            return cand
    return "docker"


def require_root() -> None:
    """Skip unless the test can start its own engine."""
    if os.geteuid() != 0:
        pytest.skip("starting a private dockerd needs root")
    if shutil.which("dockerd") is None and shutil.which("apt-get") is None:
        pytest.skip("no dockerd and no apt-get to install docker.io")


def engine_answers() -> bool:
    """Whether the private engine answers now (False without a docker CLI yet: docker-up.sh
    installs it)."""
    try:
        out = subprocess.run(
            [docker_binary(), "info"],
            capture_output=True,
            env=dict(os.environ, DOCKER_HOST=DOCKER_HOST),
            timeout=30,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return False
    return out.returncode == 0


def docker_session(warmup: WarmUp | None = None) -> Iterator[Docker]:
    """Start (or reuse) the engine; the last test session out stops it if tests started it.

    Several test runs may share the machine (developers, CI): each holds a shared lock
    on USERS_LOCK while it uses the engine, and only one that can take it exclusively
    at the end stops the daemon. A daemon started by hand (no STARTED_MARK) is left up.
    ``warmup``, this session's background set-up, is waited for first (it may have
    started the engine already) and closed before the engine is stopped.
    """
    require_root()
    env = {"DOCKER_HOST": DOCKER_HOST}
    script = str(DEPLOY / "ci" / "docker-up.sh")
    SOCK_DIR.mkdir(parents=True, exist_ok=True)
    with USERS_LOCK.open("a") as lock:
        fcntl.flock(lock, fcntl.LOCK_SH)
        if warmup is not None:
            warmup.wait()
        was_up = engine_answers()
        try:
            out = run([script, "up"], timeout=1200, check=False)
            assert out.returncode == 0, f"docker-up.sh failed:\n{out.stdout}\n{out.stderr}"
            if not was_up:
                STARTED_MARK.touch()
            yield Docker(env, docker_binary())
        finally:
            if warmup is not None:
                warmup.close(Docker(env, docker_binary()))
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                pass  # another session still uses the engine
            else:
                prune_dangling(Docker(env, docker_binary()))
                if STARTED_MARK.exists():
                    run([script, "down"], timeout=120, check=False)
                    STARTED_MARK.unlink(missing_ok=True)


def prune_dangling(docker: Docker) -> None:
    """Remove untagged images and build cache (only the last session out calls this).

    A test's image is removed by tag, but an image a container still held at that
    moment stays behind untagged: 1.2 GB each on the vfs driver, which grew the engine's
    data to tens of GB over weeks of runs on one machine. Best effort: a failure here
    must not fail the tests that used the engine.
    """
    for args in (("image", "prune", "-f"), ("builder", "prune", "-f")):
        with contextlib.suppress(subprocess.SubprocessError, OSError):
            docker(*args, timeout=300, check=False)


def pi_base_image(docker: Docker) -> str:
    """Make (or reuse) PI_BASE_IMAGE with ``docker-up.sh pi`` (debootstrap, cached tarball)."""
    out = run([str(DEPLOY / "ci" / "docker-up.sh"), "pi"], timeout=1800, check=False)
    assert out.returncode == 0, f"docker-up.sh pi failed:\n{out.stdout}\n{out.stderr}"
    return PI_BASE_IMAGE


def free_subnet(docker: Docker) -> str:
    """A /24 in 172.31.128.0/17 that no network of the engine uses (runs may overlap)."""
    used: list[ipaddress.IPv4Network] = []
    ids = docker("network", "ls", "-q").stdout.split()
    if ids:
        for net in json.loads(docker("network", "inspect", *ids).stdout):
            for cfg in (net.get("IPAM") or {}).get("Config") or []:
                with contextlib.suppress(ValueError, KeyError):
                    used.append(ipaddress.IPv4Network(cfg["Subnet"]))
    candidates = [ipaddress.IPv4Network(f"172.31.{i}.0/24") for i in range(128, 256)]
    free = [c for c in candidates if not any(c.overlaps(u) for u in used)]
    assert free, "no free test subnet left in 172.31.128.0/17"
    return str(random.choice(free))


def stage_context(dest: Path) -> Path:
    """A clean build context: only what the image needs (no venv, caches or data)."""
    dest.mkdir(parents=True, exist_ok=True)
    ignore = shutil.ignore_patterns(
        "__pycache__", "*.egg-info", "*.pyc", ".pytest_cache", "*.so", "build"
    )  # the image compiles the firmware core itself
    for name in STAGED:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, symlinks=True, ignore=ignore)
        elif src.is_file():
            shutil.copy2(src, dest / name)
    (dest / "deploy").mkdir()
    shutil.copy2(DEPLOY / "Dockerfile", dest / "deploy" / "Dockerfile")
    shutil.copy2(REPO / ".dockerignore", dest / ".dockerignore")  # as a user's build has it
    return dest


def stage_source(dest: Path) -> Path:
    """A clean copy of the source tree with deploy/ (what a `git clone` on a Pi holds)."""
    stage_context(dest)
    shutil.rmtree(dest / "deploy")
    shutil.copytree(DEPLOY, dest / "deploy", symlinks=True)
    return dest


def new_image_tag() -> str:
    """A tag of this session's own (concurrent runs build other trees)."""
    return f"skyhold:test-{uuid.uuid4().hex[:8]}"


def build_args(ctx: Path, tag: str) -> list[str]:
    """``docker build`` of deploy/Dockerfile in the staged ``ctx`` on the debootstrap base."""
    return [
        "build",
        "--network",
        "host",
        "-f",
        str(ctx / "deploy" / "Dockerfile"),
        "--build-arg",
        f"BASE_IMAGE={BASE_IMAGE}",
        "-t",
        tag,
        str(ctx),
    ]


def built_image(docker: Docker, workdir: Path, warmup: WarmUp | None = None) -> Iterator[str]:
    """`docker build --network host` of deploy/Dockerfile on the debootstrap base: the
    image ``warmup`` built in the background if it did, else built now. Removed after."""
    image = warmup.take_image() if warmup is not None else None
    try:
        if image is None:
            image = new_image_tag()
            ctx = stage_context(workdir / "context")
            out = docker(*build_args(ctx, image), timeout=1500, check=False)
            assert out.returncode == 0, (
                f"docker build failed:\n{out.stdout[-4000:]}\n{out.stderr[-4000:]}"
            )
        yield image
    finally:
        if image is not None:
            docker("rmi", "-f", image, check=False, timeout=300)
