"""`skyhold router`: a Zenoh router in-process, for hosts without ``zenohd``.

Takes the common bus flags (``--mode router|peer``, ``--listen``, ``--connect``,
``--config``, ``--cfg``, ``--unit`` and their environment variables, see
:func:`build_parser`), prints one ``listening on <locator>`` line per bound locator
(port 0 resolved), tells systemd it is ready, and stops cleanly on SIGINT or SIGTERM.
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Sequence
from typing import Any

from skyhold import bus, cli_args, sdnotify
from skyhold.stop_signals import stop_on_signals

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def build_parser() -> cli_args.ArgumentParser:
    """The router's command line: the bus flags every skyhold service takes, and -v/-q."""
    p = cli_args.ArgumentParser(
        prog="skyhold router",
        description="A Zenoh router in-process, for hosts without zenohd: the services of "
        "other hosts connect to it as clients. Takes the bus flags of every service "
        f"(--listen defaults to {DEFAULT_LISTEN} when neither the flag, SKYHOLD_LISTEN nor "
        "the config sets one). SKYHOLD_MODE applies only as router or peer and "
        "SKYHOLD_CONNECT not at all: in a host's skyhold.env they tell the router's "
        "clients how to reach it; --connect joins another router.",
    )
    bus.add_bus_arguments(p, modes=("router", "peer"), default_mode="router", connect_env="")
    p.add_argument(
        "--scouting",
        action="store_true",
        help="keep multicast scouting on (off by default: explicit endpoints)",
    )
    cli_args.add_verbosity(p)
    return p


def make_config(options: bus.BusOptions, scouting: bool = False) -> Any:
    """Map the bus options onto a router's ``zenoh.Config`` (flags override the file)."""
    import zenoh

    conf = zenoh.Config.from_file(options.config) if options.config else zenoh.Config()
    conf.insert_json5("mode", json.dumps(options.mode))
    if options.listen:
        conf.insert_json5("listen/endpoints", json.dumps(options.listen))
    elif not json.loads(conf.get_json("listen/endpoints") or "[]"):
        conf.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN]))
    if options.connect:
        conf.insert_json5("connect/endpoints", json.dumps(options.connect))
    if not scouting:
        conf.insert_json5("scouting/multicast/enabled", "false")
    for item in options.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"--cfg expects KEY:VALUE, got {item!r}")
        conf.insert_json5(key, value)
    # Read-only admin space: lets this process report the ports it really bound.
    conf.insert_json5("adminspace/enabled", "true")
    return conf


def bound_locators(session: Any, fallback: list[str]) -> list[str]:
    """The locators the router listens on, from its own admin space."""
    try:
        for reply in session.get(f"@/{session.info.zid()}/router", timeout=2.0):
            if reply.ok is not None:
                locators = json.loads(reply.ok.payload.to_string()).get("locators", [])
                if locators:
                    return [str(x) for x in locators]
    except Exception:  # admin space refused or unreadable: report the configuration
        pass
    return fallback


#: Longest wait for the Zenoh session to close on a stop (s); a stop must not hang.
CLOSE_TIMEOUT_S = 3.0


def _close_bounded(session: Any, timeout_s: float) -> None:
    """Close ``session`` but give up after ``timeout_s`` (s) with a warning."""
    closer = threading.Thread(target=session.close, name="zenoh-close", daemon=True)
    closer.start()
    closer.join(timeout_s)
    if closer.is_alive():
        print(
            f"skyhold router: session did not close within {timeout_s:g} s; exiting anyway",
            file=sys.stderr,
            flush=True,
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the router until SIGINT/SIGTERM; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        options = bus.options_from_args(args, connect_env="")
        for item in options.cfg:
            if not item.partition(":")[0] or ":" not in item:
                raise ValueError(f"--cfg expects KEY:VALUE, got {item!r}")
    except ValueError as exc:
        parser.error(str(exc))
    cli_args.setup_logging(args)
    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()

    restore = stop_on_signals(stop)
    try:
        try:
            conf = make_config(options, args.scouting)
            configured = json.loads(conf.get_json("listen/endpoints") or "[]")
            session: Any = zenoh.open(conf)
        except Exception as exc:  # zenoh raises its own error type on a bad config or port
            print(f"skyhold router: cannot start: {bus.zenoh_error_text(exc)}", file=sys.stderr)
            return 1
        try:
            print(f"skyhold router {options.unit}: zid {session.info.zid()}", flush=True)
            for locator in bound_locators(session, configured):
                print(f"listening on {locator}", flush=True)
            sdnotify.notify_ready(status="routing")
            watchdog = sdnotify.Watchdog()
            tick = min(watchdog.interval_s or 1.0, 1.0)
            while not stop.wait(tick):
                watchdog.kick()
            sdnotify.notify_stopping()
        finally:
            _close_bounded(session, CLOSE_TIMEOUT_S)
        print("skyhold router: stopped", flush=True)
        return 0
    finally:
        restore()


if __name__ == "__main__":
    raise SystemExit(main())
