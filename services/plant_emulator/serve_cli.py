"""`skyhold emulator serve`: its command line, set-up and shut-down.

The loop itself is :func:`skyhold.plant_emulator.realtime.serve`; the twin it steps is
:class:`~skyhold.plant_emulator.twin.Twin`; the serial port is
:class:`~skyhold.plant_emulator.serial_server.SerialServer`.
"""

from __future__ import annotations

import argparse
import gc
import logging
import math
import os
import sys
import threading
from collections.abc import Sequence
from typing import Any

from skyhold import bus, cli_args, sdnotify
from skyhold.plant_emulator.base_table import base_profile
from skyhold.plant_emulator.param_page import ParamPage
from skyhold.plant_emulator.plant_params import PRESET_HELP
from skyhold.plant_emulator.realtime import ROLE, serve
from skyhold.plant_emulator.serial_server import SerialServer
from skyhold.plant_emulator.twin import Twin
from skyhold.schemas.profiles import load_profile
from skyhold.stop_signals import stop_on_signals

log = logging.getLogger("skyhold.emulator")


def _serial_port(text: str) -> int:
    """A TCP port, 0 for any free one, or -1 for none."""
    if text.strip() == "-1":
        return -1
    return cli_args.tcp_port(allow_zero=True)(text)


def parser() -> cli_args.ArgumentParser:
    """The command-line parser of ``skyhold emulator serve``."""
    ap = cli_args.ArgumentParser(
        prog="skyhold emulator serve",
        description="Run the digital twin in real time behind the serial protocol "
        "(TCP and/or pty) and publish ground truth on the bus.",
    )
    ap.add_argument(
        "--host",
        default="127.0.0.1",
        help="TCP address to listen on (default: %(default)s; 0.0.0.0 for containers)",
    )
    ap.add_argument(
        "--port",
        type=_serial_port,
        default=5760,
        help="TCP port of the serial endpoint, 0 = any free one, -1 = none (default: %(default)s)",
    )
    ap.add_argument("--pty", action="store_true", help="also serve a pseudo-terminal")
    ap.add_argument(
        "--rate-hz",
        dest="rate",
        type=cli_args.positive_float,
        default=1000.0,
        metavar="HZ",
        help="firmware loop rate (Hz; default: %(default)s)",
    )
    cli_args.deprecated_alias(ap, "--rate", "--rate-hz", "rate", type=cli_args.positive_float)
    ap.add_argument(
        "--telemetry-hz",
        type=cli_args.positive_float,
        default=500.0,
        help="telemetry rate (Hz; 500 default, up to the loop rate)",
    )
    ap.add_argument(
        "--status-hz",
        type=cli_args.positive_float,
        default=10.0,
        help="status rate (Hz): the firmware core sends STATUS at 10 Hz, the only value",
    )
    ap.add_argument(
        "--truth-hz", type=cli_args.positive_float, default=100.0, help="ground-truth rate (Hz)"
    )
    ap.add_argument(
        "--base",
        default="none",
        help="base motion: none, car (a road, ~0.005 rad/s per axis at ~1 Hz), rough (a rough "
        "road, 0.05 rad/s peak), ship, sine:AXIS:FREQ_HZ:AMP_RAD_S, csv:PATH (default: none)",
    )
    ap.add_argument(
        "--target-offset",
        default="0.3,0.2",
        metavar="YAW,PITCH",
        help="target (Moon) direction from the initial LOS, deg (default: %(default)s)",
    )
    ap.add_argument(
        "--base-period",
        type=cli_args.positive_float,
        default=300.0,
        metavar="S",
        help="the base profile is tabulated for this long, then repeats",
    )
    ap.add_argument(
        "--base-start",
        choices=("calibrated", "now"),
        default="calibrated",
        help="start the base motion once the MCU's gyro calibration is done (a vehicle "
        "parked while the platform powers up), or at once (default: %(default)s)",
    )
    ap.add_argument(
        "--base-delay",
        type=cli_args.non_negative_float,
        default=0.0,
        metavar="S",
        help="start the base motion this long after --base-start (s; the batch runner "
        "`skyhold sim` starts it 1 s after the calibration; default: %(default)s)",
    )
    ap.add_argument(
        "--psi", type=cli_args.finite_float, default=0.0, help="initial yaw gimbal angle (deg)"
    )
    ap.add_argument(
        "--theta", type=cli_args.finite_float, default=0.0, help="initial pitch gimbal angle (deg)"
    )
    ap.add_argument("--preset", default="modeller", metavar="NAME|FILE", help=PRESET_HELP)
    ap.add_argument("--seed", type=cli_args.integer, default=0, help="noise and base-motion seed")
    cli_args.add_profile_argument(
        ap,
        "control profile (schemas/profiles.toml): its firmware parameters are set in "
        "the core at start, over the defaults or the --param-page (the profile's camera "
        "is the batch camera's; here the camera is the vision service)",
    )
    ap.add_argument(
        "--client-idle",
        type=cli_args.positive_float,
        default=2.0,
        metavar="S",
        help="replace a silent bridge after this long when another waits",
    )
    ap.add_argument(
        "--duration",
        type=cli_args.positive_float,
        default=None,
        metavar="S",
        help="stop after this long (default: run until SIGINT/SIGTERM)",
    )
    ap.add_argument(
        "--rt-priority",
        type=cli_args.rt_priority,
        default=0,
        metavar="N",
        help="run the loop thread SCHED_FIFO at priority N (1-99, needs CAP_SYS_NICE) so "
        "other processes cannot delay its ticks; 0 = normal scheduling (default)",
    )
    ap.add_argument(
        "--param-page",
        default=None,
        metavar="FILE",
        help="the emulated flash parameter page: loaded at start if it exists, written on "
        "SAVE_PARAMS (default: none, the page lives in memory and every start boots "
        "from the defaults)",
    )
    ap.add_argument("--no-bus", action="store_true", help="serial only, no Zenoh session")
    cli_args.add_verbosity(ap)
    bus.add_bus_arguments(ap)
    return ap


