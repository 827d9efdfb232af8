"""The arm link of a world node in its own process: the simulated arm served over authenticated loopback UDP."""

from __future__ import annotations

import hashlib
import hmac
import itertools
import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from devices.haptic import SigningKey, create_key_file
from ftkit.clock import SimulatedClock
from sim.container import ContainerWorld, SimArm, WorldLink
from sim.container.__main__ import main
from sim.container._armlink import (
    STATE,
    TARGET,
    ArmLinkError,
    ArmLinkTimeout,
    ArmServer,
    RemoteArm,
    _Codec,
    arm_link_key,
)
from sim.container._world import HOME_Q
from ftkit.protocols import RobotArm

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def world_arm():
    return SimArm(WorldLink(ContainerWorld(), SimulatedClock(start=7.0)))


@pytest.fixture
def key():
    return arm_link_key(SigningKey.generate())


@pytest.fixture
def server(world_arm, key):
    s = ArmServer(world_arm, key).start()
    yield s
    s.close()


def test_the_remote_arm_drives_the_served_arm_and_reads_the_world(server, key):
    arm = RemoteArm(server.address, key, timeout=2.0)
    try:
        assert isinstance(arm, RobotArm) and isinstance(server.arm, RobotArm)  # what TeleopLoop drives
        origin = arm.reset((0.5, -0.5))
        world = server.arm.link.world
        assert origin == server.arm.link.origin == 7.0 and np.allclose(world.q, HOME_Q, atol=1e-6)
        state = arm.state()
        np.testing.assert_array_equal(state.q, world.q)  # f64 on the wire: exact
        np.testing.assert_array_equal(state.T_base_sensor, server.arm.link.sensor_pose())
        assert state.inside and state.fault is None and state.t == 7.0 + world.time
        target = HOME_Q + np.array([0.0, 0.01, -0.01, 0.0, 0.02, 0.0])
        arm.send_joint_target(target)
        arm.state()  # the target went first (one socket, in order): it has been applied
        np.testing.assert_array_equal(world.data.ctrl, target)
        arm.stop()
        assert server.arm.stopped
        arm.send_joint_target(HOME_Q)  # refused by the stopped arm: reported in the next state
        assert "target refused" in arm.joint_state().fault and server.counts["refused"] == 1
        arm.enable()
        assert arm.joint_state().fault is None
        arm.hold()
        with pytest.raises(ValueError, match="six finite"):
            arm.send_joint_target([np.nan] * 6)
    finally:
        arm.close()


def test_a_wrong_key_is_never_answered_nor_obeyed(server, key):
    intruder = RemoteArm(server.address, arm_link_key(SigningKey.generate()), timeout=0.2)
    ctrl = server.arm.link.world.data.ctrl.copy()
    try:
        intruder.send_joint_target(HOME_Q + 0.3)
        with pytest.raises(ArmLinkTimeout):
            intruder.joint_state()
    finally:
        intruder.close()
    assert server.counts["rejected"] == 2 and server.counts["target"] == 0
    np.testing.assert_array_equal(server.arm.link.world.data.ctrl, ctrl)


def test_replayed_tampered_and_old_datagrams_are_dropped(server, key):
    codec = _Codec(key)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    arm = RemoteArm(server.address, key, timeout=2.0)
    try:
        arm.reset((0.0, 0.0))
        seq = time.monotonic_ns()
        good = codec.pack(TARGET, seq, np.asarray(HOME_Q + 0.01, dtype="<f8").tobytes())
        tampered = bytearray(codec.pack(TARGET, seq + 1, np.asarray(HOME_Q + 0.2, dtype="<f8").tobytes()))
        tampered[20] ^= 0x01
        old = codec.pack(TARGET, seq - 10**9, np.asarray(HOME_Q + 0.3, dtype="<f8").tobytes())
        for datagram in (good, good, bytes(tampered), old):
            sock.sendto(datagram, server.address)
        arm.state()  # served after the four: the server has seen them all
        np.testing.assert_array_equal(server.arm.link.world.data.ctrl, HOME_Q + 0.01)
        assert server.counts["target"] == 1 and server.counts["stale"] == 2 and server.counts["rejected"] == 1
    finally:
        sock.close()
        arm.close()


