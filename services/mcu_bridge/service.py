"""The bridge service: the :class:`~skyhold.mcu_bridge.bridge.Bridge` engine on the bus.

Publishes telemetry, MCU status, link status (2 Hz), acks and a heartbeat (1 Hz); serves
``bridge/command``; forwards ``vision/target``.

One bridge per unit. Each bridge first declares a provisional liveliness token
``skyhold/<unit>/bridge/alive/start-<start_ns>-<zid>`` and listens for ``--alive-check`` s;
if another bridge's token then ranks before its own (:attr:`keys.AliveToken.rank`:
running before starting, then earlier start, then zid) it exits with
:data:`EXIT_DUPLICATE` without touching the port. Otherwise it declares
``.../alive/run-<start_ns>-<zid>`` and starts; while it runs, a running token that ranks
before its own (two bridges that could not see each other when they started) stops it
with the same exit code, but only once that rival has proved to be a live bridge: its
heartbeat on ``bridge/heartbeat``, carrying its instance, was seen within
:data:`PROOF_WINDOW_S`. A token alone (a forged one, or a bare unranked
``.../bridge/alive``) never stops a running bridge; unranked tokens are ignored with a
warning. A running bridge outranks every starting one whatever the clocks say, so a
newcomer never displaces it; clocks only pick the winner among bridges that start together
or meet after a network split.

Health: the engine's reader and writer, the target intake and the command worker run
under the session's :class:`~skyhold.health.Health`; when one dies the heartbeat says
``failed`` with the reason and the bridge exits with :data:`~skyhold.health.EXIT_FAILED`.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime

from skyhold import bus, sdnotify
from skyhold.health import EXIT_FAILED
from skyhold.mcu_bridge.bridge import Bridge, BridgeConfig, Sinks
from skyhold.mcu_bridge.port import PortFactory, open_port
from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.stop_signals import stop_on_signals

log = logging.getLogger("skyhold.bridge")

ROLE = keys.Role(
    service="bridge",
    publishes=(
        keys.BRIDGE_TELEMETRY,
        keys.BRIDGE_MCU_STATUS,
        keys.BRIDGE_LINK,
        keys.BRIDGE_ACKS,
        keys.BRIDGE_HEARTBEAT,
    ),
    subscribes=(keys.VISION_TARGET, keys.BRIDGE_HEARTBEAT),
    serves=(keys.BRIDGE_COMMAND,),
)

#: Exit code when another bridge serves the unit (or ranks before this one).
EXIT_DUPLICATE = 3
#: A running bridge yields to a better-ranked running token only if that instance's
#: heartbeat was seen within this window (s; heartbeats come at 1 Hz).
PROOF_WINDOW_S = 5.0


class DuplicateBridge(RuntimeError):
    """Another bridge's liveliness token on this unit ranks before this bridge's."""


class Rivals:
    """The other bridges' liveliness tokens on the unit, ranked against this bridge's own.

    Fed by :meth:`bus.Bus.watch_alive` (Zenoh's thread); thread-safe.
    """

    def __init__(
        self, own: keys.AliveToken, monotonic: Callable[[], float] = time.monotonic
    ) -> None:
        self.own = own
        self._mono = monotonic
        #: instance -> monotonic time of its latest bridge heartbeat
        self._heard: dict[str, float] = {}
        self.ignored: list[str] = []  #: unranked tokens seen (ignored)
        #: The first token that ranked before :attr:`own` once armed (see :meth:`arm`).
        self.outranked_by: keys.AliveToken | None = None
        self._tokens: dict[str, keys.AliveToken] = {}
        self._lock = threading.Lock()
        self._on_outranked: Callable[[], None] | None = None

    def _first_locked(self, *, proven: bool = False) -> keys.AliveToken | None:
        now = self._mono()
        ahead = [
            t
            for t in self._tokens.values()
            if t.rank < self.own.rank
            and (not proven or now - self._heard.get(t.instance, -1e18) <= PROOF_WINDOW_S)
        ]
        return min(ahead, key=lambda t: t.rank) if ahead else None

    def first(self) -> keys.AliveToken | None:
        """The best-ranked live token that ranks before :attr:`own`, or None."""
        with self._lock:
            return self._first_locked()

    def update(self, token: keys.AliveToken, alive: bool) -> None:
        """A token appeared (``alive``) or went away. Unranked tokens are ignored."""
        if not token.zid:
            if alive and token.key not in self.ignored:
                self.ignored.append(token.key)
                log.warning(
                    "ignoring the unranked liveliness token %s (no instance: an older bridge "
                    "or not a bridge at all)",
                    token.key,
                )
            return
        with self._lock:
            if alive:
                self._tokens[token.key] = token
            else:
                self._tokens.pop(token.key, None)
            fire = self._check_locked()
        if fire is not None:
            fire()

    def heard(self, instance: str) -> None:
        """A bridge heartbeat from ``instance`` arrived: that instance proves it runs."""
        if not instance or instance == self.own.instance:
            return
        with self._lock:
            self._heard[instance] = self._mono()
            fire = self._check_locked()
        if fire is not None:
            fire()

    def arm(self, own: keys.AliveToken, on_outranked: Callable[[], None]) -> None:
        """Rank against ``own`` (the running token) and call ``on_outranked`` once if a
        running token ranks before it and its instance proves to be a live bridge (its
        heartbeat within :data:`PROOF_WINDOW_S`), now or later."""
        with self._lock:
            self.own = own
            self._on_outranked = on_outranked
            fire = self._check_locked()
        if fire is not None:
            fire()

    def _check_locked(self) -> Callable[[], None] | None:
        if self._on_outranked is None or self.outranked_by is not None:
            return None
        self.outranked_by = self._first_locked(proven=True)
        return self._on_outranked if self.outranked_by is not None else None


def describe(token: keys.AliveToken) -> str:
    """A rival bridge for a log line: its instance, start time (UTC) and token key."""
    if not token.zid:
        return f"an unranked token, probably an older bridge: {token.key}"
    started = datetime.fromtimestamp(token.start_ns / 1e9, UTC)
    return (
        f"instance {token.instance}, started {started.isoformat(timespec='milliseconds')}, "
        f"token {token.key}"
    )


def check_single(rivals: Rivals, unit: str, wait_s: float, stop: threading.Event) -> bool:
    """Listen ``wait_s`` (s) for other bridges; raise :class:`DuplicateBridge` if one ranks
    first at the end. Returns False if ``stop`` was set meanwhile (do not start)."""
    if stop.wait(wait_s):
        return False
    rival = rivals.first()
    if rival is None:
        return True
    if rival.running:
        what = f"is already running for unit {unit!r}"
    else:
        what = f"is starting at the same time for unit {unit!r} and ranks first"
    raise DuplicateBridge(
        f"another bridge {what} ({describe(rival)}); this one is {rivals.own.instance}; "
        "refusing to start a second one on the same unit"
    )


def run(
    options: bus.BusOptions,
    config: BridgeConfig,
    *,
    link_hz: float = 2.0,
    alive_check_s: float = 1.0,
    port_factory: PortFactory = open_port,
    stop: threading.Event | None = None,
) -> int:
    """Run the bridge until ``stop`` is set or SIGINT/SIGTERM; returns the exit code.

    0 after a stop; :data:`EXIT_DUPLICATE` when another bridge ranks first, at the start or
    later (then this sets ``stop`` itself); :data:`~skyhold.health.EXIT_FAILED` when a
    worker thread died (after a heartbeat that says ``failed``).
    """
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        stop_on_signals(stop)
    session = bus.Bus.open(options, ROLE)
    try:
        provisional = session.declare_alive(starting=True)
        rivals = Rivals(keys.AliveToken.parse(session.alive_key(starting=True)))
        session.watch_alive(ROLE.service, rivals.update)

        def heard(hb: m.Heartbeat) -> None:
            if hb.service == ROLE.service and hb.unit == options.unit:
                rivals.heard(hb.instance)

        session.subscribe_bounded(keys.BRIDGE_HEARTBEAT, heard, max_hz=20.0)
        if not check_single(rivals, options.unit, alive_check_s, stop):
            return 0
        session.declare_alive()
        rivals.arm(keys.AliveToken.parse(session.alive_key()), stop.set)
        session.undeclare(provisional)
        if rivals.outranked_by is not None:
            raise DuplicateBridge(
                f"another bridge is already running for unit {options.unit!r} "
                f"({describe(rivals.outranked_by)}); refusing to start a second one"
            )
        pub_tel = session.publisher(keys.BRIDGE_TELEMETRY)
        # one put per batch (~10 ms) rather than per frame: the bridge's CPU budget at 1 kHz
        pub_batch = (
            session.batch_publisher(keys.BRIDGE_TELEMETRY) if config.telemetry_batch_s > 0 else None
        )
        pub_status = session.publisher(keys.BRIDGE_MCU_STATUS)
        pub_link = session.publisher(keys.BRIDGE_LINK)
        pub_ack = session.publisher(keys.BRIDGE_ACKS, reliable_block=True)
        pub_hb = session.publisher(keys.BRIDGE_HEARTBEAT)
        engine = Bridge(
            config,
            Sinks(
                telemetry=pub_tel.put,
                status=pub_status.put,
                ack=pub_ack.put,
                telemetry_batch=pub_batch.put if pub_batch is not None else None,
            ),
            port_factory=port_factory,
            health=session.health,
        )
        session.health.on_failure(lambda _reason: stop.set())
        session.subscribe_bounded(
            keys.VISION_TARGET, engine.offer_target, on_invalid=engine.target_invalid
        )
        session.serve(keys.BRIDGE_COMMAND, engine.execute)
        engine.start()
        started = time.monotonic()
        sdnotify.notify_ready(f"bridge on {config.port}")
        watchdog = sdnotify.Watchdog()
        print(  # one write: log lines from other threads share the terminal
            f"skyhold bridge: unit {options.unit}, port {config.port} at {config.baud} baud, "
            f"instance {session.instance}\n",
            end="",
            flush=True,
        )
        hb_seq = 0
        next_link = next_hb = time.monotonic()
        try:
            while not stop.is_set() or session.health.failure is not None:
                failure = session.health.failure
                if failure is not None:
                    pub_hb.put(
                        bus.heartbeat(
                            ROLE, options.unit, hb_seq, started, "failed", failure,
                            session.instance,
                        )
                    )  # fmt: skip
                    print(f"skyhold bridge: error: {failure}", file=sys.stderr, flush=True)
                    return EXIT_FAILED
                now = time.monotonic()
                if now >= next_link:
                    pub_link.put(engine.link_status())
                    next_link += 1.0 / link_hz
                    if next_link < now:
                        next_link = now + 1.0 / link_hz
                if now >= next_hb:
                    ok = engine.connected
                    detail = "" if ok else f"link {engine.state}: {engine.last_error}"
                    state = "ok" if ok else "degraded"
                    pub_hb.put(
                        bus.heartbeat(
                            ROLE, options.unit, hb_seq, started, state, detail, session.instance
                        )
                    )
                    hb_seq += 1
                    next_hb = now + 1.0
                watchdog.kick()
                stop.wait(max(0.0, min(next_link, next_hb) - time.monotonic()))
        finally:
            sdnotify.notify_stopping()
            engine.stop()
        if rivals.outranked_by is not None:
            raise DuplicateBridge(
                f"another bridge that ranks first is running for unit {options.unit!r} "
                f"({describe(rivals.outranked_by)}); this one ({session.instance}) stops so "
                "that only one serves the unit"
            )
        return 0
    except DuplicateBridge as exc:
        print(f"skyhold bridge: error: {exc}", file=sys.stderr, flush=True)
        log.error("%s", exc)
        return EXIT_DUPLICATE
    finally:
        session.close()
