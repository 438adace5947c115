"""Live status shell: every message of the unit into :class:`UnitStatus`, shown on a timer."""

from __future__ import annotations

import sys
import threading
from pathlib import Path
from typing import TextIO

from skyhold import bus, cli_args
from skyhold.schemas import keys
from skyhold.steady_clock import steady_wall_ns
from skyhold.supervisor.catalog import MessageCatalog
from skyhold.supervisor.roles import ROLE
from skyhold.supervisor.status import UnitStatus, render

CLEAR = "\x1b[H\x1b[J"  #: cursor home + clear screen (ANSI)


def watch(
    options: bus.BusOptions,
    stop: threading.Event,
    *,
    once: bool = False,
    json_target: Path | str | None = None,
    refresh_hz: float = 4.0,
    wait_s: float = 1.5,
    out: TextIO = sys.stdout,
) -> int:
    """Show the unit's status until ``stop`` (or once after ``wait_s`` of listening).

    ``json_target``: ``-`` prints one JSON object per refresh instead of the text view;
    a file is replaced by the latest status at each refresh (and the text view shown).
    Returns 0, or 3 with ``once`` if nothing at all was heard from the unit (1 if the
    JSON file cannot be written).
    """
    to_stdout = cli_args.is_stdout(json_target)
    to_file = json_target is not None and not to_stdout
    state = UnitStatus(options.unit)
    lock = threading.Lock()
    catalog = MessageCatalog()
    heard = threading.Event()

    def on_raw(raw: bus.RawSample) -> None:
        if raw.schema is None:
            return
        try:
            msg = catalog.decode_struct(raw.schema, raw.payload)
        except ValueError:
            return
        with lock:
            state.update(msg, raw.receive_ns)
        heard.set()

    def show(live: bool) -> None:
        """Print the state once (``live``: a full-screen refresh) and rewrite the file."""
        with lock:
            now = steady_wall_ns()
            snapshot = state.to_dict(now)
            if to_stdout:
                text = cli_args.json_text(snapshot, indent=None)
            elif live:
                text = CLEAR + render(state, now) + "\n(Ctrl-C to quit)"
            else:
                text = render(state, now)
        print(text, file=out, flush=True)
        if to_file:
            cli_args.json_output(json_target, snapshot)

    try:
        opened = bus.Bus.open(options, ROLE, wait_s=wait_s if once else None)
    except bus.BusUnavailable as exc:
        print(f"skyhold supervisor status: {exc}", file=sys.stderr)
        return 3
    with opened as session:
        session.subscribe_raw(keys.unit_wildcard(options.unit), on_raw)
        try:
            if once:
                stop.wait(wait_s)
                show(live=False)
                if not heard.is_set():
                    print(
                        f"nothing heard from unit {options.unit!r} in {wait_s:g} s",
                        file=sys.stderr,
                    )
                    return 3
                return 0
            period = 1.0 / refresh_hz
            while not stop.is_set():
                show(live=True)
                stop.wait(period)
        except OSError as exc:
            print(
                f"skyhold supervisor status: cannot write {json_target}: {exc.strerror or exc}",
                file=sys.stderr,
            )
            return 1
    return 0
