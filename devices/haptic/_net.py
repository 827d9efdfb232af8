"""UDP socket helpers shared by the two ends of the haptic stream."""

from __future__ import annotations

import ipaddress
import math
import select
import socket
from collections.abc import Callable
from typing import Any

from devices.haptic._errors import HapticIOError
from ftkit.validation import check_finite_scalar, check_integer

__all__ = [
    "bind_udp",
    "wake",
    "check_port",
    "check_timeout",
    "check_address",
    "is_loopback",
    "resolve_address",
    "require_loopback",
    "receive_waiting",
]

#: Receive buffer asked for (the kernel may grant less): about a second of a 1 kHz stream
#: plus a flood, so a stalled thread does not lose datagrams.
RECEIVE_BUFFER = 1 << 20
#: Longest a blocked read waits before it looks at its stop flag (s).
READ_TIMEOUT = 0.2
#: Larger than any frame of the dialect (56 bytes, 69 signed).
MAX_DATAGRAM = 512


def check_port(port: Any, name: str = "port") -> int:
    """Return `port` as an int in 0-65535, or raise naming `name`."""
    port = check_integer(port, name, minimum=0)
    if port > 65535:
        raise ValueError(f"{name} must be at most 65535, got {port}")
    return port


def check_timeout(timeout: Any) -> float:
    """Return `timeout` as a non-negative finite float, or raise naming it."""
    if type(timeout) is float and 0.0 <= timeout < math.inf:  # the hot path: every wait checks one
        return timeout
    out = check_finite_scalar(timeout, "timeout")
    if out < 0:
        raise ValueError(f"timeout must be non-negative, got {out}")
    return out


def check_address(address: Any, name: str = "address") -> tuple[str, int]:
    """Return `address` as a (host, port) tuple, or raise naming `name`."""
    if not isinstance(address, (tuple, list)) or len(address) < 2 or not isinstance(address[0], str):
        raise TypeError(f"{name} must be a (host, port) tuple, got {address!r}")
    return address[0], check_port(address[1], f"{name}[1]")


def is_loopback(host: str) -> bool:
    """Whether `host` (a literal address or a name) means this machine's loopback only.

    A name counts when every address it resolves to is a loopback address
    (127.0.0.0/8, ::1); a name that does not resolve does not count.
    """
    try:
        return ipaddress.ip_address(host.split("%", 1)[0]).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError):
        return False
    return bool(infos) and all(ipaddress.ip_address(info[4][0].split("%", 1)[0]).is_loopback for info in infos)


def require_loopback(host: str, name: str) -> None:
    """Refuse a `host` that is not loopback, for the insecure unsigned mode (ValueError naming `name`)."""
    if not is_loopback(host):
        raise ValueError(
            f"insecure_unsigned_loopback=True works on loopback only, but {name} is {host!r}: "
            "give signing a key file instead"
        )


def resolve_address(address: tuple[str, int], family: int = 0) -> tuple[str, int]:
    """Return `address` with its host resolved (for a socket of `family`) to the numeric form a sender has.

    Raises
    ------
    HapticIOError
        The name does not resolve (for that family).
    """
    host, port = address
    try:
        info = socket.getaddrinfo(host, port, family, socket.SOCK_DGRAM)[0]
    except (OSError, UnicodeError) as exc:
        raise HapticIOError(f"cannot resolve {host}:{port}: {exc}") from exc
    return info[4][0], int(info[4][1])


def bind_udp(host: str, port: int) -> socket.socket:
    """Return a UDP socket bound to (`host`, `port`), with a large receive buffer and a read timeout.

    Raises
    ------
    HapticIOError
        The address does not resolve or cannot be bound.
    """
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0][0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
    except OSError as exc:
        raise HapticIOError(f"cannot open a UDP socket for {host}:{port}: {exc}") from exc
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        sock.bind((host, port))
        sock.settimeout(READ_TIMEOUT)
    except OSError as exc:
        sock.close()
        raise HapticIOError(f"cannot bind UDP {host}:{port}: {exc}") from exc
    return sock


def receive_waiting(sock: socket.socket, handle: Callable[[bytes, tuple], Any], timeout: float, owner: str,
                    poller: Any = None) -> int:
    """Hand every datagram waiting on the non-blocking `sock` to ``handle(data, sender)``; return how many.

    Waits up to `timeout` s for a first datagram when none is waiting.  An
    ICMP error left by an earlier send is skipped.  A `poller`
    (:func:`select.poll` with `sock` registered for reading) tells first
    whether anything is waiting, instead of a read that fails (a raised
    ``BlockingIOError`` costs several times a poll).

    Raises
    ------
    HapticIOError
        The socket failed (the message names `owner`).
    """
    n = 0
    while True:
        if poller is not None and (n or timeout <= 0.0):
            try:
                if not poller.poll(0):
                    return n
            except (OSError, ValueError) as exc:
                raise HapticIOError(f"{owner}'s socket failed: {exc}") from exc
        try:
            data, sender = sock.recvfrom(MAX_DATAGRAM)
        except BlockingIOError:
            if n or timeout <= 0.0 or not readable(sock, timeout, owner):
                return n
            timeout = 0.0
            continue
        except (ConnectionRefusedError, ConnectionResetError):
            continue  # an ICMP error for an earlier send; the socket is fine
        except OSError as exc:
            raise HapticIOError(f"{owner}'s socket failed: {exc}") from exc
        n += 1
        handle(data, sender[:2])


def readable(sock: socket.socket, timeout: float, owner: str) -> bool:
    """Whether `sock` has a datagram to read within `timeout` s (HapticIOError naming `owner` if it failed)."""
    try:
        ready, _, _ = select.select([sock], [], [], timeout)
    except (OSError, ValueError) as exc:
        raise HapticIOError(f"{owner}'s socket failed: {exc}") from exc
    return bool(ready)


def wake(sock: socket.socket) -> None:
    """Send an empty datagram to `sock`, so that a thread blocked reading it returns at once."""
    try:
        host, port = sock.getsockname()[:2]
        host = {"0.0.0.0": "127.0.0.1", "::": "::1"}.get(host, host)
        with socket.socket(sock.family, socket.SOCK_DGRAM) as poke:
            poke.sendto(b"", (host, port))
    except OSError:
        pass  # the reader's timeout ends it all the same
