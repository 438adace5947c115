"""``skyhold supervisor ...``: commands, recording, live status, analysis and replay."""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from skyhold import bus, cli_args
from skyhold.cli_args import output_dir, positive_float
from skyhold.schemas import messages as m
from skyhold.supervisor import commands

DEFAULT_TIMEOUT_S = 2.0
#: seconds after entering track from which the settled figures count (as the demo's)
DEFAULT_SETTLE_S = 2.0


def _bus_parent() -> cli_args.ArgumentParser:
    parent = cli_args.ArgumentParser(add_help=False)
    bus.add_bus_arguments(parent)
    cli_args.add_verbosity(parent)
    return parent


def _command_parent() -> cli_args.ArgumentParser:
    parent = cli_args.ArgumentParser(add_help=False)
    parent.add_argument(
        "--timeout",
        type=positive_float,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help="seconds to wait for the MCU's acknowledgement (default: %(default)s)",
    )
    cli_args.add_json_argument(parent, "the outcome (one object)", bare=True)
    return parent


def _action(
    sub: Any, name: str, text: str, parents: list[cli_args.ArgumentParser], more: str = ""
) -> cli_args.ArgumentParser:
    """A subcommand with ``text`` as its one-line help and, with ``more``, its description."""
    description = text[0].upper() + text[1:] + "." + (f" {more}" if more else "")
    parser: cli_args.ArgumentParser = sub.add_parser(
        name, parents=parents, help=text, description=description
    )
    return parser


_ACK = (
    "Sent to the bridge, which waits for the MCU's acknowledgement: exit 0 accepted, "
    "1 rejected (with the reason), 3 no answer."
)


