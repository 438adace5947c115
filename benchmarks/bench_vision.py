"""Vision benchmark: the synthetic camera's cost, then the detector's, one core.

Run: ``.venv/bin/python benchmarks/bench_vision.py [--frames N] [--camera-only]``
(``--roi-speed [--also REV]``: 2592x1944 with the ROI against the threshold + contours
+ moments anchor, the tracker with and without the disc refine; ``--cpu [--also REV]``:
CPU time per detect, less load-sensitive; ``--no-numba``: the step + ramp search and the
Tukey circles by their numpy fallbacks, as on a Pi without numba).

Camera: ``SyntheticCamera.open()`` and ``read()`` (unpaced, a full and a half Moon moving
by up to ~2 px a frame) at 640x480 and 2592x1944, median ms, next to the previous
renderer in the same run (float64, 4x4 samples in every pixel of the Moon's patch, exact
Poisson noise, two Poisson sky frames at open) and the ratio old / new.

Detector: Frames are rendered
once per resolution (full and half Moon at the camera model's radius, noise and 1 px
blur, the disc moving by up to 2 px per frame); only the detector is timed. Prints the
median and p95 latency, the fps (1 / mean), the speed ratio to the full-frame search and
the centre error (RMS). For the half Moon, ``roi`` is the default phase-corrected circle
(``--limb-fit phase``), ``roi-mo`` the limb-model fit (``--limb-fit model``:
``DetectorConfig(phase_bias=False)``) and ``roi-fa`` the plain circle (``--limb-fit fast``:
``DetectorConfig(limb_model=False, phase_bias=False)``).
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import io
import math
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from skyhold.camera_model import SENSOR_MODES, CameraModel
from skyhold.vision_pi import circle_fit, disc_refine, kernels
from skyhold.vision_pi import step_ramp as step_ramp_module
from skyhold.vision_pi.cameras import SyntheticCamera, yaw_pitch_direction
from skyhold.vision_pi.detector import DetectorConfig, Window, detect
from skyhold.vision_pi.synthetic_sky import (
    Image,
    SkyScene,
    _moon_patch_reference,
    background,
    expose,
    quantise,
    render,
    render_on,
)
from skyhold.vision_pi.tracker import Tracker

CAMERA_MODES = ("640x480", "2592x1944")


def _old_render_on(base: Image, scene: SkyScene, rng: np.random.Generator) -> Image:
    """The previous per-frame path of SyntheticCamera.read (gray frames)."""
    out = base.copy()
    x0, y0, patch = _moon_patch_reference(scene)
    if patch.size:
        px = quantise(expose(patch + np.float32(scene.sky_level), scene, rng, exact=True), scene)
        out[y0 : y0 + px.shape[0], x0 : x0 + px.shape[1]] = px
    return out


def _median_ms(fn: Callable[[], object], n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench_camera(mode: str, phase: float, frames: int) -> dict[str, float]:
    """Median ms of open() and of a frame, new camera and old renderer, same scenes."""
    model = CameraModel.for_mode(mode)
    k = [0]

    def target() -> tuple[float, float, float]:
        k[0] += 1
        a = 0.05 * k[0]
        return yaw_pitch_direction(2e-3 * math.sin(a), 1.5e-3 * math.cos(a))

    scene = SkyScene(phase_angle=phase, bright_limb_angle=0.3)
    cam = SyntheticCamera(model, target, scene, np.random.default_rng(0), sleep=None)
    opens = max(3, frames // 10)
    new_open = _median_ms(cam.open, opens)
    cam.read()
    new_frame = _median_ms(cam.read, frames)
    rng = np.random.default_rng(0)
    sky = replace(cam.scene, radius=0.0)
    old_open = _median_ms(lambda: [render(sky, rng, exact=True) for _ in range(2)], opens)
    base = render(sky, rng, exact=True)

    def old_read() -> None:
        uv = cam.pixel(target())
        assert uv is not None
        _old_render_on(base, replace(cam.scene, u=uv[0], v=uv[1]), rng)

    old_frame = _median_ms(old_read, frames)
    return {"new_open": new_open, "old_open": old_open, "new": new_frame, "old": old_frame}


def camera_table(frames: int) -> None:
    print(
        f"synthetic camera, median ms ({frames} frames, open() x {max(3, frames // 10)}):\n"
        f"{'phase':>5} {'mode':>10} {'open new':>8} {'open old':>8} {'ratio':>6} "
        f"{'frame new':>9} {'frame old':>9} {'ratio':>6} {'fps new':>7}"
    )
    for phase_name, phase in (("full", 0.0), ("half", math.pi / 2)):
        for mode in CAMERA_MODES:
            r = bench_camera(mode, phase, frames)
            print(
                f"{phase_name:>5} {mode:>10} {r['new_open']:8.1f} {r['old_open']:8.1f} "
                f"{r['old_open'] / r['new_open']:6.1f} {r['new']:9.2f} {r['old']:9.2f} "
                f"{r['old'] / r['new']:6.1f} {1e3 / r['new']:7.0f}"
            )


def moving_moon(
    cam: CameraModel, phase: float, frames: int, seed: int
) -> tuple[list[Image], list[tuple[float, float]]]:
    """``frames`` synthetic frames of a Moon of ``phase`` (rad) circling the image centre
    (40 x 30 px), and the true centre (u, v) px of each; seeded."""
    rng = np.random.default_rng(seed)
    scene = SkyScene(phase_angle=phase, bright_limb_angle=0.3).with_camera(cam)
    base = background(scene, rng)
    truth, images = [], []
    for k in range(frames):
        u = cam.cx + 40.0 * math.sin(0.05 * k)
        v = cam.cy + 30.0 * math.cos(0.05 * k)
        images.append(render_on(base, replace(scene, u=u, v=v), rng))
        truth.append((u, v))
    return images, truth


def bench(
    mode: str,
    frames: int,
    use_roi: bool,
    phase: float,
    seed: int = 0,
    config: DetectorConfig | None = None,
) -> dict[str, float]:
    cam = CameraModel.for_mode(mode)
    images, truth = moving_moon(cam, phase, frames, seed)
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


BEFORE_REV = "28a35f8"  # main before the issue-14 rework of the detector
PI3_FACTOR = 6.0  # a Raspberry Pi 3 B core vs one core here (measured-envelope guide)


def _vision_at(rev: str) -> str:
    """The name under which the whole vision package as it was at git revision ``rev``
    is importable (``vision_<rev>``): ``git archive`` of its folder into a temporary
    directory, every ``skyhold.vision_pi`` in it renamed, so that its modules call each
    other as they did then; the rest of ``skyhold`` (camera model, schemas) is today's."""
    name = "vision_" + "".join(c if c.isalnum() else "_" for c in rev)
    if name in sys.modules:
        return name
    repo = Path(__file__).resolve().parent.parent
    archive = subprocess.run(
        ["git", "archive", rev, "services/vision_pi"], capture_output=True, check=True, cwd=repo
    ).stdout
    root = Path(tempfile.mkdtemp(prefix="bench_vision_"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(root, filter="data")
    pkg = root / name
    (root / "services" / "vision_pi").rename(pkg)
    for f in pkg.rglob("*.py"):
        f.write_text(f.read_text().replace("skyhold.vision_pi", name))
    sys.path.insert(0, str(root))
    importlib.import_module(name)
    # its own compiled kernels (numba's cache is per source path: a fresh compile, ~15 s
    # a revision), before any timing
    print(f"compiling the kernels of {rev} ...", file=sys.stderr, flush=True)
    for module in ("kernels", "detector", "disc_refine"):
        with contextlib.suppress(ModuleNotFoundError):
            warm = getattr(importlib.import_module(f"{name}.{module}"), "warm_up", None)
            if warm is not None:
                warm()
                if module == "kernels":
                    break  # it warms the others
    return name


def _detector_at(rev: str) -> Any:
    """The detector module as it was at git revision ``rev`` (for before/after), on
    that revision's other vision modules (:func:`_vision_at`)."""
    pkg = _vision_at(rev)
    mod = importlib.import_module(f"{pkg}.detector")
    if NO_NUMBA[0]:
        force_numpy_search(mod)
        with contextlib.suppress(ModuleNotFoundError):
            force_numpy_search(importlib.import_module(f"{pkg}.step_ramp"))
        with contextlib.suppress(ModuleNotFoundError):  # a revision with its Tukey kernel
            off = getattr(importlib.import_module(f"{pkg}.circle_fit"), "use_kernels", None)
            if off is not None:
                off(False)
    return mod


def _tracker_at(rev: str) -> Any:
    """The tracker module at ``rev``, on that revision's detector (:func:`_vision_at`)."""
    return importlib.import_module(f"{_vision_at(rev)}.tracker")


def roi_speed(frames: int, rev: str = BEFORE_REV, also: tuple[str, ...] = ()) -> None:
    """2592x1944 with the ROI, one core: this detector, the one at ``rev`` (and at each
    of ``also``), the anchor (threshold + findContours + moments on the same ROI), same
    frames; ``now+trk``: this detector through :class:`Tracker` (its own windows, the
    sky reused between refits, the disc refine on a full Moon), after one untimed
    whole-frame lock; ``trk-nr``: the same without the disc refine (``refine_every=0``:
    ``detect()`` on every frame); ``trk-k8``: ``refine_every=8`` (the default is 32);
    ``trk-ng``: the default without the refine's global check (``global_every=0``);
    ``REV+trk``: the tracker and detector at each of
    ``also``. ``x anchor``: the ratio of the medians; ``x (mean)``: of the means (1/fps:
    the refine's frames and the ``detect()`` frames between them)."""
    old = _detector_at(rev)
    others = [(r, _detector_at(r)) for r in also]
    mode = "2592x1944"
    cam = CameraModel.for_mode(mode)
    print(
        f"ROI speed at {mode}, {frames} frames, median ms (fps = 1/mean); before = {rev}"
        + "".join(f", {r} = {r}" for r in also)
    )
    print(
        f"{'phase':>5} {'what':>7} {'median ms':>9} {'fps':>7} {'x anchor':>8} {'x (mean)':>9} "
        f"{'err px':>7} {'Pi 3 B fps (x' + format(PI3_FACTOR, 'g') + ')':>20}"
    )
    for name, phase in (("full", 0.0), ("half", math.pi / 2)):
        images, truth = moving_moon(cam, phase, frames, 0)
        wins = [
            Window.around(u, v, 2.0 * cam.moon_radius_px, cam.width, cam.height) for u, v in truth
        ]

        def run(
            fn: Callable[[Image, Window], tuple[float, float]],
            images: list[Image] = images,
            wins: list[Window] = wins,
            truth: list[tuple[float, float]] = truth,
        ) -> tuple[float, float, float]:
            times, errs = [], []
            for img, win, (u, v) in zip(images, wins, truth, strict=True):
                t0 = time.perf_counter()
                du, dv = fn(img, win)
                times.append(time.perf_counter() - t0)
                errs.append(math.hypot(du - u, dv - v))
            e = math.sqrt(statistics.fmean(x * x for x in errs))
            return 1e3 * statistics.median(times), 1.0 / statistics.fmean(times), e

        def new(img: Image, win: Window) -> tuple[float, float]:
            d = detect(img, DetectorConfig(), win, cam.moon_radius_px)
            return d.u, d.v

        def before(img: Image, win: Window) -> tuple[float, float]:
            d = old.detect(
                img,
                old.DetectorConfig(),
                old.Window(win.x0, win.y0, win.x1, win.y1),
                cam.moon_radius_px,
            )
            return float(d.u), float(d.v)

        def anchor(img: Image, win: Window) -> tuple[float, float]:
            crop = img[win.y0 : win.y1, win.x0 : win.x1]
            _, th = cv2.threshold(crop, 30, 255, cv2.THRESH_BINARY)
            cs, _ = cv2.findContours(th, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            m = cv2.moments(th, binaryImage=True)
            return m["m10"] / m["m00"] + win.x0, m["m01"] / m["m00"] + win.y0 + 0 * len(cs)

        def at(mod: Any) -> Callable[[Image, Window], tuple[float, float]]:
            def fn(img: Image, win: Window) -> tuple[float, float]:
                w = mod.Window(win.x0, win.y0, win.x1, win.y1)
                d = mod.detect(img, mod.DetectorConfig(), w, cam.moon_radius_px)
                return float(d.u), float(d.v)

            return fn

        tracker = Tracker(DetectorConfig())
        tracker.process(images[0])  # lock (whole frame), untimed
        plain = Tracker(DetectorConfig(), refine_every=0)  # detect() on every frame
        plain.process(images[0])
        methods: list[str] = []
        refusals: list[str] = []

        def tracked(
            img: Image,
            win: Window,
            tracker: Tracker = tracker,
            methods: list[str] = methods,
            refusals: list[str] = refusals,
        ) -> tuple[float, float]:
            d = tracker.process(img)
            methods.append(d.method)
            if d.method != "disc_refine" and tracker.last_refusal is not None:
                refusals.append(str(tracker.last_refusal))
            return d.u, d.v

        def tracked_plain(img: Image, win: Window, t: Tracker = plain) -> tuple[float, float]:
            d = t.process(img)
            return d.u, d.v

        dense = Tracker(DetectorConfig(), refine_every=8)  # detect() every 8th frame
        dense.process(images[0])
        no_global = Tracker(DetectorConfig(), global_every=0)  # no global check
        no_global.process(images[0])

        def tracked_by(t: Tracker) -> Callable[[Image, Window], tuple[float, float]]:
            def fn(img: Image, win: Window) -> tuple[float, float]:
                d = t.process(img)
                return d.u, d.v

            return fn

        rows = [("anchor", run(anchor)), ("before", run(before))]
        rows += [(r[:7], run(at(mod))) for r, mod in others]
        for r, mod in others:  # the revision's own tracker, same frames
            old_tracker = _tracker_at(r).Tracker(mod.DetectorConfig())
            old_tracker.process(images[0])

            def old_tracked(img: Image, win: Window, t: Any = old_tracker) -> tuple[float, float]:
                d = t.process(img)
                return float(d.u), float(d.v)

            rows.append((f"{r[:4]}+trk", run(old_tracked)))
        rows += [("now", run(new)), ("trk-nr", run(tracked_plain)), ("now+trk", run(tracked))]
        rows += [("trk-k8", run(tracked_by(dense))), ("trk-ng", run(tracked_by(no_global)))]
        a_ms, a_fps = rows[0][1][0], rows[0][1][1]
        for what, (ms, fps, err) in rows:
            print(
                f"{name:>5} {what:>7} {ms:9.2f} {fps:7.0f} {ms / a_ms:8.1f} {a_fps / fps:9.1f} "
                f"{err:7.3f} {fps / PI3_FACTOR:20.0f}"
            )
        share = methods.count("disc_refine") / max(1, len(methods))
        why = ", ".join(f"{r} {refusals.count(r)}" for r in sorted(set(refusals))) or "none"
        print(
            f"{name:>5} now+trk: {100 * share:.0f} % of the frames by the disc refine, "
            f"{methods.count('disc')} detect() frames; refusals: {why}"
        )
        lock = tracker._lock
        if lock is not None:  # the global check's own cost, on the last frame
            hs = int(lock.radius + 12)
            col, row = int(lock.u), int(lock.v)
            box: Image = images[-1][row - hs : row + hs, col - hs : col + hs]
            thr = lock.global_threshold

            def one(b: Image = box, t: float = thr) -> None:
                disc_refine.binary_disc(b, t)

            best = min(_median_ms(one, 50) for _ in range(3))
            print(f"{name:>5} global check (binary_disc on a {2 * hs} px box): {best:.3f} ms")


NO_NUMBA = [False]  # --no-numba: also applied to the detectors of --also revisions


def force_numpy_search(mod: Any = step_ramp_module) -> None:
    """Run the step + ramp search of ``mod`` (this tree's :mod:`step_ramp`, or an older
    revision's detector) as where numba is missing (``COMPILED_SEARCH`` None):
    the numpy step + ramp search on float32 windows (set at import, so patched here;
    a revision without the compiled kernel is left as it is)."""
    if not hasattr(mod, "_step_ramp_search_numpy"):
        return
    mod.COMPILED_SEARCH = None
    mod._SEARCH = mod._step_ramp_search_numpy
    mod._WINDOW_DTYPE = np.float32


def cpu_table(frames: int, also: tuple[str, ...] = ()) -> None:
    """CPU time (``time.process_time``) per ``detect()`` on the true ROI, the least of 3
    passes over the same frames, this detector and the one at each of ``also``, at
    640x480 and 2592x1944, and (``REV+trk``, ``now+trk``) each through its revision's
    :class:`Tracker` (after an untimed lock): on a machine shared with other jobs wall-clock medians
    move with the load (x2 between runs here), CPU time much less."""
    others = [(r, _detector_at(r)) for r in also]
    trackers = [_tracker_at(r).Tracker for r, mod in others] + [Tracker]
    print(f"CPU ms per detect() on the true ROI, least of 3 passes of {frames} frames")
    print(
        f"{'phase':>5} {'mode':>10} "
        + " ".join(f"{r[:9]:>9}" for r, _ in others)
        + f"{'now':>10}"
        + "".join(f"{r[:4] + '+trk':>10}" for r, _ in others)
        + f"{'now+trk':>10}"
    )
    for name, phase in (("full", 0.0), ("half", math.pi / 2)):
        for mode in CAMERA_MODES:
            cam = CameraModel.for_mode(mode)
            images, truth = moving_moon(cam, phase, frames, 0)
            wins = [
                Window.around(u, v, 2.0 * cam.moon_radius_px, cam.width, cam.height)
                for u, v in truth
            ]
            cells = []
            for mod in [m for _, m in others] + [None]:
                best = math.inf
                for _ in range(3):
                    t0 = time.process_time()
                    for img, win in zip(images, wins, strict=True):
                        if mod is None:
                            detect(img, DetectorConfig(), win, cam.moon_radius_px)
                        else:
                            w = mod.Window(win.x0, win.y0, win.x1, win.y1)
                            mod.detect(img, mod.DetectorConfig(), w, cam.moon_radius_px)
                    best = min(best, (time.process_time() - t0) / len(images))
                cells.append(f"{1e3 * best:9.2f}")
            for mod, tracker_cls in zip([m for _, m in others] + [None], trackers, strict=True):
                cfg = DetectorConfig() if mod is None else mod.DetectorConfig()
                best = math.inf  # Tracker.process after an untimed whole-frame lock
                for _ in range(3):
                    tracker = tracker_cls(cfg)
                    tracker.process(images[0])
                    t0 = time.process_time()
                    for img in images:
                        tracker.process(img)
                    best = min(best, (time.process_time() - t0) / len(images))
                cells.append(f"{1e3 * best:9.2f}")
            print(f"{name:>5} {mode:>10} " + " ".join(cells))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=60, help="frames per case (default 60)")
    p.add_argument("--camera-only", action="store_true", help="only the synthetic camera")
    p.add_argument(
        "--roi-speed",
        action="store_true",
        help=f"only 2592x1944 with the ROI: now, before ({BEFORE_REV}) and the anchor",
    )
    p.add_argument(
        "--also",
        action="append",
        default=[],
        metavar="REV",
        help="with --roi-speed: also time the detector at this git revision",
    )
    p.add_argument(
        "--cpu",
        action="store_true",
        help="only the CPU time per detect() on the true ROI (with --also REV: also REV's)",
    )
    p.add_argument(
        "--no-numba",
        action="store_true",
        help="the numpy step + ramp search and Tukey circles (numba absent: the Pi's case)",
    )
    args = p.parse_args()
    cv2.setNumThreads(1)
    if args.no_numba:
        NO_NUMBA[0] = True
        force_numpy_search()
        circle_fit.use_kernels(False)
        disc_refine.use_numpy()
    # the compiled kernels loaded before timing, as the vision service does at start
    # (else the first refined frame carries numba's cache load, ~30 ms)
    kernels.warm_up()
    print(
        "step + ramp search: "
        + ("numpy (numba absent)" if step_ramp_module.COMPILED_SEARCH is None else "numba")
    )
    if args.cpu:
        cpu_table(min(args.frames, 20), also=tuple(args.also))
        return 0
    if args.roi_speed:
        roi_speed(args.frames, also=tuple(args.also))
        return 0
    print(f"OpenCV {cv2.__version__}, cv2.setNumThreads(1), {args.frames} frames per case")
    camera_table(args.frames)
    if args.camera_only:
        return 0
    print("detector:")
    print(
        f"{'phase':>5} {'mode':>10} {'search':>6} {'median ms':>9} {'p95 ms':>7} "
        f"{'fps':>7} {'ratio':>6} {'err px rms':>10} {'found':>5}"
    )
    for phase_name, phase in (("full", 0.0), ("half", math.pi / 2)):
        for mode in reversed(list(SENSOR_MODES)):
            full = bench(mode, args.frames, False, phase)
            roi = bench(mode, args.frames, True, phase)
            rows = [("full", full), ("roi", roi)]
            if phase:  # --limb-fit model, then fast (the plain limb circle)
                model = DetectorConfig(phase_bias=False)
                rows.append(("roi-mo", bench(mode, args.frames, True, phase, config=model)))
                fast = DetectorConfig(limb_model=False, phase_bias=False)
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
