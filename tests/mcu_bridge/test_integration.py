"""Real processes: emulator serve + bridge + a test client on real Zenoh sessions."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from skyhold.mcu_bridge.bridge import telemetry_message
from skyhold.schemas import messages as m

from .procs import Client, CorruptingProxy, Proc, bridge, emulator, free_port

pytestmark = pytest.mark.timeout(60)


@dataclass
class Stack:
    unit: str
    zport: int
    sport: int
    client: Client
    emu: Proc
    bridge: Proc


@pytest.fixture(scope="module")
def stack() -> Iterator[Stack]:
    """One emulator (1 kHz telemetry) + bridge + client shared by the read-mostly tests."""
    unit, zport, sport = "itest", free_port(), free_port()
    client = Client(zport, unit)
    emu = emulator(sport, zport, unit, "--telemetry-hz", "1000")
    br = bridge(f"socket://127.0.0.1:{sport}", zport, unit)
    try:
        client.wait_telemetry(200, 20)
        yield Stack(unit, zport, sport, client, emu, br)
    finally:
        br.stop()
        emu.stop()
        client.close()


def test_telemetry_arrives_at_the_configured_rate(stack: Stack) -> None:
    tel, status = stack.client.telemetry, stack.client.status
    n0, s0, t0 = len(tel), len(status), time.monotonic()
    time.sleep(2.0)
    rate = (len(tel) - n0) / (time.monotonic() - t0)
    status_rate = (len(status) - s0) / (time.monotonic() - t0)
    assert 8 <= status_rate <= 12, status_rate
    assert status[-1].firmware_version == "1.0" and status[-1].loop_rate_hz == 1000
    assert status[-1].rx_good > 0 and status[-1].rx_bad == 0
    assert 900 <= rate <= 1100, rate
    recent = tel[-500:]
    steps = [b.mcu_time_us - a.mcu_time_us for a, b in itertools.pairwise(recent)]
    assert all(step > 0 and step % 1000 == 0 for step in steps), steps  # 1 ms ticks, in order
    assert sum(step // 1000 - 1 for step in steps) <= 5  # bus publication may drop (DROP)
    seqs = [t.seq for t in recent]
    assert all(b > a for a, b in itertools.pairwise(seqs))
    # host stamps from the time-sync mapping: within a few ms of now, increasing
    assert abs(recent[-1].stamp_ns - time.time_ns()) < 0.2e9
    assert all(b.stamp_ns > a.stamp_ns for a, b in itertools.pairwise(recent))
    link = stack.client.links[-1]
    assert link.state == "connected" and link.frames_bad == 0 and link.frames_dropped == 0
    assert link.rtt_s is not None and link.rtt_s < 0.05
    assert 0.4 < link.utilisation < 0.6  # 1 kHz of 45-byte frames at 921600 baud: 0.49


def test_mode_command_is_acknowledged_and_visible_in_telemetry(stack: Stack) -> None:
    client = stack.client
    ack = client.command(m.SetMode(stamp_ns=time.time_ns(), mode="stabilise"))
    assert ack is not None and ack.accepted and ack.reason == "ok", ack
    client.wait(lambda: client.telemetry[-1].mode == "stabilise", 2, "stabilise in telemetry")
    client.wait(
        lambda: any(a.command == "set_mode" and a.accepted for a in client.acks),
        2,
        "the ack on bridge/acks",
    )
    ack = client.command(m.SetMode(stamp_ns=time.time_ns(), mode="idle"))
    assert ack.accepted
    client.wait(lambda: client.telemetry[-1].mode == "idle", 2, "idle in telemetry")


def test_bad_commands_are_rejected_with_their_reason(stack: Stack) -> None:
    client = stack.client
    tx_before = client.links[-1].frames_tx
    bad = client.command(m.ParamSetCommand(stamp_ns=0, name="watchdog_ms", value=1e9))
    assert bad is not None and not bad.accepted and bad.reason == "out_of_range", bad
    assert "watchdog_ms" in bad.message
    unknown = client.command(m.ParamGetCommand(stamp_ns=0, name="no_such_param"))
    assert unknown.reason == "unknown_param"
    ro = client.command(m.ParamSetCommand(stamp_ns=0, name="loop_rate_hz", value=1000))
    assert ro.reason == "read_only"
    # a malformed request (wrong type) never decodes: rejected as invalid
    raw = client.bus.session.get(
        f"skyhold/{stack.unit}/bridge/command",
        payload=b'{"command":"set_rate","stamp_ns":0,"yaw":"fast","pitch":0}',
        timeout=3.0,
    )
    replies = [r.ok.payload.to_bytes() for r in raw if r.ok is not None]
    assert replies and b'"reason":"invalid"' in replies[0], replies
    # an MCU-side reject: the MCU's own reason (BUSY/BAD_STATE...) comes back verbatim
    cal = client.command(m.SetMode(stamp_ns=0, mode="manual"))
    assert cal.accepted
    busy = client.command(m.CalibrateGyro(stamp_ns=0))
    assert not busy.accepted and busy.reason == "bad_state" and busy.reason_code == 4
    client.command(m.SetMode(stamp_ns=0, mode="idle"))
    # none of the bridge-side rejects went on the wire: only the 3 MCU commands, plus
    # heartbeats and time syncs (at most ~6/s) since tx_before
    time.sleep(0.6)
    assert client.links[-1].frames_tx - tx_before < 3 + 6 * 4
    params = client.command(m.ParamListCommand(stamp_ns=0))
    assert params.accepted and len(params.params) == 30


def test_a_second_bridge_on_the_same_unit_is_refused(stack: Stack) -> None:
    second = bridge(f"socket://127.0.0.1:{stack.sport}", stack.zport, stack.unit)
    code = second.p.wait(15)
    assert code == 3, second.output()
    assert "another bridge is already running" in second.output()
    time.sleep(0.3)
    stack.client.wait_telemetry(100, 3)  # the first one is unaffected


def test_killing_and_restarting_the_emulator_resumes_the_stream() -> None:
    unit, zport, sport = "ikill", free_port(), free_port()
    client = Client(zport, unit)
    emu = emulator(sport, zport, unit)
    br = bridge(f"socket://127.0.0.1:{sport}", zport, unit)
    try:
        client.wait_telemetry(100, 20)
        emu.kill()
        client.wait(
            lambda: bool(client.links) and client.links[-1].state != "connected", 5, "link down"
        )
        time.sleep(1.0)
        emu = emulator(sport, zport, unit)
        client.wait(
            lambda: client.telemetry[-1].mcu_time_us < 3_000_000,
            15,
            "telemetry from the new emulator",
        )
        client.wait_telemetry(200, 5)
        client.wait(lambda: client.links[-1].reconnects >= 1, 3, "a counted reconnect")
        assert br.p.poll() is None
    finally:
        br.stop()
        emu.stop()
        client.close()


def test_killing_and_restarting_the_bridge_resumes_the_stream() -> None:
    unit, zport, sport = "ibkill", free_port(), free_port()
    client = Client(zport, unit)
    emu = emulator(sport, zport, unit)
    br = bridge(f"socket://127.0.0.1:{sport}", zport, unit)
    try:
        client.wait_telemetry(100, 20)
        br.kill()
        time.sleep(0.5)
        br = bridge(f"socket://127.0.0.1:{sport}", zport, unit)
        client.wait_telemetry(300, 15)
        ack = client.command(m.SetMode(stamp_ns=0, mode="stabilise"))
        assert ack is not None and ack.accepted, ack
        assert emu.p.poll() is None
    finally:
        br.stop()
        emu.stop()
        client.close()


def test_bit_errors_and_garbage_never_reach_the_bus() -> None:
    unit, zport, sport = "inoise", free_port(), free_port()
    client = Client(zport, unit)
    emu = emulator(sport, zport, unit, "--telemetry-hz", "1000")
    proxy = CorruptingProxy(sport)
    br = bridge(f"socket://127.0.0.1:{proxy.port}", zport, unit)
    try:
        client.wait_telemetry(2000, 20)
        time.sleep(0.5)
        published = list(client.telemetry)
        assert proxy.flipped > 50 and proxy.garbage_bytes > 100
        link = client.links[-1]
        assert link.frames_bad > 20 and link.frames_dropped > 0, link
        # every published sample is exactly a frame the emulator sent
        mismatched = 0
        for sample in published:
            sent = proxy.sent.get(sample.mcu_time_us)
            assert sent is not None, f"published a frame never sent: {sample}"
            expect = telemetry_message(sent, sample.stamp_ns, sample.seq)
            mismatched += expect != sample
        assert mismatched == 0
        assert len(published) < len(proxy.sent)  # damaged frames were dropped, not repaired
    finally:
        br.stop()
        proxy.close()
        emu.stop()
        client.close()
