"""The Docker set-up steps of the compose test, each checked on its own.

Private dockerd (vfs, no iptables), base image by debootstrap (cached), the build
context that .dockerignore lets in, the image built from deploy/Dockerfile, one
container running `skyhold --version`, and two containers
that reach each other by name through a Zenoh router container on a network the test
made (explicit subnet).
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from skyhold import __version__

from .dockerenv import BASE_IMAGE, Docker, free_subnet, prune_dangling
from .helpers import REPO, ZCLIENT

pytestmark = [pytest.mark.docker, pytest.mark.timeout(2400)]


def test_engine_and_cached_base_image(docker: Docker) -> None:
    info = docker("info", "--format", "{{.Driver}}").stdout.strip()
    assert info == "vfs"
    assert docker("image", "inspect", BASE_IMAGE, check=False).returncode == 0
    out = docker(
        "run",
        "--rm",
        "--network",
        "none",
        "--entrypoint",
        "python3",
        BASE_IMAGE,
        "-c",
        "import sys, venv; print(sys.version_info[:2] >= (3, 11))",
    )
    assert out.stdout.strip() == "True"


def test_prune_dangling_removes_untagged_images_only(docker: Docker, tmp_path: Path) -> None:
    """Rebuilding a tag leaves the old image untagged; the last session out prunes it
    (what kept the engine's data growing by 1.2 GB per run), and tagged images stay."""
    tag = f"skyhold:prune-{uuid.uuid4().hex[:8]}"
    ids = []
    try:
        for k in range(2):  # a label only: no layer is copied
            (tmp_path / "Dockerfile").write_text(f"FROM {BASE_IMAGE}\nLABEL skyhold.k={k}\n")
            docker("build", "-q", "-t", tag, str(tmp_path), timeout=300)
            ids.append(docker("image", "inspect", "--format", "{{.Id}}", tag).stdout.strip())
        assert ids[0] != ids[1]
        dangling = docker("images", "-q", "--no-trunc", "-f", "dangling=true").stdout.split()
        assert ids[0] in dangling
        prune_dangling(docker)
        assert docker("image", "inspect", ids[0], check=False).returncode != 0
        assert docker("image", "inspect", "--format", "{{.Id}}", tag).stdout.strip() == ids[1]
        assert docker("image", "inspect", BASE_IMAGE, check=False).returncode == 0
    finally:
        docker("rmi", "-f", tag, *ids, check=False)


def test_build_context_is_only_what_the_image_installs(docker: Docker, tmp_path: Path) -> None:
    """The repository's .dockerignore on a checkout as a user has it (a venv, caches, a
    host-built core, firmware build output, recordings): only the sources the
    Dockerfile installs reach the build."""
    ctx = tmp_path / "ctx"
    kept = [
        "pyproject.toml", "setup.py", "MANIFEST.in", "README.md", "skyhold/__init__.py",
        "schemas/serial.md", "services/plant_emulator/plant.py", "firmware/core/modes.c",
        "firmware/Makefile",
    ]  # fmt: skip
    dropped = [
        ".venv/bin/python", "skyhold/__pycache__/bus.cpython-311.pyc",
        "services/plant_emulator/_skyhold_core.cpython-311-x86_64-linux-gnu.so",
        "firmware/build/skyhold.elf", "skyhold.egg-info/PKG-INFO", "data/run.mcap",
        "demo-out/summary.json", "tests/test_bus.py", ".git/HEAD", "services/.pytest_cache/x",
        "tests/supervisor/foxglove_client/node_modules/ws/index.js",
    ]  # fmt: skip
    for rel in kept + dropped:
        (ctx / rel).parent.mkdir(parents=True, exist_ok=True)
        (ctx / rel).write_text("x\n")
    (ctx / ".dockerignore").write_text((REPO / ".dockerignore").read_text())
    (ctx / "deploy").mkdir()
    (ctx / "deploy" / "Dockerfile").write_text(
        f"FROM {BASE_IMAGE}\nCOPY . /ctx/\nRUN find /ctx -type f | sed 's|^|IN |'\n"
    )
    tag = f"skyhold:ctx-{uuid.uuid4().hex[:8]}"
    try:
        out = docker(
            "build", "--no-cache", "-f", str(ctx / "deploy" / "Dockerfile"), "-t", tag,
            str(ctx), timeout=300,
        )  # fmt: skip
        got = {ln[len("IN /ctx/") :] for ln in out.stdout.splitlines() if ln.startswith("IN ")}
        assert got == set(kept), sorted(got ^ set(kept))
    finally:
        docker("rmi", "-f", tag, check=False)


def test_image_runs_skyhold_version(docker: Docker, skyhold_image: str) -> None:
    out = docker("run", "--rm", "--network", "none", skyhold_image, "--version")
    assert out.stdout.strip() == f"skyhold {__version__}"
    out = docker(
        "run",
        "--rm",
        "--network",
        "none",
        "--entrypoint",
        "python",
        skyhold_image,
        "-c",
        "import zenoh, cv2, numba, mcap, skyhold.plant_emulator.plant; "
        "import os; print(os.getuid() != 0)",
    )
    assert out.stdout.strip() == "True", out.stdout + out.stderr


@pytest.fixture
def network(docker: Docker) -> Iterator[str]:
    name = f"skyhold-test-{uuid.uuid4().hex[:8]}"
    docker("network", "create", "--subnet", free_subnet(docker), name)
    containers: list[str] = []
    try:
        yield name
    finally:
        ids = docker("ps", "-aq", "--filter", f"network={name}", check=False).stdout.split()
        containers += ids
        if containers:
            docker("rm", "-f", *containers, check=False, timeout=120)
        docker("network", "rm", name, check=False)


def test_two_containers_talk_by_name_through_a_router(
    docker: Docker, skyhold_image: str, network: str
) -> None:
    tag = network.rsplit("-", 1)[1]
    mount = ["-v", f"{ZCLIENT}:/zclient.py:ro"]
    client = [
        "--cfg",
        'mode:"client"',
        "--cfg",
        'connect/endpoints:["tcp/router:7447"]',
        "--cfg",
        "connect/timeout_ms:{client: 20000}",
    ]
    docker(
        "run",
        "-d",
        "--name",
        f"router-{tag}",
        "--network",
        network,
        "--network-alias",
        "router",
        skyhold_image,
        "router",
        "--listen",
        "tcp/0.0.0.0:7447",
    )
    docker(
        "run",
        "-d",
        "--name",
        f"sub-{tag}",
        "--network",
        network,
        *mount,
        "--entrypoint",
        "python",
        skyhold_image,
        "/zclient.py",
        *client,
        "sub",
        "skyhold/test/**",
    )
    deadline = time.monotonic() + 60
    while "READY" not in (logs := docker("logs", f"sub-{tag}").stdout):
        assert time.monotonic() < deadline, f"subscriber never connected:\n{logs}"
        time.sleep(0.5)
    put = docker(
        "run",
        "--rm",
        "--name",
        f"pub-{tag}",
        "--network",
        network,
        *mount,
        "--entrypoint",
        "python",
        skyhold_image,
        "/zclient.py",
        *client,
        "--count",
        "10",
        "put",
        "skyhold/test/hello",
        "from-pub",
        timeout=120,
    )
    assert "READY" in put.stdout, put.stdout + put.stderr
    deadline = time.monotonic() + 20
    want = "SAMPLE skyhold/test/hello from-pub-"
    while want not in (logs := docker("logs", f"sub-{tag}").stdout):
        assert time.monotonic() < deadline, f"no sample crossed the router:\n{logs}"
        time.sleep(0.5)
    router_logs = docker("logs", f"router-{tag}").stdout
    assert "listening on tcp/" in router_logs
