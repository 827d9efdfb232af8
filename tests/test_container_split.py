"""The container world split across processes: a bus without its own frames, a one-thread node, the device apart."""

from __future__ import annotations

import threading
import time
import uuid

import can
import numpy as np
import pytest
from hil._links import multicast_works

from devices.ftcan import echo_free
from devices.haptic import HapticStream, SigningKey, create_key_file
from ftkit.clock import SimulatedClock
from sim.container import ContainerWorld, SimArm, WorldLink
from sim.container.__main__ import main
from sim.container._armlink import ArmServer, RemoteArm, arm_link_key
from sim.container._calibration import calibrate_world
from sim.container._device import DeviceProcess, LevelTeacher, OperatorView
from sim.container._node import WorldNode
from sim.container._remote import run_remote

GROUP = "239.74.163.41"  # not the HIL tests' nor the bench's


def _frame(can_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


_NO_MULTICAST = multicast_works(GROUP)
MULTICAST = pytest.mark.skipif(_NO_MULTICAST is not None, reason=str(_NO_MULTICAST))


# --------------------------------------------------------------- the node served from one thread


@MULTICAST
def test_a_node_made_without_threads_serves_its_bus_and_its_arm_from_one_thread():
    from devices.ftcan import FTSensor

    key = arm_link_key(SigningKey.generate())
    node_bus, host_bus = (can.Bus(interface="udp_multicast", channel=GROUP) for _ in range(2))
    node_view, host_view = echo_free(node_bus, "udp_multicast"), echo_free(host_bus, "udp_multicast")
    node = WorldNode(node_view, key, base_id=0x3C, threaded=False, probe=True).start()
    stop = threading.Event()
    server = threading.Thread(target=node.serve, args=(stop,), kwargs={"until": time.monotonic() + 30}, daemon=True)
    server.start()
    arm = RemoteArm(node.server.address, key, timeout=2.0)
    sensor = FTSensor(host_view, base_id=0x3C, timeout=1.0)
    try:
        assert threading.active_count() >= 2 and not node.server._thread.is_alive()  # no server thread
        origin = arm.reset((0.0, 0.0))
        t0 = time.perf_counter()
        samples = [sensor.read() for _ in range(5)]
        assert all(np.all(np.isfinite(s.wrench)) for s in samples)
        assert arm.state().t >= origin and node.server.counts["state"] >= 1
        times = node.probe_arrays()["source_perf_s"]
        assert len(times) >= 5 and np.all(np.diff(times) > 0) and times[-5] >= t0  # each sample's instant
        with pytest.raises(RuntimeError, match="threaded=False"):
            WorldNode(can.Bus(interface="virtual", channel="x"), key).serve(stop)
    finally:
        stop.set()
        server.join(5.0)
        sensor.close()
        arm.close()
        node.stop()
        for bus in (node_view, host_view, node_bus, host_bus):
            bus.shutdown()
    assert not server.is_alive()


# --------------------------------------------------------------- the operator's device apart


@pytest.fixture
def served_world():
    key = SigningKey.generate()
    server = ArmServer(SimArm(WorldLink(ContainerWorld(), SimulatedClock(start=3.0))), arm_link_key(key)).start()
    yield key, server
    server.close()


def test_the_operator_view_looks_at_most_every_period_and_keeps_its_last_sight(served_world):
    key, server = served_world
    arm = RemoteArm(server.address, arm_link_key(key), timeout=0.2)
    clock = SimulatedClock(start=10.0)
    view = OperatorView(arm, clock, period=0.01)
    try:
        T = view.sensor_pose()
        inside, ball = view.ball()
        assert T.shape == (4, 4) and inside and ball.shape == (3,) and server.counts["state"] == 1
        clock.set(10.005)
        view.sensor_pose()
        assert server.counts["state"] == 1  # within the period: the same sight
        clock.set(10.02)
        view.sensor_pose()
        assert server.counts["state"] == 2
        server.close()  # the node gone: the last sight stays, each failed look counted
        clock.set(10.04)
        np.testing.assert_array_equal(view.sensor_pose(), T)
        assert view.misses == 1 and view.world_time(10.5) == pytest.approx(0.5)
    finally:
        arm.close()


def test_the_device_apart_streams_to_the_host_renders_its_wrenches_and_notes_when(served_world):
    key, server = served_world
    stream = HapticStream(signing=key).open()
    device = DeviceProcess(stream.address, key=key, node=server.address, teacher="level", probe=True).start()
    try:
        stream.wait_for_pose(timeout=5.0)
        seqs = [stream.send_wrench([1.0, 0.0, 0.0]) for _ in range(3)]
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and seqs[-1] not in device.hand.rendered:
            time.sleep(0.01)
        probe = device.probe_arrays()
        assert seqs[-1] in probe["seq"].tolist() and probe["rendered_perf_s"].max() <= time.perf_counter()
        assert float(probe["cpu_s"]) > 0 and int(probe["device_received"]) >= 1
        deadline = time.monotonic() + 5.0  # it presses once its warm-up is over and it feels a force
        while time.monotonic() < deadline and device.hand.t_press is None:
            stream.send_wrench([1.0, 0.0, 0.0])
            time.sleep(0.01)
        assert device.hand.t_press is not None and server.counts["state"] >= 1  # it looked at the world then
        with pytest.raises(ValueError, match="teacher must be one of"):
            DeviceProcess(stream.address, key=key, node=server.address, teacher="nobody")
    finally:
        device.stop()
        stream.close()
    assert LevelTeacher.kind == "level"


@pytest.fixture(scope="module")
def calibration():
    return calibrate_world(seed=1, n_poses=6, impact_duration=12.0)


def test_a_remote_run_with_the_device_elsewhere_is_probed_and_bounded_in_real_time(calibration, tmp_path):
    key_file = tmp_path / "link.key"
    create_key_file(key_file)
    channel = f"split-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    node = WorldNode(bus, arm_link_key(key_file), base_id=0x2B, probe=True).start()
    devices = []

    def start_device(address):
        devices.append(DeviceProcess(address, key=key_file, node=node.server.address, probe=True).start())
        return devices[-1].stop

    try:
        report = run_remote(calibration, node=node.server.address, key=key_file, can=f"virtual:{channel}",
                            base_id=0x2B, controller=LevelTeacher(), position=5, time_limit=60.0,
                            sensor_rate_hz=100.0, haptic_rate_hz=100.0, probe=True, device=start_device,
                            max_real_s=2.5, can_timeout=0.5, arm_timeout=0.5)
    finally:
        node.stop()
        bus.shutdown()
    probed = report.extra["probe"]
    # ended by its real-time bound, long before the 60 s of its time limit (6000 samples at 100 Hz)
    assert 0 < report.extra["recorded"] < 600 and report.extra["state"] == "STOPPED" and report.lost_samples == 0
    assert probed.shape[1] == 5 and len(probed) > 100 and np.isnan(probed[:, 4]).all()  # rendered elsewhere
    assert np.all(probed[:, 1] <= probed[:, 2]) and np.all(probed[:, 2] <= probed[:, 3])  # read, send start, end
    assert report.device == {} and len(report.felt) == 0 and report.extra["arm_prefetched"] > 0
    rendered = dict(zip(devices[0].probe_arrays()["seq"].tolist(), devices[0].probe_arrays()["rendered_perf_s"]))
    assert sum(int(seq) in rendered for seq in probed[:, 0]) > 0.9 * len(probed)
    times = node.probe_arrays()["source_perf_s"]
    first = np.searchsorted(times, probed[:, 1])  # each read's node sample: the first after the read began
    assert np.all(first < len(times)) and np.all(times[np.minimum(first, len(times) - 1)] <= probed[:, 2])
    with pytest.raises(ValueError, match="max_real_s"):
        run_remote(calibration, node=("127.0.0.1", 9), key=key_file, can="virtual:x", clock="simulated",
                   max_real_s=1.0)


def test_the_node_and_device_commands_refuse_a_probe_file_they_cannot_write(tmp_path, capsys):
    key = tmp_path / "k.key"
    create_key_file(key)
    missing = tmp_path / "no-such-folder" / "probe.npz"
    assert main(["node", "--can", "virtual:x", "--key", str(key), "--probe", str(missing)]) == 2
    assert main(["device", "--stream", "127.0.0.1:9", "--key", str(key), "--node", "127.0.0.1:9",
                 "--probe", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.count("error: --probe:") == 2 and "Traceback" not in err
    assert main(["device", "--stream", "192.0.2.1:9", "--key", str(key), "--node", "127.0.0.1:9"]) == 2
    assert "with a loopback HOST" in capsys.readouterr().err
