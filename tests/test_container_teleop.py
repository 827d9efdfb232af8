"""The container world behind the real device adapters: CAN sensor node, signed haptic stream, ftkit's loop."""

from __future__ import annotations

import io

import can
import numpy as np
import pytest

from devices.ftcan import FTSensor, SensorEmulator
from ftkit.clock import SimulatedClock
from ftkit.io import DemoRecorder, DemoSet, save_calibration
from ftkit.teleop import TeleopState
from sim.container.__main__ import main as cli_main
from sim.container._arm import SimArm, WorldLink, sensor_calibration
from sim.container._calibration import calibrate_world
from sim.container._demos import INITIAL_POSITIONS, run_trial
from sim.container._liveview import LiveView
from sim.container._sensor import WristSensor
from sim.container._teachers import make_teacher
from sim.container._teleop import (
    STATUS_EMPTIED,
    STATUS_IN_BOX,
    WARMUP_S,
    ContainerTeleop,
    demo_channels,
    parse_can,
)
from sim.container._world import HOME_Q, BoxConfig, ContainerWorld


@pytest.fixture(scope="module")
def calibration():
    return calibrate_world(seed=1, n_poses=6, impact_duration=12.0)


@pytest.fixture(scope="module")
def runtime(calibration):
    with ContainerTeleop(calibration, seed=1) as rt:
        yield rt


@pytest.fixture(scope="module")
def calibration_file(calibration, tmp_path_factory):
    return save_calibration(tmp_path_factory.mktemp("cal") / "cal.json", calibration)


# --------------------------------------------------------------- the sensor node reads as the world's sensor


def test_the_node_on_the_bus_reads_exactly_what_the_world_sensor_model_reads():
    """Through CAN with diag(1/counts) as calibration: the WristSensor's rounding and saturation, to 1e-12."""
    sensor = WristSensor(noise_std=np.zeros(6), seed=0)
    wrenches = [np.array([1.23456, -0.5, 9.81, 0.0123, -0.0456, 0.00789]),
                np.array([40.0, 0.0, 0.0, 0.0, 0.0, 0.0])]  # beyond the int16 full scale (32.767 N)
    node_bus = can.Bus(interface="virtual", channel="test-node-reads")
    host_bus = can.Bus(interface="virtual", channel="test-node-reads")
    current = {"w": wrenches[0]}
    try:
        with SensorEmulator(node_bus, lambda t: current["w"] + sensor.bias, calibration=sensor_calibration(sensor),
                            gauge_noise=0.0, seed=0), FTSensor(host_bus, timeout=2.0) as host:
            for w in wrenches:
                current["w"] = w
                sample = host.read()
                np.testing.assert_allclose(sample.wrench, sensor.measure(w), rtol=0, atol=1e-12)
                assert sample.saturated == bool(np.any(np.abs(w + sensor.bias) > sensor.full_scale))
    finally:
        node_bus.shutdown()
        host_bus.shutdown()


def test_sim_arm_holds_stops_and_reports_its_fault():
    link = WorldLink(ContainerWorld(), SimulatedClock())
    link.reset(HOME_Q, ball_uv=(0.0, 0.0), origin=5.0)
    arm = SimArm(link)
    arm.send_joint_target(HOME_Q + 0.02)
    link.source(5.2)  # 200 physics steps towards the target
    state = arm.joint_state()
    assert state.timestamp == pytest.approx(5.2) and state.fault is None
    assert np.all(state.q - HOME_Q > 0.005)  # it moved towards the target
    arm.hold()
    np.testing.assert_array_equal(link.world.data.ctrl, HOME_Q + 0.02)  # the last target kept
    arm.fault = "protective stop"
    assert arm.joint_state().fault == "protective stop"
    with pytest.raises(Exception, match="fault"):
        arm.send_joint_target(HOME_Q)
    arm.enable()
    arm.stop()
    np.testing.assert_array_equal(link.world.data.ctrl, link.world.q)  # brakes where it is
    with pytest.raises(Exception, match="stopped"):
        arm.send_joint_target(HOME_Q)
    with pytest.raises(ValueError, match="q"):
        arm.enable() or arm.send_joint_target([np.nan] * 6)


