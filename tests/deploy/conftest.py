"""Fixtures for the deploy tests: processes that are always stopped, made certificates,
the Docker engine and images (set up in the background while the other tests run)."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from . import docker_warmup
from .dockerenv import (
    DOCKER_HOST,
    Docker,
    built_image,
    docker_binary,
    docker_session,
    pi_base_image,
)
from .helpers import DEPLOY, Procs, run
from .netns import Hosts, hosts

#: this session's background Docker set-up, if one was started
_warmup: list[docker_warmup.WarmUp] = []


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "compose: the docker-compose integration test (slow)")
    config.addinivalue_line("markers", "docker: needs a Docker engine started by the test")
    config.addinivalue_line("markers", "netns: needs root and `ip netns`")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The tests that need Docker go last (in their order), so that the engine and images,
    made in the background from the start, are ready when they come."""
    docker_warmup.docker_last(items)


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the background Docker set-up if a selected test will need it."""
    docker_items = [i for i in session.items if i.get_closest_marker("docker") is not None]
    if session.config.option.collectonly or not docker_items or not docker_warmup.enabled():
        return
    uses = {name for item in docker_items for name in getattr(item, "fixturenames", ())}
    warmup = docker_warmup.WarmUp(pi="pi_image" in uses, image="skyhold_image" in uses)
    warmup.start()
    _warmup.append(warmup)


def pytest_sessionfinish() -> None:
    """Close a warm-up whose engine no fixture took over (an early stop, a deselection)."""
    for warmup in _warmup:
        warmup.close(Docker({"DOCKER_HOST": DOCKER_HOST}, docker_binary()))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    """What the background set-up did, step by step (rc and time)."""
    for warmup in _warmup:
        for line in warmup.log:
            terminalreporter.write_line(f"docker warm-up: {line}")


@pytest.fixture
def procs() -> Iterator[Procs]:
    """Start processes with ``procs.start(argv)``; all stopped at teardown, pass or fail."""
    p = Procs()
    try:
        yield p
    finally:
        p.stop_all()


@pytest.fixture(scope="session")
def certs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A CA + identities made by deploy/certs/make-certs.sh, and a rogue CA's supervisor."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl is not installed (apt-get install openssl)")
    good = tmp_path_factory.mktemp("certs")
    rogue = tmp_path_factory.mktemp("rogue-certs")
    script = str(DEPLOY / "certs" / "make-certs.sh")
    run(
        [
            script,
            str(good),
            "router=localhost,127.0.0.1",
            "supervisor",
            "bridge",
            "vision",
            "viewer",
            "emulator",
        ],
        timeout=60,
    )
    run([script, str(rogue), "supervisor"], timeout=60, env={"CA_CN": "rogue CA"})
    return {"good": good, "rogue": rogue}


@pytest.fixture(scope="session")
def docker() -> Iterator[Docker]:
    """The private Docker engine (started by deploy/ci/docker-up.sh, stopped if we did)."""
    yield from docker_session(_warmup[0] if _warmup else None)


@pytest.fixture(scope="session")
def skyhold_image(docker: Docker, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The skyhold image built from deploy/Dockerfile on skyhold-base:bookworm-cc."""
    yield from built_image(
        docker, tmp_path_factory.mktemp("image"), _warmup[0] if _warmup else None
    )


@pytest.fixture(scope="session")
def pi_image(docker: Docker) -> str:
    """skyhold-base:bookworm-pi: Debian Bookworm with apt's python3-numpy and python3-opencv."""
    return pi_base_image(docker)


@pytest.fixture
def netns_hosts() -> Iterator[Hosts]:
    """Pi, bridge host and laptop namespaces joined through a router namespace."""
    with hosts() as h:
        yield h
