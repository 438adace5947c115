"""`skyhold bridge`: serial frames <-> bus, for the STM32 or the emulator."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from skyhold import bus, cli_args
from skyhold.mcu_bridge.bridge import DEFAULT_BAUD, DEFAULT_PORT, BridgeConfig


def batch_span(text: str) -> float:
    """``--telemetry-batch``: 0 (off) up to 1 s (a longer batch would starve live views)."""
    value = cli_args.non_negative_float(text)
    if value > 1.0:
        raise argparse.ArgumentTypeError(f"at most 1 s, got {text}")
    return value


def parser() -> cli_args.ArgumentParser:
    """The command-line parser."""
    ap = cli_args.ArgumentParser(
        prog="skyhold bridge",
        description="Bridge the MCU's serial link to the Zenoh bus: telemetry, status and "
        "link statistics out; targets, commands (acknowledged by the MCU) and heartbeats in. "
        "Reconnects on its own when the port vanishes or the peer restarts.",
    )
    ap.add_argument(
        "--port",
        "-p",
        default=DEFAULT_PORT,
        help="pyserial URL: a device (/dev/ttyACM0), socket://HOST:PORT (the "
        "emulator), loop:// (default: %(default)s)",
    )
    ap.add_argument(
        "--baud",
        "-b",
        type=cli_args.positive_int,
        default=DEFAULT_BAUD,
        help="baud rate, 8N1 (default: %(default)s)",
    )
    ap.add_argument(
        "--ack-timeout",
        type=cli_args.positive_float,
        default=0.5,
        metavar="S",
        help="wait this long for the MCU's answer to a command (default: %(default)s s)",
    )
    ap.add_argument(
        "--target-max-age",
        type=cli_args.positive_float,
        default=0.2,
        metavar="S",
        help="drop targets older than this since capture (default: %(default)s s)",
    )
    ap.add_argument(
        "--heartbeat-hz",
        type=cli_args.positive_float,
        default=4.0,
        help="heartbeats to the MCU (default: %(default)s Hz, >= 2)",
    )
    ap.add_argument(
        "--link-hz",
        type=cli_args.positive_float,
        default=2.0,
        help="LinkStatus publication rate (default: %(default)s Hz, >= 1)",
    )
    ap.add_argument(
        "--retry-max",
        type=cli_args.positive_float,
        default=2.0,
        metavar="S",
        help="longest reconnect back-off (default: %(default)s s)",
    )
    ap.add_argument(
        "--silence-timeout",
        type=cli_args.positive_float,
        default=3.0,
        metavar="S",
        help="reopen the port after this long without a valid frame (default: %(default)s s)",
    )
    ap.add_argument(
        "--alive-check",
        type=cli_args.non_negative_float,
        default=1.0,
        metavar="S",
        help="hold a provisional liveliness token and look for other bridges on the unit "
        "this long before starting (default: %(default)s s)",
    )
    ap.add_argument(
        "--telemetry-batch",
        type=batch_span,
        default=0.01,
        metavar="S",
        help="publish telemetry in batches spanning at most this long, one bus sample each "
        "(subscribers still get one message per frame); 0: one sample per frame "
        "(default: %(default)s s)",
    )
    cli_args.add_verbosity(ap)
    bus.add_bus_arguments(ap)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code (3: another bridge serves the unit)."""
    args = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    cli_args.setup_logging(args)
    if args.heartbeat_hz < 2.0 or args.link_hz < 1.0:
        print(
            "skyhold bridge: error: --heartbeat-hz must be >= 2 and --link-hz >= 1", file=sys.stderr
        )
        return 2
    if not 0.0 <= args.telemetry_batch <= 1.0:
        print("skyhold bridge: error: --telemetry-batch must be in 0..1 s", file=sys.stderr)
        return 2
    try:
        options = bus.options_from_args(args)
    except ValueError as exc:
        print(f"skyhold bridge: error: {exc}", file=sys.stderr)
        return 2
    config = BridgeConfig(
        port=args.port,
        baud=args.baud,
        heartbeat_hz=args.heartbeat_hz,
        ack_timeout_s=args.ack_timeout,
        target_max_age_s=args.target_max_age,
        retry_max_s=args.retry_max,
        silence_timeout_s=args.silence_timeout,
        telemetry_batch_s=args.telemetry_batch,
    )
    from skyhold.mcu_bridge import service

    return service.run(options, config, link_hz=args.link_hz, alive_check_s=args.alive_check)