# --------------------------------------------------------------- a demonstration through the devices


def test_a_teleoperation_through_the_devices_empties_the_box_and_the_recording_opens(runtime, calibration, tmp_path):
    rt = runtime
    rt.world.sensor.rng = np.random.default_rng(2)
    teacher = make_teacher("strategy", rt.config, np.random.default_rng(2))
    path = tmp_path / "live.npz"
    with DemoRecorder(path, channels=demo_channels(rt.robot), calibration=calibration, flush_interval_s=0.2) as rec:
        d = rt.run_trial(teacher, INITIAL_POSITIONS[0], time_limit=10.0, rng=np.random.default_rng(2), recorder=rec,
                         labels={"initial_position": 0}, probe=True)
    r = rt.last_report
    assert d.labels["success"] and d.labels["kind"] == "strategy"
    assert d.box[-1] == STATUS_EMPTIED and np.all(d.box[:-1] == STATUS_IN_BOX)
    assert d.ball[-1, 2] > BoxConfig().depth  # through the floor's plane
    # every sample crossed the bus and every pose and wrench the socket, none lost
    assert r.lost_samples == 0 and r.sensor["timeouts"] == 0
    assert r.sensor["samples"] == r.timing["force.total"].count >= d.n_samples + 100 * WARMUP_S - 1
    assert r.stream["lost"] == 0 and r.device["lost"] == 0 and r.stream["bad_signature"] == r.stream["unsigned"] == 0
    # one wrench per sample, and the zero the loop sends when it stops
    assert r.stream["sent"] == r.sensor["samples"] + 1 and r.device["received"] >= r.sensor["samples"]
    # each rendered by the device's next period (the last sample ends the trial before one)
    assert len(r.latency) == r.sensor["samples"] - 1 and np.all(np.diff(r.latency, axis=1) >= 0)
    # the operator was in control throughout, every sample valid, 100 Hz
    assert np.all(d.commander == 1) and np.all(d.flags == 0) and np.all(d.buttons == 1)
    np.testing.assert_allclose(np.diff(d.t), 0.01, atol=1e-9)
    kinds = d.events.kind.tolist()
    assert kinds[0] == "start" and kinds[-1] == "stop" and "deadman_on" in kinds
    assert kinds.index("deadman_on") < kinds.index("trial.begin") < kinds.index("trial.end")
    # the device rendered what the loop sent: the felt force is the ball's weight, turned into the device frame
    felt = r.felt[r.felt[:, 0] > d.t[0]]
    assert np.median(np.linalg.norm(felt[:, 1:], axis=1)) == pytest.approx(BoxConfig().ball_mass * 9.80665, rel=0.15)
    # the recording holds the same demonstration, through DemoSet
    (back,) = DemoSet.load(path)
    for name in ("t", "q", "raw", "conditioned", "target_q", "box", "ball", "status"):
        np.testing.assert_array_equal(back[name], d[name])
    assert back.labels == d.labels and back.events.kind.tolist() == kinds
    X, y, xn, yn, _ = DemoSet.load(path).arrays(inputs=["conditioned"], outputs=["q"])
    assert X.shape == (d.n_samples, 6) and xn[0] == "conditioned.fx" and yn[0].startswith("q.")


def test_the_same_seed_gives_the_same_demonstration_through_the_devices(calibration):
    def once(seed):
        return run_trial(calibration, "random", INITIAL_POSITIONS[5], seed=seed, time_limit=1.5)

    a, b, c = once(3), once(3), once(4)
    for name in ("t", "q", "raw", "conditioned", "target_q", "haptic_pose", "ball"):
        np.testing.assert_array_equal(a[name], b[name])
    assert a.events.kind.tolist() == b.events.kind.tolist()
    assert not np.array_equal(a.raw, c.raw)


