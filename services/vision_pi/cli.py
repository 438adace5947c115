"""``skyhold vision``: run the vision service, or ``skyhold vision detect`` offline."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import threading
from typing import Any

from skyhold import cli_args
from skyhold.camera_model import SENSOR_MODES, CameraModel
from skyhold.cli_args import positive_float
from skyhold.vision_pi.detection import Reason
from skyhold.vision_pi.detector_config import DetectorConfig
from skyhold.vision_pi.input_curve import InputCurve, parse_curve

log = logging.getLogger("skyhold.vision")

#: ``--limb-fit`` choices, for a partial Moon (see ``--help``)
LIMB_FITS = ("phase", "model", "fast")


#: the largest value of each of OpenCV's 8-bit HSV channels: H is degrees / 2
HSV_MAX = (179, 255, 255)


def _hsv(text: str) -> tuple[int, int, int]:
    """``H,S,V`` in OpenCV's 8-bit HSV (H 0-179, S and V 0-255; argparse type)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected H,S,V, e.g. 35,80,80")
    values = []
    for name, part, top in zip("HSV", parts, HSV_MAX, strict=True):
        try:
            value = int(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: {name} is not an integer") from None
        if not 0 <= value <= top:
            raise argparse.ArgumentTypeError(f"{text!r}: {name} must be 0-{top}")
        values.append(value)
    return values[0], values[1], values[2]


def _input_curve(text: str) -> InputCurve:
    """``--gamma``: linear, srgb or a power G > 0 (argparse type)."""
    try:
        return parse_curve(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_detector_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("detector")
    g.add_argument(
        "--gamma",
        type=_input_curve,
        default=InputCurve(),
        metavar="{linear,srgb,G}",
        help="how the frames' values encode light; they are decoded to linear counts "
        "before detection (8-bit frames to 0-1023, per colour channel). linear: the Pi "
        "camera (tuned linear) and raw frames; srgb: most webcams (opencv:), JPEG and "
        "PNG photos (folder:) and video files (video:); G: a plain power, linear = "
        "value^G, e.g. 2.2. A partial Moon measured on an sRGB frame as if linear is "
        "off along the Sun's direction (see docs/vision.md) (default: linear)",
    )
    g.add_argument(
        "--target",
        choices=("moon", "colour"),
        default="moon",
        help="moon: bright disc on a dark sky; colour: largest blob of an HSV "
        "range, for laboratory targets (default: %(default)s)",
    )
    g.add_argument(
        "--method",
        choices=("auto", "limb", "moments"),
        default="auto",
        help="Moon centre: moments for a full disc, limb circle fit otherwise "
        "(default: %(default)s)",
    )
    g.add_argument(
        "--limb-fit",
        choices=LIMB_FITS,
        default="phase",
        help="partial Moon: phase = circle through the limb's edge points corrected "
        "for the blur's bias on a noise-free model of the lit part (best on real "
        "skies: shading laws, maria and blur the fit does not assume); model = "
        "least-squares fit of a blurred Lommel-Seeliger edge with linear limb "
        "darkening (best when the sky follows that law, e.g. the synthetic camera); "
        "fast = circle through the edge points only (largest error under blur) "
        "(default: %(default)s)",
    )
    g.add_argument(
        "--hsv-low",
        type=_hsv,
        default=(35, 80, 80),
        metavar="H,S,V",
        help="colour mode lower bound, OpenCV HSV: H 0-179 (degrees / 2), S and V "
        "0-255; an H above --hsv-high's wraps through red (default: 35,80,80 green)",
    )
    g.add_argument(
        "--hsv-high",
        type=_hsv,
        default=(85, 255, 255),
        metavar="H,S,V",
        help="colour mode upper bound (default: 85,255,255)",
    )
    g.add_argument(
        "--detect-sigma",
        type=positive_float,
        default=6.0,
        help="threshold above the sky in noise sigmas (default: %(default)s)",
    )
    g.add_argument(
        "--min-radius",
        type=cli_args.non_negative_float,
        default=3.0,
        help="smallest accepted radius, px (default: %(default)s)",
    )
    g.add_argument(
        "--radius-prior-px",
        type=positive_float,
        default=None,
        metavar="PX",
        help="known Moon radius, px: one more observation in a partial Moon's limb "
        "fit (--limb-fit phase or model; no effect on a full disc): focal length "
        "in px (calibrated) times the Moon's angular radius of the night. It helps "
        "where noise limits (an under-exposed crescent at 640x480: 0.65 -> 0.25 px "
        "worst with the exact radius); where the limb points are biased (maria "
        "along a blurred limb) it moves that bias into the centre (a half Moon at "
        "1296x972: 0.32 -> 1.0 px): see docs/vision.md. Not "
        "taken from the camera model: its moon_radius_px assumes the mean "
        "0.518 deg and the nominal focal length, while the Moon's apparent "
        "size varies by -5..+8 %% with its distance, and a prior 1 %% off "
        "already costs accuracy (default: off)",
    )
    g.add_argument(
        "--radius-prior-sigma-px",
        type=positive_float,
        default=None,
        metavar="PX",
        help="sigma of --radius-prior-px, px: smaller holds the radius harder "
        f"(default: {DetectorConfig().radius_prior_sigma_px:g})",
    )


def _check_detector_arguments(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Errors between detector flags (argparse exits with status 2)."""
    if args.target == "colour" and not args.gamma.is_linear:
        p.error("--gamma acts only on --target moon (--hsv-low/--hsv-high are encoded values)")
    for i, name in ((1, "S"), (2, "V")):
        if args.hsv_low[i] > args.hsv_high[i]:
            p.error(
                f"--hsv-low's {name} ({args.hsv_low[i]}) is above --hsv-high's "
                f"({args.hsv_high[i]}): no pixel would match (only H may wrap, through red)"
            )
    if args.radius_prior_px is None:
        if args.radius_prior_sigma_px is not None:
            p.error("--radius-prior-sigma-px needs --radius-prior-px")
        return
    if args.target != "moon" or args.limb_fit == "fast" or args.method == "moments":
        p.error(
            "--radius-prior-px acts only on a partial Moon's limb fit: it needs --target moon, "
            "--limb-fit phase or model and --method auto or limb"
        )


def _config(args: argparse.Namespace) -> DetectorConfig:
    return DetectorConfig(
        mode=args.target,
        method=args.method,
        hsv_low=args.hsv_low,
        hsv_high=args.hsv_high,
        detect_sigma=args.detect_sigma,
        min_radius_px=args.min_radius,
        limb_model=args.limb_fit != "fast",
        phase_bias=args.limb_fit == "phase",
        radius_prior_px=args.radius_prior_px,
        radius_prior_sigma_px=args.radius_prior_sigma_px or DetectorConfig().radius_prior_sigma_px,
    )


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def detect_parser() -> cli_args.ArgumentParser:
    """The argument parser of ``skyhold vision detect``."""
    p = cli_args.ArgumentParser(
        prog="skyhold vision detect",
        description="Find the target in image files and print a table; --json FILE (- for "
        "standard output, instead of the table) writes one JSON object a line per "
        "image: path, found, u, v (px; centre of the top-left pixel is (0, 0), "
        "u right, v down), radius (px), reason. Unreadable images are reported "
        "(reason 'unreadable', message on stderr) and the exit code is 1.",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE")
    cli_args.add_json_argument(p, "one object per image, one a line,", bare=True)
    _add_detector_arguments(p)
    return p


def detect_main(argv: list[str]) -> int:
    """``skyhold vision detect``: a table or JSON lines; exit 1 if any image is unreadable."""
    p = detect_parser()
    args = p.parse_args(cli_args.bare_json_before_inputs(argv, p.prog))
    _check_detector_arguments(p, args)
    config = _config(args)
    curve: InputCurve = args.gamma
    bad = 0
    text = not cli_args.is_stdout(args.json)  # the table, unless stdout carries the JSON
    try:
        with cli_args.json_lines(args.json) as write:
            for path in args.images:
                row = _detect_row(path, config, curve)
                bad += row["reason"] == str(Reason.UNREADABLE)
                write(row)
                if text:
                    pos = (
                        f"u={row['u']:.3f} v={row['v']:.3f} r={row['radius']:.2f}"
                        if row["found"]
                        else "-"
                    )
                    print(f"{path}\t{row['reason']}\t{pos}", flush=True)
    except OSError as exc:
        print(f"skyhold vision detect: cannot write {args.json}: {exc.strerror}", file=sys.stderr)
        return 1
    return 1 if bad else 0


def _detect_row(path: str, config: DetectorConfig, curve: InputCurve) -> dict[str, Any]:
    """The ``--json`` object of one image (px), decoded by ``curve`` (``--gamma``) before
    detection; an unreadable one is reported on stderr."""
    from skyhold.vision_pi.cameras import UnreadableFrame, read_image
    from skyhold.vision_pi.detector import detect
    from skyhold.vision_pi.input_curve import decode

    try:
        image = read_image(path)
    except UnreadableFrame as exc:
        print(f"skyhold vision detect: {exc}", file=sys.stderr)
        return {
            "path": path,
            "found": False,
            "u": None,
            "v": None,
            "radius": None,
            "reason": str(Reason.UNREADABLE),
        }
    det = detect(decode(image, curve), config)
    return {
        "path": path,
        "found": det.found,
        "u": _num(det.u),
        "v": _num(det.v),
        "radius": _num(det.radius),
        "reason": str(det.reason),
    }


def run_parser() -> cli_args.ArgumentParser:
    """The argument parser of ``skyhold vision [run]``."""
    from skyhold import bus

    p = cli_args.ArgumentParser(
        prog="skyhold vision",
        description="Camera -> sub-pixel target centre on the bus (vision/target, preview, "
        "status, heartbeat). `skyhold vision detect --help` for offline use.",
    )
    p.add_argument(
        "--camera",
        default="synthetic",
        help="synthetic | picamera2[:MODE] | opencv:N | video:PATH | folder:DIR "
        "(default: %(default)s)",
    )
    p.add_argument(
        "--mode-size",
        dest="sensor_mode",
        choices=tuple(SENSOR_MODES),
        default="2592x1944",
        help="OV5647 sensor mode (default: %(default)s)",
    )
    p.add_argument(
        "--focal-length-mm",
        type=positive_float,
        default=25.0,
        help="lens focal length, mm (default: %(default)s)",
    )
    p.add_argument(
        "--fps",
        type=positive_float,
        default=30.0,
        help="camera frame rate, Hz (default: %(default)s)",
    )
    p.add_argument("--loop", action="store_true", help="loop video files and folders")
    p.add_argument("--no-roi", action="store_true", help="always search the whole frame")
    p.add_argument(
        "--open-timeout-s",
        type=positive_float,
        default=5.0,
        metavar="S",
        help="a camera open() still pending after this long is a camera error "
        "(status camera_error, retried with back-off; a second open is not "
        "started while the first is outstanding), s (default: %(default)s)",
    )
    p.add_argument(
        "--read-timeout-s",
        type=positive_float,
        default=2.0,
        metavar="S",
        help="a frame read blocked for this long is a camera error (the camera "
        "is re-opened with back-off), s (default: %(default)s)",
    )
    p.add_argument(
        "--preview-hz",
        type=cli_args.non_negative_float,
        default=1.0,
        help="JPEG preview rate, Hz (default: %(default)s; 0 = off)",
    )
    p.add_argument(
        "--phase-deg",
        type=cli_args.finite_float,
        default=0.0,
        help="synthetic Moon phase angle, deg (0 full, 90 half)",
    )
    p.add_argument(
        "--static-yaw-mrad",
        type=cli_args.finite_float,
        default=0.0,
        help="synthetic Moon's yaw offset while no ground truth arrives, mrad",
    )
    p.add_argument(
        "--static-pitch-mrad",
        type=cli_args.finite_float,
        default=0.0,
        help="synthetic Moon's pitch offset while no ground truth arrives, mrad",
    )
    p.add_argument(
        "--max-frames", type=cli_args.positive_int, default=None, help="stop after N observations"
    )
    cli_args.add_verbosity(p, log_level_alias=True)
    _add_detector_arguments(p)
    bus.add_bus_arguments(p)
    return p


def run_main(argv: list[str]) -> int:
    """``skyhold vision [run]``: the service on the bus."""
    from skyhold import bus, sdnotify
    from skyhold.schemas import keys
    from skyhold.stop_signals import stop_on_signals

    p = run_parser()
    args = p.parse_args(argv)
    _check_detector_arguments(p, args)
    # the camera back-ends, the detector and its compiled kernels load only now: --help
    # and a bad flag answer at once
    from skyhold.vision_pi.cameras import CameraError, open_camera_spec, yaw_pitch_direction
    from skyhold.vision_pi.service import ROLE, VisionService
    from skyhold.vision_pi.synthetic_sky import SkyScene
    from skyhold.vision_pi.tracker import Tracker

    cli_args.setup_logging(args)
    model = CameraModel.for_mode(
        args.sensor_mode, focal_length_m=args.focal_length_mm * 1e-3, frame_rate_hz=args.fps
    )
    try:
        options = bus.options_from_args(args)
    except ValueError as exc:
        p.error(str(exc))
    with bus.Bus.open(options, ROLE) as b:
        latest = b.subscribe_latest(keys.EMULATOR_TRUTH)
        truth: list[Any] = []
        static = yaw_pitch_direction(args.static_yaw_mrad * 1e-3, args.static_pitch_mrad * 1e-3)

        def target() -> tuple[float, float, float] | None:
            msg = latest()
            if msg is not None:
                truth[:] = [msg]
            return tuple(truth[0].target_p) if truth else static

        try:
            camera = open_camera_spec(
                args.camera,
                model=model,
                target=target,
                loop=args.loop,
                scene=SkyScene(phase_angle=math.radians(args.phase_deg)),
            )
        except (ValueError, CameraError) as exc:
            print(f"skyhold vision: {exc}", file=sys.stderr)
            return 2
        publishers = {t.path: b.publisher(t) for t in ROLE.publishes}
        service = VisionService(
            camera,
            Tracker(_config(args), use_roi=not args.no_roi),
            lambda topic, msg: publishers[topic.path].put(msg),
            unit=b.unit,
            preview_hz=args.preview_hz,
            open_timeout_s=args.open_timeout_s,
            read_timeout_s=args.read_timeout_s,
            input_curve=args.gamma,
        )
        b.declare_alive()
        stop = threading.Event()
        stop_on_signals(stop)
        log.info(
            "vision: camera %s, %dx%d, %.1f urad/px, input curve %s",
            camera.name,
            model.width,
            model.height,
            model.rad_per_px * 1e6,
            args.gamma,
        )
        sdnotify.notify_ready(f"vision: camera {camera.name}")
        try:
            service.run(stop, args.max_frames)
        finally:
            sdnotify.notify_stopping()
    if service.frames == 0 and service.last_error:
        # --max-frames ended the run on camera errors alone: that is a failure, not a run
        print(f"skyhold vision: no frame was read: {service.last_error}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``skyhold vision``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "detect":
        return detect_main(args[1:])
    if args and args[0] == "run":
        args = args[1:]
    return run_main(args)
