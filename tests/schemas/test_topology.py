"""The topology file against the key expressions and the Role each service declares."""

from __future__ import annotations

import importlib

import pytest

from skyhold.schemas import keys, messages

TOPOLOGY = keys.load_topology()


def test_topics_in_file_match_keys_module() -> None:
    in_file = {path: value.split(" -> ") for path, value in TOPOLOGY["topics"].items()}
    in_code = {
        t.path: [t.schema] + ([t.reply_schema] if t.reply_schema else []) for t in keys.TOPICS
    }
    assert in_file == in_code


def test_every_topic_schema_is_a_bus_message() -> None:
    for topic in keys.TOPICS:
        assert topic.schema in messages.MESSAGE_TYPES
        assert topic.key("isp1") == f"skyhold/isp1/{topic.service}/{topic.name}"


@pytest.mark.parametrize("service", sorted(TOPOLOGY["services"]))
def test_service_role_in_code_matches_the_file(service: str) -> None:
    entry = TOPOLOGY["services"][service]
    role: keys.Role = importlib.import_module(entry["module"]).ROLE
    assert role.service == service
    for kind in ("publishes", "subscribes", "serves", "queries"):
        assert sorted(t.path for t in getattr(role, kind)) == sorted(entry[kind]), kind
    assert list(role.wildcards) == entry.get("wildcards", [])
    assert role.replays == entry.get("replays", False)


def test_units_are_validated() -> None:
    assert keys.check_unit("isp-2_b") == "isp-2_b"
    for bad in ("", "a/b", "*", "x" * 33, "isp 1"):
        with pytest.raises(ValueError):
            keys.check_unit(bad)
    assert keys.parse_key("skyhold/isp1/bridge/telemetry") == ("isp1", "bridge", "telemetry")
    assert keys.parse_key("other/isp1/x") is None
