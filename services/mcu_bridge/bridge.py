"""The bridge engine: serial reader and writer threads around the pure cores.

* Reader thread: opens the port (retrying with back-off while it is absent), reads what
  arrives, decodes frames (TELEMETRY on the fast path: plain counts straight to the bus
  message), maps the MCU clock to host time (slewed, so stamps never go back:
  :class:`~skyhold.mcu_bridge.timesync.StampMapper`) and hands telemetry (in batches of
  at most ``telemetry_batch_s``) and status to the sinks. It never waits on the bus: sinks
  must not block (Zenoh DROP publishers). With batches it pauses ``read_coalesce_s``
  between reads while no answer from the MCU is due, so one read takes several frames.
* Target intake (:meth:`Bridge.offer_target`, the bus's intake thread): checks a target
  and writes it to the port itself, at most one TARGET frame per
  :data:`TARGET_MIN_INTERVAL_S`; a newer one meanwhile waits in the one slot.
* Writer thread: sends a waiting target when its interval is over, queued command
  requests, heartbeats and time-sync requests. One writer at a time holds the port.
* :meth:`Bridge.execute`: validate a bus command, send it, wait for the MCU's own answer.
  An answer that comes after the timeout is published on bridge/acks as a *late ack*.
* Both threads run under a :class:`~skyhold.health.Health`: one that raises (a bug) is a
  failure of the service, which then reports ``failed`` and exits non-zero.
* Inputs refused before the wire (targets, commands) and frames not published are
  counted by ``source.reason`` in :attr:`Bridge.rejected`, shown in LinkStatus.

The port factory and the clocks are injected; the bus is reached only through
:class:`Sinks`, so the engine runs in tests with plain lists as sinks.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec

from skyhold.health import Health
from skyhold.mcu_bridge import commands
from skyhold.mcu_bridge.linkstats import LinkStats
from skyhold.mcu_bridge.port import Port, PortError, PortFactory, open_port
from skyhold.mcu_bridge.targets import TargetForwarder
from skyhold.mcu_bridge.timesync import StampMapper, TimeSyncEstimator
from skyhold.schemas import messages as m
from skyhold.schemas.params import ParamTable, load_params
from skyhold.schemas.serial_protocol import (
    ANGLE_LSB,
    DUTY_LSB,
    NO_VALUE,
    RATE_LSB,
    TRACK_ERR_LSB,
    Ack,
    AckResult,
    Command,
    CommandCode,
    DecodeError,
    Fault,
    Frame,
    FrameDecoder,
    FrameEncoder,
    Heartbeat,
    HostState,
    Message,
    Mode,
    ParamGet,
    ParamSet,
    ParamsSource,
    ParamValue,
    Side,
    Status,
    Target,
    Telemetry,
    TelemetryCounts,
    TimeSync,
    telemetry_from_counts,
)

log = logging.getLogger("skyhold.bridge")

DEFAULT_PORT = "/dev/ttyACM0"
DEFAULT_BAUD = 921600


@dataclass
class BridgeConfig:
    """Bridge settings. Times in s, rates in Hz."""

    port: str = DEFAULT_PORT
    baud: int = DEFAULT_BAUD
    heartbeat_hz: float = 4.0  #: host heartbeats to the MCU (state RUNNING; STOPPING at exit)
    timesync_hz: float = 2.0  #: time-sync requests (a burst of 5 after each connect)
    ack_timeout_s: float = 0.5  #: wait for the MCU's answer to a command
    target_max_age_s: float = 0.2  #: older targets are dropped, never sent
    retry_min_s: float = 0.1  #: first reconnect delay; doubles up to retry_max_s
    retry_max_s: float = 2.0
    read_timeout_s: float = 0.05
    silence_timeout_s: float = 3.0  #: no valid frame for this long -> reopen the port
    #: telemetry goes to ``Sinks.telemetry_batch`` in batches spanning at most this long
    #: (s; 0: one message per frame to ``Sinks.telemetry``); see docs/bridge.md
    telemetry_batch_s: float = 0.01
    #: most samples in one batch (a burst after a stall is split)
    telemetry_batch_max: int = m.MAX_BATCH_SAMPLES
    #: with batches, pause between reads while no answer is due (s; 0: read as soon as
    #: bytes arrive, as without batches)
    read_coalesce_s: float = 0.004


@dataclass
class Sinks:
    """Where decoded messages go (the bus publishers in the service). Must not block."""

    telemetry: Callable[[m.McuTelemetry], None]
    status: Callable[[m.McuStatus], None]
    ack: Callable[[m.CommandAck], None]
    #: called with (host receive time ns, raw message) for every valid frame (benchmarks)
    on_frame: Callable[[int, Message], None] | None = None
    #: if set (and ``BridgeConfig.telemetry_batch_s`` > 0), telemetry comes here in order,
    #: a list of consecutive samples at a time, instead of one by one to ``telemetry``
    telemetry_batch: Callable[[list[m.McuTelemetry]], None] | None = None


@dataclass
class _Pending:
    request: Message | None = None
    event: threading.Event = field(default_factory=threading.Event)
    reply: Ack | ParamValue | None = None
    link_lost: bool = False
    #: the bridge's own request: the name of the firmware limit it reads at connect
    limit: str = ""


@dataclass
class _Late:
    """A command whose answer did not come within the timeout: a late answer is reported."""

    tag: str
    request: Message
    sent_s: float  #: monotonic time when it was queued
    forget_s: float  #: monotonic time after which a late answer is no longer expected


#: How long after its timeout an answer still counts as a late ack (s).
LATE_ACK_WINDOW_S = 10.0


_MODE_NAMES = {int(x): x.name.lower() for x in Mode}
_SOURCE_NAMES = {int(x): x.name.lower() for x in ParamsSource}
_FAULTS = tuple((int(f.value), (f.name or "").lower()) for f in Fault if f.value)


def mode_name(mode: int) -> str:
    """The bus ModeName of a firmware mode (the decoder admits only known modes; anything
    else, which cannot come from it, reads as 'safe' rather than raising)."""
    return _MODE_NAMES.get(mode, "safe")


def params_source_name(source: int) -> str:
    """The bus name of STATUS.params_source ('saved_invalid' for an unexpected value)."""
    return _SOURCE_NAMES.get(source, "saved_invalid")


def fault_names(faults: int) -> list[str]:
    """Names of the set fault flags, lower case (reserved bits are not named)."""
    return [name for bit, name in _FAULTS if faults & bit]


class Bridge:
    """Serial <-> bus engine. ``start()`` the threads, ``stop()`` them."""

    def __init__(
        self,
        config: BridgeConfig,
        sinks: Sinks,
        *,
        params: ParamTable | None = None,
        port_factory: PortFactory = open_port,
        clock_ns: Callable[[], int] = time.time_ns,
        monotonic: Callable[[], float] = time.monotonic,
        health: Health | None = None,
    ) -> None:
        self.config = config
        self.sinks = sinks
        self.params = params if params is not None else load_params()
        self._factory = port_factory
        self._now_ns = clock_ns
        self._mono = monotonic
        self.stats = LinkStats(config.port, config.baud)
        self.timesync = TimeSyncEstimator()
        #: host stamps of telemetry and status: the time-sync mapping, slewed
        self.stamps = StampMapper()
        self.targets = TargetForwarder(config.target_max_age_s)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._port: Port | None = None
        self._state = "connecting"
        self.last_error = ""
        self._outbox: deque[Message] = deque()
        self._pending: dict[int, _Pending] = {}
        self._next_request = 0
        self._running = False
        self._threads: list[threading.Thread] = []
        self._seq_tel = 0
        self._seq_status = 0
        self._started = monotonic()
        self._sync_burst = 0
        self.last_mcu_heartbeat: Heartbeat | None = None
        self.last_status: Status | None = None
        #: the position command in force (rad): from an OK-acked SET_POSITION when its ACK
        #: arrives, else from the latest STATUS; NaN until the first of them
        self.pos_cmd = (math.nan, math.nan)
        self._stopping_sent = threading.Event()
        #: TELEMETRY frames not published: "no value" (-32768) in a field that needs one
        self.telemetry_no_value = 0
        self.health = health if health is not None else Health("bridge")
        #: inputs refused and frames not published, by "source.reason"
        self.rejected: Counter[str] = Counter()
        self._rejected_lock = threading.Lock()
        #: the MCU's limits (commands.LIMIT_PARAMS) read at connect; empty until answered
        self.limits: dict[str, float] = {}
        self._limit_ids = {
            spec.id: name for name in commands.LIMIT_PARAMS if (spec := self.params.get(name))
        }
        self._late: dict[int, _Late] = {}
        #: one writer at a time on the port (the writer thread and the target intake)
        self._tx_lock = threading.Lock()
        self._encoder = FrameEncoder()
        #: the next TARGET frame may go out at this monotonic time (s)
        self._next_target_s = 0.0
        #: an answer from the MCU is due until this monotonic time (s): read without pause
        self._reply_due = 0.0
        self._rx_wake = threading.Event()
        #: telemetry in batches (reader thread only): the open batch and when it is due
        self._batching = sinks.telemetry_batch is not None and config.telemetry_batch_s > 0
        self._batch: list[m.McuTelemetry] = []
        self._batch_due = 0.0

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Start the reader and writer threads."""
        self._running = True
        for name, target in (("bridge-rx", self._rx_loop), ("bridge-tx", self._tx_loop)):
            self._threads.append(self.health.thread(name, target))

    def stop(self) -> None:
        """Stop the threads and close the port; tells the MCU first (HEARTBEAT STOPPING)."""
        if self._threads and self._enqueue(self._heartbeat(HostState.STOPPING)):
            self._stopping_sent.wait(0.3)
        self.health.stopping()
        with self._lock:
            self._running = False
            self._wake.notify_all()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        self._close_port(None, "")

    @property
    def state(self) -> str:
        """Link state: connected, connecting or disconnected."""
        return self._state

    @property
    def connected(self) -> bool:
        """True while the port is open."""
        return self._state == "connected"

    def link_status(self) -> m.LinkStatus:
        """A LinkStatus snapshot (call from one thread only)."""
        status = self.stats.snapshot(
            self._mono(),
            self._now_ns(),
            self._state,
            self.timesync.rtt_s,
            self.timesync.offset_s,
            self.timesync.drift_ppm,
            self.last_error,
        )
        rejected = self.rejected_counts()
        return msgspec.structs.replace(status, rejected=rejected) if rejected else status

    def reject(self, source: str, reason: str) -> int:
        """Count one refused input (or unpublished frame) as ``source.reason``; the count."""
        key = f"{source}.{reason}"
        with self._rejected_lock:
            self.rejected[key] += 1
            count = self.rejected[key]
        if count == 1 or count % 1000 == 0:
            log.warning("rejected %s: %s (%d so far)", source, reason, count)
        return count

    def rejected_counts(self) -> dict[str, int]:
        """A copy of :attr:`rejected`, with the target forwarder's refusals and the received
        frames the decoder rejected, by cause (``frame.crc``, ``frame.overrun``, ...)."""
        with self._rejected_lock:
            counts = dict(self.rejected)
        for reason, n in list(self.targets.rejected.items()):
            counts[f"target.{reason}"] = counts.get(f"target.{reason}", 0) + n
        if self.targets.stale:
            counts["target.stale_at_send"] = self.targets.stale
        for cause, n in zip(DecodeError, list(self.stats.errors), strict=True):
            if n:
                counts[f"frame.{cause.name.lower()}"] = n
        return dict(sorted(counts.items()))

    # ------------------------------------------------------------------ port handling
    def _close_port(self, port: Port | None, error: str) -> None:
        """Close ``port`` if it is still the current one (None: whatever is open)."""
        with self._lock:
            current = self._port
            if current is None or (port is not None and port is not current):
                return
            self._port = None
            self._state = "disconnected" if error else self._state
            if error:
                self.last_error = error
            for request_id in [i for i, p in self._pending.items() if p.limit]:
                del self._pending[request_id]  # the bridge's own reads: asked again
            failed = list(self._pending.values())
            self._outbox.clear()
        current.close()
        for pending in failed:  # commands in flight cannot be answered on a new link
            pending.link_lost = True
            pending.event.set()
        if error:
            log.warning("link %s lost: %s", self.config.port, error)

    def _open(self) -> Port | None:
        try:
            port = self._factory(self.config.port, self.config.baud)
        except (PortError, OSError) as exc:
            msg = str(exc)
            if msg != self.last_error:
                log.warning("cannot open %s: %s (retrying)", self.config.port, msg)
            self.last_error = msg
            return None
        with self._lock:
            self._port = port
            self._state = "connected"
            self._sync_burst = 5
            self._wake.notify_all()
        self.stats.on_connect()
        self.timesync.reset()
        log.info("link %s open", self.config.port)
        self._read_limits()
        return port

    def _read_limits(self) -> None:
        """Ask the MCU for the limits that bound SET_POSITION and SET_RATE (answered in
        :meth:`_dispatch`; until then only the schema's limits apply)."""
        self.limits = {}
        requests: list[Message] = []
        for param_id, name in self._limit_ids.items():
            request = ParamGet(self._request_id(), param_id)
            with self._lock:
                self._pending[request.request_id] = _Pending(request, limit=name)
            requests.append(request)
        self._enqueue(*requests)

    # ------------------------------------------------------------------ reader thread
    def _rx_loop(self) -> None:
        delay = self.config.retry_min_s
        while self._running:
            port = self._open()
            if port is None:
                self._state = "connecting" if not self.stats.connects else "disconnected"
                end = self._mono() + delay
                while self._running and self._mono() < end:
                    time.sleep(min(0.05, delay))
                delay = min(delay * 2.0, self.config.retry_max_s)
                continue
            delay = self.config.retry_min_s
            error = self._read_until_failure(port)
            self._close_port(port, error or "closed")

    def _read_until_failure(self, port: Port) -> str:
        try:
            return self._read_frames(port)
        finally:
            self._flush_telemetry()

    def _read_frames(self, port: Port) -> str:
        decoder = FrameDecoder(Side.HOST)
        last_valid = self._mono()
        timeout = self.config.read_timeout_s
        while self._running:
            wait = timeout
            if self._batch:  # wake in time to publish the open batch
                wait = max(0.0, min(timeout, self._batch_due - self._mono()))
            try:
                data = port.read_some(wait)
            except PortError as exc:
                return str(exc)
            now = self._mono()
            if not data:
                if self._batch and now >= self._batch_due:
                    self._flush_telemetry()
                if now - last_valid > self.config.silence_timeout_s:
                    return f"no valid frame for {self.config.silence_timeout_s:g} s"
                continue
            rx_ns = self._now_ns()
            frames = self.stats.feed_fast(decoder, data)
            if frames:
                last_valid = now
            for frame in frames:
                try:
                    if type(frame) is TelemetryCounts:
                        self._on_telemetry(frame.counts, rx_ns)
                    else:
                        assert isinstance(frame, Frame)
                        self._dispatch(frame.message, rx_ns)
                except Exception:  # a sink failure must not kill the reader
                    log.exception("handling a %s frame failed", type(frame).__name__)
            if self._batch and (
                now >= self._batch_due or len(self._batch) >= self.config.telemetry_batch_max
            ):
                self._flush_telemetry()
            self._coalesce()
        return ""

    def _coalesce(self) -> None:
        """Let frames gather for ``read_coalesce_s`` before the next read, unless the MCU's
        answer to something just sent is due (a TimeSync answer's receive time is part of
        the clock estimate; acks end a command's wait): one read per few frames instead of
        one per frame. The writer wakes this at once when it sends such a request."""
        pause = self.config.read_coalesce_s
        now = self._mono()
        if pause <= 0 or not self._batching or now < self._reply_due:
            return  # (one message per frame: published as soon as it arrives)
        if self._batch:  # the open batch goes out when due, not a pause later
            pause = min(pause, self._batch_due - now)
            if pause <= 0:
                return
        self._rx_wake.wait(pause)
        self._rx_wake.clear()

    def _on_telemetry(self, counts: tuple[int, ...], rx_ns: int) -> None:
        """The fast path of one TELEMETRY frame (plain counts) to the bus message."""
        if self.sinks.on_frame is not None:
            self.sinks.on_frame(rx_ns, telemetry_from_counts(counts))
        if NO_VALUE in counts[3:15]:  # a field that must have a value has none
            self.telemetry_no_value += 1
            if self.reject("telemetry", "no_value") == 1:
                log.warning(
                    "telemetry without a value where one is required: %s",
                    telemetry_from_counts(counts),
                )
            return
        stamp = self.stamps.map(self.timesync, counts[0], rx_ns)
        self._emit(telemetry_message_from_counts(counts, stamp, self._seq_tel, self.pos_cmd))

    def _emit(self, msg: m.McuTelemetry) -> None:
        self._seq_tel += 1
        if self._batching:
            if not self._batch:  # a new batch: published at most telemetry_batch_s from now
                self._batch_due = self._mono() + self.config.telemetry_batch_s
            self._batch.append(msg)
        else:
            self.sinks.telemetry(msg)

    def _flush_telemetry(self) -> None:
        """Hand the open telemetry batch to the sink (reader thread)."""
        batch, self._batch = self._batch, []
        if batch and self.sinks.telemetry_batch is not None:
            try:
                self.sinks.telemetry_batch(batch)
            except Exception:  # a sink failure must not kill the reader
                log.exception("publishing a telemetry batch failed")

    def _dispatch(self, msg: Message, rx_ns: int) -> None:
        if self.sinks.on_frame is not None:
            self.sinks.on_frame(rx_ns, msg)
        if isinstance(msg, Telemetry):  # the reader takes the fast path (_on_telemetry)
            if not _has_required_values(msg):
                self.telemetry_no_value += 1
                if self.reject("telemetry", "no_value") == 1:
                    log.warning("telemetry without a value where one is required: %s", msg)
                return
            stamp = self.stamps.map(self.timesync, msg.mcu_time_us, rx_ns)
            self._emit(telemetry_message(msg, stamp, self._seq_tel, self.pos_cmd))
        elif isinstance(msg, Status):
            self.last_status = msg
            self.pos_cmd = (msg.pos_cmd_yaw, msg.pos_cmd_pitch)
            stamp = self.stamps.map(self.timesync, msg.mcu_time_us, rx_ns)
            self.sinks.status(status_message(msg, stamp, self._seq_status))
            self._seq_status += 1
        elif isinstance(msg, Ack | ParamValue):
            with self._lock:
                pending = self._pending.get(msg.request_id)
                if pending is not None and pending.limit:
                    del self._pending[msg.request_id]
            if isinstance(msg, ParamValue) and msg.result == AckResult.OK:
                name = self._limit_ids.get(msg.param_id)
                if name is not None:  # a limit read at connect, or a param get/set of one
                    self.limits[name] = float(msg.value)
            if pending is None:
                self._late_answer(msg)
                return
            if pending.limit:
                return
            request = pending.request
            if (
                isinstance(msg, Ack)
                and msg.result == AckResult.OK
                and isinstance(request, Command)
                and request.code == CommandCode.SET_POSITION
            ):
                self.pos_cmd = (request.a, request.b)
            pending.reply = msg
            pending.event.set()
        elif isinstance(msg, TimeSync):
            # v2: only the host asks; an MCU answer has tc1 = its 64-bit ns clock (> 0)
            steps, before = self.timesync.host_steps, self.timesync.offset_s or 0.0
            self.timesync.update(msg, rx_ns)
            if self.timesync.host_steps != steps:
                log.warning(
                    "the host clock stepped %+.3f s: time sync restarted, telemetry stamps "
                    "follow the new clock",
                    (self.timesync.offset_s or 0.0) - before,
                )
        elif isinstance(msg, Heartbeat):
            self.last_mcu_heartbeat = msg
        else:
            log.warning("unexpected %s from the MCU", type(msg).__name__)

    def _late_answer(self, msg: Ack | ParamValue) -> None:
        """An answer for no waiting command: a late ack if it timed out, else unsolicited."""
        now = self._mono()
        with self._lock:
            late = self._late.pop(msg.request_id, None)
            for request_id in [i for i, x in self._late.items() if x.forget_s < now]:
                del self._late[request_id]
        if late is None:
            self.reject("ack", "unsolicited")
            log.warning("unsolicited %s for request %d", type(msg).__name__, msg.request_id)
            return
        self.reject("ack", "late")
        after_ms = (now - late.sent_s) * 1000.0
        ok = msg.result == AckResult.OK
        if ok:
            message = (
                f"late ack: applied by the MCU after the timeout ({after_ms:.0f} ms after it "
                f"was sent; the timeout is {self.config.ack_timeout_s:g} s)"
            )
        else:
            message = (
                f"late ack: rejected by the MCU after the timeout ({after_ms:.0f} ms after "
                f"it was sent): {commands.reason_of(msg.result)}"
            )
        reason = commands.reason_of(msg.result)
        ack = m.CommandAck(
            stamp_ns=self._now_ns(),
            command=late.tag,
            accepted=ok,
            reason=reason,  # type: ignore[arg-type]
            reason_code=m.ACK_REASON_CODES[reason],
            message=message,
        )
        log.warning("%s: %s", late.tag, message)
        self.sinks.ack(ack)

    # ------------------------------------------------------------------ writer thread
    def _enqueue(self, *msgs: Message) -> bool:
        with self._lock:
            if self._port is None:
                return False
            self._outbox.extend(msgs)
            self._wake.notify_all()
            return True

    def offer_target(self, obs: m.TargetObservation) -> None:
        """A vision observation arrived on the bus (the target intake thread). Checked first
        (:func:`~skyhold.mcu_bridge.targets.check`); a refused one is only counted.

        An accepted one is written to the port at once from this thread (no hand-off to
        the writer: that cost ~0.6 ms), unless the previous TARGET frame went out less than
        :data:`TARGET_MIN_INTERVAL_S` ago: then it waits in the one slot for the writer,
        which sends the newest one when the interval is over (at most 250 frames/s
        whatever arrives). Never waits longer than a port write.
        """
        if not self.targets.offer(obs, self._now_ns()):
            return
        with self._lock:
            port = self._port
            direct = port is not None and self._mono() >= self._next_target_s
            if not direct:
                self._wake.notify_all()
                return
        target = self.targets.take(self._now_ns())
        if target is not None and port is not None:
            self._send(port, [target])

    def _send(self, port: Port, msgs: list[Message]) -> None:
        """Encode and write ``msgs`` in order (any thread: one writer at a time); a port
        error closes the port."""
        try:
            with self._tx_lock:
                for msg in msgs:
                    if isinstance(msg, TimeSync) and msg.tc1 == 0:  # stamp as late as possible
                        msg = TimeSyncEstimator.request(self._now_ns())
                    if isinstance(msg, TimeSync | Command | ParamGet | ParamSet):
                        self._reply_due = self._mono() + REPLY_WINDOW_S  # read it at once
                        self._rx_wake.set()
                    frame = self._encoder.encode(msg)
                    port.write(frame)
                    self.stats.on_tx(len(frame))
                    if isinstance(msg, Target):
                        self._next_target_s = self._mono() + TARGET_MIN_INTERVAL_S
                    elif isinstance(msg, Heartbeat) and msg.state == HostState.STOPPING:
                        self._stopping_sent.set()
        except PortError as exc:
            self._close_port(port, str(exc))

    def target_invalid(self, exc: Exception) -> None:
        """A sample on the target key that is no TargetObservation (no or another schema,
        undecodable): counted as ``target.<kind>``."""
        self.reject("target", str(getattr(exc, "kind", "undecodable")))

    def _tx_loop(self) -> None:
        hb_period = 1.0 / self.config.heartbeat_hz
        next_hb = next_sync = self._mono()
        while True:
            with self._lock:
                while self._running and (
                    self._port is None
                    or (
                        not self._outbox
                        and not (self.targets.pending and self._mono() >= self._next_target_s)
                        and self._mono() < min(next_hb, next_sync)
                    )
                ):
                    due = min(next_hb, next_sync)
                    if self.targets.pending:
                        due = min(due, self._next_target_s)
                    wait = due - self._mono()
                    self._wake.wait(timeout=0.1 if self._port is None else max(0.0, wait))
                if not self._running:
                    return
                port = self._port
                out = list(self._outbox)
                self._outbox.clear()
                burst = self._sync_burst
            now = self._mono()
            if self.targets.pending and now >= self._next_target_s:
                target = self.targets.take(self._now_ns())
                if target is not None:
                    out.insert(0, target)
            if now >= next_hb:
                out.append(self._heartbeat(HostState.RUNNING))
                next_hb = now + hb_period
            if burst or now >= next_sync:
                out.append(TimeSyncEstimator.request(self._now_ns()))
                if burst:
                    with self._lock:
                        self._sync_burst = max(0, self._sync_burst - 1)
                    next_sync = now + 0.02 if burst > 1 else now + 1.0 / self.config.timesync_hz
                else:
                    next_sync = now + 1.0 / self.config.timesync_hz
            if port is None or not out:
                continue
            self._send(port, out)

    def _heartbeat(self, state: HostState) -> Heartbeat:
        """A host HEARTBEAT: ms since this bridge started (u32, wraps), and ``state``."""
        uptime_ms = int((self._mono() - self._started) * 1000) & 0xFFFFFFFF
        return Heartbeat(uptime_ms=uptime_ms, state=int(state))

    # ------------------------------------------------------------------ commands
    def _request_id(self) -> int:
        with self._lock:
            for _ in range(0x10000):
                self._next_request = (self._next_request + 1) & 0xFFFF
                if self._next_request not in self._pending and self._next_request not in self._late:
                    return self._next_request
        raise RuntimeError("no free request id")

    def execute(self, command: Any) -> m.CommandAck:
        """Validate, send and await one bus command; returns (and publishes) its CommandAck.

        ``command`` may be an exception (an undecodable request), answered with 'invalid'.
        Blocks the calling thread for at most ``ack_timeout_s``.
        """
        ack = self._execute(command)
        try:
            self.sinks.ack(ack)
        except Exception:
            log.exception("publishing an ack failed")
        return ack

    def _execute(self, command: Any) -> m.CommandAck:
        if isinstance(command, Exception):
            kind = str(getattr(command, "kind", "undecodable"))
            self.reject("command", kind)
            if kind == "rate_limited":
                return commands.bridge_ack(
                    "unknown", "busy", f"not read: {command}", self._now_ns()
                )
            return commands.bridge_ack(
                "unknown", "invalid", f"invalid command: {command}", self._now_ns()
            )
        planned = commands.plan(command, self.params, self._request_id, dict(self.limits))
        if isinstance(planned, commands.Rejection):
            self.reject("command", planned.reason)
            return commands.bridge_ack(planned.tag, planned.reason, planned.message, self._now_ns())
        waits = [_Pending(request) for request in planned.requests]
        sent = self._mono()
        queued: set[int] = set()  # request ids that went to the writer
        with self._lock:
            for request, pending in zip(planned.requests, waits, strict=True):
                self._pending[request.request_id] = pending
        try:
            deadline = sent + self.config.ack_timeout_s
            # At most MAX_IN_FLIGHT requests wait for their replies at a time: a parameter
            # list is 34 requests, whose 884 bytes of replies would overflow the MCU's
            # 256-byte send ring if asked at once (the twin showed 12 of 34 coming back).
            for start in range(0, len(waits), MAX_IN_FLIGHT):
                chunk = planned.requests[start : start + MAX_IN_FLIGHT]
                if start and self._mono() >= deadline:
                    break
                if not self._enqueue(*chunk):
                    return commands.bridge_ack(
                        planned.tag,
                        "link_down",
                        f"serial link {self.config.port} is {self._state}: {self.last_error}",
                        self._now_ns(),
                    )
                queued.update(r.request_id for r in chunk)
                for pending in waits[start : start + MAX_IN_FLIGHT]:
                    pending.event.wait(max(0.0, deadline - self._mono()))
                if any(p.link_lost for p in waits[start : start + MAX_IN_FLIGHT]):
                    break
            if any(p.link_lost and p.reply is None for p in waits):
                return commands.bridge_ack(
                    planned.tag,
                    "link_down",
                    "serial link lost before the MCU answered",
                    self._now_ns(),
                )
            return commands.ack_from_replies(
                planned, [p.reply for p in waits], self._now_ns(), self.config.ack_timeout_s
            )
        finally:
            with self._lock:
                for request in planned.requests:
                    left = self._pending.pop(request.request_id, None)
                    sent_it = request.request_id in queued
                    if sent_it and left is not None and not left.link_lost and left.reply is None:
                        now = self._mono()
                        self._late[request.request_id] = _Late(
                            planned.tag, request, sent, now + LATE_ACK_WINDOW_S
                        )