def build_parser() -> cli_args.ArgumentParser:
    busp, cmdp = _bus_parent(), _command_parent()
    parser = cli_args.ArgumentParser(
        prog="skyhold supervisor",
        description="Command a skyhold unit, record its bus to MCAP, watch it live, analyse "
        "and replay recordings. Commands wait for the MCU's acknowledgement and exit 0 "
        "(accepted), 1 (rejected, with the reason), 3 (no answer: timeout naming the unit).",
    )
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")

    for mode, text in (
        ("idle", "motors off, loops idle"),
        ("stabilise", "hold the line of sight inertially (rate loops)"),
        ("track", "track the target seen by the camera"),
    ):
        _action(sub, mode, f"set mode {mode}: {text}", [busp, cmdp], _ACK)
    for name, what, unit in (
        ("position", "manual gimbal angles", "rad (deg with --deg)"),
        ("rate", "LOS rate setpoint in stabilise mode", "rad/s (deg/s with --deg)"),
    ):
        p = _action(sub, name, f"{what}, {unit}", [busp, cmdp], _ACK)
        p.add_argument("yaw", type=cli_args.finite_float, help=f"yaw, {unit}")
        p.add_argument("pitch", type=cli_args.finite_float, help=f"pitch, {unit}")
        p.add_argument("--deg", action="store_true", help="values are in degrees")

    _action(
        sub,
        "calibrate",
        "re-run the gyro bias calibration (in idle only; keep the platform still)",
        [busp, cmdp],
        _ACK,
    )
    pp = _action(sub, "param", "read, write or save firmware parameters", [])
    psub = pp.add_subparsers(dest="param_action", required=True, metavar="get|set|list|save|apply")
    g = _action(psub, "get", "read one parameter", [busp, cmdp], _ACK)
    g.add_argument("name")
    s = _action(psub, "set", "write one parameter (bounds checked)", [busp, cmdp], _ACK)
    s.add_argument("name")
    s.add_argument("value", type=cli_args.finite_float, help="new value, in the parameter's unit")
    _action(psub, "list", "read every parameter", [busp, cmdp], _ACK)
    ap_ = _action(
        psub,
        "apply",
        "put the firmware on a control profile (paper or skyhold)",
        [busp, cmdp],
        "Sets every parameter a control profile names (schemas/profiles.toml), one "
        "acknowledged SET each, in an order that never runs the aided tracking gains "
        "without gyro aiding; stops at the first refusal. RAM only: `param save` (in "
        "idle) keeps them over a reset. Best done in idle or stabilise. Exit 0 when every "
        "SET was accepted.",
    )
    cli_args.add_profile_argument(ap_, "control profile", positional=True)
    _action(
        psub,
        "save",
        "write the parameters in force to the MCU's flash (in idle only); "
        "they are loaded at the next boot",
        [busp, cmdp],
        _ACK,
    )

    r = _action(
        sub,
        "record",
        "record every topic of the unit to MCAP",
        [busp],
        "Stops on SIGINT/SIGTERM or after --duration, finishes the file and prints a "
        "summary (messages, drops and invalid samples per topic).",
    )
    r.add_argument("--out", type=Path, default=Path("."), metavar="DIR", help="output folder")
    r.add_argument("--name", help="file name without .mcap (default: skyhold-UNIT-TIME)")
    r.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds")
    r.add_argument(
        "--split-mb",
        type=cli_args.non_negative_float,
        default=0.0,
        metavar="MB",
        help="new file every MB",
    )
    r.add_argument(
        "--split-s",
        type=cli_args.non_negative_float,
        default=0.0,
        metavar="S",
        help="new file every S s",
    )
    cli_args.add_json_argument(r, "the summary")
    cli_args.deprecated_alias(r, "--summary-json", "--json", "json", type=cli_args.json_target)

    st = _action(
        sub,
        "status",
        "live terminal view of the unit",
        [busp],
        "Link state, mode, gimbal angles, rates, tracking error, vision and heartbeats; "
        "anything silent for 2 s is marked stale. --once listens --wait seconds and prints "
        "once (exit 3 if nothing was heard). --json - prints one JSON object per refresh; "
        "--json FILE keeps FILE replaced by the latest one.",
    )
    st.add_argument("--once", action="store_true", help="listen briefly, print once, exit")
    cli_args.add_json_argument(st, "the status", bare=True)
    st.add_argument(
        "--rate-hz",
        type=positive_float,
        default=4.0,
        metavar="HZ",
        help="refresh rate, Hz (default: %(default)s)",
    )
    cli_args.deprecated_alias(st, "--rate", "--rate-hz", "rate_hz", type=positive_float)
    st.add_argument(
        "--wait", type=positive_float, default=1.5, metavar="S", help="listen time of --once"
    )

    lv = _action(
        sub,
        "live",
        "Foxglove live view (WebSocket server)",
        [busp],
        "Relays the unit's topics and the gimbal's pose to Foxglove over a WebSocket "
        "(docs/supervisor.md names the clients that connect).",
    )
    lv.add_argument(
        "--host", default="127.0.0.1", help="address to serve on (default: %(default)s)"
    )
    lv.add_argument(
        "--port",
        type=cli_args.tcp_port(),
        default=8765,
        help="TCP port, 0 = any free one (default: %(default)s)",
    )

    a = _action(
        sub,
        "analyze",
        "BMI, jitter, tracking error, step response of a run",
        [],
        "Reads a recording (a damaged one up to the damage), prints the figures; "
        "docs/supervisor.md defines them. Exits 3 if the file holds no telemetry, "
        "ground truth or target message to analyse.",
    )
    a.add_argument("mcap", type=Path, metavar="RUN.mcap")
    cli_args.add_json_argument(a, "the figures")
    a.add_argument("--plots", type=output_dir, metavar="DIR", help="write PNG plots here")
    a.add_argument(
        "--settle",
        type=cli_args.non_negative_float,
        default=DEFAULT_SETTLE_S,
        metavar="S",
        help="also score the true error and the jitter from S s after entering track, "
        "as `skyhold demo --settle` does (default: %(default)s)",
    )
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    cli_args.add_verbosity(a)

    rp = _action(
        sub,
        "replay",
        "play a recording back onto the bus",
        [busp],
        "Publishes each recorded sample under its original key and schema, paced by its "
        "receive time / --speed.",
    )
    rp.add_argument("mcap", type=Path, metavar="RUN.mcap")
    rp.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        help="1 = real time, N = N times faster",
    )
    rp.add_argument(
        "--wait-peer",
        type=cli_args.non_negative_float,
        default=5.0,
        metavar="S",
        help="wait up to S s for a peer or router before the first sample, so nothing is "
        "sent to nobody; then replay anyway with a warning (default: %(default)s)",
    )
    return parser


def _command(args: argparse.Namespace, stamp_ns: int) -> m.BusMessage:
    action = args.action
    if action in ("idle", "stabilise", "track"):
        return commands.set_mode(action, stamp_ns)
    if action == "position":
        return commands.set_position(args.yaw, args.pitch, args.deg, stamp_ns)
    if action == "rate":
        return commands.set_rate(args.yaw, args.pitch, args.deg, stamp_ns)
    if action == "calibrate":
        return commands.calibrate_gyro(stamp_ns)
    if action == "param":
        if args.param_action == "get":
            return commands.param_get(args.name, stamp_ns)
        if args.param_action == "set":
            return commands.param_set(args.name, args.value, stamp_ns)
        if args.param_action == "save":
            return commands.save_params(stamp_ns)
        return commands.param_list(stamp_ns)
    raise ValueError(f"not a command: {action}")


