"""Two real Zenoh sessions over tcp/127.0.0.1 exchange every message type."""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

import msgspec
import pytest
import zenoh

from skyhold import bus as busmod
from skyhold.bus import Bus, BusOptions
from skyhold.schemas import keys, messages
from tests.conftest import connecting_options, listening_options
from tests.supervisor import factories

NOW = 1_765_000_000_000_000_000

EXAMPLES: dict[keys.Topic, Any] = {
    keys.VISION_TARGET: messages.TargetObservation(
        stamp_ns=NOW,
        seq=1,
        frame_width=640,
        frame_height=480,
        found=True,
        reason="ok",
        u=320.25,
        v=240.5,
        radius_px=20.2,
        blob_area_px=1281.0,
        latency_s=0.004,
        roi=True,
    ),
    keys.VISION_PREVIEW: messages.CompressedImage(
        timestamp=messages.Time(sec=NOW // 10**9, nsec=0),
        frame_id="camera",
        data=b"\xff\xd8\xff\x00jpeg",
        format="jpeg",
    ),
    keys.VISION_STATUS: messages.VisionStatus(
        stamp_ns=NOW,
        seq=2,
        camera="synthetic",
        state="running",
        width=640,
        height=480,
        fps=30.0,
        frames=300,
        drops=0,
        found_ratio=1.0,
        latency_s_median=0.003,
        last_error="",
    ),
    keys.BRIDGE_TELEMETRY: factories.telemetry(3, NOW),
    keys.BRIDGE_MCU_STATUS: messages.McuStatus(
        stamp_ns=NOW,
        seq=4,
        mcu_time_us=2000,
        mode="idle",
        protocol_version=1,
        firmware_version="1.0",
        faults=2,
        fault_names=["GYRO_CALIBRATING"],
        loop_rate_hz=1000,
        loop_overruns=0,
        rx_good=10,
        rx_bad=0,
        watchdog_ms=500,
        pos_cmd_yaw=0.1,
        pos_cmd_pitch=None,
        params_source="saved",
        targets_rejected=3,
    ),
    keys.BRIDGE_LINK: messages.LinkStatus(
        stamp_ns=NOW,
        seq=5,
        port="socket://127.0.0.1:5760",
        state="connected",
        baud=921600,
        frames_good=500,
        frames_bad=1,
        frames_dropped=0,
        frames_tx=40,
        bytes_rx=22500,
        bytes_tx=800,
        rx_bytes_per_s=22500.0,
        tx_bytes_per_s=800.0,
        utilisation=0.24,
        rtt_s=0.0004,
        clock_offset_s=1.7e9,
        clock_drift_ppm=12.0,
        reconnects=0,
        last_error="",
    ),
    keys.BRIDGE_ACKS: messages.CommandAck(
        stamp_ns=NOW,
        command="set_mode",
        accepted=False,
        reason="bad_state",
        reason_code=4,
        message="cannot track while calibrating",
    ),
    keys.BRIDGE_HEARTBEAT: busmod.heartbeat(keys.Role("bridge"), "test", 6, time.monotonic()),
    keys.EMULATOR_TRUTH: messages.GroundTruth(
        stamp_ns=NOW,
        seq=7,
        sim_time_s=1.0,
        psi=0.0,
        theta=0.0,
        los_i=(1.0, 0.0, 0.0),
        target_i=(1.0, 0.0, 0.0),
        target_p=(1.0, 0.0, 0.0),
        los_error_yaw=0.0,
        los_error_pitch=0.0,
        base_attitude_wxyz=(1.0, 0.0, 0.0, 0.0),
        base_rate_b=(0.0, 0.0, 0.01),
        platform_rate_p=(0.0, 0.0, 0.0),
    ),
}
PUBLISHER = keys.Role("tester", publishes=tuple(EXAMPLES))
SUBSCRIBER = keys.Role("listener", subscribes=tuple(EXAMPLES))


def wait_for(predicate: Any, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def two_buses(bus_port: int) -> Any:
    listener = Bus.open(listening_options(bus_port), SUBSCRIBER)
    talker = Bus.open(connecting_options(bus_port), PUBLISHER)
    yield talker, listener
    talker.close()
    listener.close()


def test_every_message_type_crosses_the_bus_and_a_malformed_one_is_counted(
    two_buses: tuple[Bus, Bus],
) -> None:
    talker, listener = two_buses
    got: dict[str, list[Any]] = {}
    lock = threading.Lock()
    for topic in EXAMPLES:

        def keep(msg: Any, path: str = topic.path) -> None:
            with lock:
                got.setdefault(path, []).append(msg)

        listener.subscribe(topic, keep)
    publishers = {topic: talker.publisher(topic) for topic in EXAMPLES}
    time.sleep(0.3)  # let declarations propagate

    def all_arrived() -> bool:
        for topic, pub in publishers.items():
            if topic.path not in got:
                pub.put(EXAMPLES[topic])
        return len(got) == len(EXAMPLES)

    assert wait_for(all_arrived), f"missing: {set(t.path for t in EXAMPLES) - set(got)}"
    for topic, msg in EXAMPLES.items():
        assert got[topic.path][0] == msg

    # Malformed JSON, a wrong type and a wrong schema name: counted, never delivered.
    key = listener.key(keys.BRIDGE_TELEMETRY)
    session = talker.session
    session.put(key, b"{not json", encoding=busmod.encoding_for("skyhold.McuTelemetry"))
    session.put(
        key, b'{"stamp_ns": "yesterday"}', encoding=busmod.encoding_for("skyhold.McuTelemetry")
    )
    telemetry_json = busmod.codec_for(keys.BRIDGE_TELEMETRY).encode(EXAMPLES[keys.BRIDGE_TELEMETRY])
    session.put(key, telemetry_json, encoding=busmod.encoding_for("skyhold.TargetObservation"))
    assert wait_for(lambda: listener.invalid[key] == 3), listener.invalid
    # counted here, not before the bad puts: all_arrived may have re-sent the telemetry
    # while its first put was in flight (a loaded host); those copies were put before the
    # bad ones on the same key and session, so they have been delivered by now
    before = len(got[keys.BRIDGE_TELEMETRY.path])
    publishers[keys.BRIDGE_TELEMETRY].put(EXAMPLES[keys.BRIDGE_TELEMETRY])
    assert wait_for(lambda: len(got[keys.BRIDGE_TELEMETRY.path]) == before + 1)


def test_query_and_reply_with_validation(bus_port: int) -> None:
    server = Bus.open(
        listening_options(bus_port), keys.Role("bridge", serves=(keys.BRIDGE_COMMAND,))
    )
    client = Bus.open(
        connecting_options(bus_port), keys.Role("supervisor", queries=(keys.BRIDGE_COMMAND,))
    )
    try:

        def handle(request: Any) -> messages.CommandAck:
            if isinstance(request, busmod.InvalidMessage):
                return messages.CommandAck(
                    stamp_ns=1,
                    command="?",
                    accepted=False,
                    reason="invalid",
                    reason_code=100,
                    message=str(request),
                )
            return messages.CommandAck(
                stamp_ns=1,
                command="set_mode",
                accepted=True,
                reason="ok",
                reason_code=0,
                message=request.mode,
            )

        server.serve(keys.BRIDGE_COMMAND, handle)
        # a query sent before the queryable's declaration reached the client gets no reply
        # at once: ask again until it answers (bounded), not once after a fixed pause
        replies: list[Any] = []

        def answered() -> bool:
            replies.append(
                client.query(
                    keys.BRIDGE_COMMAND, messages.SetMode(stamp_ns=1, mode="track"), timeout_s=3.0
                )
            )
            return replies[-1] is not None

        assert wait_for(answered, timeout_s=10.0)
        ack = replies[-1]
        assert ack is not None and ack.accepted and ack.message == "track"
        raw = list(
            client.session.get(
                client.key(keys.BRIDGE_COMMAND), payload=b'{"command":1}', timeout=3.0
            )
        )
        oks = [r.ok for r in raw if r.ok is not None]
        assert len(oks) == 1, [r.err.payload.to_string() for r in raw if r.err is not None]
        reply = busmod.codec_for(keys.BRIDGE_COMMAND, reply=True).decode(oks[0].payload.to_bytes())
        assert reply.reason == "invalid"
        assert server.invalid[server.key(keys.BRIDGE_COMMAND)] == 1
        nobody = client.query(
            keys.BRIDGE_COMMAND,
            messages.SetMode(stamp_ns=1, mode="idle"),
            timeout_s=0.5,
            unit="no-such-unit",
        )
        assert nobody is None
    finally:
        client.close()
        server.close()


def test_role_refuses_undeclared_topics(bus_port: int) -> None:
    with Bus.open(listening_options(bus_port), keys.Role("vision")) as b:
        with pytest.raises(ValueError, match="does not publish"):
            b.publisher(keys.BRIDGE_TELEMETRY)
        with pytest.raises(ValueError, match="does not subscribe"):
            b.subscribe(keys.VISION_TARGET, print)
        with pytest.raises(ValueError, match="wildcard"):
            b.subscribe_raw("skyhold/**", print)


def test_embedded_default_joins_peers_without_a_router(
    bus_port: int,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv("SKYHOLD_BUS_PORT", str(bus_port))
    sub_role = keys.Role("a", subscribes=(keys.VISION_TARGET,))
    pub_role = keys.Role("b", publishes=(keys.VISION_TARGET,))
    buses = [Bus.open(BusOptions(unit="test"), r) for r in (sub_role, pub_role, pub_role)]
    try:
        got: list[Any] = []
        buses[0].subscribe(keys.VISION_TARGET, got.append)
        pubs = [b.publisher(keys.VISION_TARGET) for b in buses[1:]]
        time.sleep(0.5)
        msg = EXAMPLES[keys.VISION_TARGET]

        def both() -> bool:
            for p in pubs:
                p.put(msg)
            return len(got) >= 4

        assert wait_for(both)
    finally:
        for b in buses:
            b.close()


def test_flags_and_environment_build_the_config(monkeypatch: pytest.MonkeyPatch) -> None:
    parser = argparse.ArgumentParser()
    busmod.add_bus_arguments(parser)
    monkeypatch.setenv("SKYHOLD_CONNECT", "tcp/127.0.0.1:1234, tcp/127.0.0.1:1235")
    opts = busmod.options_from_args(
        parser.parse_args(["--unit", "isp7", "--cfg", "scouting/multicast/enabled:false"])
    )
    assert opts.connect == ["tcp/127.0.0.1:1234", "tcp/127.0.0.1:1235"] and opts.unit == "isp7"
    conf = busmod.zenoh_config(opts)
    assert "1235" in conf.get_json("connect/endpoints")
    with pytest.raises(ValueError, match="KEY:VALUE"):
        busmod.zenoh_config(BusOptions(cfg=["novalue"]))
    with pytest.raises(ValueError, match="cannot read Zenoh config"):
        busmod.zenoh_config(BusOptions(config="/nonexistent/zenoh.json5"))
    with pytest.raises(ValueError, match="invalid unit"):
        busmod.options_from_args(parser.parse_args(["--unit", "a/b"]))
    assert isinstance(busmod.encoding_for("x"), zenoh.Encoding)
    assert busmod.schema_of(busmod.encoding_for("skyhold.Heartbeat")) == "skyhold.Heartbeat"


def test_a_client_waits_for_its_router_and_gives_up_after_wait_s(bus_port: int) -> None:
    endpoint = f"tcp/127.0.0.1:{bus_port}"
    client_opts = BusOptions(mode="client", connect=[endpoint], unit="test")
    started = time.monotonic()
    with pytest.raises(busmod.BusUnavailable, match="no Zenoh router answered"):
        Bus.open(client_opts, PUBLISHER, wait_s=0.6)
    assert 0.5 <= time.monotonic() - started < 5.0

    opened: list[Bus] = []
    thread = threading.Thread(target=lambda: opened.append(Bus.open(client_opts, PUBLISHER)))
    thread.start()
    time.sleep(1.0)  # the client is retrying: no router yet
    assert not opened
    router = Bus.open(BusOptions(mode="router", listen=[endpoint], unit="test"), SUBSCRIBER)
    try:
        thread.join(timeout=10.0)
        assert opened, "the client did not connect once the router came up"
        got: list[Any] = []
        router.subscribe(keys.VISION_TARGET, got.append)
        pub = opened[0].publisher(keys.VISION_TARGET)

        def put_and_look() -> bool:
            pub.put(EXAMPLES[keys.VISION_TARGET])
            return bool(got)

        assert wait_for(put_and_look)
    finally:
        for b in opened:
            b.close()
        router.close()


@pytest.mark.timeout(60)
def test_liveliness_tokens_carry_the_instance_and_are_counted_and_watched(bus_port: int) -> None:
    a = Bus.open(listening_options(bus_port), PUBLISHER)
    b: Bus | None = None
    live: list[tuple[str, bool]] = []
    try:
        a.watch_alive("tester", lambda token, alive: live.append((token.key, alive)))
        own = a.declare_alive()
        assert a.instance == f"{a.started_ns:020d}-{a.zid}"
        assert a.alive_key() == f"skyhold/test/tester/alive/run-{a.instance}"
        assert a.others_alive("tester", timeout_s=0.3) == 0  # its own token does not count
        b = Bus.open(connecting_options(bus_port), PUBLISHER)
        b_keys = {b.alive_key(starting=True), b.alive_key()}
        b.declare_alive(starting=True)
        b.declare_alive()
        # b's two tokens reach a one by one: wait for both, then check they are one instance
        assert wait_for(lambda: {t.key for t in a.alive_tokens("tester", timeout_s=0.3)} == b_keys)
        assert a.others_alive("tester", timeout_s=0.3) == 1
        assert wait_for(lambda: {k for k, alive in live if alive} == b_keys), live
        late: list[str] = []  # a watcher declared now gets the present tokens (history)
        a.watch_alive("tester", lambda token, alive: late.append(token.key))
        assert wait_for(lambda: set(late) == b_keys), late
        older = b.session.liveliness().declare_token(keys.liveliness_key("tester", "test"))
        assert wait_for(lambda: a.others_alive("tester", timeout_s=0.3) == 2)
        older.undeclare()
        assert wait_for(lambda: b is not None and b.others_alive("tester", timeout_s=0.3) == 1)
        a.undeclare(own)
        assert wait_for(lambda: b is not None and b.others_alive("tester", timeout_s=0.3) == 0)
        b.close()
        b = None
        assert wait_for(lambda: {(k, False) for k in b_keys} <= set(live)), live
        assert a.others_alive("tester", timeout_s=0.3) == 0
    finally:
        if b is not None:
            b.close()
        a.close()


def test_telemetry_batches_reach_subscribers_one_message_at_a_time(bus_port: int) -> None:
    """The bridge's McuTelemetryBatch on bridge/telemetry: typed subscribers get each
    McuTelemetry, raw subscribers one sample per message (or the batch, unbatch=False), and
    a single McuTelemetry on the same key (a replay) still arrives as before."""
    talker = Bus.open(
        listening_options(bus_port), keys.Role("bridge", publishes=(keys.BRIDGE_TELEMETRY,))
    )
    listener = Bus.open(
        connecting_options(bus_port),
        keys.Role("supervisor", subscribes=(keys.BRIDGE_TELEMETRY,), wildcards=("x",)),
    )
    try:
        typed: list[Any] = []
        raw: list[busmod.RawSample] = []
        whole: list[busmod.RawSample] = []
        listener.subscribe(keys.BRIDGE_TELEMETRY, typed.append)
        listener.subscribe_raw(keys.unit_wildcard("test"), raw.append)
        listener.subscribe_raw(keys.unit_wildcard("test"), whole.append, unbatch=False)
        batch_pub = talker.batch_publisher(keys.BRIDGE_TELEMETRY)
        single_pub = talker.publisher(keys.BRIDGE_TELEMETRY)
        samples = [factories.telemetry(k, NOW + k * 1_000_000) for k in range(10)]

        warm = factories.telemetry(10**6, NOW)  # until the routes are up

        def arrived() -> bool:
            if not typed:
                batch_pub.put([warm])
            return bool(typed) and bool(raw) and bool(whole)

        assert wait_for(arrived)
        time.sleep(0.3)  # warm-up batches still in flight
        for got in (typed, raw, whole):
            got.clear()
        batch_pub.put(samples[:7])
        single_pub.put(samples[7])
        batch_pub.put(samples[8:])
        assert wait_for(lambda: len(typed) == 10 and len(raw) == 10 and len(whole) == 3), (
            len(typed), len(raw), len(whole)
        )  # fmt: skip
        assert typed == samples
        decode = msgspec.json.Decoder(messages.McuTelemetry).decode
        assert [decode(r.payload) for r in raw] == samples
        assert {r.schema for r in raw} == {"skyhold.McuTelemetry"}
        assert [r.schema for r in whole] == [
            "skyhold.McuTelemetryBatch",
            "skyhold.McuTelemetry",
            "skyhold.McuTelemetryBatch",
        ]
        # a batch with one bad sample is refused whole and counted, like a bad message
        key = listener.key(keys.BRIDGE_TELEMETRY)
        bad = b'{"stamp_ns":1,"seq":0,"samples":[{"seq":"x"}]}'
        talker.session.put(key, bad, encoding=busmod.encoding_for("skyhold.McuTelemetryBatch"))
        assert wait_for(lambda: listener.invalid[key] == 1)
        assert len(typed) == 10
    finally:
        talker.close()
        listener.close()
