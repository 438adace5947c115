"""Benchmark of the bridge process at 1 kHz telemetry.

Runs ``skyhold bridge`` as a real process against an in-process TCP 'MCU' that sends a
telemetry frame every 1 ms (``mcu_time_us`` = frame number) and does not answer time sync,
so every published McuTelemetry carries ``stamp_ns`` = the bridge's host clock when the
read returned the frame (its arrival on the port). Prints:

* frames/s sustained on the bus and the bridge's frame loss, and whether latency grows
  (backlog) from the first to the last second;
* the bridge process's CPU share (utime + stime over wall time, of one core);
* latency from arrival on the port to the sample in a bus subscriber (median, p99), and
  from the MCU's write to the subscriber (adds the loopback TCP hop);
* targets: from publication on ``vision/target`` to the bytes of the Target frame at the
  MCU (30 Hz, median and p99).

Usage: ``.venv/bin/python benchmarks/bench_bridge.py [--seconds 10] [--rate 1000]``
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

from skyhold import bus
from skyhold.ports import free_port
from skyhold.schemas import keys
from skyhold.schemas.serial_protocol import (
    Fault,
    FrameDecoder,
    FrameEncoder,
    Mode,
    Target,
    Telemetry,
)
from skyhold.supervisor import loadgen

ROOT = Path(__file__).resolve().parents[1]
ROLE = keys.Role(
    service="vision", publishes=(keys.VISION_TARGET,), subscribes=(keys.BRIDGE_TELEMETRY,)
)


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


class FakeMcu:
    """Sends telemetry at ``rate`` Hz to whoever connects; records Target arrivals."""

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
        enc, dec = FrameEncoder(), FrameDecoder()
        period = 1.0 / self.rate
        k, t0 = 1, time.perf_counter()
        zeros = [0.0] * 16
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
                        self.targets[f.message.seq] = now
                continue
            frame = enc.encode(Telemetry(k, Mode.IDLE, Fault.NONE, *zeros))
            self.sent_ns[k] = time.time_ns()
            conn.sendall(frame)
            k += 1


def cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    args = ap.parse_args()
    sport, zport, unit = free_port(), free_port(), "bench"
    mcu = FakeMcu(sport, args.rate)
    session = bus.Bus.open(bus.BusOptions(listen=[f"tcp/127.0.0.1:{zport}"], unit=unit), ROLE)
    got: list[tuple[int, int, int]] = []  # (frame k, stamp_ns, receive ns)
    session.subscribe(
        keys.BRIDGE_TELEMETRY, lambda t: got.append((t.mcu_time_us, t.stamp_ns, time.time_ns()))
    )
    pub = session.publisher(keys.VISION_TARGET)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "skyhold",
            "bridge",
            "--port",
            f"socket://127.0.0.1:{sport}",
            "--connect",
            f"tcp/127.0.0.1:{zport}",
            "--unit",
            unit,
            "--alive-check",
            "0.3",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 20
        while len(got) < 500 and time.monotonic() < deadline:
            time.sleep(0.05)
        if len(got) < 500:
            print("bridge did not start", file=sys.stderr)
            return 1
        time.sleep(1.0)  # settle
        n0, c0, w0 = len(got), cpu_s(proc.pid), time.monotonic()
        k_first = got[-1][0]
        published: dict[int, int] = {}
        seq = 0
        end = w0 + args.seconds
        while time.monotonic() < end:
            stamp = time.time_ns()
            pub.put(
                loadgen.target(
                    seq,
                    stamp,
                    u=320.0,
                    v=240.0,
                    radius_px=20.0,
                    blob_area_px=1200.0,
                    latency_s=0.0,
                    roi=False,
                )
            )
            published[seq] = stamp
            seq += 1
            time.sleep(1 / 30)
        n1, c1, w1 = len(got), cpu_s(proc.pid), time.monotonic()
        window = got[n0:n1]
        k_last = window[-1][0]
        frames_sent = k_last - k_first
        port_to_bus = [(r - s) / 1e3 for _, s, r in window]
        wire_to_bus = [(r - mcu.sent_ns[k]) / 1e3 for k, _, r in window if k in mcu.sent_ns]
        t_lat = [(mcu.targets[q] - published[q]) / 1e3 for q in published if q in mcu.targets]
        first_s = port_to_bus[: int(args.rate)]
        last_s = port_to_bus[-int(args.rate) :]
        print(f"bridge benchmark: {args.rate:g} Hz telemetry for {w1 - w0:.1f} s")
        print(
            f"  frames/s on the bus      {len(window) / (w1 - w0):8.1f}  "
            f"(sent {frames_sent}, received {len(window)}, lost {frames_sent - len(window)})"
        )
        print(f"  bridge CPU share         {100 * (c1 - c0) / (w1 - w0):8.1f} % of one core")
        print(
            f"  port -> bus subscriber   median {statistics.median(port_to_bus):6.0f} us, "
            f"p99 {pct(port_to_bus, 0.99):6.0f} us, max {max(port_to_bus):6.0f} us"
        )
        print(
            f"  MCU write -> subscriber  median {statistics.median(wire_to_bus):6.0f} us, "
            f"p99 {pct(wire_to_bus, 0.99):6.0f} us"
        )
        print(
            f"  backlog check            median first s {statistics.median(first_s):.0f} us, "
            f"last s {statistics.median(last_s):.0f} us"
        )
        print(
            f"  target bus -> port       median {statistics.median(t_lat):6.0f} us, "
            f"p99 {pct(t_lat, 0.99):6.0f} us ({len(t_lat)} of {len(published)} arrived)"
        )
    finally:
        proc.terminate()
        proc.wait(5)
        mcu.run = False
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