def _run_apply(args: argparse.Namespace, options: bus.BusOptions) -> int:
    """``param apply PROFILE``: one acknowledged SET per parameter, stop at a refusal."""
    from skyhold.supervisor import command_client

    stamp = m.now_ns()
    batch: list[m.BusMessage] = [
        commands.param_set(n, v, stamp) for n, v in commands.profile_settings(args.profile)
    ]
    outcomes = command_client.send_all(options, batch, args.timeout)
    code = outcomes[-1].exit_code if outcomes else commands.EXIT_OK
    record = {
        "unit": options.unit,
        "profile": args.profile,
        "applied": sum(o.exit_code == commands.EXIT_OK for o in outcomes),
        "of": len(batch),
        "results": [o.record for o in outcomes],
    }
    if not cli_args.is_stdout(args.json):
        for o in outcomes:
            print(o.text, file=sys.stdout if o.exit_code == commands.EXIT_OK else sys.stderr)
        done = f"profile {args.profile}: {record['applied']} of {len(batch)} parameters set"
        print(done, file=sys.stdout if code == commands.EXIT_OK else sys.stderr)
    try:
        cli_args.json_output(args.json, record, indent=None if cli_args.is_stdout(args.json) else 2)
    except OSError as exc:
        print(f"skyhold supervisor: cannot write {args.json}: {exc.strerror}", file=sys.stderr)
        return 1
    return code


def _run_command(args: argparse.Namespace, options: bus.BusOptions) -> int:
    from skyhold.supervisor import command_client

    if getattr(args, "param_action", None) == "apply":
        return _run_apply(args, options)

    try:
        command = _command(args, m.now_ns())
    except Exception as exc:  # msgspec enforces the bounds when the Struct is built
        print(f"skyhold supervisor: {exc}", file=sys.stderr)
        return commands.EXIT_USAGE
    outcome = command_client.send(options, command, args.timeout)
    if cli_args.is_stdout(args.json):
        cli_args.json_output(args.json, outcome.record, indent=None)
        return outcome.exit_code
    stream = sys.stdout if outcome.exit_code == commands.EXIT_OK else sys.stderr
    print(outcome.text, file=stream)
    try:
        cli_args.json_output(args.json, outcome.record)
    except OSError as exc:
        print(f"skyhold supervisor: cannot write {args.json}: {exc.strerror}", file=sys.stderr)
        return 1
    return outcome.exit_code


def _run_record(args: argparse.Namespace, options: bus.BusOptions) -> int:
    from skyhold.supervisor import record_service
    from skyhold.supervisor.recorder import RecorderError

    stop = threading.Event()
    record_service.install_stop_signals(stop)
    try:
        summary = record_service.record(
            options,
            args.out,
            args.name or record_service.default_name(options.unit),
            stop,
            duration_s=args.duration,
            split_bytes=int(args.split_mb * 1e6),
            split_s=args.split_s,
        )
    except RecorderError as exc:
        print(f"skyhold supervisor record: {exc}", file=sys.stderr)
        return 1
    print(summary.to_text(), file=cli_args.text_stream(args.json))
    try:
        cli_args.json_output(args.json, summary.to_dict())
    except OSError as exc:
        print(f"skyhold supervisor record: cannot write {args.json}: {exc.strerror}",
              file=sys.stderr)  # fmt: skip
        return 1
    return 0


def _run_status(args: argparse.Namespace, options: bus.BusOptions) -> int:
    from skyhold.supervisor import record_service, status_service

    stop = threading.Event()
    record_service.install_stop_signals(stop)
    return status_service.watch(
        options, stop, once=args.once, json_target=args.json, refresh_hz=args.rate_hz,
        wait_s=args.wait,
    )  # fmt: skip


def _run_live(args: argparse.Namespace, options: bus.BusOptions) -> int:
    from skyhold.supervisor import foxglove_view, record_service

    stop = threading.Event()
    record_service.install_stop_signals(stop)

    def ready(port: int) -> None:
        print(foxglove_view.describe(args.host, port), flush=True)

    return foxglove_view.serve(options, stop, host=args.host, port=args.port, on_ready=ready)


def _check_param_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``param get|set NAME [VALUE]``: the name and value against schemas/params.toml, the
    table the firmware is built from, before anything is sent (argparse exits with 2)."""
    if args.action != "param" or args.param_action not in ("get", "set"):
        return
    import difflib

    from skyhold.schemas.params import load_params

    table = load_params()
    name: str = args.name
    if name not in table:
        close = difflib.get_close_matches(name, list(table), n=3, cutoff=0.6)
        hint = f"; did you mean {' or '.join(close)}?" if close else ""
        parser.error(f"unknown parameter {name!r}{hint} (`param list` reads them all)")
    if args.param_action == "set":
        reason = table[name].check(args.value)
        if reason is not None:
            parser.error(f"param set {name} {args.value:g}: {reason}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``skyhold supervisor``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    _check_param_arguments(parser, args)
    cli_args.setup_logging(args)
    if args.action == "analyze":
        from skyhold.supervisor import analyze_cli

        return analyze_cli.run(args)
    try:
        options = bus.options_from_args(args)
    except ValueError as exc:
        parser.error(str(exc))
    if args.action == "record":
        return _run_record(args, options)
    if args.action == "status":
        return _run_status(args, options)
    if args.action == "live":
        return _run_live(args, options)
    if args.action == "replay":
        from skyhold.supervisor import replay

        return replay.run(args, options)
    return _run_command(args, options)
