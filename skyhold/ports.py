"""Free loopback TCP ports that no outgoing connection can take first.

The usual trick, bind port 0 and close, hands out a port from the kernel's *ephemeral*
range. Between that close and the real server's bind, any outgoing ``connect()`` on the
machine may be given the same number as its source port, and the server then fails with
"address in use". Ports below the ephemeral range are never chosen for outgoing
connections, so a port picked there stays free until someone binds it on purpose.
"""

from __future__ import annotations

import os
import socket
import threading
from pathlib import Path

#: Fallback when /proc is not there to say where the ephemeral range starts.
DEFAULT_EPHEMERAL_LOW = 32768
#: The lowest port handed out (above the registered ports most services use).
LOW = 20000

_lock = threading.Lock()
_cursor: int | None = None  # offset into the range of the next port to try


def ephemeral_low(path: Path = Path("/proc/sys/net/ipv4/ip_local_port_range")) -> int:
    """The first port of the kernel's ephemeral (outgoing source) range."""
    try:
        return int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return DEFAULT_EPHEMERAL_LOW


def _bindable(port: int, host: str) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that is free now and below the ephemeral range.

    Each process walks the range from its own pid-derived offset and never hands out the
    same port twice, so concurrent test processes rarely meet. Falls back to the kernel's
    choice (port 0) if the range is exhausted.
    """
    global _cursor
    high = ephemeral_low()
    span = high - LOW
    if span < 100:  # an unusual ephemeral range: nothing to gain
        return _kernel_port(host)
    with _lock:
        if _cursor is None:
            _cursor = (os.getpid() * 7919) % span
        for _ in range(span):
            port = LOW + _cursor
            _cursor = (_cursor + 1) % span
            if _bindable(port, host):
                return port
    return _kernel_port(host)


def _kernel_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])
