"""``skyhold supervisor live``: a real Foxglove WebSocket server fed by a real Zenoh bus.

The client is a minimal RFC 6455 WebSocket client speaking the Foxglove WebSocket protocol
(``foxglove.sdk.v1``): it reads the advertised channels, subscribes, and decodes the
binary message frames; the ``/tf`` payloads (protobuf ``foxglove.FrameTransforms``) are
decoded with a small wire-format reader (no protobuf package is installed here).
"""

from __future__ import annotations

import base64
import json
import math
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from skyhold.schemas import keys
from skyhold.schemas import messages as m
from skyhold.supervisor import foxglove_view as fv

from .conftest import free_port
from .factories import telemetry


# ------------------------------------------------------------------ WebSocket client
class WsClient:
    """Just enough of a WebSocket client for the Foxglove protocol (no fragmentation)."""

    def __init__(self, port: int, timeout: float = 5.0) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
            ).encode()
        )
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            assert chunk, "server closed during the handshake"
            head += chunk
        head, self.buf = head.split(b"\r\n\r\n", 1)
        assert head.startswith(b"HTTP/1.1 101"), head
        assert b"foxglove.sdk.v1" in head

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            assert chunk, "server closed the connection"
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def recv(self) -> tuple[int, bytes]:
        """(opcode, payload) of the next data frame (1 text, 2 binary)."""
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            payload = self._read(n)
            if b0 & 0x0F in (1, 2):
                return b0 & 0x0F, payload

    def send_json(self, obj: Any) -> None:
        data = json.dumps(obj).encode()
        mask = os.urandom(4)
        n = len(data)
        header = bytes([0x81]) + (
            bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        )
        self.sock.sendall(header + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))

    def close(self) -> None:
        self.sock.close()


# ------------------------------------------------------------------ protobuf wire format
def pb_fields(data: bytes) -> dict[int, list[Any]]:
    """Field number -> values (ints for varints, bytes for length-delimited, float64s)."""
    out: dict[int, list[Any]] = {}
    i = 0

    def varint() -> int:
        nonlocal i
        shift = value = 0
        while True:
            b = data[i]
            i += 1
            value |= (b & 0x7F) << shift
            shift += 7
            if not b & 0x80:
                return value

    while i < len(data):
        tag = varint()
        field, wire = tag >> 3, tag & 7
        if wire == 0:
            v: Any = varint()
        elif wire == 1:
            v = struct.unpack("<d", data[i : i + 8])[0]
            i += 8
        elif wire == 2:
            n = varint()
            v = data[i : i + n]
            i += n
        elif wire == 5:
            v = struct.unpack("<f", data[i : i + 4])[0]
            i += 4
        else:
            raise ValueError(f"wire type {wire}")
        out.setdefault(field, []).append(v)
    return out


def decode_transforms(payload: bytes) -> dict[tuple[str, str], tuple[float, float, float, float]]:
    """(parent, child) -> quaternion (x, y, z, w) of a protobuf foxglove.FrameTransforms."""
    out = {}
    for raw in pb_fields(payload).get(1, []):
        f = pb_fields(raw)  # FrameTransform: 2 parent, 3 child, 5 rotation
        q = pb_fields(f[5][0]) if 5 in f else {}
        quat = tuple(q.get(k, [0.0])[0] for k in (1, 2, 3, 4))
        out[(f[2][0].decode(), f[3][0].decode())] = quat
    return out


# ------------------------------------------------------------------ helpers
def qrot(q: tuple[float, ...], v: np.ndarray) -> np.ndarray:
    x, y, z, w = q
    u = np.array([x, y, z])
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def test_transform_tree_matches_the_emulator_convention() -> None:
    """base<-gimbal<-platform maps +x_p as Rz(psi) Ry(theta) does (emulator's platform_to_base)."""
    for psi, theta in ((0.0, 0.0), (0.4, -0.3), (-math.pi / 4, math.pi / 4), (2.0, 1.2)):
        tfs = decode_transforms(fv.gimbal_transforms(psi, theta, 1_000).encode())
        assert list(tfs) == [("base", "gimbal"), ("gimbal", "platform")]
        qz, qy = tfs[("base", "gimbal")], tfs[("gimbal", "platform")]
        cz, sz, cy, sy = math.cos(psi), math.sin(psi), math.cos(theta), math.sin(theta)
        rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        for v in np.eye(3):
            np.testing.assert_allclose(qrot(qz, qrot(qy, v)), rz @ ry @ v, atol=1e-12)


