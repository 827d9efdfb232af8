"""python-can's udp_multicast bus as a CAN controller reads it: without its own frames, on loopback."""

from __future__ import annotations

import socket
import time
import uuid

import can
import pytest
from hil._links import multicast_works

from devices.ftcan import (
    EchoFreeBus,
    SensorEmulator,
    echo_free,
    open_wrench_source,
    send_on_loopback,
)
from devices.ftcan._bus import ECHO_WINDOW_S

GROUP = "239.74.163.42"  # not the other tests' nor the bench's


def _frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


_NO_MULTICAST = multicast_works(GROUP)
MULTICAST = pytest.mark.skipif(_NO_MULTICAST is not None, reason=str(_NO_MULTICAST))


def test_the_view_drops_each_own_frame_once_and_keeps_what_others_send_and_what_waits_behind():
    channel = f"echo-{uuid.uuid4().hex}"
    own = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)
    other = can.Bus(interface="virtual", channel=channel)
    view = EchoFreeBus(own)
    try:
        view.send(_frame(0x200))
        other.send(_frame(0x200))  # the same frame from another sender: not an echo (one per frame sent)
        other.send(_frame(0x201, b"\x01"))
        got = [view.recv(0.0), view.recv(0.0), view.recv(0.0)]  # no wait: read on past the echo
        assert [m.arbitration_id for m in got[:2]] == [0x200, 0x201] and got[2] is None and view.echoes == 1
        # an own frame whose echo never came: after the window an identical frame is another sender's
        view._sent.append((time.monotonic() - 1e-3, view._key(_frame(0x300))))
        other.send(_frame(0x300))
        assert view.recv(1.0).arbitration_id == 0x300 and view.echoes == 1
        assert ECHO_WINDOW_S > 0.05
        with pytest.raises(TypeError, match="bus must be a can.BusABC"):
            EchoFreeBus(object())
    finally:
        view.shutdown()
        own.shutdown()
        other.shutdown()
    assert echo_free(other, "virtual") is other


@MULTICAST
def test_a_multicast_bus_sent_on_loopback_still_hears_and_is_heard_by_a_plain_one():
    a = can.Bus(interface="udp_multicast", channel=GROUP)
    b = can.Bus(interface="udp_multicast", channel=GROUP)
    view = echo_free(a, "udp_multicast")
    try:
        assert isinstance(view, EchoFreeBus)
        sock = getattr(getattr(a, "_multicast", None), "_socket", None)  # python-can's; a release may move it
        if sock is not None:
            assert socket.inet_ntoa(sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)) == "127.0.0.1"
        view.send(_frame(0x211, b"\x02"))
        assert b.recv(2.0).arbitration_id == 0x211
        assert view.recv(0.1) is None and view.echoes == 1  # its own frame came back, and was dropped
        b.send(_frame(0x212, b"\x03"))
        assert view.recv(2.0).arbitration_id == 0x212
        assert not send_on_loopback(can.Bus(interface="virtual", channel="not-multicast"))
    finally:
        view.shutdown()
        a.shutdown()
        b.shutdown()




def test_a_view_that_owns_its_bus_shuts_it_down():
    channel = f"echo-{uuid.uuid4().hex}"
    inner, kept = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    EchoFreeBus(inner, own=True).shutdown()
    EchoFreeBus(kept).shutdown()
    assert inner._is_shutdown and not kept._is_shutdown
    kept.shutdown()


@MULTICAST
def test_the_sensor_opened_on_udp_multicast_does_not_read_its_own_requests_as_replies():
    """open_wrench_source (ftkit-calibrate --can udp_multicast:GROUP) against a node in a thread."""
    node_bus = echo_free(can.Bus(interface="udp_multicast", channel=GROUP), "udp_multicast", own=True)
    node = SensorEmulator(node_bus, lambda t: [0.0, 0.0, 5.0, 0.0, 0.0, 0.1], base_id=0x3D, gauge_noise=0.0).start()
    try:
        with open_wrench_source(f"udp_multicast:{GROUP}", base_id=0x3D, timeout=1.0) as source:
            samples = [source.read() for _ in range(20)]
            stats = source.stats
        assert all(abs(s.wrench[2] - 5.0) < 0.05 for s in samples), [s.wrench for s in samples[:3]]
        # on the bare interface every request came back and was counted malformed or unmatched
        assert stats.samples == 20 and stats.malformed == 0 and stats.unmatched == 0 and stats.unknown_ids == 0
        assert source.bus._is_shutdown and source.bus._inner._is_shutdown  # the view owned the bus
    finally:
        node.stop()
        node_bus.shutdown()
    assert node.stats.requests >= 20
