"""Command shell: one command as a Zenoh query to the bridge, the MCU's ack as an Outcome."""

from __future__ import annotations

import time

from skyhold import bus
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.supervisor import commands
from skyhold.supervisor.roles import ROLE

#: pause between attempts while the session is still finding its peers (s)
RETRY_PAUSE_S = 0.05


def _ask(
    session: bus.Bus, unit: str, command: m.BusMessage, deadline: float, timeout_s: float
) -> commands.Outcome:
    """One command on an open session: the ack, or at ``deadline`` (monotonic s) the
    timeout outcome, which states ``timeout_s``.

    A freshly opened session may not have reached its peers yet, so a query that ends with
    no reply long before the deadline (no route to a queryable) is sent again; a query is
    only repeated when no bridge answered it, so a command is never acknowledged twice.
    """
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        ack = session.query(keys.BRIDGE_COMMAND, command, timeout_s=remaining)
        if ack is not None:
            return commands.from_ack(unit, command, ack)
        time.sleep(min(RETRY_PAUSE_S, max(0.0, deadline - time.monotonic())))
    return commands.from_timeout(unit, command, keys.BRIDGE_COMMAND.key(unit), timeout_s)


def send(options: bus.BusOptions, command: m.BusMessage, timeout_s: float) -> commands.Outcome:
    """Send ``command`` to ``options.unit``'s bridge and wait up to ``timeout_s`` for the ack
    (the session's opening included)."""
    deadline = time.monotonic() + timeout_s
    try:
        opened = bus.Bus.open(options, ROLE, wait_s=timeout_s)
    except bus.BusUnavailable:
        key = keys.BRIDGE_COMMAND.key(options.unit)
        return commands.from_timeout(options.unit, command, key, timeout_s)
    with opened as session:
        return _ask(session, options.unit, command, deadline, timeout_s)


def send_all(
    options: bus.BusOptions, batch: list[m.BusMessage], timeout_s: float
) -> list[commands.Outcome]:
    """Send ``batch`` in order over one session, each with ``timeout_s`` for its ack;
    stops at the first command that is not accepted (its outcome is the last one)."""
    if not batch:
        return []
    try:
        opened = bus.Bus.open(options, ROLE, wait_s=timeout_s)
    except bus.BusUnavailable:
        key = keys.BRIDGE_COMMAND.key(options.unit)
        return [commands.from_timeout(options.unit, batch[0], key, timeout_s)]
    outcomes: list[commands.Outcome] = []
    with opened as session:
        for command in batch:
            deadline = time.monotonic() + timeout_s
            outcomes.append(_ask(session, options.unit, command, deadline, timeout_s))
            if outcomes[-1].exit_code != commands.EXIT_OK:
                break
    return outcomes