def realtime_priority(priority: int) -> bool:
    """Make the calling thread SCHED_FIFO at ``priority``; False (and a warning) if refused."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, ValueError, AttributeError) as exc:
        log.warning("--rt-priority %d refused (%s): normal scheduling", priority, exc)
        return False
    log.info("loop thread SCHED_FIFO priority %d", priority)
    return True


def twin_from_args(
    args: argparse.Namespace,
    base: Any,
    target_offset_deg: tuple[float, float],
    saved_page: bytes | None,
) -> Twin:
    """The twin ``serve`` steps, with the control profile's parameters set in its core."""
    yaw_deg, pitch_deg = target_offset_deg
    return Twin(
        args.rate,
        args.telemetry_hz,
        base,
        (math.radians(yaw_deg), math.radians(pitch_deg)),
        args.preset,
        args.seed,
        base_period_s=args.base_period,
        psi0=math.radians(args.psi),
        theta0=math.radians(args.theta),
        hold_base_until_calibrated=args.base_start == "calibrated",
        base_delay_s=args.base_delay,
        saved_page=saved_page,
        firmware_params=load_profile(args.profile).params,
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    args = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    cli_args.setup_logging(args)
    try:
        yaw_deg, pitch_deg = (float(x) for x in args.target_offset.split(","))
        base = base_profile(args.base, args.seed)
        if not 0 < args.telemetry_hz <= args.rate:
            raise ValueError("--telemetry-hz must be in (0, --rate-hz]")
        if args.status_hz != 10.0:
            raise ValueError("--status-hz: the firmware core sends STATUS at 10 Hz only")
        page = ParamPage(args.param_page)
        options = bus.options_from_args(args)
        twin = twin_from_args(args, base, (yaw_deg, pitch_deg), page.load())
    except (ValueError, KeyError, OSError) as exc:
        print(f"skyhold emulator serve: error: {exc}", file=sys.stderr)
        return 2
    profile = load_profile(args.profile)
    # on the log (stderr): stdout's first line is "serving tcp ..." for the scripts
    log.info(
        "profile %s: %d firmware parameter(s) set%s",
        profile.name,
        len(profile.params),
        f" ({', '.join(sorted(profile.params))})" if profile.params else "",
    )
    try:
        server = SerialServer(
            args.host, None if args.port < 0 else args.port, args.pty, args.client_idle
        )
    except OSError as exc:
        print(
            f"skyhold emulator serve: error: cannot listen on {args.host}:{args.port}: {exc}",
            file=sys.stderr,
        )
        return 1
    stop = threading.Event()
    stop_on_signals(stop)
    session = None if args.no_bus else bus.Bus.open(options, ROLE)
    try:
        if session is not None:
            session.declare_alive()
        twin.step()  # compile the numba kernels before serving
        # Everything built so far (modules, numba and llvmlite objects) lives as long as
        # the process: out of the collector's reach, a full collection no longer walks it
        # (one took ~10-20 ms, i.e. late ticks).
        gc.collect()
        gc.freeze()
        if args.rt_priority:
            realtime_priority(args.rt_priority)
        if server.tcp_port is not None:
            print(f"serving tcp {args.host}:{server.tcp_port}", flush=True)
        if server.pty_path is not None:
            print(f"serving pty {server.pty_path}", flush=True)
        sdnotify.notify_ready("emulator serving")
        jitter = serve(
            twin, server, session, options.unit, stop, args.truth_hz, args.duration, page
        )
        print(f"skyhold emulator: {jitter.summary()}", flush=True)
    finally:
        server.close()
        if session is not None:
            session.close()
    return 0