def test_a_policy_takes_over_when_the_operator_lets_go(runtime):
    class Hold:
        """A 'policy' that asks for the home pose tilted 3 degrees about joint 6."""

        def predict(self, X):
            return np.tile(HOME_Q + np.array([0, 0, 0, 0, 0, np.deg2rad(3)]), (len(X), 1))

    d = runtime.run_trial(Hold(), INITIAL_POSITIONS[5], time_limit=1.0)
    assert d.labels["kind"] == "policy" and np.all(d.commander == 2)
    assert "handover" in d.events.kind.tolist()
    assert d.q[-1, 5] - d.q[0, 5] > np.deg2rad(1)  # smoothed and speed-limited towards the target
    assert runtime.last_report.lost_samples == 0


def test_an_arm_fault_mid_run_stops_the_loop(runtime):
    def fault_at_2s(rt, loop, trial):
        if rt.link.world_time(rt.clock.now()) >= 2.0:
            rt.arm.fault = "protective stop"

    teacher = make_teacher("random", runtime.config, np.random.default_rng(0))
    d = runtime.run_trial(teacher, INITIAL_POSITIONS[5], time_limit=5.0, live=fault_at_2s)
    assert not d.labels["success"] and d.t[-1] < 2.1
    assert runtime.loop.state is TeleopState.STOPPED
    assert "fault.arm_fault" in d.events.kind.tolist()
    runtime.arm.enable()  # the next trial enables it anyway


def test_the_live_view_prints_rates_losses_and_events(runtime):
    out = io.StringIO()
    view = LiveView(out, interval_s=0.0)
    teacher = make_teacher("strategy", runtime.config, np.random.default_rng(0))
    runtime.run_trial(teacher, INITIAL_POSITIONS[0], time_limit=0.3, live=view)
    view.close()
    text = out.getvalue()
    assert view.lines > 10 and "sensor  100.0 Hz" in text and "haptic  100.0 Hz" in text
    assert "lost 0 samples, 0 poses" in text and "events" in text and "real time" in text


def test_the_wall_clock_mode_runs_and_ends_by_itself(calibration):
    with ContainerTeleop(calibration, clock="wall", seed=0) as rt:
        assert rt.haptic_rate_hz == 1000.0
        teacher = make_teacher("strategy", rt.config, np.random.default_rng(0))
        d = rt.run_trial(teacher, INITIAL_POSITIONS[5], time_limit=0.3, probe=True)
        r = rt.last_report
    # it ends by itself: after the time limit, or (a machine too loaded to engage) after the engagement timeout
    assert r.real_s < 30.0 and rt.loop.state is TeleopState.STOPPED
    assert d.n_samples <= 30 and np.all(np.diff(d.t) > 0)
    assert (d.n_samples > 0) == ("trial.begin" in d.events.kind.tolist())
    assert r.stream["received"] > r.sensor["samples"] > 50  # the device paces itself at 1 kHz, the sensor at 100 Hz
    assert len(r.latency) and np.all(r.latency[:, 2] > 0)


# --------------------------------------------------------------- the command line


def test_cli_teleop_records_and_plots(calibration_file, tmp_path, capsys):
    rec, png = tmp_path / "teleop.npz", tmp_path / "teleop.png"
    args = ["teleop", "--calibration", str(calibration_file), "--position", "0", "--time-limit", "6",
            "--record", str(rec), "--no-progress"]
    try:
        import matplotlib  # noqa: F401

        args += ["--plot", str(png)]
    except ImportError:
        png = None
    assert cli_main(args) == 0
    out = capsys.readouterr().out
    assert "strategy teacher from position 0, simulated clock" in out and "emptied after" in out
    assert "0 lost" in out and f"wrote {rec}" in out
    (demo,) = DemoSet.load(rec)
    assert demo.labels["success"] and demo.labels["initial_position"] == 0
    if png is not None:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("extra", "code", "message"),
    [(["--can", "vcan0"], 2, "INTERFACE:CHANNEL"), (["--can", "nosuch:x"], 2, "no interface"),
     (["--position", "11"], 2, "at most 10"), (["--clock", "sundial"], 2, "invalid choice"),
     (["--sensor-rate", "100", "--haptic-rate", "150"], 2, "multiple"), (["--time-limit", "-1"], 2, "positive")],
)
def test_cli_teleop_usage_errors(extra, code, message, calibration_file, capsys):
    assert cli_main(["teleop", "--calibration", str(calibration_file), *extra]) == code
    assert message in capsys.readouterr().err


