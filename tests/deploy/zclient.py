"""A tiny Zenoh client for the deploy tests: one action per process, one line per event.

usage: python zclient.py [--config F] [--cfg KEY:VALUE]... ACTION KEY [PAYLOAD]
  sub KEY             print ``SAMPLE <key> <payload>`` for every sample
  queryable KEY       print ``QUERY <key> <payload>`` and reply ``ack:<payload>``
  put KEY PAYLOAD     put ``PAYLOAD-<i>`` every --period s, --count times (0: forever)
  get KEY PAYLOAD     query --count times; print ``REPLY <payload>`` or ``NOREPLY``
Prints ``READY`` once declared; ``OPEN-FAILED <error>`` and exit 3 if it cannot connect.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from typing import Any


def _config(args: argparse.Namespace) -> Any:
    import zenoh

    conf = zenoh.Config.from_file(args.config) if args.config else zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    for item in args.cfg:
        key, _, value = item.partition(":")
        conf.insert_json5(key, value)
    return conf


def main(argv: list[str] | None = None) -> int:
    """Run one action until done or SIGTERM/SIGINT."""
    p = argparse.ArgumentParser()
    p.add_argument("--config")
    p.add_argument("--cfg", action="append", default=[])
    p.add_argument("--count", type=int, default=0)
    p.add_argument("--period", type=float, default=0.1)
    p.add_argument("action", choices=["sub", "queryable", "put", "get"])
    p.add_argument("key")
    p.add_argument("payload", nargs="?", default="x")
    args = p.parse_args(argv)
    import zenoh

    zenoh.init_log_from_env_or("error")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())

    def say(line: str) -> None:
        print(line, flush=True)

    try:
        session: Any = zenoh.open(_config(args))
    except Exception as exc:
        say(f"OPEN-FAILED {exc}")
        return 3
    keep: list[Any] = []
    if args.action == "sub":
        keep.append(
            session.declare_subscriber(
                args.key, lambda s: say(f"SAMPLE {s.key_expr} {s.payload.to_string()}")
            )
        )
    elif args.action == "queryable":

        def on_query(q: Any) -> None:
            body = q.payload.to_string() if q.payload is not None else ""
            say(f"QUERY {q.key_expr} {body}")
            q.reply(q.key_expr, f"ack:{body}")

        keep.append(session.declare_queryable(args.key, on_query))
    say(f"READY {json.dumps([str(z) for z in session.info.routers_zid()])}")
    i = 0
    while not stop.is_set() and (args.count == 0 or i < args.count):
        if args.action == "put":
            session.put(args.key, f"{args.payload}-{i}")
        elif args.action == "get":
            replies = [r for r in session.get(args.key, payload=f"{args.payload}-{i}", timeout=1.0)]
            oks = [r.ok.payload.to_string() for r in replies if r.ok is not None]
            say(f"REPLY {oks[0]}" if oks else "NOREPLY")
        else:
            stop.wait(0.2)
            continue
        i += 1
        stop.wait(args.period)
    if args.action in ("sub", "queryable") or args.count == 0:
        stop.wait()
    say("DONE")
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
