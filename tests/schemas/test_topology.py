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


def test_batched_topics_in_file_match_keys_module() -> None:
    in_code = {t.path: t.batch_schema for t in keys.TOPICS if t.batch_schema}
    assert TOPOLOGY["batches"] == in_code
    for topic in keys.TOPICS:
        if topic.batch_schema:
            assert messages.BATCH_OF[topic.batch_schema] == topic.schema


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


def test_liveliness_keys_rank_instances() -> None:
    zid = "2f7b8b93ce6dc13b9798921e2e06eff9"
    inst = keys.instance_id(1_765_000_000_123_456_789, zid)
    assert inst == f"01765000000123456789-{zid}"
    run = keys.liveliness_key("bridge", "isp1", inst)
    assert run == f"skyhold/isp1/bridge/alive/run-{inst}"
    start = keys.liveliness_key("bridge", "isp1", inst, starting=True)
    assert start == f"skyhold/isp1/bridge/alive/start-{inst}"
    assert keys.liveliness_key("bridge", "isp1") == "skyhold/isp1/bridge/alive"
    assert keys.liveliness_wildcard("bridge", "isp1") == "skyhold/isp1/bridge/alive/**"
    token = keys.AliveToken.parse(run)
    assert (token.running, token.start_ns, token.zid) == (True, 1_765_000_000_123_456_789, zid)
    assert token.instance == inst and token.key == run
    assert not keys.AliveToken.parse(start).running

    def parse(start_ns: int, zid: str, starting: bool = False) -> keys.AliveToken:
        key = keys.liveliness_key("bridge", "u", keys.instance_id(start_ns, zid), starting=starting)
        return keys.AliveToken.parse(key)

    # running ranks before starting whatever the clocks say
    assert parse(9 * 10**18, "ff").rank < parse(1, "00", starting=True).rank
    # within a phase: earlier start first, then the lower zid; the keys sort the same way
    tokens = [parse(5, "b"), parse(10**18, "a"), parse(5, "a"), parse(42, "0"), parse(5, "ab")]
    by_rank = sorted(tokens, key=lambda t: t.rank)
    assert [(t.start_ns, t.zid) for t in by_rank] == [
        (5, "a"),
        (5, "ab"),
        (5, "b"),
        (42, "0"),
        (10**18, "a"),
    ]
    assert by_rank == sorted(tokens, key=lambda t: t.key)
    # a bare (older) or unreadable token counts as running since the epoch: it ranks first
    for odd in ("skyhold/isp1/bridge/alive", "skyhold/isp1/bridge/alive/whatever"):
        bare = keys.AliveToken.parse(odd)
        assert bare.running and bare.start_ns == 0 and not bare.zid and bare.instance == odd
        assert bare.rank < token.rank
    for bad_start, bad_zid in ((-1, zid), (10**20, zid), (1, "XYZ"), (1, ""), (1, "a/b")):
        with pytest.raises(ValueError):
            keys.instance_id(bad_start, bad_zid)