def test_an_arm_that_is_gone_times_out_and_only_loopback_is_spoken(world_arm, key):
    server = ArmServer(world_arm, key).start()
    address = server.address
    server.close()
    arm = RemoteArm(address, key, timeout=0.1)
    try:
        t0 = time.monotonic()
        with pytest.raises(ArmLinkTimeout, match="did not answer within 0.1 s"):
            arm.hold()
        assert time.monotonic() - t0 < 5.0 and arm.timeouts == 1
        assert isinstance(ArmLinkTimeout("x"), (ArmLinkError, TimeoutError))
    finally:
        arm.close()
    with pytest.raises(ValueError, match="loopback"):
        ArmServer(world_arm, key, host="0.0.0.0")
    with pytest.raises(ValueError, match="loopback"):
        RemoteArm(("192.0.2.1", 9), key)


def test_the_node_command_serves_until_sigterm(tmp_path):
    key = tmp_path / "arm.key"
    create_key_file(key)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    node = subprocess.Popen([sys.executable, "-m", "sim.container", "node", "--can", "virtual:armlink-test",
                             "--key", str(key)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, cwd=ROOT)
    try:
        ready, _, _ = select.select([node.stdout], [], [], 120)
        line = node.stdout.readline() if ready else ""
        assert line.startswith("READY can=virtual:armlink-test base_id=0x20 clock=wall arm=127.0.0.1:"), line
        host, port = line.split("arm=")[1].split(":")
        arm = RemoteArm((host, int(port)), arm_link_key(key), timeout=5.0)
        try:
            assert np.allclose(arm.joint_state().q, HOME_Q, atol=1e-3)
        finally:
            arm.close()
        node.send_signal(signal.SIGTERM)
        out, err = node.communicate(timeout=60)
    finally:
        if node.poll() is None:
            node.kill()
            node.communicate()
    assert node.returncode == 0, err
    assert out.startswith("STOPPED requests=0") and "'state': 1" in out


def _signed(key: bytes, magic: bytes, version: int, kind: int, seq: int, payload: bytes = b"") -> bytes:
    """A datagram framed and signed as the module's docstring says, independently of its _Codec."""
    body = magic + bytes([version, kind]) + seq.to_bytes(8, "little") + payload
    return body + hmac.new(key, body, hashlib.sha256).digest()[:16]


def test_malformed_and_out_of_range_datagrams_are_dropped_counted_and_never_obeyed(server, key):
    arm = RemoteArm(server.address, key, timeout=2.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        arm.reset((0.0, 0.0))
        world = server.arm.link.world
        ctrl = world.data.ctrl.copy()

        def q(v):
            return np.asarray(v, dtype="<f8").tobytes()

        seq = itertools.count(time.monotonic_ns())  # after the reset's, before the next state request's
        upper = world.robot.upper_limits
        rejected = [
            b"",  # empty
            b"FTAL\x01",  # short
            _signed(key, b"FTAX", 1, TARGET, next(seq), q(HOME_Q + 0.05)),  # wrong magic, well signed
            _signed(key, b"FTAL", 2, TARGET, next(seq), q(HOME_Q + 0.05)),  # wrong version
            _signed(key, b"FTAL", 1, 99, next(seq), q(HOME_Q + 0.05)),  # unknown kind
            _signed(key, b"FTAL", 1, TARGET, next(seq), q(HOME_Q[:5])),  # five joints
            _signed(key, b"FTAL", 1, TARGET, next(seq), q(HOME_Q) + b"\x00"),  # one byte too many
            _signed(key, b"FTAL", 1, STATE, next(seq), b"\x00"),  # a state request with a payload
            _signed(key, b"FTAL", 1, TARGET, next(seq), q(HOME_Q + 0.05)) + bytes(4000),  # oversized
        ]
        refused = [
            _signed(key, b"FTAL", 1, TARGET, next(seq), q(np.r_[HOME_Q[:5], np.nan])),
            _signed(key, b"FTAL", 1, TARGET, next(seq), q(np.r_[np.inf, HOME_Q[1:]])),
            _signed(key, b"FTAL", 1, TARGET, next(seq), q(np.r_[HOME_Q[:2], upper[2] + 0.1, HOME_Q[3:]])),
        ]
        for datagram in rejected + refused:
            sock.sendto(datagram, server.address)
        state = arm.state()  # served after them all: the server thread is alive
        assert server.counts["rejected"] == len(rejected) and server.counts["refused"] == len(refused)
        assert server.counts["target"] == len(refused) and server.counts["errors"] == 0
        assert "joint limits" in state.fault
        np.testing.assert_array_equal(world.data.ctrl, ctrl)  # none reached the arm
        # a well-signed request from an address that is not loopback is dropped too
        assert server._handle(_signed(key, b"FTAL", 1, STATE, time.monotonic_ns()), ("192.0.2.7", 40000)) is None
        assert server.counts["rejected"] == len(rejected) + 1 and server.counts["state"] == 1
        arm.send_joint_target(HOME_Q + 0.01)  # a good target is taken again and clears the refusal
        assert arm.joint_state().fault is None
        np.testing.assert_array_equal(world.data.ctrl, HOME_Q + 0.01)
    finally:
        sock.close()
        arm.close()


def test_a_datagram_recorded_before_a_server_restart_is_stale_and_a_restarted_client_is_served(world_arm, key):
    before = _signed(key, b"FTAL", 1, TARGET, time.monotonic_ns(), np.asarray(HOME_Q + 0.2, "<f8").tobytes())
    server = ArmServer(world_arm, key).start()  # the restarted server
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    arm = RemoteArm(server.address, key, timeout=2.0)
    try:
        ctrl = world_arm.link.world.data.ctrl.copy()
        sock.sendto(before, server.address)  # replayed from the previous life, before any live request
        arm.state()
        assert server.counts["stale"] == 1 and server.counts["target"] == 0
        np.testing.assert_array_equal(world_arm.link.world.data.ctrl, ctrl)
        arm.close()
        arm = RemoteArm(server.address, key, timeout=2.0)  # the client restarts: a fresh socket and seq
        arm.reset((0.0, 0.0))
        arm.send_joint_target(HOME_Q + 0.01)
        assert arm.joint_state().fault is None and server.counts["target"] == 1
        np.testing.assert_array_equal(world_arm.link.world.data.ctrl, HOME_Q + 0.01)
    finally:
        sock.close()
        arm.close()
        server.close()
    assert not server._thread.is_alive() and server._sock.fileno() == -1  # closed: no thread, no socket


def test_a_reset_the_world_refuses_is_answered_as_refused_not_left_to_time_out(server, key):
    arm = RemoteArm(server.address, key, timeout=2.0)
    try:
        t0 = time.monotonic()
        with pytest.raises(ArmLinkError, match="reset refused.*ball_uv") as info:
            arm.reset((2.0, 0.0))  # outside [-1, 1]^2
        assert not isinstance(info.value, ArmLinkTimeout) and time.monotonic() - t0 < 1.5
        with pytest.raises(ArmLinkError, match="reset refused"):
            arm.reset((float("nan"), 0.0))
        assert server.counts["reset"] == 2 and server.counts["errors"] == 0
        assert arm.reset((0.0, 0.0)) == server.arm.link.origin  # still serving
    finally:
        arm.close()


def test_ports_out_of_range_are_refused_with_a_message_and_exit_status_2(world_arm, key, tmp_path, capsys):
    with pytest.raises(ValueError, match="port must be a UDP port"):
        ArmServer(world_arm, key, port=70000)
    with pytest.raises(ValueError, match="port must be a UDP port"):
        RemoteArm(("127.0.0.1", 70000), key)
    key_file = tmp_path / "arm.key"
    create_key_file(key_file)
    assert main(["node", "--can", "virtual:x", "--key", str(key_file), "--port", "70000"]) == 2
    assert main(["node", "--can", "virtual:x", "--key", str(key_file), "--duration", "nan"]) == 2
    for node in ("127.0.0.1:70000", "192.0.2.1:5000", "localhost:5000"):
        assert main(["remote", "--node", node, "--key", str(key_file), "--can", "virtual:x"]) == 2, node
    assert main(["remote", "--node", "127.0.0.1:5000", "--key", str(key_file), "--can", "nocolon"]) == 2
    assert main(["remote", "--node", "127.0.0.1:5000", "--key", str(key_file), "--can", "virtual:x",
                 "--arm-timeout", "0"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("--node must be HOST:PORT") == 3, err


def test_the_clock_request_sets_a_lockstep_nodes_clock_and_a_wall_node_refuses_it(server, key):
    """Lockstep across processes: the host's time becomes the node's (forward only, acknowledged)."""
    from ftkit.clock import SimulatedClock as Clock

    node_clock = Clock(start=3.0)

    def set_clock(t):
        if not t >= node_clock.now():
            raise ValueError(f"t = {t!r} s is before the node's clock")
        node_clock.set(t)

    lockstep = ArmServer(server.arm, key, set_clock=set_clock).start()
    arm, wall = RemoteArm(lockstep.address, key, timeout=2.0), RemoteArm(server.address, key, timeout=2.0)
    try:
        arm.set_clock(3.25)
        assert node_clock.now() == 3.25 and lockstep.counts["clock"] == 1  # f64 on the wire: exact
        with pytest.raises(ArmLinkError, match="clock refused: t = 3.0 s is before"):
            arm.set_clock(3.0)
        assert node_clock.now() == 3.25
        with pytest.raises(ValueError, match="t must be finite"):
            arm.set_clock(math.inf)
        with pytest.raises(ArmLinkError, match="keeps its own clock"):
            wall.set_clock(10.0)
        with pytest.raises(TypeError, match="set_clock must be callable"):
            ArmServer(server.arm, key, set_clock=1.0)
    finally:
        arm.close()
        wall.close()
        lockstep.close()


def test_a_node_on_the_hosts_clock_runs_a_demonstration_in_lockstep_as_one_process_does(tmp_path):
    """The world node in lockstep: the same demonstration twice, whatever the speed of either side."""
    import uuid

    import can

    from devices.haptic import create_key_file
    from sim.container._calibration import calibrate_world
    from sim.container._node import WorldNode
    from sim.container._remote import run_remote

    key_file = tmp_path / "arm.key"
    create_key_file(key_file)
    calibration = calibrate_world(seed=1, n_poses=6, impact_duration=12.0)
    runs = []
    for _ in range(2):
        channel = f"lockstep-{uuid.uuid4().hex}"
        with can.Bus(interface="virtual", channel=channel) as bus, \
                WorldNode(bus, arm_link_key(key_file), base_id=0x2B, clock="host") as node:
            report = run_remote(calibration, node=node.server.address, key=key_file, can=f"virtual:{channel}",
                                base_id=0x2B, time_limit=10.0, clock="simulated", haptic_rate_hz=100.0)
            runs.append(report)
    a, b = (r.demonstration for r in runs)
    assert a.labels["success"] and runs[0].lost_samples == 0 and runs[0].extra["arm_timeouts"] == 0
    assert a.n_samples == b.n_samples and a.metadata["clock"] == "simulated"
    np.testing.assert_array_equal(a.t, b.t)  # the world's time of every sample: one period apart, no jitter
    np.testing.assert_allclose(np.diff(a.t), 0.01, atol=1e-9)
    assert a.channel_names == b.channel_names and {"raw", "q", "ball"} <= set(a.channel_names)
    for name in a.channel_names:  # the same run, bit for bit: the sensor's readings, the commands, the ball
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    with pytest.raises(ValueError, match="whole multiple"):
        run_remote(calibration, node=("127.0.0.1", 9), key=key_file, can="virtual:x", clock="simulated",
                   haptic_rate_hz=150.0)
    with pytest.raises(ValueError, match="clock must be one of"):
        run_remote(calibration, node=("127.0.0.1", 9), key=key_file, can="virtual:x", clock="lockstep")


def test_two_watchers_whose_state_requests_cross_are_both_served_and_commands_keep_one_order(server, key):
    codec = _Codec(key)
    host, watcher = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    arm = RemoteArm(server.address, key, timeout=2.0)
    try:
        for sock in (host, watcher):
            sock.bind(("127.0.0.1", 0))
            sock.settimeout(2.0)
        arm.reset((0.0, 0.0))
        early, late = time.monotonic_ns(), time.monotonic_ns() + 1000
        # the later-signed request arrives first, from another watcher: before, the earlier one was stale
        watcher.sendto(codec.pack(STATE, late), server.address)
        host.sendto(codec.pack(STATE, early), server.address)
        replies = [codec.unpack(sock.recvfrom(512)[0]) for sock in (watcher, host)]
        assert [r[1] for r in replies] == [late, early] and server.counts["stale"] == 0
        # a replayed state request from the same address is stale still
        host.sendto(codec.pack(STATE, early), server.address)
        arm.state()
        assert server.counts["stale"] == 1
        # commands are ordered across every sender: one signed before the last command taken is dropped
        seq = time.monotonic_ns()
        host.sendto(codec.pack(TARGET, seq + 10**6, np.asarray(HOME_Q + 0.01, "<f8").tobytes()), server.address)
        watcher.sendto(codec.pack(TARGET, seq, np.asarray(HOME_Q + 0.2, "<f8").tobytes()), server.address)
        arm.state()
        assert server.counts["stale"] == 2 and server.counts["target"] == 1
        np.testing.assert_array_equal(server.arm.link.world.data.ctrl, HOME_Q + 0.01)
    finally:
        host.close()
        watcher.close()
        arm.close()


def test_a_prefetching_arm_takes_the_state_asked_for_ahead_and_asks_afresh_when_it_is_old(server, key):
    arm = RemoteArm(server.address, key, timeout=2.0, prefetch=0.5)
    plain = RemoteArm(server.address, key, timeout=2.0)  # its requests, answered in turn, mark what was served
    try:
        plain.reset((0.0, 0.0))
        first = arm.state()  # nothing asked for yet: asked and waited for; the next one asked for at once
        plain.state()
        assert arm.prefetched == 0 and server.counts["state"] == 3
        second = arm.state()  # the one asked ahead (its reply waited in the socket), the next asked again
        q_now = plain.state().q
        assert arm.prefetched == 1 and server.counts["state"] == 5
        assert second.t >= first.t and second.q.tolist() == q_now.tolist()
        # other requests meanwhile keep the reply of the one asked ahead for the next read
        arm.hold()
        arm.enable()
        arm.state()
        assert arm.prefetched == 2 and arm.timeouts == 0
        time.sleep(0.6)  # older than `prefetch`: asked afresh, the old reply thrown away
        plain.state()
        before = server.counts["state"]
        arm.state()
        plain.state()
        assert arm.prefetched == 2 and server.counts["state"] == before + 3  # the fresh one, the next, plain's
        with pytest.raises(ValueError, match="prefetch"):
            RemoteArm(server.address, key, prefetch=0.0)
    finally:
        arm.close()
        plain.close()


def test_a_prefetching_arm_whose_server_is_gone_times_out(world_arm, key):
    server = ArmServer(world_arm, key).start()
    arm = RemoteArm(server.address, key, timeout=0.2, prefetch=5.0)
    try:
        arm.state()
        server.close()  # the request asked ahead is answered (it was served before the close) or never
        with pytest.raises(ArmLinkTimeout):
            arm.state()
            arm.state()  # asked ahead by the read before: never answered
        assert arm.timeouts == 1
    finally:
        arm.close()
        server.close()