@pytest.fixture
def live(bus_factory: Any) -> Iterator[tuple[Any, int, subprocess.Popen[str]]]:
    """A publisher bus and a ``skyhold supervisor live`` process connected to it."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    role = keys.Role(
        "testpub", publishes=(keys.BRIDGE_TELEMETRY, keys.EMULATOR_TRUTH), replays=True
    )  # replays: put_raw of any topic, for the Node client's test
    pub_bus = bus_factory.open(role, listen=endpoint)
    port = free_port()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "skyhold",
            "supervisor",
            "live",
            "--port",
            str(port),
            "--connect",
            endpoint,
            "--unit",
            "t1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        assert proc.stdout is not None
        seen: list[str] = []  # INFO log lines (stderr, merged) may come first
        while len(seen) < 20 and not any(f"ws://127.0.0.1:{port}" in x for x in seen):
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line)
        assert any(f"ws://127.0.0.1:{port}" in x for x in seen), seen
        yield pub_bus, port, proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


@pytest.mark.timeout(60)
def test_live_view_advertises_every_topic_and_the_gimbal_pose(live: Any) -> None:
    pub_bus, port, proc = live
    ws = WsClient(port)
    try:
        channels: dict[str, dict[str, Any]] = {}
        expected = {t.key("t1") for t in keys.TOPICS if t.kind == "publish"} | {fv.TF_TOPIC}
        deadline = time.monotonic() + 10
        while not expected <= set(channels) and time.monotonic() < deadline:
            op, data = ws.recv()
            if op == 1:
                msg = json.loads(data)
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
        assert expected <= set(channels), sorted(channels)
        tf = channels[fv.TF_TOPIC]
        assert tf["schemaName"] == "foxglove.FrameTransforms"
        for t in keys.TOPICS:
            if t.kind != "publish":
                continue
            c = channels[t.key("t1")]
            assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
            assert c["schemaName"] == t.schema
            assert json.loads(c["schema"])["title"] == t.schema

        tel_key = keys.BRIDGE_TELEMETRY.key("t1")
        ws.send_json({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": tf["id"]},
            {"id": 2, "channelId": channels[tel_key]["id"]},
        ]})  # fmt: skip
        pub_tel = pub_bus.publisher(keys.BRIDGE_TELEMETRY)
        pub_truth = pub_bus.publisher(keys.EMULATOR_TRUTH)
        psi, theta = 0.3, -0.4
        q_base = (math.cos(0.05), 0.0, math.sin(0.05), 0.0)  # w x y z: 0.1 rad about y
        got_tel: dict[str, Any] | None = None
        got_tf: dict[tuple[str, str], tuple[float, float, float, float]] = {}
        seq = 0
        deadline = time.monotonic() + 15
        while (got_tel is None or len(got_tf) < 3) and time.monotonic() < deadline:
            now = time.time_ns()
            pub_tel.put(telemetry(seq, now, psi=psi, theta=theta))
            pub_truth.put(
                m.GroundTruth(
                    stamp_ns=now, seq=seq, sim_time_s=seq * 0.05, psi=psi, theta=theta,
                    los_i=(1.0, 0.0, 0.0), target_i=(1.0, 0.0, 0.0), target_p=(1.0, 0.0, 0.0),
                    los_error_yaw=0.0, los_error_pitch=0.0, base_attitude_wxyz=q_base,
                    base_rate_b=(0.0, 0.0, 0.0), platform_rate_p=(0.0, 0.0, 0.0),
                )
            )  # fmt: skip
            seq += 1
            ws.sock.settimeout(0.05)
            try:
                while True:
                    op, data = ws.recv()
                    if op != 2 or data[0] != 1:
                        continue
                    sub_id, _log_time = struct.unpack("<IQ", data[1:13])
                    if sub_id == 1:
                        got_tf.update(decode_transforms(data[13:]))
                    elif sub_id == 2:
                        got_tel = json.loads(data[13:])
            except TimeoutError:
                pass
        assert got_tel is not None, "no telemetry relayed"
        assert got_tel["psi"] == psi and got_tel["theta"] == theta
        assert set(got_tf) == {("base", "gimbal"), ("gimbal", "platform"), ("world", "base")}
        np.testing.assert_allclose(
            got_tf[("base", "gimbal")], (0, 0, math.sin(psi / 2), math.cos(psi / 2)), atol=1e-12
        )
        np.testing.assert_allclose(
            got_tf[("gimbal", "platform")],
            (0, math.sin(theta / 2), 0, math.cos(theta / 2)),
            atol=1e-12,
        )
        w, x, y, z = q_base
        np.testing.assert_allclose(got_tf[("world", "base")], (x, y, z, w), atol=1e-12)
    finally:
        ws.close()
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0


# ------------------------------------------------------------------ a real Foxglove client
CLIENT_DIR = Path(__file__).with_name("foxglove_client")


def node_client() -> list[str]:
    """argv prefix of the @foxglove/ws-protocol client; skip (or fail under
    SKYHOLD_REQUIRE_NODE=1, as in CI) when Node or its installed packages are missing."""
    node = shutil.which("node")
    missing = None
    if node is None:
        missing = "node is not installed"
    elif not (CLIENT_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        missing = "no node_modules: run `npm ci --prefix tests/supervisor/foxglove_client`"
    if missing is not None:
        if os.environ.get("SKYHOLD_REQUIRE_NODE") == "1":
            pytest.fail(f"SKYHOLD_REQUIRE_NODE=1: {missing}")
        pytest.skip(missing)
    assert node is not None
    return [node, str(CLIENT_DIR / "client.js")]


def _minimal(ti: Any) -> Any:
    """The smallest valid value of a msgspec type (bounds respected), as JSON data."""
    mi = msgspec.inspect
    if isinstance(ti, mi.Metadata):
        return _minimal(ti.type)
    if isinstance(ti, mi.StructType):
        return {f.encode_name: _minimal(f.type) for f in ti.fields if f.required}
    if isinstance(ti, mi.IntType | mi.FloatType):
        lo = ti.ge if ti.ge is not None else (ti.gt + 1 if ti.gt is not None else 0)
        if ti.le is not None:
            lo = min(lo, ti.le)
        return float(lo) if isinstance(ti, mi.FloatType) else int(lo)
    if isinstance(ti, mi.BoolType):
        return False
    if isinstance(ti, mi.StrType):
        return "x" * (ti.min_length or 0)
    if isinstance(ti, mi.BytesType):
        return base64.b64encode(b"\x00" * (ti.min_length or 0)).decode()
    if isinstance(ti, mi.TupleType):
        return [_minimal(t) for t in ti.item_types]
    if isinstance(ti, mi.ListType | mi.VarTupleType | mi.SetType | mi.FrozenSetType):
        return [_minimal(ti.item_type) for _ in range(ti.min_length or 0)]
    if isinstance(ti, mi.DictType):
        return {}
    if isinstance(ti, mi.EnumType | mi.LiteralType):
        values = [v.value for v in ti.cls] if isinstance(ti, mi.EnumType) else list(ti.values)
        return values[0]
    if isinstance(ti, mi.UnionType):
        return _minimal(next(t for t in ti.types if not isinstance(t, mi.NoneType)))
    if isinstance(ti, mi.NoneType):
        return None
    raise TypeError(f"no minimal value for {ti!r}")


def sample_payload(schema: str, seq: int, **over: Any) -> bytes:
    """A valid JSON payload of ``schema`` (checked by decoding it as that type)."""
    if schema == "skyhold.McuTelemetry":
        return msgspec.json.encode(telemetry(seq, time.time_ns(), **over))
    data = _minimal(msgspec.inspect.type_info(m.MESSAGE_TYPES[schema]))
    data.update(over)
    payload = json.dumps(data).encode()
    msgspec.json.decode(payload, type=m.MESSAGE_TYPES[schema])
    return payload


def _client_events(proc: subprocess.Popen[str]) -> list[dict[str, Any]]:
    out, _ = proc.communicate(timeout=30)
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


@pytest.mark.timeout(90)
def test_foxglove_ws_protocol_client_decodes_one_message_per_channel(live: Any) -> None:
    """@foxglove/ws-protocol (the protocol library of Foxglove's app) over foxglove.sdk.v1:
    every relayed topic and /tf is advertised, subscribed and one message of each decoded,
    JSON channels by their encoding and /tf by the protobuf schema the server sent."""
    argv = node_client()
    replayer, port, _proc = live
    published = {t.key("t1"): t.schema for t in keys.TOPICS if t.kind == "publish"}
    expected = [*published, fv.TF_TOPIC]
    client = subprocess.Popen(
        [*argv, f"ws://127.0.0.1:{port}", "foxglove.sdk.v1", "20", *expected],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    psi, theta = 0.25, -0.1
    q_base = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)  # w x y z: 0.2 rad about x
    sent: dict[str, dict[str, Any]] = {}
    try:
        seq = 0
        deadline = time.monotonic() + 25
        while client.poll() is None and time.monotonic() < deadline:
            for key, schema in published.items():
                assert schema is not None
                over: dict[str, Any] = {}
                if schema == "skyhold.McuTelemetry":
                    over = {"psi": psi, "theta": theta}
                elif schema == "skyhold.GroundTruth":
                    over = {"base_attitude_wxyz": q_base}
                payload = sample_payload(schema, seq, **over)
                sent.setdefault(key, json.loads(payload))
                replayer.put_raw(key, payload, schema)
            seq += 1
            time.sleep(0.05)
        events = _client_events(client)
    finally:
        if client.poll() is None:
            os.killpg(client.pid, signal.SIGKILL)
            client.wait()
    assert client.returncode == 0, events
    assert events[0] == {"event": "open", "protocol": "foxglove.sdk.v1"}, events[:3]
    got = {e["topic"]: e for e in events if e["event"] == "message"}
    assert set(got) == set(expected), sorted(got)
    for key, schema in published.items():
        assert got[key]["schemaName"] == schema
        first = got[key]["message"]
        assert set(first) == set(sent[key]), key  # the relayed JSON, field for field
        if schema == "skyhold.McuTelemetry":
            assert first["psi"] == psi and first["theta"] == theta
    transforms = got[fv.TF_TOPIC]["message"]["transforms"]
    tf = {(t["parentFrameId"], t["childFrameId"]): t["rotation"] for t in transforms}
    want = {
        ("base", "gimbal"): (0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2)),
        ("gimbal", "platform"): (0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)),
        ("world", "base"): (q_base[1], q_base[2], q_base[3], q_base[0]),
    }
    assert tf and set(tf) <= set(want), tf  # telemetry's pair or the truth's base
    for pair, q in tf.items():
        np.testing.assert_allclose([q["x"], q["y"], q["z"], q["w"]], want[pair], atol=1e-12)


@pytest.mark.timeout(60)
def test_the_old_subprotocol_is_refused(live: Any) -> None:
    """foxglove-sdk serves foxglove.sdk.v1 only: a client offering just
    foxglove.websocket.v1 (older Foxglove apps, Lichtblick 1.21 and older) gets HTTP 400, as
    docs/supervisor.md says. Should the SDK accept both, this fails: update the docs."""
    argv = node_client()
    _pub_bus, port, _proc = live
    client = subprocess.run(
        [*argv, f"ws://127.0.0.1:{port}", "foxglove.websocket.v1", "10", fv.TF_TOPIC],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    events = [json.loads(x) for x in client.stdout.splitlines() if x.startswith("{")]
    assert client.returncode == 1 and events[0]["status"] == 400, (client.stdout, client.stderr)