#: After a TimeSync, command or parameter request, the reader reads without pause this
#: long (s): the MCU answers within a few ms; a later answer is read at most
#: ``read_coalesce_s`` after it arrives (the command timeout is 0.5 s by default).
REPLY_WINDOW_S = 0.1

#: Shortest time between two TARGET frames (s): at most 250 a second reach the MCU (7.6 %
#: of the link) whatever arrives on the bus; vision sends 30-60 a second.
TARGET_MIN_INTERVAL_S = 0.004

#: Requests of one command that may wait for their replies at the same time (see
#: :meth:`Bridge.execute`): 4 PARAM_VALUE replies are 104 bytes on the wire.
MAX_IN_FLIGHT = 4

#: TELEMETRY fields that always have a value (only the tracking errors may be "no value")
_REQUIRED = (
    "psi", "theta", "rate_px", "rate_py", "rate_pz", "rate_bx", "rate_by", "rate_bz",
    "rate_cmd_yaw", "rate_cmd_pitch", "motor_yaw", "motor_pitch",
)  # fmt: skip


def _has_required_values(t: Telemetry) -> bool:
    return not any(math.isnan(getattr(t, name)) for name in _REQUIRED)


def _value(x: float) -> float | None:
    """A decoded fixed-point value for the bus: NaN ("no value", count -32768) is null."""
    return None if math.isnan(x) else x


