"""The bridge engine in-process against real sockets: an MCU peer built from the firmware
core (FirmwareCore, the C build), an absent port that appears later, a silent MCU, loop://."""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from skyhold.mcu_bridge.bridge import Bridge, BridgeConfig, Sinks
from skyhold.mcu_bridge.port import PortError, SerialPort, open_port
from skyhold.plant_emulator.fwcore import FirmwareCore
from skyhold.plant_emulator.io_types import SensorFrame
from skyhold.schemas import messages as m
from skyhold.schemas.serial_protocol import (
    FrameDecoder,
    FrameEncoder,
    Heartbeat,
    Message,
    Side,
    Target,
    Telemetry,
)
from skyhold.supervisor import loadgen

from .procs import free_port

pytestmark = pytest.mark.timeout(30)
STILL = SensorFrame((0, 0, 0), (0, 0, 0), 2048, 2048)


class McuPeer:
    """A TCP 'MCU': the firmware core stepped at 1 kHz, telemetry every tick, or silent."""

    def __init__(self, port: int, answer: bool = True) -> None:
        self.listener = socket.create_server(("127.0.0.1", port))
        self.answer = answer
        self.received: list[tuple[float, Message]] = []
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        self.listener.settimeout(0.1)
        while not self._stop:
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                continue
            fw = FirmwareCore(
                {
                    "pot_yaw_zero_counts": 2048,
                    "pot_pitch_zero_counts": 2048,
                    "gyro_cal_ms": 100,
                    "telemetry_divider": 1,
                },
                1000.0,
            )
            dec = FrameDecoder(Side.MCU)
            next_t = time.monotonic()
            with conn:
                while not self._stop:
                    ready, _, _ = select.select([conn], [], [], max(0.0, next_t - time.monotonic()))
                    if ready:
                        data = conn.recv(65536)
                        if not data:
                            break
                        for frame in dec.feed(data):
                            self.received.append((time.monotonic(), frame.message))
                        fw.feed(data)  # the core parses the same bytes and replies
                    if time.monotonic() >= next_t:
                        next_t += 0.001
                        fw.step(STILL)
                    out = fw.drain()  # replies, telemetry every tick, status at 10 Hz
                    if self.answer and out:
                        try:
                            conn.sendall(out)
                        except OSError:
                            break

    def close(self) -> None:
        self._stop = True
        self._t.join(2)
        self.listener.close()


class Collect:
    def __init__(self) -> None:
        self.telemetry: list[m.McuTelemetry] = []
        self.status: list[m.McuStatus] = []
        self.acks: list[m.CommandAck] = []

    def sinks(self) -> Sinks:
        return Sinks(self.telemetry.append, self.status.append, self.acks.append)


