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
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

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
    role = keys.Role("testpub", publishes=(keys.BRIDGE_TELEMETRY, keys.EMULATOR_TRUTH))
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