def test_cli_teleop_bad_paths_fail_before_running(calibration_file, tmp_path, capsys):
    assert cli_main(["teleop", "--calibration", str(calibration_file), "--record",
                     str(tmp_path / "missing" / "r.npz")]) == 1
    assert "error" in capsys.readouterr().err
    assert cli_main(["teleop", "--calibration", str(calibration_file), "--plot", str(tmp_path)]) == 1
    assert "error" in capsys.readouterr().err
    assert cli_main(["teleop", "--calibration", str(tmp_path / "none.json")]) == 1
    assert "error" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{}")
    assert cli_main(["teleop", "--calibration", str(tmp_path / "bad.json")]) == 1
    assert "bad.json" in capsys.readouterr().err


def test_parse_can_gives_each_virtual_runtime_its_own_bus():
    a, b = parse_can("virtual"), parse_can("virtual")
    assert a[0] == b[0] == "virtual" and a[1] != b[1]
    assert parse_can("socketcan:vcan0") == ("socketcan", "vcan0")
    with pytest.raises(ValueError, match="INTERFACE:CHANNEL"):
        parse_can("vcan0")


def test_container_teleop_bad_options(calibration):
    with pytest.raises(ValueError, match="clock"):
        ContainerTeleop(calibration, clock="sundial")
    with pytest.raises(ValueError, match="haptic_rate_hz"):
        ContainerTeleop(calibration, sensor_rate_hz=100.0, haptic_rate_hz=150.0)
    with pytest.raises(TypeError, match="calibration"):
        ContainerTeleop({"filter": None})
    with pytest.raises(ValueError, match="INTERFACE:CHANNEL"):
        ContainerTeleop(calibration, can="vcan0")


def test_what_the_haptic_stream_drops_mid_demonstration_is_an_event_of_the_recording(runtime):
    """The runtime's haptic device is watched: datagrams it drops become the loop's events, with their time.

    (``_Stream``, the runtime's wrapper that notes each wrench's counter, once hid the stream's counters
    from the loop, and a demonstration recorded garbage and unsigned poses as nothing at all.)
    """
    import socket

    rt = runtime
    teacher = make_teacher("strategy", rt.config, np.random.default_rng(3))

    class Intruder:
        """The teacher, and beside it another process on loopback sending the stream what it must drop."""

        def __init__(self):
            self.calls, self.sock = 0, socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def __getattr__(self, name):
            return getattr(teacher, name)

        def tilt(self, *args, **kwargs):
            self.calls += 1
            if self.calls == 250:  # 1.5 s after the press: recording
                self.sock.sendto(b"\xfd not a MAVLink frame", rt.stream.address)
            return teacher.tilt(*args, **kwargs)

    intruder = Intruder()
    try:
        d = rt.run_trial(intruder, INITIAL_POSITIONS[0], time_limit=10.0, rng=np.random.default_rng(3))
    finally:
        intruder.sock.close()
    assert intruder.calls > 250 and rt.last_report.stream["malformed"] >= 1
    kinds = d.events.kind.tolist()
    assert "haptic.malformed" in kinds, kinds
    t = d.events.t[kinds.index("haptic.malformed")]
    assert d.t[0] <= t <= d.t[-1]
