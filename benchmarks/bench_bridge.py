"""Benchmark of the bridge process at 1 kHz telemetry, against raw zenoh-python in the same run.

Two processes run side by side over the same window, so machine noise hits both:

* ``skyhold bridge`` against an in-process TCP 'MCU' that sends a TELEMETRY frame every
  1 ms (``mcu_time_us`` = frame number) and records the arrival of every TARGET frame;
* a *raw* zenoh-python peer (this script with ``--raw-peer``): it puts a telemetry-sized
  JSON payload every 1 ms with a plain ``Publisher.put`` (no decoding, no batching), and
  relays every sample of a raw target key to a TCP socket from its subscriber callback
  (a raw Zenoh hop followed by a socket write: the floor for the bridge's target path).

Prints, for each: frames/s and loss, CPU share (utime + stime over wall time, of one core),
telemetry latency from the write on the MCU's socket (the raw peer: from its ``put``) to a
bus subscriber here, and target latency from the publication here to the bytes at the
MCU's socket (the raw peer: at the relay's socket). The ratios and differences printed at
the end are the figures of issue #15: bridge CPU against the raw publisher's, and the
target latency the bridge adds (p99) over the raw hop.

Usage: ``.venv/bin/python benchmarks/bench_bridge.py [--seconds 20] [--rate 1000]
[--target-hz 50] [--bridge-arg=--telemetry-batch=0 ...]``
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import zenoh

from skyhold import bus
from skyhold.ports import free_port
from skyhold.schemas import keys
from skyhold.schemas.serial_protocol import (
    Fault,
    FrameDecoder,
    FrameEncoder,
    Mode,
    Side,
    Target,
    Telemetry,
)
from skyhold.supervisor import loadgen

ROOT = Path(__file__).resolve().parents[1]
ROLE = keys.Role(
    service="vision", publishes=(keys.VISION_TARGET,), subscribes=(keys.BRIDGE_TELEMETRY,)
)
UNIT = "bench"
RAW_TELEMETRY = f"skyhold/{UNIT}/raw/telemetry"
RAW_TARGET = f"skyhold/{UNIT}/raw/target"


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class FakeMcu:
    """Sends telemetry at ``rate`` Hz to whoever connects; records Target arrivals (ns)."""

    def __init__(self, port: int, rate: float) -> None:
        self.ls = socket.create_server(("127.0.0.1", port))
        self.rate = rate
        self.sent_ns: dict[int, int] = {}
        self.targets: dict[int, int] = {}
        self.run = True
        self.t = threading.Thread(target=self._serve, daemon=True)
        self.t.start()

    def _serve(self) -> None:
        conn, _ = self.ls.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        enc, dec = FrameEncoder(), FrameDecoder(Side.MCU)
        period = 1.0 / self.rate
        k, t0 = 1, time.perf_counter()
        zeros = [0.0] * 14
        while self.run:
            due = t0 + k * period
            wait = due - time.perf_counter()
            ready, _, _ = select.select([conn], [], [], max(0.0, wait))
            if ready:
                now = time.time_ns()
                data = conn.recv(65536)
                if not data:
                    return
                for f in dec.feed(data):
                    if isinstance(f.message, Target):
                        self.targets.setdefault(f.message.seq, now)
                continue
            frame = enc.encode(Telemetry(k, Mode.IDLE, Fault.NONE, *zeros))
            self.sent_ns[k] = time.time_ns()
            conn.sendall(frame)
            k += 1


class RelaySink:
    """Accepts the raw peer's relay connection; records each relayed target's arrival (ns)."""

    def __init__(self, port: int) -> None:
        self.ls = socket.create_server(("127.0.0.1", port))
        self.targets: dict[int, int] = {}
        self.t = threading.Thread(target=self._serve, daemon=True)
        self.t.start()

    def _serve(self) -> None:
        conn, _ = self.ls.accept()
        buf = b""
        while True:
            data = conn.recv(65536)
            now = time.time_ns()
            if not data:
                return
            buf += data
            *lines, buf = buf.split(b"\n")
            for line in lines:
                self.targets.setdefault(json.loads(line)["seq"], now)


def raw_peer(args: argparse.Namespace) -> int:
    """The raw zenoh-python peer: 1 kHz puts, and a target relay from the callback."""
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([args.raw_peer]))
    conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    sink = socket.create_connection(("127.0.0.1", args.sink_port))
    sink.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    lock = threading.Lock()

    def relay(sample: zenoh.Sample) -> None:
        with lock:
            sink.sendall(sample.payload.to_bytes() + b"\n")

    # a payload the size of one McuTelemetry in JSON (~480 bytes)
    body = json.dumps({"seq": 0, "sent_ns": 0, "pad": "x" * 420})
    with zenoh.open(conf) as session:
        session.declare_subscriber(RAW_TARGET, relay)
        pub = session.declare_publisher(RAW_TELEMETRY, encoding=zenoh.Encoding.APPLICATION_JSON)
        period = 1.0 / args.rate
        t0 = time.perf_counter()
        k = 0
        end = t0 + args.seconds
        while True:
            due = t0 + k * period
            now = time.perf_counter()
            if now >= end:
                break
            if due > now:
                time.sleep(due - now)
            payload = body.replace('"sent_ns": 0', f'"sent_ns": {time.time_ns()}', 1)
            pub.put(payload.replace('"seq": 0', f'"seq": {k}', 1).encode())
            k += 1
    return 0


def summary(xs: list[float]) -> str:
    if not xs:
        return "no samples"
    med, p99 = statistics.median(xs), pct(xs, 0.99)
    return f"median {med:7.0f} us, p99 {p99:7.0f} us, max {max(xs):7.0f} us"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="telemetry rate (Hz)")
    ap.add_argument("--target-hz", type=float, default=50.0, help="target rate (Hz)")
    ap.add_argument(
        "--bridge-arg", action="append", default=[], help="extra argument for skyhold bridge"
    )
    ap.add_argument("--raw-peer", metavar="ENDPOINT", help=argparse.SUPPRESS)
    ap.add_argument("--sink-port", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.raw_peer:
        return raw_peer(args)
    sport, zport, rport = free_port(), free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    mcu = FakeMcu(sport, args.rate)
    relay = RelaySink(rport)
    session = bus.Bus.open(bus.BusOptions(listen=[endpoint], unit=UNIT), ROLE)
    got: list[tuple[int, int]] = []  # (frame k, receive ns)
    raw_got: list[tuple[int, int, int]] = []  # (k, sent ns, receive ns)
    session.subscribe(keys.BRIDGE_TELEMETRY, lambda t: got.append((t.mcu_time_us, time.time_ns())))

    def on_raw(sample: zenoh.Sample) -> None:
        now = time.time_ns()
        d = json.loads(sample.payload.to_bytes())
        raw_got.append((d["seq"], d["sent_ns"], now))

    session.session.declare_subscriber(RAW_TELEMETRY, on_raw)
    pub = session.publisher(keys.VISION_TARGET)
    raw_pub = session.session.declare_publisher(
        RAW_TARGET, encoding=zenoh.Encoding.APPLICATION_JSON
    )
    bridge = subprocess.Popen(
        [sys.executable, "-m", "skyhold", "bridge", "--port", f"socket://127.0.0.1:{sport}",
         "--connect", endpoint, "--unit", UNIT, "--alive-check", "0.3", *args.bridge_arg],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    raw = subprocess.Popen(
        [sys.executable, __file__, "--raw-peer", endpoint, "--sink-port", str(rport),
         "--seconds", str(args.seconds + 25.0), "--rate", str(args.rate)],
        cwd=ROOT, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 25
        while (len(got) < 500 or len(raw_got) < 500) and time.monotonic() < deadline:
            time.sleep(0.05)
        if len(got) < 500 or len(raw_got) < 500:
            print(f"did not start: bridge {len(got)}, raw {len(raw_got)} samples", file=sys.stderr)
            return 1
        time.sleep(1.0)  # settle
        n0, r0 = len(got), len(raw_got)
        c0, rc0, w0 = cpu_s(bridge.pid), cpu_s(raw.pid), time.monotonic()
        k_first = got[n0 - 1][0]  # the last one before the window (more may arrive now)
        published: dict[int, int] = {}
        raw_published: dict[int, int] = {}
        seq = 0
        end = w0 + args.seconds
        period = 1.0 / args.target_hz
        while time.monotonic() < end:
            stamp = time.time_ns()
            msg = loadgen.target(seq, stamp, u=320.0, v=240.0, radius_px=20.0,
                                 blob_area_px=1200.0, latency_s=0.0, roi=False)  # fmt: skip
            data = bus.codec_for(keys.VISION_TARGET).encode(msg)
            for which in (0, 1) if seq % 2 else (1, 0):  # alternate who goes first
                if which == 0:
                    published[seq] = time.time_ns()
                    pub.put(msg)
                else:
                    raw_published[seq] = time.time_ns()
                    raw_pub.put(data)
            seq += 1
            time.sleep(period)
        n1, r1 = len(got), len(raw_got)
        c1, rc1, w1 = cpu_s(bridge.pid), cpu_s(raw.pid), time.monotonic()
        time.sleep(0.3)  # the last targets
        wall = w1 - w0
        window = got[n0:n1]
        k_last = window[-1][0]
        frames_sent = k_last - k_first
        wire_to_bus = [(r - mcu.sent_ns[k]) / 1e3 for k, r in window if k in mcu.sent_ns]
        raw_window = raw_got[r0:r1]
        raw_lat = [(r - s) / 1e3 for _, s, r in raw_window]
        raw_sent = raw_window[-1][0] - raw_window[0][0] + 1
        t_lat = [(mcu.targets[q] - published[q]) / 1e3 for q in published if q in mcu.targets]
        rt_lat = [
            (relay.targets[q] - raw_published[q]) / 1e3 for q in raw_published if q in relay.targets
        ]
        cpu_bridge = 100 * (c1 - c0) / wall
        cpu_raw = 100 * (rc1 - rc0) / wall
        print(f"bridge benchmark: {args.rate:g} Hz telemetry, {args.target_hz:g} Hz targets, "
              f"{wall:.1f} s; bridge args {args.bridge_arg or 'default'}")  # fmt: skip
        print("  bridge (skyhold bridge)")
        lost = frames_sent - len(window)
        print(f"    telemetry on the bus   {len(window) / wall:8.1f} /s "
              f"(sent {frames_sent}, received {len(window)}, lost {lost})")  # fmt: skip
        print(f"    CPU share              {cpu_bridge:8.1f} % of one core")
        print(f"    MCU write -> bus sub.  {summary(wire_to_bus)}")
        print(f"    target bus -> MCU      {summary(t_lat)} ({len(t_lat)} of {len(published)})")
        print("  raw zenoh-python peer (1 kHz put; subscriber callback -> socket)")
        print(f"    telemetry on the bus   {len(raw_window) / wall:8.1f} /s "
              f"(sent {raw_sent}, received {len(raw_window)})")  # fmt: skip
        print(f"    CPU share              {cpu_raw:8.1f} % of one core")
        print(f"    put -> bus subscriber  {summary(raw_lat)}")
        print(f"    target hop -> socket   {summary(rt_lat)} "
              f"({len(rt_lat)} of {len(raw_published)})")  # fmt: skip
        paired = [
            (mcu.targets[q] - published[q] - relay.targets[q] + raw_published[q]) / 1e3
            for q in published
            if q in mcu.targets and q in relay.targets
        ]
        if paired:
            print(f"  per target, bridge minus raw hop (same instant): {summary(paired)}")
        print(f"  load average (1 min) {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        if t_lat and rt_lat:
            print(f"  bridge CPU / raw publisher CPU: {cpu_bridge / max(cpu_raw, 1e-9):.2f}; "
                  f"target latency added by the bridge: median "
                  f"{statistics.median(t_lat) - statistics.median(rt_lat):.0f} us, "
                  f"p99 {pct(t_lat, 0.99) - pct(rt_lat, 0.99):.0f} us")  # fmt: skip
    finally:
        for proc in (bridge, raw):
            proc.terminate()
        for proc in (bridge, raw):
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
        mcu.run = False
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
