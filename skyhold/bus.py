"""Bus plumbing shared by every service: uniform Zenoh flags, typed publish and subscribe.

Every program takes the same flags (as the zenoh-python examples do)::

    --mode peer|client|router  --connect ENDPOINT  --listen ENDPOINT
    --config FILE.json5  --cfg KEY:VALUE  --unit NAME

Environment variables give the defaults, so a systemd EnvironmentFile or a compose file can
set them: ``SKYHOLD_UNIT``, ``SKYHOLD_MODE``, ``SKYHOLD_CONNECT`` and ``SKYHOLD_LISTEN``
(comma-separated endpoints), ``SKYHOLD_ZENOH_CONFIG`` (a file).

The embedded default needs no router: with no endpoint given, every service is a peer that
tries to listen on ``tcp/127.0.0.1:7447`` (the first one gets it; the others go on without
it), also listens on an ephemeral loopback port, and connects to ``tcp/127.0.0.1:7447``
(``SKYHOLD_BUS_PORT`` changes the port). A peer given ``--connect`` but no ``--listen``
listens on an ephemeral loopback port only, so gossip can join it to other local peers
without it opening a port on every interface.
Gossip then joins all peers on the machine directly. Multicast scouting is off unless a
config file turns it on.

Across hosts, run the services as clients of a router (``--mode client --connect
tcp/ROUTER:7447``, or ``skyhold router`` where there is no zenohd): a peer given only
``--connect`` listens on loopback, so peers on other hosts cannot reach it directly. A
client waits for its router (see :meth:`Bus.open`).

Messages travel as JSON with the Zenoh encoding ``application/json;<schema name>``. A
received payload that is not valid JSON for its topic's schema, or that carries another
schema name, is logged and counted in :attr:`Bus.invalid`, never passed on and never fatal.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import re
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import msgspec
import zenoh

from skyhold.health import Health
from skyhold.schemas import keys, messages
from skyhold.steady_clock import steady_wall_ns

log = logging.getLogger("skyhold.bus")

DEFAULT_PORT = 7447
DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"


def default_endpoint() -> str:
    """The embedded default endpoint; ``SKYHOLD_BUS_PORT`` moves it off 7447."""
    port = os.environ.get("SKYHOLD_BUS_PORT", str(DEFAULT_PORT))
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"SKYHOLD_BUS_PORT must be a TCP port number, got {port!r}")
    return f"tcp/127.0.0.1:{port}"


JSON = "application/json"

M = TypeVar("M")


@dataclass
class BusOptions:
    """The uniform bus settings of a service (see the module docstring)."""

    mode: str = "peer"
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    config: str | None = None
    cfg: list[str] = field(default_factory=list)
    unit: str = keys.DEFAULT_UNIT


#: Longest single attempt of a client to reach its router (s); Bus.open retries after it.
CLIENT_ATTEMPT_S = 2.0
#: Zenoh log filter of the embedded default: errors, less the harmless self-connection.
_QUIET_SELF = "error,zenoh_transport::unicast::establishment::open=off"


def _env_list(name: str) -> list[str]:
    return [item.strip() for item in os.environ.get(name, "").split(",") if item.strip()]


#: Zenoh session modes (``--mode``, ``SKYHOLD_MODE``).
MODES = ("peer", "client", "router")


def _env_mode(modes: Sequence[str], default: str) -> str:
    """``SKYHOLD_MODE`` if it is one of ``modes``, else ``default``.

    A valid Zenoh mode that this command does not take (``client`` for the router, which
    shares its host's skyhold.env with its clients) does not apply; any other value is
    kept, for :func:`options_from_args` to refuse.
    """
    env = os.environ.get("SKYHOLD_MODE")
    if not env or (env in MODES and env not in modes):
        return default
    return env


def add_bus_arguments(
    parser: argparse.ArgumentParser,
    *,
    modes: Sequence[str] = MODES,
    default_mode: str = "peer",
    connect_env: str = "SKYHOLD_CONNECT",
) -> None:
    """Add the uniform bus flags to ``parser`` (``modes``: the ``--mode`` choices;
    ``connect_env``: the variable that fills ``--connect``, as in :func:`options_from_args`)."""
    group = parser.add_argument_group(
        "bus (Zenoh)",
        "With no endpoint, services on one machine find each other on "
        f"{DEFAULT_ENDPOINT} (no router needed).",
    )
    group.add_argument(
        "--mode",
        choices=tuple(modes),
        default=_env_mode(modes, default_mode),
        help="Zenoh session mode (default: %(default)s; env SKYHOLD_MODE)",
    )
    group.add_argument(
        "-e",
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable"
        + (f"; env {connect_env})" if connect_env else ")"),
    )
    group.add_argument(
        "-l",
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable; env SKYHOLD_LISTEN)",
    )
    group.add_argument(
        "-c",
        "--config",
        default=os.environ.get("SKYHOLD_ZENOH_CONFIG"),
        metavar="FILE",
        help="Zenoh JSON5 config file (env SKYHOLD_ZENOH_CONFIG); flags override it",
    )
    group.add_argument(
        "--cfg",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="set one Zenoh config key to a JSON5 value, e.g. 'scouting/multicast/enabled:true'",
    )
    group.add_argument(
        "--unit",
        default=os.environ.get("SKYHOLD_UNIT", keys.DEFAULT_UNIT),
        help="platform unit name in the key expressions (default: %(default)s; env SKYHOLD_UNIT)",
    )


#: ``<protocol>/<address>`` with optional ``?metadata`` and ``#config`` (Zenoh endpoints)
_ENDPOINT = re.compile(r"^[a-z][a-z0-9+-]*/[^\s/][^\s]*$")


def check_endpoint(text: str) -> str:
    """``text`` if it has the shape of a Zenoh endpoint, else ValueError naming it."""
    if not _ENDPOINT.match(text):
        raise ValueError(
            f"{text!r} is not a Zenoh endpoint: use PROTOCOL/ADDRESS, e.g. tcp/192.0.2.5:7447"
        )
    return text


def zenoh_error_text(exc: BaseException) -> str:
    """A Zenoh error as one readable line: its message without Rust locations or paths."""
    text = str(exc)
    inner = re.search(r'msg: "((?:[^"\\]|\\.)*)"', text)
    if inner:
        text = inner.group(1)
    text = re.sub(r"\s+at\s+\S+\.rs:\d+(:\d+)?\.?", "", text)
    return " ".join(text.split()).rstrip(".:")


def options_from_args(
    args: argparse.Namespace, *, connect_env: str = "SKYHOLD_CONNECT"
) -> BusOptions:
    """The :class:`BusOptions` of parsed flags (environment variables fill the gaps).

    ``connect_env``: the variable that fills ``--connect`` ("" for none: the router's
    SKYHOLD_CONNECT names the router itself). Raises ValueError for an endpoint that is
    not ``PROTOCOL/ADDRESS``, a bad mode or a bad unit.
    """
    if args.mode not in MODES:
        raise ValueError(f"SKYHOLD_MODE must be one of {', '.join(MODES)}, got {args.mode!r}")
    connect = list(args.connect) if args.connect else _env_list(connect_env)
    listen = list(args.listen) if args.listen else _env_list("SKYHOLD_LISTEN")
    for endpoint in (*connect, *listen):
        check_endpoint(endpoint)
    return BusOptions(
        mode=args.mode,
        connect=connect,
        listen=listen,
        config=args.config,
        cfg=list(args.cfg),
        unit=keys.check_unit(args.unit),
    )


def zenoh_config(options: BusOptions) -> zenoh.Config:
    """Build the Zenoh config: file, then mode and endpoints, then ``--cfg`` overrides."""
    if options.config:
        try:
            conf = zenoh.Config.from_file(options.config)
        except Exception as exc:  # zenoh raises its own error type
            raise ValueError(
                f"cannot read Zenoh config {options.config!r}: {zenoh_error_text(exc)}"
            ) from exc
    else:
        conf = zenoh.Config()
        conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("mode", json.dumps(options.mode))
    embedded = not options.config and not options.connect and not options.listen
    if embedded:
        endpoint = default_endpoint()
        conf.insert_json5("listen/endpoints", json.dumps([endpoint, "tcp/127.0.0.1:0"]))
        conf.insert_json5("listen/exit_on_failure", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/timeout_ms", "0")
    if options.connect:
        conf.insert_json5("connect/endpoints", json.dumps(options.connect))
        # Keep retrying in the background instead of failing when a peer is not up yet.
        # (Zenoh's timeout_ms 0 means "no retry": a peer that started first never joined.
        # -1 retries for ever without blocking a peer's open; a client's open would block,
        # so Bus.open bounds each client attempt itself.)
        conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/timeout_ms", "-1")
    if options.listen:
        conf.insert_json5("listen/endpoints", json.dumps(options.listen))
    elif options.connect and options.mode == "peer" and not options.config:
        # Zenoh's peer default listens on every interface; stay on loopback unless told.
        conf.insert_json5("listen/endpoints", json.dumps(["tcp/127.0.0.1:0"]))
    for item in options.cfg:
        key, sep, value = item.partition(":")
        if not sep or not key:
            raise ValueError(f"--cfg expects KEY:VALUE, got {item!r}")
        try:
            conf.insert_json5(key, value)
        except Exception as exc:
            raise ValueError(f"invalid --cfg {item!r}: {zenoh_error_text(exc)}") from exc
    return conf


def encoding_for(schema: str) -> zenoh.Encoding:
    """``application/json;<schema>``."""
    return zenoh.Encoding.APPLICATION_JSON.with_schema(schema)


def schema_of(encoding: zenoh.Encoding) -> str | None:
    """The schema name carried by an encoding, or None."""
    text = str(encoding)
    mime, sep, schema = text.partition(";")
    return schema if sep and mime == JSON else None


@dataclass(frozen=True)
class RawSample:
    """A received sample as bytes, for the recorder: key, payload, schema name, receive time."""

    key: str
    payload: bytes
    schema: str | None
    receive_ns: int  #: ns since the Unix epoch, on the steady clock ``steady_wall_ns``


class BusUnavailable(ConnectionError):
    """No router answered a client within its waiting time."""


class InvalidMessage(ValueError):
    """A payload that does not decode as its topic's schema.

    ``kind``: ``no_schema`` (no schema name in the encoding where one is required),
    ``wrong_schema`` (another schema's name) or ``undecodable`` (not valid for the schema).
    """

    def __init__(self, text: str, kind: str = "undecodable") -> None:
        super().__init__(text)
        self.kind = kind


class RateLimited(InvalidMessage):
    """A request refused unread: more requests than the key's rate limit allows."""

    def __init__(self, text: str) -> None:
        super().__init__(text, "rate_limited")


#: Bounded intake of a subscription (:meth:`Bus.subscribe_bounded`): samples kept by Zenoh
#: per key (the oldest are dropped, in Zenoh's own thread, without any Python work).
INTAKE_CAPACITY = 8
#: Most batches per second a bounded subscription takes from its ring.
INTAKE_MAX_HZ = 200.0
#: Queries kept per served key before the oldest are dropped (each then ends at once).
SERVE_CAPACITY = 16
#: Requests per second a served key answers in full (token bucket), and its burst.
SERVE_RATE_HZ = 50.0
SERVE_BURST = 20.0


class Codec(Generic[M]):
    """JSON encoding and validating decoding of one message type (and of its batches)."""

    def __init__(self, message_type: Any, schema: str, batch_schema: str | None = None) -> None:
        self.schema = schema
        self.batch_schema = batch_schema
        self._decoder: msgspec.json.Decoder[M] = msgspec.json.Decoder(message_type)
        self._encoder = msgspec.json.Encoder()
        self._batch_decoder: msgspec.json.Decoder[Any] | None = (
            msgspec.json.Decoder(messages.MESSAGE_TYPES[batch_schema]) if batch_schema else None
        )

    def decode_all(self, payload: bytes, schema: str | None = None) -> list[M]:
        """The messages of a payload: one, or every sample of a batch (``schema`` =
        :attr:`batch_schema`); raises :class:`InvalidMessage` with the reason."""
        if self._batch_decoder is None or schema != self.batch_schema:
            return [self.decode(payload, schema)]
        try:
            return list(self._batch_decoder.decode(payload).samples)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            raise InvalidMessage(str(exc)) from exc

    def encode(self, message: M) -> bytes:
        """The JSON bytes of ``message``."""
        return self._encoder.encode(message)

    def decode(self, payload: bytes, schema: str | None = None) -> M:
        """Decode and validate; raises :class:`InvalidMessage` with the reason."""
        if schema is not None and schema != self.schema:
            raise InvalidMessage(
                f"schema {schema!r} where {self.schema!r} was expected", "wrong_schema"
            )
        try:
            return self._decoder.decode(payload)
        except (msgspec.ValidationError, msgspec.DecodeError) as exc:
            raise InvalidMessage(str(exc)) from exc

    def decode_sample(self, sample: zenoh.Sample) -> M:
        """Decode a sample that must carry this codec's schema name in its encoding."""
        schema = schema_of(sample.encoding)
        if schema is None:
            raise InvalidMessage(
                f"no schema in the encoding {str(sample.encoding)!r} (expected "
                f"{JSON};{self.schema})",
                "no_schema",
            )
        return self.decode(sample.payload.to_bytes(), schema)


def codec_for(topic: keys.Topic, reply: bool = False) -> Codec[Any]:
    """The codec of a topic's payload (or its query reply)."""
    if reply and topic.reply_schema:
        return Codec(messages.MESSAGE_TYPES[topic.reply_schema], topic.reply_schema)
    return Codec(messages.MESSAGE_TYPES[topic.schema], topic.schema, topic.batch_schema)


class Publisher(Generic[M]):
    """Publishes typed messages on one topic."""

    def __init__(self, publisher: zenoh.Publisher, codec: Codec[M]) -> None:
        self._publisher = publisher
        self._codec = codec

    def put(self, message: M) -> None:
        """Publish one message."""
        self._publisher.put(self._codec.encode(message))

    def undeclare(self) -> None:
        """Stop publishing."""
        self._publisher.undeclare()


class BatchPublisher(Generic[M]):
    """Publishes lists of messages of one topic as batches (``Topic.batch_schema``): one
    Zenoh put per list. Subscribers through this module get the messages one by one."""

    def __init__(self, publisher: zenoh.Publisher, batch_type: Any) -> None:
        self._publisher = publisher
        self._type = batch_type
        self._encoder = msgspec.json.Encoder()
        self.seq = 0  #: batches published (count)

    def put(self, batch: list[M]) -> None:
        """Publish ``batch`` (at least one message, in order) as one bus sample."""
        first: Any = batch[0]
        message = self._type(stamp_ns=first.stamp_ns, seq=self.seq, samples=batch)
        self._publisher.put(self._encoder.encode(message))
        self.seq += 1

    def undeclare(self) -> None:
        """Stop publishing."""
        self._publisher.undeclare()


class Bus:
    """A Zenoh session bound to a unit and to the role of the service that opened it."""

    def __init__(self, session: zenoh.Session, role: keys.Role, unit: str) -> None:
        self.session = session
        self.role = role
        self.unit = keys.check_unit(unit)
        self.invalid: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._last_warning: dict[str, float] = {}
        self._handles: list[Any] = []
        self._closing = False
        #: The health of the service's worker threads (see :mod:`skyhold.health`).
        self.health = Health(role.service)
        #: Wall clock when the session opened (ns since the epoch): ranks liveliness tokens.
        self.started_ns = time.time_ns()
        #: The Zenoh session id (lowercase hex).
        self.zid = str(session.info.zid()).lower()

    @classmethod
    def open(cls, options: BusOptions, role: keys.Role, *, wait_s: float | None = None) -> Bus:
        """Open a session from :class:`BusOptions` for a service's :class:`~keys.Role`.

        A client cannot open a session before a router answers, so in client mode this
        keeps trying (back-off 0.5 s to 5 s, a warning each time) for ``wait_s`` seconds,
        or for ever when it is None (a service on a Pi that boots before the laptop);
        then it raises :class:`BusUnavailable`. Peers and routers open at once.
        """
        embedded = not options.config and not options.connect and not options.listen
        # The embedded default both listens on and connects to one loopback port, so the
        # session that owns the port meets itself once; Zenoh logs that as an error.
        zenoh.init_log_from_env_or(_QUIET_SELF if embedded else "error")
        conf = zenoh_config(options)
        if options.mode != "client":
            return cls(zenoh.open(conf), role, options.unit)
        deadline = None if wait_s is None else time.monotonic() + wait_s
        pause = 0.5
        while True:
            # A client's open waits for its router for connect/timeout_ms, for ever with
            # the shipped configs' -1: bound every attempt so that wait_s holds.
            left = CLIENT_ATTEMPT_S if deadline is None else deadline - time.monotonic()
            attempt_ms = max(1, round(1000 * min(CLIENT_ATTEMPT_S, left)))
            conf.insert_json5("connect/timeout_ms", str(attempt_ms))
            try:
                return cls(zenoh.open(conf), role, options.unit)
            except Exception as exc:  # zenoh.ZError: no router reachable
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    raise BusUnavailable(
                        f"no Zenoh router answered at {', '.join(options.connect) or '(none)'}"
                        f" within {wait_s:g} s: {zenoh_error_text(exc)}"
                    ) from exc
                log.warning(
                    "no Zenoh router reachable (%s); retrying in %.1f s",
                    zenoh_error_text(exc),
                    pause,
                )
                time.sleep(pause if remaining is None else min(pause, remaining))
                pause = min(5.0, pause * 2)

    def close(self) -> None:
        """Undeclare everything and close the session."""
        self._closing = True
        self.health.stopping()
        for handle in reversed(self._handles):
            with contextlib.suppress(Exception):  # already gone with the session
                handle.undeclare()
        self._handles.clear()
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def key(self, topic: keys.Topic) -> str:
        """The key expression of ``topic`` on this bus's unit."""
        return topic.key(self.unit)

    def _check(self, topic: keys.Topic, allowed: Sequence[keys.Topic], what: str) -> None:
        if topic not in allowed:
            raise ValueError(
                f"service {self.role.service!r} does not {what} {topic.path!r}: "
                "add it to its Role and to schemas/topology.toml"
            )

    def count_invalid(self, key: str, reason: str) -> None:
        """Count and log (at most once a second per key) a rejected message."""
        with self._lock:
            self.invalid[key] += 1
            count = self.invalid[key]
            now = time.monotonic()
            if now - self._last_warning.get(key, -1e9) < 1.0:
                return
            self._last_warning[key] = now
        log.warning("rejected message on %s (%d so far): %s", key, count, reason)

    def publisher(self, topic: keys.Topic, *, reliable_block: bool = False) -> Publisher[Any]:
        """A typed publisher for one of the role's topics.

        ``reliable_block`` uses congestion control BLOCK (never drop on a local link) instead
        of the default DROP, for streams a recorder must not lose.
        """
        self._check(topic, self.role.publishes, "publish")
        congestion = (
            zenoh.CongestionControl.BLOCK if reliable_block else zenoh.CongestionControl.DROP
        )
        pub = self.session.declare_publisher(
            self.key(topic), encoding=encoding_for(topic.schema), congestion_control=congestion
        )
        self._handles.append(pub)
        return Publisher(pub, codec_for(topic))

    def batch_publisher(
        self, topic: keys.Topic, *, reliable_block: bool = False
    ) -> BatchPublisher[Any]:
        """A publisher of batches for a topic with a ``batch_schema`` (see
        :class:`BatchPublisher`; ``reliable_block`` as in :meth:`publisher`)."""
        self._check(topic, self.role.publishes, "publish")
        if not topic.batch_schema:
            raise ValueError(f"topic {topic.path!r} carries no batches")
        congestion = (
            zenoh.CongestionControl.BLOCK if reliable_block else zenoh.CongestionControl.DROP
        )
        pub = self.session.declare_publisher(
            self.key(topic),
            encoding=encoding_for(topic.batch_schema),
            congestion_control=congestion,
        )
        self._handles.append(pub)
        return BatchPublisher(pub, messages.MESSAGE_TYPES[topic.batch_schema])

    def subscribe(
        self,
        topic: keys.Topic,
        callback: Callable[[Any], None],
        *,
        unit: str | None = None,
    ) -> None:
        """Call ``callback(message)`` for every valid message on ``topic`` (background thread).

        Invalid messages are counted in :attr:`invalid` and logged; the callback must not
        block for long.
        """
        self._check(topic, self.role.subscribes, "subscribe to")
        codec = codec_for(topic)
        key = topic.key(unit or self.unit)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                batch = codec.decode_all(sample.payload.to_bytes(), schema_of(sample.encoding))
            except InvalidMessage as exc:
                self.count_invalid(str(sample.key_expr), str(exc))
                return
            for message in batch:
                try:
                    callback(message)
                except Exception:
                    log.exception("subscriber callback for %s failed", key)

        self._handles.append(self.session.declare_subscriber(key, on_sample))

    def subscribe_bounded(
        self,
        topic: keys.Topic,
        callback: Callable[[Any], None],
        *,
        on_invalid: Callable[[InvalidMessage], None] | None = None,
        capacity: int = INTAKE_CAPACITY,
        max_hz: float = INTAKE_MAX_HZ,
    ) -> None:
        """A flood-proof subscription: ``callback(message)`` in a worker thread of its own.

        Zenoh keeps the newest ``capacity`` samples of the key in a ring (older ones are
        dropped in Zenoh's thread, with no Python work), and the worker takes what the ring
        holds at most ``max_hz`` times a second, so a flood on this key costs a bounded
        share of the CPU and never delays another key's callback. Samples must carry the
        topic's schema name in their encoding; any other sample is counted in
        :attr:`invalid`, given to ``on_invalid`` and dropped. An exception in ``callback``
        is a failure of the service (:attr:`health`), never a silent stop.
        """
        self._check(topic, self.role.subscribes, "subscribe to")
        codec = codec_for(topic)
        key = self.key(topic)
        sub = self.session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))
        self._handles.append(sub)
        period = 1.0 / max_hz

        def work() -> None:
            while not self._closing:
                try:
                    first = sub.recv()
                except Exception:
                    if self._closing:
                        return
                    raise
                started = time.monotonic()
                batch = [first]
                while len(batch) < capacity and (more := sub.try_recv()) is not None:
                    batch.append(more)
                for sample in batch:
                    try:
                        message = codec.decode_sample(sample)
                    except InvalidMessage as exc:
                        self.count_invalid(key, str(exc))
                        if on_invalid is not None:
                            on_invalid(exc)
                        continue
                    callback(message)
                left = started + period - time.monotonic()
                if left > 0:
                    time.sleep(left)

        self.health.thread(f"intake {topic.path}", work)

    def subscribe_latest(self, topic: keys.Topic) -> Callable[[], Any | None]:
        """Subscribe keeping only the newest valid message; returns a function that takes it.

        The returned function gives the newest message not yet taken, or None.
        """
        slot: list[Any] = []
        lock = threading.Lock()

        def keep(message: Any) -> None:
            with lock:
                slot[:] = [message]

        def take() -> Any | None:
            with lock:
                return slot.pop() if slot else None

        self.subscribe(topic, keep)
        return take

    def subscribe_raw(
        self, key_expr: str, callback: Callable[[RawSample], None], *, unbatch: bool = True
    ) -> None:
        """Every sample matching ``key_expr`` as bytes (for the recorder; wildcard roles only).

        ``unbatch``: a batch (a schema in :data:`messages.BATCH_OF`) comes as one sample per
        message it holds, with the message's schema and JSON (unvalidated), so readers see
        the same samples as without batching; a batch that cannot be split comes as is.
        """
        if not self.role.wildcards:
            raise ValueError(f"service {self.role.service!r} has no wildcard subscriptions")
        batch_of = messages.BATCH_OF if unbatch else {}

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            schema = schema_of(sample.encoding)
            now = steady_wall_ns()  # a step of the wall clock does not move it
            parts = messages.split_batch(payload) if schema in batch_of else None
            raws = (
                [RawSample(key, payload, schema, now)]
                if parts is None
                else [RawSample(key, part, batch_of[schema or ""], now) for part in parts]
            )
            for raw in raws:
                try:
                    callback(raw)
                except Exception:
                    log.exception("raw subscriber callback for %s failed", key_expr)

        self._handles.append(self.session.declare_subscriber(key_expr, on_sample))

    def put_raw(self, key: str, payload: bytes, schema: str | None) -> None:
        """Publish recorded bytes under their original key (replay roles only)."""
        if not self.role.replays:
            raise ValueError(f"service {self.role.service!r} may not replay recordings")
        encoding = encoding_for(schema) if schema else zenoh.Encoding.APPLICATION_JSON
        self.session.put(key, payload, encoding=encoding)

    def serve(
        self,
        topic: keys.Topic,
        handler: Callable[[Any], Any],
        *,
        capacity: int = SERVE_CAPACITY,
        rate_hz: float = SERVE_RATE_HZ,
        burst: float = SERVE_BURST,
    ) -> None:
        """Answer queries on ``topic``: ``handler(request) -> reply message``, in a worker.

        Zenoh keeps the newest ``capacity`` queries (an older one is dropped and ends at
        once, with no reply); one worker thread of this service answers them in order, off
        Zenoh's threads, so a slow handler never stalls the session. An undecodable request
        reaches ``handler`` as an :class:`InvalidMessage` instance, and a request beyond
        the key's rate limit (``rate_hz`` with a burst of ``burst``, token bucket) as a
        :class:`RateLimited` one without being read; ``handler`` must return the reply for
        them too. Every query ends as soon as it is answered (not at the querier's
        timeout). A handler exception is logged and answered with an error reply.
        """
        self._check(topic, self.role.serves, "serve")
        request_codec = codec_for(topic)
        reply_codec = codec_for(topic, reply=True)
        key = self.key(topic)
        queryable = self.session.declare_queryable(key, zenoh.handlers.RingChannel(capacity))
        self._handles.append(queryable)

        def answer(query: zenoh.Query, request: Any) -> None:
            try:
                reply = handler(request)
                query.reply(
                    key, reply_codec.encode(reply), encoding=encoding_for(reply_codec.schema)
                )
            except Exception as exc:
                log.exception("query handler for %s failed", key)
                query.reply_err(f"internal error: {exc}")

        def work() -> None:
            tokens, last = burst, time.monotonic()
            while not self._closing:
                try:
                    query = queryable.recv()
                except Exception:
                    if self._closing:
                        return
                    raise
                now = time.monotonic()
                tokens, last = min(burst, tokens + (now - last) * rate_hz), now
                with query:  # leaving the block finalises the query: the querier is done
                    if tokens < 1.0:
                        self.count_invalid(key, "rate limit")
                        answer(
                            query,
                            RateLimited(f"more than {rate_hz:g} requests/s on {topic.path}"),
                        )
                    else:
                        tokens -= 1.0
                        payload = query.payload.to_bytes() if query.payload is not None else b""
                        request: Any
                        try:
                            request = request_codec.decode(payload)
                        except InvalidMessage as exc:
                            self.count_invalid(key, str(exc))
                            request = exc
                        answer(query, request)
                        del request  # an exception's traceback would keep the query alive
                    del query
                if tokens < 1.0:  # over the limit: at most rate_hz answers a second
                    time.sleep(1.0 / rate_hz)

        self.health.thread(f"serve {topic.path}", work)

    def query(
        self, topic: keys.Topic, request: Any, *, timeout_s: float, unit: str | None = None
    ) -> Any | None:
        """Send ``request`` to the queryable of ``topic``; the first valid reply, or None.

        None means no reply arrived within ``timeout_s`` (no such unit or service).
        """
        self._check(topic, self.role.queries, "query")
        request_codec = codec_for(topic)
        reply_codec = codec_for(topic, reply=True)
        key = topic.key(unit or self.unit)
        replies = self.session.get(
            key,
            payload=request_codec.encode(request),
            encoding=encoding_for(topic.schema),
            timeout=timeout_s,
        )
        for reply in replies:
            if reply.ok is None:
                err = reply.err
                log.warning("error reply on %s: %s", key, err.payload.to_string() if err else "")
                continue
            sample = reply.ok
            try:
                return reply_codec.decode(sample.payload.to_bytes(), schema_of(sample.encoding))
            except InvalidMessage as exc:
                self.count_invalid(key, str(exc))
        return None

    @property
    def instance(self) -> str:
        """This session's instance id: ``<start_ns>-<zid>`` (see :func:`keys.instance_id`)."""
        return keys.instance_id(self.started_ns, self.zid)

    def alive_key(self, *, starting: bool = False) -> str:
        """The key of this session's liveliness token (``starting``: the bridge's check)."""
        return keys.liveliness_key(self.role.service, self.unit, self.instance, starting=starting)

    def declare_alive(self, *, starting: bool = False) -> Any:
        """Declare this service's liveliness token; returns it (undeclared on close).

        The key carries the instance's rank (:meth:`alive_key`). ``starting`` declares the
        bridge's provisional token, held while it checks that no other bridge ranks first.
        """
        token = self.session.liveliness().declare_token(self.alive_key(starting=starting))
        self._handles.append(token)
        return token

    def undeclare(self, handle: Any) -> None:
        """Undeclare one token, publisher or subscriber now instead of on close."""
        with contextlib.suppress(ValueError):
            self._handles.remove(handle)
        handle.undeclare()

    def alive_tokens(self, service: str, timeout_s: float = 1.0) -> list[keys.AliveToken]:
        """The liveliness tokens of ``service`` on this unit held by *other* sessions."""
        replies = self.session.liveliness().get(
            keys.liveliness_wildcard(service, self.unit), timeout=timeout_s
        )
        tokens = (keys.AliveToken.parse(str(r.ok.key_expr)) for r in replies if r.ok is not None)
        return [t for t in tokens if t.zid != self.zid]

    def others_alive(self, service: str, timeout_s: float = 1.0) -> int:
        """How many *other* instances of ``service`` currently hold a liveliness token."""
        return len({t.instance for t in self.alive_tokens(service, timeout_s)})

    def watch_alive(self, service: str, callback: Callable[[keys.AliveToken, bool], None]) -> None:
        """Call ``callback(token, alive)`` as other sessions' tokens of ``service`` come and go.

        A liveliness subscriber with history: the tokens present now arrive first. Runs in
        Zenoh's background thread; the callback must not block or call into Zenoh.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            token = keys.AliveToken.parse(str(sample.key_expr))
            if token.zid == self.zid:
                return
            try:
                callback(token, sample.kind == zenoh.SampleKind.PUT)
            except Exception:
                log.exception("liveliness callback for %s failed", token.key)

        self._handles.append(
            self.session.liveliness().declare_subscriber(
                keys.liveliness_wildcard(service, self.unit), on_sample, history=True
            )
        )


def heartbeat(
    role: keys.Role,
    unit: str,
    seq: int,
    started_monotonic: float,
    state: str = "ok",
    detail: str = "",
    instance: str = "",
) -> messages.Heartbeat:
    """A service heartbeat message (``instance``: the sender's :attr:`Bus.instance`)."""
    import socket

    from skyhold import __version__

    return messages.Heartbeat(
        stamp_ns=time.time_ns(),
        seq=seq,
        service=role.service,
        unit=unit,
        host=socket.gethostname(),
        pid=os.getpid(),
        uptime_s=max(0.0, time.monotonic() - started_monotonic),
        state=state,  # type: ignore[arg-type]
        detail=detail,
        version=__version__,
        instance=instance,
    )