def wait(cond: Callable[[], Any], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def engine(port: int) -> Iterator[tuple[Bridge, Collect]]:
    out = Collect()
    config = BridgeConfig(
        port=f"socket://127.0.0.1:{port}", retry_min_s=0.05, retry_max_s=0.2, ack_timeout_s=0.3
    )
    bridge = Bridge(config, out.sinks())
    bridge.start()
    try:
        yield bridge, out
    finally:
        bridge.stop()


def test_absent_port_is_retried_and_the_link_resumes_on_its_own(
    engine: tuple[Bridge, Collect], port: int
) -> None:
    bridge, out = engine
    wait(lambda: "cannot connect" in bridge.link_status().last_error, 5, "a failed connect")
    status = bridge.link_status()
    assert status.state == "connecting" and "cannot connect" in status.last_error
    ack = bridge.execute(m.SetMode(stamp_ns=0, mode="stabilise"))
    assert ack.reason == "link_down" and ack.reason_code == 102 and out.acks[-1] == ack
    peer = McuPeer(port)
    try:
        wait(lambda: len(out.telemetry) > 200, 5, "telemetry after the port appeared")
        assert bridge.connected
        ack = bridge.execute(m.SetMode(stamp_ns=0, mode="stabilise"))
        assert ack.accepted, ack
        wait(lambda: out.telemetry[-1].mode == "stabilise", 3, "mode in telemetry")
        # the MCU vanishes: state goes down, then comes back when it returns
        peer.close()
        wait(lambda: bridge.state == "disconnected", 3, "link down")
        peer = McuPeer(port)
        n = len(out.telemetry)
        wait(lambda: len(out.telemetry) > n + 200, 5, "telemetry after the restart")
        assert bridge.stats.reconnects >= 1
    finally:
        peer.close()


def test_heartbeats_timesync_and_newest_targets_reach_the_wire(
    engine: tuple[Bridge, Collect], port: int
) -> None:
    bridge, out = engine
    peer = McuPeer(port)
    try:
        wait(lambda: bridge.connected and bridge.timesync.synced, 3, "link and time sync")
        t0 = time.monotonic()
        for k in range(30):  # a 30 Hz camera
            stamp = time.time_ns() - 5_000_000  # captured 5 ms ago
            bridge.offer_target(
                loadgen.target(
                    k, stamp, u=300.0 + k, v=200.0, radius_px=10.0, latency_s=0.005, roi=False
                )
            )
            time.sleep(1 / 30)

        def sent() -> list[tuple[float, Target]]:
            return [(t, msg) for t, msg in list(peer.received) if isinstance(msg, Target)]

        # the last one reaches the peer's thread (bounded), not within a fixed 0.2 s
        wait(lambda: any(msg.seq == 29 for _, msg in sent()), 3, "the last target")
        targets = sent()
        beats = [t for t, msg in peer.received if isinstance(msg, Heartbeat) and t >= t0]
        assert [msg.seq for _, msg in targets] == list(range(30))
        # age = capture (5 ms ago) to send: its tx thread may wait for the CPU on a loaded
        # host, so 0.2 s, not 50 ms (a unit error would be off by 1000x)
        assert all(5_000 <= msg.age_us < 200_000 for _, msg in targets)
        assert len(beats) >= 2 * (time.monotonic() - t0) - 1  # >= 2 Hz
        # an old observation (captured 1 s ago, older than the last) is never sent
        n = len(targets)
        old = time.time_ns() - 10**9
        bridge.offer_target(
            loadgen.target(
                99, old, u=1.0, v=1.0, radius_px=1.0, blob_area_px=1.0, latency_s=0.0, roi=False
            )
        )
        time.sleep(0.1)
        assert len([1 for _, x in peer.received if isinstance(x, Target)]) == n
        assert bridge.targets.out_of_order == 1
        # telemetry stamps come from the time-sync mapping, close to the receive time (the
        # peer's 1 kHz Python thread lags and catches up on a loaded host: 0.25 s)
        assert abs(out.telemetry[-1].stamp_ns - time.time_ns()) < 250_000_000
    finally:
        peer.close()


def test_a_target_flood_is_capped_and_the_newest_target_still_goes_out(
    engine: tuple[Bridge, Collect], port: int
) -> None:
    """Targets go out from the offering thread at once, but at most one per 4 ms: 200
    offered within ~20 ms reach the MCU as a handful of frames, the newest among them."""
    bridge, _out = engine
    peer = McuPeer(port)
    try:
        wait(lambda: bridge.connected, 3, "link")
        t0 = time.monotonic()
        base = time.time_ns()
        for k in range(200):
            bridge.offer_target(loadgen.target(k, base + k * 1000, u=100.0 + k % 300))
        spent = time.monotonic() - t0

        def sent() -> list[Target]:
            return [msg for _, msg in list(peer.received) if isinstance(msg, Target)]

        wait(lambda: any(msg.seq == 199 for msg in sent()), 3, "the newest target")
        seqs = [msg.seq for msg in sent()]
        assert seqs[0] == 0 and seqs[-1] == 199 and seqs == sorted(seqs)
        # one now, then one per 4 ms (+1: the writer's last one after the loop)
        assert len(seqs) <= spent / 0.004 + 2, (len(seqs), spent)
    finally:
        peer.close()


def test_a_silent_mcu_gives_a_timeout_not_an_accept(
    engine: tuple[Bridge, Collect], port: int
) -> None:
    bridge, _out = engine
    peer = McuPeer(port, answer=False)
    try:
        wait(lambda: bridge.connected, 3, "link")
        t = time.monotonic()
        ack = bridge.execute(m.SetMode(stamp_ns=0, mode="manual"))
        assert ack.reason == "timeout" and not ack.accepted
        assert 0.25 < time.monotonic() - t < 1.0
        assert any(
            isinstance(msg, m.SetMode) or getattr(msg, "code", None) == 1
            for _, msg in peer.received
        )
    finally:
        peer.close()


def test_open_port_errors_are_clear() -> None:
    with pytest.raises(PortError, match="cannot open /dev/does-not-exist"):
        open_port("/dev/does-not-exist", 921600)
    with pytest.raises(PortError, match="bad socket URL"):
        open_port("socket://nohost", 921600)


def test_loop_url_round_trips_frames() -> None:
    port = SerialPort("loop://", 921600)
    frame = FrameEncoder().encode(Telemetry(7, 0, 0, *([0.0] * 14)))
    port.write(frame * 3)
    data = port.read_some(0.2)
    frames = FrameDecoder().feed(data)
    assert len(frames) == 3 and frames[0].message.mcu_time_us == 7  # type: ignore[union-attr]
    assert port.read_some(0.05) == b""
    port.close()


def test_link_status_publishes_the_rejected_frames_by_cause() -> None:
    # On loop:// the bridge reads its own frames back: its connect-time PARAM_GETs are a
    # host->MCU id arriving at the host, so each is an unknown_id reject. LinkStatus must
    # say so by cause (docs/serial-protocol.md, Counting), not only in the frames_bad total.
    out = Collect()
    bridge = Bridge(BridgeConfig(port="loop://", retry_min_s=0.05), out.sinks())
    bridge.start()
    try:
        wait(lambda: bridge.link_status().frames_bad >= 3, 5, "the 3 limit reads looped back")
        status = bridge.link_status()
        by_cause = {k: n for k, n in status.rejected.items() if k.startswith("frame.")}
        assert by_cause.get("frame.unknown_id", 0) >= 3, status.rejected
        assert sum(by_cause.values()) == status.frames_bad
    finally:
        bridge.stop()
