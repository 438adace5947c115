"""Real processes: emulator serve + bridge + a test client on real Zenoh sessions."""

from __future__ import annotations

import itertools
import math
import statistics
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest

from skyhold.mcu_bridge.bridge import telemetry_message
from skyhold.schemas import messages as m
from skyhold.schemas.params import load_params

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
    tel, status, links = stack.client.telemetry, stack.client.status, stack.client.links
    n0, s0, l0 = len(tel), len(status), len(links)
    # A window of 2 s of the frames' own MCU clock, waited for up to 10 s of wall time:
    # on a loaded host (CI builds a docker image alongside) the emulator's real-time
    # loop falls behind the wall clock (1.39 s of MCU time in 2 s of wall time once), and
    # a stream that stops still fails the span check below.
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        time.sleep(0.25)
        if len(tel) - n0 >= 2 and (tel[-1].mcu_time_us - tel[n0].mcu_time_us) * 1e-6 >= 2.0:
            break
    # Rates by the frames' own MCU clock, not by when they reached this process: on a
    # loaded host a descheduled bridge or client bunches arrivals at the window's edges.
    window, status_window = tel[n0:], status[s0:]
    span_s = (window[-1].mcu_time_us - window[0].mcu_time_us) * 1e-6
    rate = (len(window) - 1) / span_s
    status_span_s = (status_window[-1].mcu_time_us - status_window[0].mcu_time_us) * 1e-6
    status_rate = (len(status_window) - 1) / status_span_s
    assert span_s > 1.5, span_s  # the stream kept flowing through the 2 s window
    assert 8 <= status_rate <= 12, status_rate
    assert status[-1].firmware_version == "2.0" and status[-1].loop_rate_hz == 1000
    assert status[-1].protocol_version == 2
    assert status[-1].rx_good > 0 and status[-1].rx_bad == 0
    assert 900 <= rate <= 1100, rate
    recent = tel[-500:]
    steps = [b.mcu_time_us - a.mcu_time_us for a, b in itertools.pairwise(recent)]
    assert all(step > 0 and step % 1000 == 0 for step in steps), steps  # 1 ms ticks, in order
    assert sum(step // 1000 - 1 for step in steps) <= 5  # bus publication may drop (DROP)
    seqs = [t.seq for t in recent]
    assert all(b > a for a, b in itertools.pairwise(seqs))
    # host stamps from the time-sync mapping: close to now (a wrong mapping is off by
    # seconds; 0.5 s leaves room for a loaded host's delivery lag), increasing
    assert abs(recent[-1].stamp_ns - time.time_ns()) < 0.5e9
    assert all(b.stamp_ns > a.stamp_ns for a, b in itertools.pairwise(recent))
    link = links[-1]
    assert link.state == "connected" and link.frames_bad == 0 and link.frames_dropped == 0
    # RTT and utilisation: the median of the window's link reports (2 Hz), so that one
    # exchange or one 0.5 s rate window stretched by a descheduled process does not decide
    reports = links[l0:]
    assert reports, "no link status in 2 s"
    rtts = [r.rtt_s for r in reports]
    assert all(r is not None for r in rtts) and statistics.median(rtts) < 0.05, rtts
    utilisations = [r.utilisation for r in reports]
    # 1 kHz of 43-byte frames at 921600 baud: 0.467 (0.47 with STATUS)
    assert 0.4 < statistics.median(utilisations) < 0.6, utilisations


def test_mode_command_is_acknowledged_and_visible_in_telemetry(stack: Stack) -> None:
    client = stack.client
    ack = client.command(m.SetMode(stamp_ns=time.time_ns(), mode="stabilise"))
    assert ack is not None and ack.accepted and ack.reason == "ok", ack
    # 5 s: a bounded wait, generous for a loaded host (normally a few ms)
    client.wait(lambda: client.telemetry[-1].mode == "stabilise", 5, "stabilise in telemetry")
    client.wait(
        lambda: any(a.command == "set_mode" and a.accepted for a in client.acks),
        5,
        "the ack on bridge/acks",
    )
    ack = client.command(m.SetMode(stamp_ns=time.time_ns(), mode="idle"))
    assert ack is not None and ack.accepted, ack
    client.wait(lambda: client.telemetry[-1].mode == "idle", 5, "idle in telemetry")


def test_bad_commands_are_rejected_with_their_reason(stack: Stack) -> None:
    client = stack.client
    # a link report from now on: an older one may predate the connect's burst of syncs
    start_ns = time.time_ns()
    client.wait(lambda: client.links[-1].stamp_ns > start_ns, 3, "a fresh link status")
    first, a0 = client.links[-1], len(client.acks)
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
    done_ns = time.time_ns()

    def to_mcu() -> list[Any]:  # every execution publishes its ack, a retried query's too
        return [a for a in client.acks[a0:] if a.command in ("set_mode", "calibrate_gyro")]

    client.wait(lambda: len(to_mcu()) >= 3, 3, "the acks of the 3 MCU commands")
    client.wait(lambda: client.links[-1].stamp_ns > done_ns, 3, "a link status after the commands")
    last = client.links[-1]
    # none of the bridge-side rejects went on the wire: only the MCU commands (3, or more
    # if a slow reply made client.command ask again), plus heartbeats (4/s) and time
    # syncs (2/s) over the time between the two link reports, by their own stamps (a
    # loaded host may take seconds for these commands)
    elapsed_s = (last.stamp_ns - first.stamp_ns) / 1e9
    sent = last.frames_tx - first.frames_tx
    assert sent <= len(to_mcu()) + 6 * elapsed_s + 2, (sent, elapsed_s, to_mcu())
    params = client.command(m.ParamListCommand(stamp_ns=0))
    # every parameter of the table comes back (the bridge paces the 34 requests)
    assert params.accepted and len(params.params) == len(load_params())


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
        # the new emulator's clock starts again from 0: a sample earlier than the old
        # emulator's last one (stragglers from the old one are later) is from the new one
        n_old, last_old_us = len(client.telemetry), client.telemetry[-1].mcu_time_us
        time.sleep(1.0)
        emu = emulator(sport, zport, unit)
        client.wait(
            lambda: any(t.mcu_time_us < last_old_us for t in client.telemetry[n_old:]),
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
        # a new bridge that still sees the killed one's token refuses to start (exit 3)
        client.wait(
            lambda: client.bus.others_alive("bridge", timeout_s=0.3) == 0,
            10,
            "the killed bridge's liveliness token to go",
        )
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

        def damaged() -> bool:  # garbage depends on the read chunks, fewer on a loaded host
            link = client.links[-1]
            return (
                proxy.flipped > 50
                and proxy.garbage_bytes > 100
                and link.frames_bad > 20
                and link.frames_dropped > 0
            )

        client.wait(damaged, 15, "flipped bits, garbage, bad and dropped frames on the link")
        published = list(client.telemetry)
        # every published sample is exactly a frame the emulator sent
        mismatched = 0
        for sample in published:
            sent = proxy.sent.get(sample.mcu_time_us)
            assert sent is not None, f"published a frame never sent: {sample}"
            # pos_cmd is not in a v2 TELEMETRY frame (the bridge adds it from STATUS/ACKs)
            yaw, pitch = sample.pos_cmd_yaw, sample.pos_cmd_pitch
            pos_cmd = (math.nan if yaw is None else yaw, math.nan if pitch is None else pitch)
            expect = telemetry_message(sent, sample.stamp_ns, sample.seq, pos_cmd)
            mismatched += expect != sample
        assert mismatched == 0
        assert len(published) < len(proxy.sent)  # damaged frames were dropped, not repaired
    finally:
        br.stop()
        proxy.close()
        emu.stop()
        client.close()