def telemetry_message(
    t: Telemetry,
    stamp_ns: int,
    seq: int,
    pos_cmd: tuple[float, float] = (math.nan, math.nan),
) -> m.McuTelemetry:
    """The bus message of one serial telemetry frame; ``pos_cmd``: the position command in
    force (rad, NaN = not known yet), which v2 carries in STATUS and ACKs, not TELEMETRY."""
    return m.McuTelemetry(
        stamp_ns=stamp_ns,
        seq=seq,
        mcu_time_us=t.mcu_time_us,
        mode=mode_name(t.mode),  # type: ignore[arg-type]
        faults=int(t.faults),
        psi=t.psi,
        theta=t.theta,
        rate_px=t.rate_px,
        rate_py=t.rate_py,
        rate_pz=t.rate_pz,
        rate_bx=t.rate_bx,
        rate_by=t.rate_by,
        rate_bz=t.rate_bz,
        rate_cmd_yaw=t.rate_cmd_yaw,
        rate_cmd_pitch=t.rate_cmd_pitch,
        pos_cmd_yaw=_value(pos_cmd[0]),
        pos_cmd_pitch=_value(pos_cmd[1]),
        motor_yaw=t.motor_yaw,
        motor_pitch=t.motor_pitch,
        track_err_yaw=_value(t.track_err_yaw),
        track_err_pitch=_value(t.track_err_pitch),
    )


