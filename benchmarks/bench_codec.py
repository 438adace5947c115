"""Encode/decode cost per message: the serial codec and the bus (JSON) types.

Usage: python benchmarks/bench_codec.py [--n N]
Prints microseconds per message, one run; compare ratios, not absolute times.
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
from skyhold.schemas import keys
from skyhold.schemas import serial_protocol as sp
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
    n = parser.parse_args().n
    print(f"serial codec (n={n})")
    print(f"{'message':<12} {'bytes':>5} {'encode us':>10} {'decode us':>10}")
    for msg_type, msg in SAMPLES.items():
        frame = sp.encode_frame(msg, 1)
        decoder = sp.FrameDecoder()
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
    print(f"bus JSON (msgspec, n={n})")
    print(f"{'topic':<20} {'bytes':>5} {'encode us':>10} {'decode us':>10}")
    for topic, msg in EXAMPLES.items():
        codec = bus.codec_for(topic)
        data = codec.encode(msg)
        enc = per_call_us(partial(codec.encode, msg), n)
        dec = per_call_us(partial(codec.decode, data), n)
        print(f"{topic.path:<20} {len(data):>5} {enc:>10.2f} {dec:>10.2f}")
    assert keys.BRIDGE_TELEMETRY in EXAMPLES


if __name__ == "__main__":
    main()
