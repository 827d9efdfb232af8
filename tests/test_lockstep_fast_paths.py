"""The shortcuts of the lockstep runtime's per-period paths give what the plain paths give."""

from __future__ import annotations

import select
import socket

import can
import numpy as np
import pytest

from devices.ftcan import FTSensor, SensorEmulator
from devices.ftcan._emulator import _idle
from devices.haptic import HapticIOError
from devices.haptic._net import receive_waiting
from ftkit.clock import SimulatedClock
from ftkit.kinematics import Robot
from test_teleop import Rig


# ---------------------------------------------------------------- a poll before a read of the haptic sockets


@pytest.fixture()
def pair():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    poller = select.poll()
    poller.register(rx, select.POLLIN)
    yield rx, tx, poller
    rx.close()
    tx.close()


@pytest.mark.parametrize("use_poller", [False, True])
def test_receive_waiting_hands_every_datagram_waiting_with_or_without_a_poller(pair, use_poller):
    rx, tx, poller = pair
    got = []
    handle = lambda data, sender: got.append((data, sender))  # noqa: E731
    poller = poller if use_poller else None
    assert receive_waiting(rx, handle, 0.0, "test", poller) == 0  # nothing waits
    for k in range(3):
        tx.sendto(bytes([k]) * 5, rx.getsockname())
    assert receive_waiting(rx, handle, 0.0, "test", poller) == 3
    assert [d for d, _ in got] == [b"\x00" * 5, b"\x01" * 5, b"\x02" * 5]
    assert all(s == tx.getsockname() for _, s in got)
    assert receive_waiting(rx, handle, 0.0, "test", poller) == 0
    tx.sendto(b"late", rx.getsockname())
    assert receive_waiting(rx, handle, 1.0, "test", poller) == 1  # waits for a first one
    assert got[-1][0] == b"late"


def test_receive_waiting_with_a_poller_skips_an_icmp_error_and_reports_a_closed_socket(pair):
    rx, tx, poller = pair
    closed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closed.bind(("127.0.0.1", 0))
    nobody = closed.getsockname()
    closed.close()
    rx.sendto(b"x", nobody)  # the port unreachable error waits on rx
    tx.sendto(b"y", rx.getsockname())
    got = []
    n = 0
    for _ in range(3):  # the error and the datagram, whichever the kernel reports first
        n += receive_waiting(rx, lambda d, s: got.append(d), 0.0, "test", poller)
    assert n == 1 and got == [b"y"]
    rx.close()
    with pytest.raises(HapticIOError, match="test's socket failed"):
        receive_waiting(rx, lambda d, s: None, 0.0, "test", poller)


# ---------------------------------------------------------------- a look at the virtual bus's queue


def test_idle_knows_an_empty_virtual_bus_and_nothing_else():
    a = can.Bus(interface="virtual", channel="idle-test")
    b = can.Bus(interface="virtual", channel="idle-test")
    try:
        assert _idle(b)
        a.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"))
        assert not _idle(b) and _idle(a)  # a does not hear itself
        assert b.recv(0.0).arbitration_id == 0x123
        assert _idle(b)
    finally:
        a.shutdown()
        b.shutdown()

    class Other(can.BusABC):  # another interface, even one with a queue of its own: read it
        def __init__(self):
            import queue

            self.queue = queue.Queue()
            super().__init__(channel="other")

        def send(self, msg, timeout=None):
            pass

    other = Other()
    assert not _idle(other)
    other.shutdown()


def test_a_lockstep_node_answers_every_request_and_leaves_nothing_unread():
    clock = SimulatedClock()
    node_bus = can.Bus(interface="virtual", channel="lockstep-idle")
    host_bus = can.Bus(interface="virtual", channel="lockstep-idle")
    wrench = np.array([1.0, -2.0, 3.0, 0.1, -0.2, 0.3])
    node = SensorEmulator(node_bus, lambda t: wrench, gauge_noise=0.0, clock=clock, threaded=False).start()
    view = node.lockstep(host_bus, timeout=5.0)
    try:
        sensor = FTSensor(view, clock=clock, timeout=1.0)
        before = node.stats.requests
        for k in range(20):
            clock.advance(0.01)
            sample = sensor.read()
            np.testing.assert_allclose(sample.wrench, wrench, atol=0.05)
        assert node.stats.requests - before == 20
        assert sensor.stats.timeouts == 0 and sensor.stats.drained == 0
        assert _idle(node_bus) and _idle(host_bus)
        assert view.recv(0.0) is None
        host_bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""))  # to nobody's bus
        node_bus.send(can.Message(arbitration_id=0x7FE, is_extended_id=False, data=b"\x02"))
        assert view.recv(0.0).arbitration_id == 0x7FE  # a frame waiting is read as before
    finally:
        sensor.close()
        view.shutdown()
        node.stop()
        node_bus.shutdown()
        host_bus.shutdown()


# ---------------------------------------------------------------- the loop's look at the devices' counters


class _Counted:
    def __init__(self, stats):
        self.stats = stats


@pytest.fixture(scope="module")
def robot():
    return Robot.bundled("rx60")


def test_counters_that_move_together_are_events_in_the_devices_order(robot):
    counters = {"requests": 0, "samples": 0, "malformed": 0, "duplicates": 0, "bus_errors": 0}
    device = _Counted(counters)
    rig = Rig(robot, watch={"sensor": device})
    rig.run(0.05)
    for _ in range(3):  # traffic only: no event
        counters["requests"] += 1
        counters["samples"] += 1
        rig.run(0.01)
    assert not any(e.kind.startswith("sensor.") for e in rig.loop.events)
    counters["bus_errors"] += 2
    counters["malformed"] += 1
    counters["requests"] += 1
    rig.run(0.01)
    kinds = [e.kind for e in rig.loop.events if e.kind.startswith("sensor.")]
    assert kinds == ["sensor.malformed", "sensor.bus_errors"]  # the order of the device's counters
    assert rig.loop.counts["sensor.malformed"] == 1 and rig.loop.counts["sensor.bus_errors"] == 2
    assert "sensor.requests" not in rig.loop.counts


def test_counters_that_cannot_be_hashed_are_still_watched(robot):
    counters = {"requests": 0, "malformed": 0, "history": [1, 2]}
    rig = Rig(robot, watch={"sensor": _Counted(counters)})
    rig.run(0.05)
    counters["malformed"] += 3
    counters["requests"] += 1
    rig.run(0.01)
    assert rig.loop.counts["sensor.malformed"] == 3
    assert "sensor.requests" not in rig.loop.counts and "sensor.history" not in rig.loop.counts