_MODE_BY_ID = tuple(mode_name(i) for i in range(max(_MODE_NAMES) + 1))
_A, _R, _D, _T = ANGLE_LSB, RATE_LSB, DUTY_LSB, TRACK_ERR_LSB


def telemetry_message_from_counts(
    counts: tuple[int, ...],
    stamp_ns: int,
    seq: int,
    pos_cmd: tuple[float, float] = (math.nan, math.nan),
) -> m.McuTelemetry:
    """:func:`telemetry_message` of a fast-path frame
    (:class:`~skyhold.schemas.serial_protocol.TelemetryCounts` ``.counts``): the same
    values (count x scale), with no intermediate :class:`Telemetry`. The required fields
    must have values (the caller checks for -32768); a tracking error of -32768 is null."""
    t_us, mode, faults, psi, theta, px, py, pz, bx, by, bz, cy, cp, my, mp, ey, ep = counts
    return m.McuTelemetry(
        stamp_ns=stamp_ns,
        seq=seq,
        mcu_time_us=t_us,
        mode=_MODE_BY_ID[mode],  # type: ignore[arg-type]
        faults=faults,
        psi=psi * _A,
        theta=theta * _A,
        rate_px=px * _R,
        rate_py=py * _R,
        rate_pz=pz * _R,
        rate_bx=bx * _R,
        rate_by=by * _R,
        rate_bz=bz * _R,
        rate_cmd_yaw=cy * _R,
        rate_cmd_pitch=cp * _R,
        pos_cmd_yaw=_value(pos_cmd[0]),
        pos_cmd_pitch=_value(pos_cmd[1]),
        motor_yaw=my * _D,
        motor_pitch=mp * _D,
        track_err_yaw=None if ey == NO_VALUE else ey * _T,
        track_err_pitch=None if ep == NO_VALUE else ep * _T,
    )


def status_message(s: Status, stamp_ns: int, seq: int) -> m.McuStatus:
    """The bus message of one serial status frame."""
    return m.McuStatus(
        stamp_ns=stamp_ns,
        seq=seq,
        mcu_time_us=s.mcu_time_us,
        mode=mode_name(s.mode),  # type: ignore[arg-type]
        protocol_version=s.protocol_version,
        firmware_version=f"{s.firmware_version >> 8}.{s.firmware_version & 0xFF}",
        faults=int(s.faults),
        fault_names=fault_names(int(s.faults)),
        loop_rate_hz=s.loop_rate_hz,
        loop_overruns=s.loop_overruns,
        rx_good=s.rx_good,
        rx_bad=s.rx_bad,
        watchdog_ms=s.watchdog_ms,
        pos_cmd_yaw=_value(s.pos_cmd_yaw),
        pos_cmd_pitch=_value(s.pos_cmd_pitch),
        params_source=params_source_name(s.params_source),  # type: ignore[arg-type]
        targets_rejected=s.targets_rejected,
    )
