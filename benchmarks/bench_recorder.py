"""Recorder benchmark: sustained msgs/s with zstd, and CPU share at the nominal load.

1. Core throughput: McapRecorder.write (validation + MCAP + zstd) of nominal-mix
   messages as fast as one thread allows (no bus).
2. End to end: the ``skyhold supervisor record`` process on a real Zenoh session
   (loopback TCP) while this process publishes 1 kHz telemetry + 30 Hz vision + 1 Hz link
   status; reports the recorder process's CPU share (user+sys / wall, one core = 100 %)
   and checks no message was lost.

    .venv/bin/python benchmarks/bench_recorder.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import msgspec
from mcap.writer import CompressionType, Writer

from skyhold import bus
from skyhold.ports import free_port
from skyhold.supervisor import loadgen
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.recorder import McapRecorder, RawSample

T0 = 1_700_000_000_000_000_000


def nominal_samples(n: int) -> list[RawSample]:
    """``n`` telemetry samples and a target every 33 of them, as they arrive on the bus."""
    key_t, key_v = "skyhold/b/bridge/telemetry", "skyhold/b/vision/target"
    samples = []
    for i in range(n):
        stamp = T0 + i * 1_000_000
        if i % 33 == 0:
            samples.append(RawSample(key_v, msgspec.json.encode(loadgen.target(i // 33, stamp)),
                                     "skyhold.TargetObservation", stamp))  # fmt: skip
        samples.append(RawSample(key_t, msgspec.json.encode(loadgen.telemetry(i, stamp)),
                                 "skyhold.McuTelemetry", stamp))  # fmt: skip
    return samples


def batched(samples: list[RawSample], n: int = 10) -> list[RawSample]:
    """The same samples as the bridge publishes them: telemetry in batches of ``n``
    (``skyhold.McuTelemetryBatch``, 10 ms at 1 kHz), everything else as is."""
    out: list[RawSample] = []
    group: list[RawSample] = []

    def flush() -> None:
        if group:
            body = b",".join(g.payload for g in group)
            payload = b'{"schema_version":1,"stamp_ns":%d,"seq":0,"samples":[%s]}' % (
                group[0].recv_ns,
                body,
            )
            out.append(
                RawSample(group[0].key, payload, "skyhold.McuTelemetryBatch", group[-1].recv_ns)
            )
            group.clear()

    for s in samples:
        if s.schema == "skyhold.McuTelemetry":
            group.append(s)
            if len(group) == n:
                flush()
        else:
            out.append(s)
    flush()
    return out


def core_throughput(samples: list[RawSample], folder: Path) -> tuple[float, float]:
    """(messages per second, compression ratio) of the recorder core with zstd."""
    payload = sum(len(s.payload) for s in samples)
    rec = McapRecorder(folder, "core", MessageCatalog())
    t = time.perf_counter()
    for s in samples:
        rec.write(s)
    rec.close()
    dt = time.perf_counter() - t
    assert rec.summary.invalid == 0 and rec.summary.wrong_type == 0
    return rec.summary.messages / dt, payload / (folder / "core.mcap").stat().st_size


def bare_writer(samples: list[RawSample], folder: Path) -> float:
    """Messages per second of a bare mcap-python writer (zstd, the recorder's chunk size)
    writing the same messages: one schema and channel per topic, no validation."""
    catalog = MessageCatalog()
    t = time.perf_counter()
    with open(folder / "bare.mcap", "wb") as stream:
        writer = Writer(stream, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        writer.start(profile="", library="bare")
        channels: dict[str, int] = {}
        for s in samples:
            cid = channels.get(s.key)
            if cid is None:
                name = s.schema or ""
                sid = writer.register_schema(name, "jsonschema", catalog.json_schema(name) or b"")
                cid = channels[s.key] = writer.register_channel(s.key, "json", sid)
            writer.add_message(cid, s.recv_ns, s.payload, s.recv_ns)
        writer.finish()  # type: ignore[no-untyped-call]
    return len(samples) / (time.perf_counter() - t)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12])  # utime + stime
    return ticks / 100.0


def end_to_end(seconds: float, folder: Path) -> dict[str, float]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    summary = folder / "summary.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "skyhold", "supervisor", "record", "--out", str(folder),
         "--name", "e2e", "--unit", "bench", "--connect", ep, "--json", str(summary)],
        stdout=subprocess.DEVNULL,
    )  # fmt: skip
    session = bus.Bus.open(bus.BusOptions(listen=[ep], unit="bench"), loadgen.ROLE)
    try:
        time.sleep(2.0)  # recorder start-up and route set-up
        cpu0, wall0 = _cpu_s(proc.pid), time.monotonic()
        sent = loadgen.publish_nominal(session, seconds)
        cpu1, wall1 = _cpu_s(proc.pid), time.monotonic()
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)
    finally:
        session.close()
        proc.kill()
    rec = json.loads(summary.read_text())
    recorded = sum(t["messages"] for k, t in rec["topics"].items() if k in sent.sent)
    return {
        "sent": sent.total,
        "recorded": recorded,
        "lost": sent.total - recorded,
        "rate_msgs_s": sent.total / (wall1 - wall0),
        "cpu_share_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
    }


def validation_only(samples: list[RawSample]) -> float:
    """Messages per second of the validation alone (the typed msgspec decode the recorder
    does per message): with the bare writer's time, the floor of a validating recorder."""
    catalog = MessageCatalog()
    t = time.perf_counter()
    for s in samples:
        catalog.decode_struct(s.schema or "", s.payload)
    return len(samples) / (time.perf_counter() - t)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="end-to-end duration")
    ap.add_argument("--core-messages", type=int, default=30_000)
    ap.add_argument("--rounds", type=int, default=5, help="interleaved core runs (best of)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        samples = nominal_samples(args.core_messages)
        batches = batched(samples)
        bare = rate = rate_b = valid = 0.0
        for _ in range(args.rounds):  # interleaved, best of each: the machine's load drifts
            bare = max(bare, bare_writer(samples, Path(tmp)))
            r, ratio = core_throughput(samples, Path(tmp))
            rate = max(rate, r)
            rate_b = max(rate_b, core_throughput(batches, Path(tmp))[0])
            valid = max(valid, validation_only(samples))
        print(f"bare mcap-python writer (zstd), the same messages: {bare:,.0f} msg/s; "
              f"validation alone {valid:,.0f} msg/s, so bare writer + validation = "
              f"{1 + bare / valid:.2f} x the bare writer's time")  # fmt: skip
        print(f"core, one sample per message: {rate:,.0f} msg/s (validate + MCAP + zstd), "
              f"compression {ratio:.1f}x; time / bare writer's = {bare / rate:.2f}")  # fmt: skip
        print(f"core, telemetry in batches of 10 as the bridge sends it: {rate_b:,.0f} msg/s "
              f"written; time / bare writer's = {bare / rate_b:.2f}")  # fmt: skip
        e = end_to_end(args.seconds, Path(tmp))
        print(
            f"end to end at nominal load ({e['rate_msgs_s']:.0f} msg/s for {args.seconds:g} s): "
            f"sent {e['sent']:.0f}, recorded {e['recorded']:.0f}, lost {e['lost']:.0f}; "
            f"recorder CPU {e['cpu_share_pct']:.1f} % of one core"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
