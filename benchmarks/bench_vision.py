"""Vision benchmark: detector fps and latency per frame, full frame vs ROI, one core.

Run: ``.venv/bin/python benchmarks/bench_vision.py [--frames N]``. Frames are rendered
once per resolution (full and half Moon at the camera model's radius, noise and 1 px
blur, the disc moving by up to 2 px per frame); only the detector is timed. Prints the
median and p95 latency, the fps (1 / mean), the speed ratio to the full-frame search and
the centre error (RMS). For the half Moon, ``roi-fa`` is the ROI with
``DetectorConfig(limb_model=False)`` (``--limb-fit fast``: no limb-model fit).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import cv2
import numpy as np

from skyhold.camera_model import SENSOR_MODES, CameraModel
from skyhold.vision_pi.detector import DetectorConfig
from skyhold.vision_pi.synthetic_sky import SkyScene, background, render_on
from skyhold.vision_pi.tracker import Tracker


def bench(
    mode: str,
    frames: int,
    use_roi: bool,
    phase: float,
    seed: int = 0,
    config: DetectorConfig | None = None,
) -> dict[str, float]:
    cam = CameraModel.for_mode(mode)
    rng = np.random.default_rng(seed)
    scene = SkyScene(phase_angle=phase, bright_limb_angle=0.3).with_camera(cam)
    base = background(scene, rng)
    truth, images = [], []
    for k in range(frames):
        u = cam.cx + 40.0 * math.sin(0.05 * k)
        v = cam.cy + 30.0 * math.cos(0.05 * k)
        images.append(render_on(base, SkyScene(**{**scene.__dict__, "u": u, "v": v}), rng))
        truth.append((u, v))
    tracker = Tracker(config or DetectorConfig(), use_roi=use_roi)
    tracker.process(images[0])
    times, errs = [], []
    for img, (u, v) in zip(images, truth, strict=True):
        t0 = time.perf_counter()
        det = tracker.process(img)
        times.append(time.perf_counter() - t0)
        if det.found:
            errs.append(math.hypot(det.u - u, det.v - v))
    mean = statistics.fmean(times)
    return {
        "median_ms": 1e3 * statistics.median(times),
        "p95_ms": 1e3 * sorted(times)[int(0.95 * (len(times) - 1))],
        "fps": 1.0 / mean,
        "err_rms": math.sqrt(statistics.fmean(e * e for e in errs)) if errs else math.nan,
        "found": len(errs) / len(times),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60, help="frames per case (default 60)")
    args = p.parse_args()
    cv2.setNumThreads(1)
    print(f"OpenCV {cv2.__version__}, cv2.setNumThreads(1), {args.frames} frames per case")
    print(
        f"{'phase':>5} {'mode':>10} {'search':>6} {'median ms':>9} {'p95 ms':>7} "
        f"{'fps':>7} {'ratio':>6} {'err px rms':>10} {'found':>5}"
    )
    for phase_name, phase in (("full", 0.0), ("half", math.pi / 2)):
        for mode in reversed(list(SENSOR_MODES)):
            full = bench(mode, args.frames, False, phase)
            roi = bench(mode, args.frames, True, phase)
            rows = [("full", full), ("roi", roi)]
            if phase:  # the old limb circle fit, without the limb-model fit (--limb-fit fast)
                fast = DetectorConfig(limb_model=False)
                rows.append(("roi-fa", bench(mode, args.frames, True, phase, config=fast)))
            for name, r in rows:
                ratio = r["fps"] / full["fps"]
                print(
                    f"{phase_name:>5} {mode:>10} {name:>6} {r['median_ms']:9.2f} "
                    f"{r['p95_ms']:7.2f} {r['fps']:7.1f} {ratio:6.1f} {r['err_rms']:10.3f} "
                    f"{r['found']:5.2f}"
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
