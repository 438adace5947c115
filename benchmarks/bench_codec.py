"""Encode/decode cost per message: the serial codec and the bus (JSON) types.

Usage: python benchmarks/bench_codec.py [--n N] [--fuzz N]
Prints microseconds per message, one run; compare ratios, not absolute times; the link
budget of protocol v2; and the corrupted-frame fuzz's accept rates, CRC-32 against a
CRC-16 variant (``--fuzz 0`` skips it).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skyhold import bus
from skyhold.mcu_bridge.commands import LIMIT_PARAMS
from skyhold.schemas import keys
from skyhold.schemas import serial_protocol as sp
from skyhold.schemas.params import load_params
from tests.schemas import serial_fuzz
from tests.schemas.test_serial_protocol import SAMPLES
from tests.test_bus import EXAMPLES


def per_call_us(fn: Callable[[], Any], n: int) -> float:
    """Best of 3 runs of n calls, in microseconds per call."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per measurement")
    parser.add_argument("--fuzz", type=int, default=1_000_000, help="corrupted frames (0: none)")
    args = parser.parse_args()
    n = args.n
    print(f"serial codec v{sp.PROTOCOL_VERSION} (n={n})")
    print(f"{'message':<12} {'bytes':>5} {'encode us':>10} {'decode us':>10}")
    for msg_type, msg in SAMPLES.items():
        frame = sp.encode_frame(msg, 1)
        side = sp.Side.HOST if msg_type in sp.MCU_TO_HOST else sp.Side.MCU
        decoder = sp.FrameDecoder(side)
        enc = per_call_us(partial(sp.encode_frame, msg, 1), n)
        dec = per_call_us(partial(decoder.feed, frame), n)
        print(f"{msg_type.__name__:<12} {len(frame):>5} {enc:>10.2f} {dec:>10.2f}")
    tel = sp.encode_frame(SAMPLES[sp.Telemetry], 1)
    stream = tel * 1000
    decoder = sp.FrameDecoder()
    t = per_call_us(lambda: decoder.feed(stream), max(1, n // 1000)) / 1000
    print(
        f"telemetry decoded from a 1000-frame chunk: {t:.2f} us/frame "
        f"({1e6 / t:,.0f} frames/s on one core)"
    )
    print()
    telemetry_to_bus(n)
    print()
    link_budget()
    if args.fuzz:
        print()
        for crc16 in (False, True):
            r = serial_fuzz.run(args.fuzz, crc16=crc16)
            name = "CRC-16 variant" if crc16 else "CRC-32 (v2)   "
            print(
                f"fuzz {name}: {r.accepted_wrong} of {r.trials} corrupted MCU->host frames "
                f"accepted wrongly (rate {r.rate:.1e}), {r.seconds:.1f} s decoding "
                f"({r.seconds / r.trials * 1e6:.1f} us/frame)"
            )
    print()
    print(f"bus JSON (msgspec, n={n})")
    print(f"{'topic':<20} {'bytes':>5} {'encode us':>10} {'decode us':>10}")
    for topic, msg in EXAMPLES.items():
        codec = bus.codec_for(topic)
        data = codec.encode(msg)
        enc = per_call_us(partial(codec.encode, msg), n)
        dec = per_call_us(partial(codec.decode, data), n)
        print(f"{topic.path:<20} {len(data):>5} {enc:>10.2f} {dec:>10.2f}")
    assert keys.BRIDGE_TELEMETRY in EXAMPLES


def telemetry_to_bus(n: int) -> None:
    """One TELEMETRY frame decoded and turned into its bus message (time stamp included),
    as the bridge's reader does it: the fast path (:meth:`FrameDecoder.feed_fast`, plain
    counts) against the message path (:meth:`FrameDecoder.feed` -> Telemetry ->
    McuTelemetry), and against COBS + CRC + struct alone, the floor."""
    from cobs import cobs

    from skyhold.mcu_bridge.bridge import Bridge, BridgeConfig, Sinks
    from skyhold.mcu_bridge.linkstats import LinkStats

    frame = sp.encode_frame(SAMPLES[sp.Telemetry], 1)
    out: list[Any] = []
    engine = Bridge(BridgeConfig(), Sinks(telemetry=out.append, status=out.append, ack=out.append))
    stats = LinkStats("bench", 921600)
    fast_dec, slow_dec = sp.FrameDecoder(), sp.FrameDecoder()

    def fast() -> None:
        for f in stats.feed_fast(fast_dec, frame):
            engine._on_telemetry(f.counts, 1)  # type: ignore[union-attr]
        out.clear()

    def slow() -> None:
        for f in stats.feed(slow_dec, frame):
            engine._dispatch(f.message, 1)
        out.clear()

    encoded = frame[:-1]

    def floor() -> None:
        raw = cobs.decode(encoded)
        sp.crc32(raw[:-4])
        sp.TELEMETRY_COUNTS.unpack_from(raw, 3)

    best = [float("inf")] * 3
    for _ in range(7):  # interleaved, best of 7: the machine's load comes in bursts
        for i, f in enumerate((fast, slow, floor)):
            best[i] = min(best[i], per_call_us(f, max(1, n // 4)))
    t_fast, t_slow, t_floor = best
    print("telemetry frame -> bus message (McuTelemetry, stamped), us per frame:")
    print(f"  fast path (feed_fast + counts)        {t_fast:6.2f}  ({t_fast / t_floor:.1f}x floor)")
    print(f"  message path (feed + Telemetry)       {t_slow:6.2f}  ({t_slow / t_floor:.1f}x floor)")
    print(f"  floor: cobs + crc + struct alone      {t_floor:6.2f}")


def link_budget(baud: int = 921600) -> None:
    """Both directions' shares of the link at 1 kHz and 500 Hz telemetry (8N1)."""
    size = sp.frame_size
    # what bridge.py sends on (re)connect: 3 PARAM_GET (the limits it checks commands
    # against), 5 TIMESYNC 20 ms apart, a HEARTBEAT, the newest TARGET; the MCU answers the
    # 3 gets and the 5 syncs. A `param list` is one PARAM_GET / PARAM_VALUE per parameter
    # of schemas/params.toml.
    n_limits = len(LIMIT_PARAMS)
    connect = (
        n_limits * size(sp.ParamGet) + 5 * size(sp.TimeSync) + size(sp.Heartbeat) + size(sp.Target)
    )
    answers = n_limits * size(sp.ParamValue) + 5 * size(sp.TimeSync)
    n_params = len(load_params())
    plist_down, plist_up = n_params * size(sp.ParamGet), n_params * size(sp.ParamValue)
    for tel_hz in (1000.0, 500.0):
        up = {
            "TELEMETRY": (sp.Telemetry, tel_hz),
            "STATUS": (sp.Status, 10.0),
            "HEARTBEAT": (sp.Heartbeat, 4.0),
            "TIMESYNC": (sp.TimeSync, 2.0),
            "ACK/PARAM_VALUE (10/s)": (sp.ParamValue, 10.0),
        }
        down = {
            "TARGET (60 Hz)": (sp.Target, 60.0),
            "HEARTBEAT": (sp.Heartbeat, 4.0),
            "TIMESYNC": (sp.TimeSync, 2.0),
            "COMMAND/PARAM (10/s)": (sp.ParamSet, 10.0),
        }
        for name, table in (("MCU->host", up), ("host->MCU", down)):
            share = sum(sp.link_utilisation(t, hz, baud) for t, hz in table.values())
            print(f"link budget, telemetry {tel_hz:g} Hz, {name}: {share * 100:.2f} % of {baud}")
    print(f"connect burst host->MCU: {connect} bytes over 80 ms (answers: {answers} bytes)")
    print(
        f"param list ({n_params} parameters): {plist_down} bytes host->MCU, "
        f"{plist_up} bytes MCU->host "
        f"({plist_up * 10 / baud * 1e3:.1f} ms of link)"
    )


if __name__ == "__main__":
    main()
