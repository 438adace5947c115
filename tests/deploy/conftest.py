"""Fixtures for the deploy tests: processes that are always stopped, made certificates."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from .dockerenv import Docker, built_image, docker_session, pi_base_image
from .helpers import DEPLOY, Procs, run
from .netns import Hosts, hosts


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "compose: the docker-compose integration test (slow)")
    config.addinivalue_line("markers", "docker: needs a Docker engine started by the test")
    config.addinivalue_line("markers", "netns: needs root and `ip netns`")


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
    yield from docker_session()


@pytest.fixture(scope="session")
def skyhold_image(docker: Docker, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The skyhold image built from deploy/Dockerfile on skyhold-base:bookworm-cc."""
    yield from built_image(docker, tmp_path_factory.mktemp("image"))


@pytest.fixture(scope="session")
def pi_image(docker: Docker) -> str:
    """skyhold-base:bookworm-pi: Debian Bookworm with apt's python3-numpy and python3-opencv."""
    return pi_base_image(docker)


@pytest.fixture
def netns_hosts() -> Iterator[Hosts]:
    """Pi, bridge host and laptop namespaces joined through a router namespace."""
    with hosts() as h:
        yield h
