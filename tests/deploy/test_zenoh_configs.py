"""The shipped Zenoh configs: they load, use explicit endpoints with multicast scouting
off, and the secured router's access control matches schemas/topology.toml."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import zenoh

from skyhold.schemas import keys

from .helpers import DEPLOY

ZDIR = DEPLOY / "zenoh"
PLAIN = sorted(ZDIR.glob("*.json5"))
SECURE = sorted((ZDIR / "secure").glob("*.json5"))
IDENTITIES = ("bridge", "vision", "emulator", "supervisor", "viewer")


def _get(path: Path, key: str) -> Any:
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


def test_the_three_roles_and_the_secured_files_exist() -> None:
    assert {p.stem for p in PLAIN} == {"router", "pi", "laptop"}
    assert {p.stem for p in SECURE} == {"router", *IDENTITIES}


@pytest.mark.parametrize("path", PLAIN + SECURE, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_explicit_endpoints_and_no_multicast(path: Path) -> None:
    assert _get(path, "scouting/multicast/enabled") is False
    mode = _get(path, "mode")
    endpoints = _get(path, "listen/endpoints" if mode == "router" else "connect/endpoints")
    assert endpoints and all(e.endswith(":7447") for e in endpoints), endpoints
    if path.parent.name == "secure":
        assert all(e.startswith("tls/") for e in endpoints)
        assert _get(path, "transport/link/protocols") == ["tls"]
        assert _get(path, "transport/link/tls/enable_mtls") is True
        if mode != "router":
            assert mode == "client", "only a client's traffic is checked by the router"
            tls = _get(path, "transport/link/tls")
            assert tls["connect_certificate"] == f"/etc/skyhold/certs/{path.stem}.pem"
            assert tls["connect_private_key"] == f"/etc/skyhold/certs/{path.stem}.key"


def _rules_of(acl: dict[str, Any], subject: str) -> list[dict[str, Any]]:
    ids = {r for p in acl["policies"] if subject in p["subjects"] for r in p["rules"]}
    return [r for r in acl["rules"] if r["id"] in ids]


def _ingress_keys(acl: dict[str, Any], subject: str, message: str) -> set[str]:
    return {
        k
        for r in _rules_of(acl, subject)
        if r["permission"] == "allow" and "ingress" in r["flows"] and message in r["messages"]
        for k in r["key_exprs"]
    }


def test_access_control_follows_the_topology() -> None:
    acl = _get(ZDIR / "secure" / "router.json5", "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {
        i: [i] for i in IDENTITIES
    }
    topology = keys.load_topology()["services"]
    command = f"{keys.PREFIX}/*/{keys.BRIDGE_COMMAND.path}"
    for who in IDENTITIES:
        assert (command in _ingress_keys(acl, who, "query")) == (who == "supervisor"), who
        assert (command in _ingress_keys(acl, who, "declare_queryable")) == (who == "bridge")
    bridge_put = _ingress_keys(acl, "bridge", "put")
    wanted = {f"skyhold/*/{p}" for p in topology["bridge"]["publishes"]}
    assert wanted | {"skyhold/*/bridge/alive"} == bridge_put
    for who in ("vision", "emulator", "supervisor", "viewer"):
        assert not any(
            k.startswith("skyhold/*/bridge/") and k != command
            for k in _ingress_keys(acl, who, "put")
        ), who
    for who in ("vision", "emulator"):
        for topic in topology[who]["publishes"]:
            key = f"skyhold/*/{topic}"
            assert any(
                k == key or (k.endswith("/**") and key.startswith(k[:-2]))
                for k in _ingress_keys(acl, who, "put")
            ), key
    assert not _ingress_keys(acl, "viewer", "put")
