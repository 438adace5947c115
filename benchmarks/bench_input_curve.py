"""Input-curve benchmark: :func:`skyhold.vision_pi.input_curve.decode` per frame.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_input_curve.py [--repeat N]``

At 640x480, 1296x972 and 2592x1944, the median ms of one decode of a random uint8 frame
(sRGB curve, the LUT already built): gray, BGR (per channel, the service's and ``detect``'s
path), and for comparison the detector's gray conversion after the per-channel decode
(what ``to_gray`` then does), the cheaper gray-then-decode it replaces, and the gray
conversion of the undecoded uint8 frame (``to_gray`` today, no decode).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import cv2
import numpy as np

from skyhold.vision_pi.input_curve import SRGB, decode, lut

SIZES = ((640, 480), (1296, 972), (2592, 1944))


def median_ms(fn: Callable[[], object], repeat: int) -> float:
    """Median wall time of ``fn()`` over ``repeat`` calls after one warm-up, ms."""
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=30)
    a = ap.parse_args()
    rng = np.random.default_rng(1)
    lut(SRGB, 8)
    head = ("gray", 7), ("bgr", 7), ("bgr+gray", 9), ("gray->dec", 10), ("gray8", 7)
    print(f"{'size':10} " + " ".join(f"{n:>{k}}" for n, k in head) + "  (ms / frame)")
    for w, h in SIZES:
        bgr = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        g = median_ms(lambda: decode(gray, SRGB), a.repeat)  # noqa: B023
        c = median_ms(lambda: decode(bgr, SRGB), a.repeat)  # noqa: B023
        cg = median_ms(
            lambda: cv2.cvtColor(decode(bgr, SRGB), cv2.COLOR_BGR2GRAY),  # noqa: B023
            a.repeat,
        )
        gd = median_ms(
            lambda: decode(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), SRGB),  # noqa: B023
            a.repeat,
        )
        g8 = median_ms(lambda: cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), a.repeat)  # noqa: B023
        print(f"{w}x{h:<5} {g:7.2f} {c:7.2f} {cg:9.2f} {gd:10.2f} {g8:7.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
