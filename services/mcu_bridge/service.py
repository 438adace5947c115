"""The bridge service: the :class:`~skyhold.mcu_bridge.bridge.Bridge` engine on the bus.

Publishes telemetry, MCU status, link status (2 Hz), acks and a heartbeat (1 Hz); serves
``bridge/command``; forwards ``vision/target``. Refuses to start when another bridge holds
the unit's liveliness token.
"""

from __future__ import annotations

import logging
import sys
import threading
import time

from skyhold import bus, sdnotify
from skyhold.mcu_bridge.bridge import Bridge, BridgeConfig, Sinks
from skyhold.mcu_bridge.port import PortFactory, open_port
from skyhold.schemas import keys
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
    subscribes=(keys.VISION_TARGET,),
    serves=(keys.BRIDGE_COMMAND,),
)

#: Exit code when another bridge already serves the unit.
EXIT_DUPLICATE = 3


class DuplicateBridge(RuntimeError):
    """Another bridge holds this unit's liveliness token."""


def check_single(session: bus.Bus, wait_s: float) -> None:
    """Raise :class:`DuplicateBridge` if another bridge is alive on the unit.

    Asks repeatedly for ``wait_s`` (s) so a freshly opened session has time to meet its peers.
    """
    deadline = time.monotonic() + wait_s
    while True:
        if session.others_alive(ROLE.service, timeout_s=0.3) > 0:
            raise DuplicateBridge(
                f"another bridge is already running for unit {session.unit!r} (liveliness "
                f"token {keys.liveliness_key(ROLE.service, session.unit)}); refusing to start "
                "a second one on the same unit"
            )
        if time.monotonic() >= deadline:
            return
        time.sleep(0.1)


def run(
    options: bus.BusOptions,
    config: BridgeConfig,
    *,
    link_hz: float = 2.0,
    alive_check_s: float = 1.0,
    port_factory: PortFactory = open_port,
    stop: threading.Event | None = None,
) -> int:
    """Run the bridge until ``stop`` is set or SIGINT/SIGTERM; returns the exit code."""
    stop = stop or threading.Event()
    if threading.current_thread() is threading.main_thread():
        stop_on_signals(stop)
    session = bus.Bus.open(options, ROLE)
    try:
        check_single(session, alive_check_s)
        session.declare_alive()
        pub_tel = session.publisher(keys.BRIDGE_TELEMETRY)
        pub_status = session.publisher(keys.BRIDGE_MCU_STATUS)
        pub_link = session.publisher(keys.BRIDGE_LINK)
        pub_ack = session.publisher(keys.BRIDGE_ACKS, reliable_block=True)
        pub_hb = session.publisher(keys.BRIDGE_HEARTBEAT)
        engine = Bridge(
            config,
            Sinks(telemetry=pub_tel.put, status=pub_status.put, ack=pub_ack.put),
            port_factory=port_factory,
        )
        session.subscribe(keys.VISION_TARGET, engine.offer_target)
        session.serve(keys.BRIDGE_COMMAND, engine.execute)
        engine.start()
        started = time.monotonic()
        sdnotify.notify_ready(f"bridge on {config.port}")
        watchdog = sdnotify.Watchdog()
        print(
            f"skyhold bridge: unit {options.unit}, port {config.port} at {config.baud} baud",
            flush=True,
        )
        hb_seq = 0
        next_link = next_hb = time.monotonic()
        try:
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_link:
                    pub_link.put(engine.link_status())
                    next_link += 1.0 / link_hz
                    if next_link < now:
                        next_link = now + 1.0 / link_hz
                if now >= next_hb:
                    ok = engine.connected
                    detail = "" if ok else f"link {engine.state}: {engine.last_error}"
                    pub_hb.put(
                        bus.heartbeat(
                            ROLE, options.unit, hb_seq, started, "ok" if ok else "degraded", detail
                        )
                    )
                    hb_seq += 1
                    next_hb = now + 1.0
                watchdog.kick()
                stop.wait(max(0.0, min(next_link, next_hb) - time.monotonic()))
        finally:
            sdnotify.notify_stopping()
            engine.stop()
        return 0
    except DuplicateBridge as exc:
        print(f"skyhold bridge: error: {exc}", file=sys.stderr, flush=True)
        log.error("%s", exc)
        return EXIT_DUPLICATE
    finally:
        session.close()
