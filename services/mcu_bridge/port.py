"""Serial ports behind one small interface, so the bridge can be tested without hardware.

:func:`open_port` opens any pyserial URL (``/dev/ttyACM0``, ``/dev/pts/3``, ``loop://``,
``rfc2217://``...) through pyserial, except ``socket://host:port``, which is opened as a
plain TCP socket: pyserial's socket back-end reports at most one byte in ``in_waiting``,
so reading "whatever has arrived" would cost one call per byte at 1 kHz telemetry.
"""

from __future__ import annotations

import contextlib
import select
import socket
from collections.abc import Callable
from typing import Protocol
from urllib.parse import urlsplit

import serial

#: Largest read per call (bytes).
READ_CHUNK = 65536


class PortError(OSError):
    """The port cannot be opened, or it failed or closed while in use."""


class Port(Protocol):
    """A byte stream to the MCU."""

    def read_some(self, timeout_s: float) -> bytes:
        """Whatever has arrived, waiting up to ``timeout_s`` (s) for the first byte.

        Returns b"" on timeout; raises :class:`PortError` if the port failed or closed.
        """
        ...

    def write(self, data: bytes) -> None:
        """Write all of ``data``; raises :class:`PortError` on failure."""
        ...

    def close(self) -> None:
        """Close the port (idempotent)."""
        ...


PortFactory = Callable[[str, int], Port]


class SocketPort:
    """``socket://host:port``: a TCP connection (the emulator's serial endpoint)."""

    def __init__(self, host: str, port: int, connect_timeout_s: float = 2.0) -> None:
        try:
            self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        except OSError as exc:
            raise PortError(f"cannot connect to {host}:{port}: {exc}") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.settimeout(2.0)  # bounds a blocked write; reads use select
        self._closed = False

    def read_some(self, timeout_s: float) -> bytes:
        try:
            ready, _, _ = select.select([self._sock], [], [], timeout_s)
            if not ready:
                return b""
            data = self._sock.recv(READ_CHUNK)
        except (OSError, ValueError) as exc:
            raise PortError(f"socket read failed: {exc}") from exc
        if not data:
            raise PortError("peer closed the connection")
        return data

    def write(self, data: bytes) -> None:
        try:
            self._sock.sendall(data)
        except (OSError, ValueError) as exc:
            raise PortError(f"socket write failed: {exc}") from exc

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(OSError):
                self._sock.shutdown(socket.SHUT_RDWR)
            self._sock.close()


class SerialPort:
    """Any other pyserial URL or device path, at ``baud`` bit/s (8N1)."""

    def __init__(self, url: str, baud: int) -> None:
        try:
            self._ser = serial.serial_for_url(url, baudrate=baud, timeout=0.05, write_timeout=2.0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise PortError(f"cannot open {url}: {exc}") from exc

    def read_some(self, timeout_s: float) -> bytes:
        try:
            if self._ser.timeout != timeout_s:
                self._ser.timeout = timeout_s
            first = bytes(self._ser.read(1))
            if not first:
                return b""
            waiting = self._ser.in_waiting
            return first + bytes(self._ser.read(min(waiting, READ_CHUNK))) if waiting else first
        except (serial.SerialException, OSError, TypeError, ValueError) as exc:
            raise PortError(f"serial read failed: {exc}") from exc

    def write(self, data: bytes) -> None:
        try:
            self._ser.write(data)
        except (serial.SerialException, OSError, TypeError, ValueError) as exc:
            raise PortError(f"serial write failed: {exc}") from exc

    def close(self) -> None:
        with contextlib.suppress(serial.SerialException, OSError):
            self._ser.close()


def open_port(url: str, baud: int) -> Port:
    """Open ``url`` (see the module docstring); raises :class:`PortError`."""
    if url.startswith("socket://"):
        parts = urlsplit(url)
        if not parts.hostname or parts.port is None:
            raise PortError(f"bad socket URL {url!r}: expected socket://host:port")
        return SocketPort(parts.hostname, parts.port)
    return SerialPort(url, baud)
