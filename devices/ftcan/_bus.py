"""A CAN bus view without its own frames: python-can's ``udp_multicast`` interface as a CAN controller reads.

python-can's ``udp_multicast`` interface (a bus between processes without a kernel module) hands a
sender its own frames back: every process on the group receives every datagram, its own included (the
multicast loop that lets two processes on one machine hear each other), and its
``receive_own_messages=False`` does not remove them.  A CAN controller never reads what it sent
(SocketCAN only with ``recv_own_msgs``).  So on that bus the host's driver reads its own request back
each period (and counts it as a malformed reply, an event of the loop each period), and the sensor
node reads back both frames of each reply: a read, an unpacking and a classification per frame, in the
processes whose wake-ups make the latency.  :class:`EchoFreeBus` drops them.

The interface also sends on the default route's interface (a LAN card, with ``hop_limit=1``: the frames
leave the machine), which costs each frame a trip through that card's driver: about 60 us a frame from
a send to its receipt on this project's CI machine, 22 us on loopback.  :func:`echo_free` sends an IPv4
group's frames on loopback instead (``IP_MULTICAST_IF``; the group is joined on loopback too), for
processes on one machine; a plain ``udp_multicast`` bus on the same machine still hears them and is
heard.
"""

from __future__ import annotations

import collections
import logging
import socket
import time

import can

__all__ = ["EchoFreeBus", "echo_free", "send_on_loopback"]

logger = logging.getLogger(__name__)

#: Seconds a sent frame's echo is awaited; after that an identical frame is taken as another sender's.
ECHO_WINDOW_S = 0.5


class EchoFreeBus(can.BusABC):
    """A view of `bus` that drops the echo of each frame it sent (the first identical frame read back).

    A frame counts as the echo of one sent when it has its identifier, its kind and its data and comes
    within :data:`ECHO_WINDOW_S` of the send; each sent frame drops one echo at most.

    Parameters
    ----------
    bus : can.BusABC
        A bus that hands its own frames back (``udp_multicast``).
    own : bool, default False
        Whether the view owns `bus`: its :meth:`shutdown` then shuts `bus` down too (by default it
        leaves it open for its owner).

    Attributes
    ----------
    echoes : int
        Own frames dropped.

    Examples
    --------
    >>> import can
    >>> a = can.Bus(interface="virtual", channel="echo-doctest", receive_own_messages=True)
    >>> b = can.Bus(interface="virtual", channel="echo-doctest")
    >>> view = EchoFreeBus(a)
    >>> view.send(can.Message(arbitration_id=0x200, data=b"", is_extended_id=False))
    >>> b.send(can.Message(arbitration_id=0x201, data=b"\\x01", is_extended_id=False))
    >>> hex(view.recv(1.0).arbitration_id), view.recv(0.05), view.echoes
    ('0x201', None, 1)
    >>> view.shutdown(); a.shutdown(); b.shutdown()
    """

    def __init__(self, bus: can.BusABC, *, own: bool = False) -> None:
        if not isinstance(bus, can.BusABC):
            raise TypeError(f"bus must be a can.BusABC, got {bus!r}")
        self._inner = bus
        self._own = bool(own)
        self._sent: collections.deque[tuple[float, tuple]] = collections.deque()
        self.echoes = 0
        self.channel_info = f"{getattr(bus, 'channel_info', bus)} without its own frames"
        super().__init__(channel=getattr(bus, "channel", None))

    @staticmethod
    def _key(msg: can.Message) -> tuple:
        return msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, bytes(msg.data)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        self._sent.append((time.monotonic() + ECHO_WINDOW_S, self._key(msg)))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self._inner.recv(remaining)  # the inner bus applies its filters
            if msg is None or not self._is_echo(msg):
                return msg, True  # an echo: read on (what waits behind it, within the same time)

    def _is_echo(self, msg: can.Message) -> bool:
        sent = self._sent
        now = time.monotonic()
        while sent and sent[0][0] < now:
            sent.popleft()  # never came back: another sender's identical frame is not taken for it
        if not sent:
            return False
        key = self._key(msg)
        for i, (_, k) in enumerate(sent):
            if k == key:
                del sent[i]
                self.echoes += 1
                return True
        return False

    def fileno(self) -> int:
        return self._inner.fileno()

    def shutdown(self) -> None:
        """Shut the view down, and the inner bus if the view owns it (else its owner does)."""
        try:
            super().shutdown()
        finally:
            if self._own:
                self._inner.shutdown()


def send_on_loopback(bus: can.BusABC) -> bool:
    """Make a ``udp_multicast`` bus on an IPv4 group send on loopback (and join the group there); whether it could.

    python-can has no option for it: the socket is its interface's (``bus._multicast._socket``).  A bus
    of another kind, an IPv6 group, or a python-can whose interface keeps its socket elsewhere is left
    as it is (False).
    """
    multicast = getattr(bus, "_multicast", None)
    sock, group = getattr(multicast, "_socket", None), getattr(multicast, "group", None)
    if not isinstance(sock, socket.socket) or not isinstance(group, str) or getattr(multicast, "ip_version", 4) != 4:
        return False
    try:
        loopback = socket.inet_aton("127.0.0.1")
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + loopback)
    except OSError as exc:
        logger.debug("the multicast group %s stays on the default interface: %s", group, exc)
        return False
    return True


def echo_free(bus: can.BusABC, interface: str, *, own: bool = False) -> can.BusABC:
    """`bus` itself, or on ``udp_multicast`` an :class:`EchoFreeBus` view of it, its frames sent on loopback.

    `own` is the view's (:class:`EchoFreeBus`): with it, shutting the result down shuts `bus` down,
    whichever it is.

    Examples
    --------
    >>> import can
    >>> bus = can.Bus(interface="virtual", channel="echo-free-doctest")
    >>> echo_free(bus, "virtual") is bus
    True
    >>> bus.shutdown()
    """
    if interface != "udp_multicast":
        return bus
    send_on_loopback(bus)
    return EchoFreeBus(bus, own=own)
