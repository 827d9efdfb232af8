"""The F/T driver against the emulated node, end to end over python-can's virtual bus."""

from __future__ import annotations

import threading
import time
import uuid

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import devices.ftcan._driver as driver_module
from devices.ftcan import (
    DEFAULT_FIRMWARE,
    DeviceError,
    Faults,
    ForceUnit,
    FTSensor,
    LogSamples,
    Opcode,
    Sample,
    SensorEmulator,
    SensorError,
    SensorIOError,
    SensorSaturated,
    SensorStats,
    SensorTimeout,
    StatusFlags,
    TorqueUnit,
    encode_gauges,
    encode_reply,
    is_fault,
    read_log,
)
from ftkit.clock import WALL_CLOCK, SimulatedClock
from ftkit.errors import FileFormatError, FtkitError
from ftkit.protocols import WrenchSample, WrenchSource

WRENCH = np.array([12.0, -7.5, 40.0, 0.3, -0.2, 0.05])
NOISE = 2.0  # gauge counts


def error_bound(calibration: np.ndarray, noise: float, k: float = 6.0) -> np.ndarray:
    """Per-axis bound on |read - true|: half a count of rounding per gauge plus k sigma of gauge noise.

    With ``w_read = C (g_true + n + q)``, ``|q_j| <= 1/2`` and ``n ~ N(0, noise² I)``:
    ``|w_read - w|_i <= 1/2 sum_j |C_ij| + k noise sqrt(sum_j C_ij²)`` except with probability
    about 2e-9 per axis and sample for k = 6.
    """
    return 0.5 * np.abs(calibration).sum(axis=1) + k * noise * np.sqrt((calibration**2).sum(axis=1))


class Rig:
    """An emulated node and a driver on one virtual channel."""

    def __init__(self, source=lambda t: WRENCH, *, node_kwargs=None, open_sensor=True, **sensor_kwargs):
        # no trailing digits: can.Logger would take them for a channel number
        self.channel = f"ftcan-driver-{uuid.uuid4().hex}-bus"
        self.node_bus = can.Bus(interface="virtual", channel=self.channel)
        self.host_bus = can.Bus(interface="virtual", channel=self.channel)
        kwargs = {"seed": 0, "gauge_noise": NOISE, "reset_time": 0.005} | (node_kwargs or {})
        self.node = SensorEmulator(self.node_bus, source, **kwargs).start()
        sensor_kwargs.setdefault("timeout", 0.2)
        self.sensor = FTSensor(self.host_bus, **sensor_kwargs) if open_sensor else None

    def bound(self, k=6.0):
        return error_bound(self.node.calibration, self.node.gauge_noise, k)

    def close(self):
        if self.sensor is not None:
            self.sensor.close()
        self.node.stop()
        self.node_bus.shutdown()
        self.host_bus.shutdown()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


@pytest.fixture
def make_rig():
    rigs = []

    def factory(*args, **kwargs):
        rigs.append(Rig(*args, **kwargs))
        return rigs[-1]

    yield factory
    for r in rigs:
        r.close()


def read_until_ok(sensor, attempts=20):
    for _ in range(attempts):
        try:
            return sensor.read()
        except SensorTimeout:
            continue
    raise AssertionError(f"no successful read in {attempts} attempts")


class ScriptedNode:
    """Answers each request `arbitration_id` with a scripted list of frames (after the rig's node is stopped)."""

    def __init__(self, rig, script, arbitration_id=0x200):
        rig.node.stop()
        self.bus, self.script, self.stop = rig.node_bus, script, threading.Event()
        self.arbitration_id = arbitration_id
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.is_set():
            msg = self.bus.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id == self.arbitration_id and msg.dlc <= 1:
                for frame in self.script():
                    self.bus.send(frame)

    def close(self):
        self.stop.set()
        self.thread.join(2)


# -------------------------------------------------------------------- opening
def test_open_reads_identity_and_calibration(rig):
    s = rig.sensor
    assert s.serial_number == "FT21435"
    assert tuple(s.firmware) == DEFAULT_FIRMWARE == (3, 7, 0) and str(s.firmware) == "3.7.0"
    assert (s.counts_per_force, s.counts_per_torque) == (1_000_000, 1_000_000)
    assert (s.force_unit, s.torque_unit) == (ForceUnit.N, TorqueUnit.N_M) and s.units_reported
    np.testing.assert_array_equal(s.matrix, rig.node.matrix)
    np.testing.assert_array_equal(s.calibration, rig.node.calibration)
    assert not s.calibration.flags.writeable
    # opening: serial, firmware, counts, units and six matrix rows
    assert rig.node.stats.requests == 10 and s.stats.requests == 10
    assert "FT21435" in repr(s) and "0x20" in repr(s)


def test_open_with_calibration_index_selects_it(make_rig):
    r = make_rig(calibration_index=0)
    assert r.node.stats.requests == 11


# --------------------------------------------------------- firmware versions
@pytest.mark.parametrize("firmware", [(3, 2, 517), (3, 6, 65535), (2, 0, 0)])
def test_firmware_older_than_3_7_opens_without_counts_and_units(make_rig, firmware, caplog):
    """Such a node has no READ_COUNTS and READ_UNITS: asking for them timed out the opening."""
    with caplog.at_level("WARNING", logger="devices.ftcan._driver"):
        r = make_rig(node_kwargs={"firmware": firmware})
    s = r.sensor
    assert tuple(s.firmware) == firmware and not s.units_reported
    assert (s.counts_per_force, s.counts_per_torque) == (1_000_000, 1_000_000)
    assert (s.force_unit, s.torque_unit) == (ForceUnit.N, TorqueUnit.N_M)
    # serial, firmware and six matrix rows: the node was never asked what it does not know
    assert r.node.stats.requests == 8 == s.stats.requests and r.node.stats.ignored == 0
    assert s.stats.timeouts == 0
    assert "cannot report its units" in caplog.text and "force_unit=" in caplog.text
    np.testing.assert_array_equal(s.calibration, r.node.calibration)
    assert np.all(np.abs(s.read().wrench - WRENCH) <= r.bound())


def test_firmware_3_7_is_asked_for_counts_and_units(make_rig):
    r = make_rig(node_kwargs={"firmware": (3, 7, 1), "counts_per_force": 2_000_000, "counts_per_torque": 50_000,
                              "force_unit": ForceUnit.LBF, "torque_unit": TorqueUnit.N_MM})
    s = r.sensor
    assert s.units_reported and r.node.stats.requests == 10
    assert (s.counts_per_force, s.counts_per_torque, s.force_unit, s.torque_unit) == (
        2_000_000, 50_000, ForceUnit.LBF, TorqueUnit.N_MM)
    assert np.all(np.abs(s.read().wrench - WRENCH) <= r.bound())


def test_old_firmware_with_units_stated_by_the_user(make_rig):
    """A pre-3.7 board calibrated in lbf and lbf·in: the user says so, the wrench comes out in SI."""
    r = make_rig(node_kwargs={"firmware": (3, 2, 517), "force_unit": ForceUnit.LBF, "torque_unit": TorqueUnit.LBF_IN},
                 force_unit=ForceUnit.LBF, torque_unit=TorqueUnit.LBF_IN)
    assert (r.sensor.force_unit, r.sensor.torque_unit) == (ForceUnit.LBF, TorqueUnit.LBF_IN)
    np.testing.assert_allclose(r.sensor.calibration, r.node.calibration, rtol=1e-12)
    assert np.all(np.abs(r.sensor.read().wrench - WRENCH) <= r.bound())


def test_units_given_that_the_node_contradicts_are_refused(make_rig):
    r = make_rig(open_sensor=False, node_kwargs={"torque_unit": TorqueUnit.N_MM})
    with pytest.raises(SensorError, match="torque_unit N_MM"):
        FTSensor(r.host_bus, timeout=0.2, torque_unit=TorqueUnit.N_M)
    r.sensor = FTSensor(r.host_bus, timeout=0.2, torque_unit=TorqueUnit.N_MM)  # agreeing: fine


def test_no_node_times_out_on_open():
    channel = f"ftcan-nobody-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as bus:
        t0 = time.monotonic()
        with pytest.raises(SensorTimeout, match="READ_SERIAL") as info:
            FTSensor(bus, timeout=0.05)
        elapsed = time.monotonic() - t0
    assert isinstance(info.value, TimeoutError) and isinstance(info.value, DeviceError)
    assert isinstance(info.value, FtkitError)
    assert elapsed < 0.05 + 2.0  # bounded: timeout plus a generous margin


# ------------------------------------------------------- wrench reads back
def test_read_returns_the_source_within_the_quantisation_and_noise_bound(rig):
    bound = rig.bound()
    for _ in range(50):
        sample = rig.sensor.read()
        assert isinstance(sample, Sample)
        assert np.all(np.abs(sample.wrench - WRENCH) <= bound)
        assert sample.status == 0 and not sample.saturated
        assert sample.gauges.dtype == np.int16 and sample.wrench.shape == (6,)
        assert not sample.wrench.flags.writeable and not sample.gauges.flags.writeable
        assert sample.latency >= 0
    assert rig.sensor.stats.samples == 50


def test_bound_is_not_vacuous(make_rig):
    """The rounding-only bound is tight: without noise the errors reach a good part of it."""
    current = {"w": WRENCH}
    r = make_rig(lambda t: current["w"], node_kwargs={"gauge_noise": 0.0})
    bound = error_bound(r.node.calibration, 0.0)
    rng = np.random.default_rng(1)
    worst = np.zeros(6)
    box = np.array([100, 100, 200, 3, 3, 4])
    for _ in range(60):
        current["w"] = rng.uniform(-1, 1, 6) * box
        worst = np.maximum(worst, np.abs(r.sensor.read().wrench - current["w"]) / bound)
    assert np.all(worst <= 1.0)
    assert np.all(worst > 0.2)


def test_random_wrenches_read_back(make_rig):
    current = {"w": np.zeros(6)}
    r = make_rig(lambda t: current["w"])
    bound = r.bound()

    @settings(max_examples=40, deadline=None)
    @given(w=st.tuples(*[st.floats(-150, 150)] * 2, st.floats(-400, 400), *[st.floats(-4, 4)] * 3))
    def check(w):
        current["w"] = np.array(w)
        sample = r.sensor.read()
        assert not sample.saturated and not sample.fault
        assert np.all(np.abs(sample.wrench - current["w"]) <= bound)

    check()


def test_time_varying_source_is_sampled_when_requested(make_rig):
    calls = []

    def ramp(t):
        calls.append(t)
        return np.array([100 * np.sin(t), 0, 20 * t, 0, 0.5 * np.cos(t), 0])

    r = make_rig(ramp)
    for _ in range(10):
        n_before = len(calls)
        sample = r.sensor.read()
        assert len(calls) == n_before + 1
        assert np.all(np.abs(sample.wrench - ramp(calls[-1])) <= r.bound())


@pytest.mark.parametrize(
    ("force_unit", "torque_unit", "cpf", "cpt"),
    [(ForceUnit.LBF, TorqueUnit.LBF_IN, 2_500_000, 40_000), (ForceUnit.KGF, TorqueUnit.N_MM, 7, 3_000_000)],
)
def test_units_and_counts_are_applied(make_rig, force_unit, torque_unit, cpf, cpt):
    r = make_rig(node_kwargs=dict(force_unit=force_unit, torque_unit=torque_unit,
                                  counts_per_force=cpf, counts_per_torque=cpt))
    s = r.sensor
    assert (s.force_unit, s.torque_unit, s.counts_per_force, s.counts_per_torque) == (force_unit, torque_unit, cpf, cpt)
    # the matrix on the wire is in the node's units and counts: not the SI one
    assert not np.allclose(s.matrix, r.node.calibration)
    assert np.all(np.abs(s.read().wrench - WRENCH) <= r.bound())


# ----------------------------------------------------------------- saturation
def test_saturation_is_flagged_and_counted_not_raised(make_rig):
    current = {"w": WRENCH}
    r = make_rig(lambda t: current["w"])
    current["w"] = np.array([0, 0, 3000.0, 0, 0, 0])  # far beyond the gauges' range
    sample = r.sensor.read()
    assert sample.saturated and StatusFlags.GAUGE_OVERLOAD in sample.status
    assert np.abs(sample.gauges.astype(int)).max() == 32767
    current["w"] = WRENCH
    assert not r.sensor.read().saturated
    assert r.sensor.stats.saturated == 1 and r.node.stats.saturated == 1


def test_gauge_at_the_limit_is_saturated_without_the_status_bit(make_rig):
    """Real hardware sets no overload bit: the gauge value alone must flag the sample."""
    current = {"w": WRENCH}
    r = make_rig(lambda t: current["w"], node_kwargs={"gauge_noise": 0.0})
    at_limit = np.array([32767.0, 0, 0, 0, 0, 0])
    current["w"] = r.node.calibration @ at_limit  # gauge 0 lands exactly on +32767: not clipped
    sample = r.sensor.read()
    assert sample.gauges[0] == 32767 and sample.status == 0
    assert sample.saturated
    current["w"] = r.node.calibration @ (at_limit - [1, 0, 0, 0, 0, 0])
    assert not r.sensor.read().saturated


def test_gauge_at_minus_32768_is_saturated(rig):
    """A node that sends -32768 (the emulator never does) is saturated too."""
    node = ScriptedNode(rig, lambda: encode_gauges(0x20, 0, [-32768, 0, 0, 0, 0, 0]))
    try:
        sample = rig.sensor.read()
    finally:
        node.close()
    assert sample.gauges[0] == -32768 and sample.saturated and sample.status == 0


# --------------------------------------------------------------------- faults
def test_dropped_frames_time_out_and_reads_recover(rig):
    rig.node.faults = Faults(drop_every=2)
    outcomes = []
    for _ in range(6):
        try:
            rig.sensor.read()
            outcomes.append("ok")
        except SensorTimeout as exc:
            assert "READ_GAUGES" in str(exc)
            outcomes.append("timeout")
    assert "timeout" in outcomes
    assert rig.sensor.stats.timeouts == outcomes.count("timeout")
    rig.node.clear_faults()
    for _ in range(5):
        assert np.all(np.abs(read_until_ok(rig.sensor).wrench - WRENCH) <= rig.bound())


def test_delayed_replies_longer_than_the_timeout(make_rig):
    r = make_rig(timeout=0.05)
    r.node.inject_faults(delay=0.12)
    with pytest.raises(SensorTimeout):
        r.sensor.read()
    assert r.sensor.stats.timeouts == 1
    r.node.clear_faults()
    time.sleep(0.3)  # let the late reply arrive; the next request throws it away
    sample = r.sensor.read()
    assert np.all(np.abs(sample.wrench - WRENCH) <= r.bound())
    assert r.sensor.stats.unmatched >= 2  # the late reply's two frames


def test_a_reply_later_than_the_timeout_is_never_taken_for_a_later_request(make_rig):
    """Each late reply lands in the next request's window; the driver must not take it for that one's.

    The node's reading is 10 N per second of its clock, so each sample says when the node took it: a
    sample taken before the read that returned it was called is a late reply passed off as new.
    """
    r = make_rig(lambda t: [0.0, 0.0, 10.0 * t, 0.0, 0.0, 0.0], timeout=0.05, node_kwargs={"gauge_noise": 0.0})
    r.node.inject_faults(delay=0.08)
    outcomes = []
    for _ in range(8):
        asked = time.monotonic() - r.node.time_origin
        try:
            sample = r.sensor.read()
        except SensorTimeout:
            outcomes.append("timeout")
            continue
        outcomes.append("sample")
        assert sample.wrench[2] / 10.0 >= asked - 1e-3, "a late reply was taken for a new one"
    assert r.sensor.stats.resyncs >= 7 and outcomes[0] == "timeout"
    r.node.clear_faults()
    time.sleep(0.5)  # the late replies arrive; the next read throws them away
    asked = time.monotonic() - r.node.time_origin
    sample = read_until_ok(r.sensor)
    assert sample.wrench[2] / 10.0 >= asked - 1e-3


def test_delayed_replies_within_the_timeout_show_in_latency(make_rig):
    r = make_rig(timeout=1.0)
    r.node.inject_faults(delay=0.05)
    sample = r.sensor.read()
    assert sample.latency >= 0.05 * 0.9
    assert np.all(np.abs(sample.wrench - WRENCH) <= r.bound())


def test_wrong_dlc_frames_are_ignored_and_counted(rig):
    rig.node.faults = Faults(wrong_dlc_every=1)
    with pytest.raises(SensorTimeout):
        rig.sensor.read()
    assert rig.sensor.stats.malformed == 2
    rig.node.clear_faults()
    assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())


def test_duplicates_are_ignored_and_counted(rig):
    rig.node.faults = Faults(duplicate_every=1)
    for _ in range(5):
        assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())
    rig.node.clear_faults()
    rig.sensor.read()  # throws away the last duplicate, counting it
    stats = rig.sensor.stats
    # every extra frame is ignored exactly once: as a duplicate, or, when it came after the next
    # request went out and stood in for that request's frame, the displaced frame as unmatched
    assert stats.duplicates + stats.unmatched == rig.node.stats.duplicated == 10
    assert stats.duplicates >= 5


def test_unknown_identifiers_are_ignored_and_counted(rig):
    rig.node.faults = Faults(unknown_ids=True)
    for _ in range(4):
        assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())
    rig.node.clear_faults()
    rig.sensor.read()
    assert rig.sensor.stats.unknown_ids == rig.node.stats.unknown_sent == 8


def test_unrequested_frames_of_the_node_are_unmatched(rig):
    with can.Bus(interface="virtual", channel=rig.channel) as other:
        other.send(encode_reply(0x20, Opcode.READ_COUNTS, 1, 1))  # stale: nobody asked
        other.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=b""))  # another host's request
        other.send(can.Message(arbitration_id=0x7FF, is_extended_id=True, data=b"\x00"))
        time.sleep(0.05)
        rig.sensor.read()
    stats = rig.sensor.stats
    # the stale reply, the other host's request and the node's two-frame answer to it
    assert stats.unmatched == 4 and stats.unknown_ids == 1 and stats.malformed == 0
    assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())


OLD = encode_gauges(0x20, 0, [1, 2, 3, 4, 5, 6])
NEW = encode_gauges(0x20, 0, [10, 20, 30, 40, 50, 60])


@pytest.mark.parametrize(
    ("script", "unmatched", "duplicates"),
    [
        (lambda: [NEW[0], NEW[1]], 0, 0),  # the node's order
        (lambda: [NEW[1], NEW[0]], 0, 0),  # swapped, as two open drivers accept
        (lambda: [OLD[0], NEW[0], NEW[1]], 1, 0),  # a stale first frame, replaced by the newer copy
        (lambda: [OLD[1], NEW[1], NEW[0]], 1, 0),  # likewise, from a node that swaps
        (lambda: [NEW[0], NEW[0], NEW[1]], 0, 1),  # a repeated first frame
        (lambda: [NEW[1], NEW[1], NEW[0]], 0, 1),  # a repeated second frame, swapped
    ],
    ids=["in-order", "swapped", "stale-first", "stale-second-swapped", "repeat", "repeat-swapped"],
)
def test_reply_frames_are_taken_in_either_order(rig, script, unmatched, duplicates):
    sample, before, after = _read_scripted(rig, script)
    assert sample.gauges.tolist() == [10, 20, 30, 40, 50, 60]
    assert after.unmatched - before.unmatched == unmatched
    assert after.duplicates - before.duplicates == duplicates
    assert after.timeouts == before.timeouts


def _read_scripted(rig, script, *, earlier=()):
    """One reading from a :class:`ScriptedNode` answering `script`, and the driver's stats around it.

    `earlier` holds the gauges each reading before it must give (they set the driver's last reply).
    """
    node = ScriptedNode(rig, script)
    try:
        for gauges in earlier:
            assert rig.sensor.read().gauges.tolist() == gauges
        before = rig.sensor.stats
        sample = rig.sensor.read()
        return sample, before, rig.sensor.stats
    finally:
        node.close()


class _Replies:
    """The scripted node's replies, one list of frames per request, in turn."""

    def __init__(self, *replies):
        self.replies = list(replies)

    def __call__(self):
        return self.replies.pop(0) if self.replies else []


def test_a_late_copy_of_the_last_reply_is_not_taken_for_this_ones_frame(rig):
    """A duplicate of the last reply's second frame, sent after the next request went out, came first.

    The reply used to be taken as complete with it: the second frame of the last reading with the
    first of this one (in a software VM's timing, six matrix rows read at opening got a row's third
    frame from the row before, and the sensor's every reading was wrong by tens of newtons).
    """
    sample, before, after = _read_scripted(rig, _Replies([OLD[0], OLD[1]], [OLD[1], NEW[0], NEW[1]]),
                                           earlier=[[1, 2, 3, 4, 5, 6]])
    assert sample.gauges.tolist() == [10, 20, 30, 40, 50, 60]
    assert after.duplicates - before.duplicates == 1 and after.unmatched == before.unmatched
    assert after.timeouts == before.timeouts == 0


def test_a_swapped_reply_whose_second_frame_did_not_change_is_read_whole(rig):
    """The same order as a late copy, from a node that swaps frames: SG1, SG3, SG5 did not change.

    The frame put aside as a possible late copy is this reply's own when no other comes by the
    deadline: the reading is taken, late, never lost.
    """
    changed = encode_gauges(0x20, 0, [10, 2, 30, 4, 50, 6])
    sample, before, after = _read_scripted(rig, _Replies([OLD[0], OLD[1]], [changed[1], changed[0]]),
                                           earlier=[[1, 2, 3, 4, 5, 6]])
    assert sample.gauges.tolist() == [10, 2, 30, 4, 50, 6]
    assert after.timeouts == before.timeouts == 0 and after.duplicates == before.duplicates


@pytest.mark.parametrize("clock", ["wall", "simulated"])
def test_a_reading_is_stamped_when_its_reply_reached_the_bus_not_when_it_was_read(rig, clock, monkeypatch):
    """On a loaded host the reply waits for the reading thread: the reading is as old as its frames.

    The thread gets to run 20 ms after each gauge frame came in (each keeps the timestamp the bus gave
    it on arrival), so a reading takes 40 ms; on the wall clock its stamp is its last frame's arrival.
    """
    from ftkit.clock import WALL_CLOCK, SimulatedClock

    host_clock = WALL_CLOCK if clock == "wall" else SimulatedClock(start=5.0)
    sensor = FTSensor(rig.host_bus, clock=host_clock, timeout=1.0)
    recv = rig.host_bus.recv

    def late_recv(timeout=None):
        msg = recv(timeout=timeout)
        if msg is not None and msg.arbitration_id & 0xF in (0x0, 0x1):
            time.sleep(0.02)
        return msg

    monkeypatch.setattr(rig.host_bus, "recv", late_recv)
    try:
        for _ in range(3):
            before = WALL_CLOCK.now()
            sample = sensor.read()
            after = WALL_CLOCK.now()
            assert after - before >= 0.04 and sample.latency >= 0.04
            if clock == "wall":  # the last frame arrived within the first 20 ms: long before the read ended
                assert before <= sample.timestamp <= after - 0.015, (before, sample.timestamp, after)
            else:
                assert sample.timestamp == 5.0  # a simulated clock: stamped when read, as it was
    finally:
        sensor.close()


def test_a_node_that_swaps_gauge_frames_reads_back(rig):
    """The host used to take base|0x1 before base|0x0 for a straggler and time out."""
    rig.node.inject_faults(swap_gauges_every=2)
    for _ in range(10):
        sample = rig.sensor.read()
        assert np.all(np.abs(sample.wrench - WRENCH) <= rig.bound())
    assert rig.node.stats.swapped == 5
    assert rig.sensor.stats.timeouts == 0 and rig.sensor.stats.samples == 10


def test_a_flood_of_foreign_frames_cannot_stretch_a_read_past_its_timeout(rig, monkeypatch):
    """100,000 queued frames once kept read(timeout=0.1) busy for 319 ms throwing them away.

    The driver's real-time clock is replaced by one that moves 20 µs per reading of it, so the test
    does not depend on this machine's speed: the 0.1 s deadline falls after about 5,000 frames.
    """
    n_flood = 100_000
    with can.Bus(interface="virtual", channel=rig.channel) as other:
        foreign = can.Message(arbitration_id=0x7F0, is_extended_id=False, data=b"\x00" * 8)
        for _ in range(n_flood):
            other.send(foreign)
    fake = {"t": 0.0}

    def stepping_clock():
        fake["t"] += 20e-6
        return fake["t"]

    monkeypatch.setattr(driver_module, "_monotonic", stepping_clock)
    rig.sensor._timeout = 0.1
    with pytest.raises(SensorTimeout, match="flooded"):
        rig.sensor.read()
    stats = rig.sensor.stats
    assert fake["t"] <= 0.1 + 1e-3  # the deadline was kept on the driver's clock
    assert 1_000 < stats.drained < n_flood  # it stopped throwing frames away at the deadline
    assert stats.unknown_ids == stats.drained  # and counted every one it threw away
    assert stats.flooded == 1 and stats.timeouts == 1
    assert rig.node.stats.requests == 10  # the opening's requests only: this one was never sent
    monkeypatch.undo()
    while True:  # the flood subsides: a read that finds a clear bus works again
        try:
            sample = rig.sensor.read()
            break
        except SensorTimeout:
            continue
    assert np.all(np.abs(sample.wrench - WRENCH) <= rig.bound())
    assert rig.sensor.stats.drained == n_flood


def test_silent_node_times_out_within_the_timeout(rig):
    rig.node.inject_faults(silent=True)
    t0 = time.monotonic()
    with pytest.raises(SensorTimeout):
        rig.sensor.read()
    elapsed = time.monotonic() - t0
    assert rig.sensor.timeout * 0.9 <= elapsed < rig.sensor.timeout + 2.0
    rig.node.clear_faults()
    rig.sensor.read()


def test_bus_error_bit_triggers_the_reset_procedure(rig):
    rig.node.inject_faults(bus_error=True)
    sample = rig.sensor.read()
    assert StatusFlags.CAN_BUS_ERROR in sample.status
    assert rig.sensor.stats.bus_errors == 1 and rig.sensor.stats.resets == 1
    assert rig.node.stats.resets == 1
    rig.node.clear_faults()
    sample = rig.sensor.read()
    assert sample.status == 0  # the reset cleared the node's latch
    assert np.all(np.abs(sample.wrench - WRENCH) <= rig.bound())


def test_reset_that_never_comes_back_times_out(make_rig):
    r = make_rig(reset_timeout=0.2, timeout=0.05)
    r.node.inject_faults(silent=True)
    with pytest.raises(SensorTimeout, match="reset_timeout"):
        r.sensor.reset()


def test_explicit_reset(rig):
    rig.sensor.reset()
    assert rig.node.stats.resets == 1
    assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())


def test_set_base_id_takes_effect_at_the_next_power_up(rig, caplog):
    """The manual's acknowledgement carries no data: the driver once discarded it and timed out."""
    with caplog.at_level("WARNING", logger="devices.ftcan._driver"):
        rig.sensor.set_base_id(0x11)
    assert rig.sensor.pending_base_id == 0x11 == rig.node.pending_base_id
    assert rig.sensor.stats.timeouts == 0 and rig.sensor.stats.malformed == 0
    assert "power-up" in caplog.text and "switch the sensor off and on" in caplog.text
    assert "base_id=0x11" in caplog.text
    # a reset is not enough: the node still answers at its old identifier
    rig.sensor.reset()
    assert rig.node.base_id == 0x20 == rig.sensor.base_id
    assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())
    rig.node.power_cycle()  # the user switches it off and on
    assert rig.node.base_id == 0x11
    with pytest.raises(SensorTimeout):
        rig.sensor.read()  # nobody at 0x20 any more
    time.sleep(0.05)  # the node's restart time
    with FTSensor(rig.host_bus, base_id=0x11, timeout=0.2) as moved:
        assert np.all(np.abs(moved.read().wrench - WRENCH) <= rig.bound())


@pytest.mark.parametrize("payload", [b"", b"\x11", b"\x11\x00"], ids=["manual", "echo", "two-bytes"])
def test_set_base_id_accepts_any_acknowledgement(rig, payload):
    ack = can.Message(arbitration_id=0x20D, is_extended_id=False, data=payload)
    node = ScriptedNode(rig, lambda: [ack], arbitration_id=0x20D)
    try:
        rig.sensor.set_base_id(0x11)
    finally:
        node.close()
    assert rig.sensor.pending_base_id == 0x11 and rig.sensor.stats.malformed == 0


def test_set_baud_divisor_is_stored_until_power_up(rig, caplog):
    with caplog.at_level("WARNING", logger="devices.ftcan._driver"):
        rig.sensor.set_baud_divisor(3)
    assert "power-up" in caplog.text and "bit rate" in caplog.text
    assert rig.node.bit_rate_divisor is None  # stored, not yet in use
    rig.node.power_cycle()
    assert rig.node.bit_rate_divisor == 3


def test_active_calibration_and_status_errors(rig):
    assert not rig.sensor.read().fault
    rig.sensor.set_active_calibration(2)
    sample = rig.sensor.read()
    assert StatusFlags.BAD_ACTIVE_CALIBRATION in sample.status and sample.fault and "fault" in repr(sample)
    assert np.all(sample.wrench == 0)  # the emulator holds only calibration 0
    assert rig.sensor.stats.status_errors == 1
    rig.sensor.set_active_calibration(0)
    sample = rig.sensor.read()
    assert not sample.fault and np.all(np.abs(sample.wrench - WRENCH) <= rig.bound())


@pytest.mark.parametrize(
    ("status", "fault"),
    [
        (0, False),
        (StatusFlags.ANY_ERROR, True),  # the summary bit alone: an error nothing explains
        (StatusFlags.ANY_ERROR | (1 << 9), True),  # a reserved bit
        (StatusFlags.ANY_ERROR | StatusFlags.GAUGE_OVERLOAD, False),  # saturation: reported apart
        (StatusFlags.ANY_ERROR | StatusFlags.CAN_BUS_ERROR, False),  # the bus, not the sensor
        (StatusFlags.WATCHDOG_RESET, False),
        (StatusFlags.CONFIGURATION_INVALID, True),
        (StatusFlags.ANY_ERROR | StatusFlags.SUPPLY_TOO_LOW | StatusFlags.CAN_BUS_ERROR, True),
    ],
)
def test_fault_flag_from_the_status_word(status, fault):
    assert is_fault(status) is fault


@pytest.mark.parametrize(
    ("status", "fault"),
    [(StatusFlags.ANY_ERROR, True), (StatusFlags.ANY_ERROR | StatusFlags.GAUGE_OVERLOAD, False),
     (StatusFlags.EEPROM_FAILURE | StatusFlags.ANY_ERROR, True)],
)
def test_samples_carry_the_fault_flag(rig, status, fault):
    node = ScriptedNode(rig, lambda: encode_gauges(0x20, int(status), [1, 2, 3, 4, 5, 6]))
    try:
        sample = rig.sensor.read()
    finally:
        node.close()
    assert sample.fault is fault and rig.sensor.stats.status_errors == int(fault)


# ----------------------------------------------------- protocols and clock
def test_the_driver_is_a_wrench_source_and_its_samples_wrench_samples(rig):
    assert isinstance(rig.sensor, WrenchSource)
    sample = rig.sensor.read()
    assert isinstance(sample, WrenchSample)
    assert isinstance(sample.timestamp, float) and sample.saturated is False and sample.fault is False


def test_samples_are_stamped_on_the_driver_clock(make_rig):
    clock = SimulatedClock(start=100.0)
    r = make_rig(clock=clock)
    assert r.sensor.clock is clock
    first = r.sensor.read()
    assert first.timestamp == 100.0
    clock.advance(0.25)
    second = r.sensor.read()
    assert second.timestamp == 100.25
    # the bus's own time and the latency are real, whatever the clock
    assert abs(second.bus_timestamp - time.time()) < 60.0 and second.bus_timestamp >= first.bus_timestamp
    assert 0.0 < second.latency < 5.0


def test_the_default_clock_is_the_wall_clock(rig):
    assert rig.sensor.clock is WALL_CLOCK
    before = WALL_CLOCK.now()
    sample = rig.sensor.read()
    assert before <= sample.timestamp <= WALL_CLOCK.now()


def test_one_simulated_clock_drives_the_node_and_the_driver(make_rig):
    """A simulation on SimulatedClock: the source is called at the time the sample is stamped with."""
    clock = SimulatedClock()
    seen = []

    def source(t):
        seen.append(t)
        return np.array([t, 0.0, 0.0, 0.0, 0.0, 0.0])

    r = make_rig(source, node_kwargs={"clock": clock, "time_origin": 0.0, "gauge_noise": 0.0}, clock=clock)
    for t in (1.0, 2.5, 7.0):
        clock.set(t)
        sample = r.sensor.read()
        assert seen[-1] == t == sample.timestamp
        assert abs(sample.wrench[0] - t) <= r.bound()[0]


def test_tare_documents_the_payload_it_folds_into_the_bias():
    doc = FTSensor.tare.__doc__
    assert "payload" in doc and "WrenchConditioner.tare" in doc


def test_read_diagnostic(rig):
    assert rig.sensor.read_diagnostic(3) == 45000
    with pytest.raises(SensorTimeout):
        rig.sensor.read_diagnostic(9)  # a channel the node does not answer


def test_bus_failure_is_wrapped(rig):
    rig.host_bus.shutdown()
    with pytest.raises(SensorIOError) as info:
        rig.sensor.read()
    assert isinstance(info.value.__cause__, can.CanError)
    assert isinstance(info.value, SensorError)


# ------------------------------------------------------------------------ tare
def test_tare_and_clear_bias(rig):
    bias = rig.sensor.tare(n_samples=25)
    # the mean of 25 readings: rounding bound plus 6 sigma of the mean's noise
    assert np.all(np.abs(bias - WRENCH) <= error_bound(rig.node.calibration, NOISE / 5.0))
    np.testing.assert_array_equal(rig.sensor.bias, bias)
    sample = rig.sensor.read()
    assert np.all(np.abs(sample.wrench) <= rig.bound() + error_bound(rig.node.calibration, NOISE / 5.0))
    rig.sensor.clear_bias()
    assert np.all(np.abs(rig.sensor.read().wrench - WRENCH) <= rig.bound())
    rig.sensor.bias = [1, 0, 0, 0, 0, 0]
    assert abs(rig.sensor.read().wrench[0] - (WRENCH[0] - 1)) <= rig.bound()[0]


def test_tare_refuses_saturated_samples(make_rig):
    r = make_rig(lambda t: [0, 0, 5000.0, 0, 0, 0])
    with pytest.raises(SensorSaturated, match="saturated"):
        r.sensor.tare(n_samples=3)
    np.testing.assert_array_equal(r.sensor.bias, np.zeros(6))


# ---------------------------------------------------------------------- poller
def wait_for(predicate, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        time.sleep(0.01)


def test_poller_fills_the_buffer_and_calls_listeners(rig):
    received = []
    rig.sensor.add_listener(received.append)
    rig.sensor.start_polling(200.0)
    assert rig.sensor.polling and "polling" in repr(rig.sensor)
    wait_for(lambda: len(received) >= 40)
    direct = rig.sensor.read()  # reading while polling is safe
    rig.sensor.stop_polling()
    assert not rig.sensor.polling
    assert np.all(np.abs(direct.wrench - WRENCH) <= rig.bound())
    latest = rig.sensor.latest(10)
    assert len(latest) == 10 and latest[-1] is received[-1]
    assert all(a.timestamp <= b.timestamp for a, b in zip(latest, latest[1:]))
    assert all(np.all(np.abs(s.wrench - WRENCH) <= rig.bound()) for s in received)
    assert len(rig.sensor.latest(10**6)) == len(received)
    assert rig.sensor.latest(0) == []
    stats = rig.sensor.stats
    assert stats.samples == len(received) + 1


def test_a_failing_listener_does_not_stop_the_poller(rig):
    good = []

    def bad(sample):
        raise RuntimeError("listener bug")

    rig.sensor.add_listener(bad)
    rig.sensor.add_listener(good.append)
    rig.sensor.start_polling(100.0)
    wait_for(lambda: len(good) >= 10)
    rig.sensor.remove_listener(bad)
    n_errors = rig.sensor.stats.listener_errors
    rig.sensor.stop_polling()
    assert n_errors >= 10
    with pytest.raises(ValueError, match="listener"):
        rig.sensor.remove_listener(bad)


def test_poller_counts_lost_samples_and_recovers(rig):
    got = []
    rig.sensor.add_listener(got.append)
    rig.node.inject_faults(silent=True)
    rig.sensor.start_polling(50.0)
    wait_for(lambda: rig.sensor.stats.timeouts >= 2)
    rig.node.clear_faults()
    wait_for(lambda: len(got) >= 5)
    rig.sensor.stop_polling()
    stats = rig.sensor.stats
    # each timeout loses its tick, and the ticks that passed while waiting count as overruns
    assert stats.lost == stats.timeouts + stats.overruns
    assert stats.overruns >= stats.timeouts  # a 0.2 s timeout spans ten 20 ms ticks


def test_listener_can_stop_the_poller(rig):
    event = threading.Event()

    def stop_after_one(sample):
        rig.sensor.stop_polling()
        event.set()

    rig.sensor.add_listener(stop_after_one)
    rig.sensor.start_polling(100.0)
    assert event.wait(10)
    wait_for(lambda: not rig.sensor.polling)
    rig.sensor.stop_polling()


def test_start_polling_twice_is_an_error(rig):
    rig.sensor.start_polling(20.0)
    with pytest.raises(SensorError, match="already polling"):
        rig.sensor.start_polling(20.0)
    rig.sensor.stop_polling()


# ------------------------------------------------------------------ lifecycle
def test_close_is_idempotent_and_context_manager_closes(rig):
    with rig.sensor as s:
        s.start_polling(50.0)
    assert s.closed and not s.polling and "closed" in repr(s)
    s.close()
    with pytest.raises(SensorError, match="closed"):
        s.read()
    with pytest.raises(SensorError, match="closed"):
        s.start_polling(10.0)
    # the bus stays open: a new driver works on it
    with FTSensor(rig.host_bus) as again:
        again.read()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"base_id": 0x80}, ValueError, "base_id"),
        ({"base_id": "0x20"}, TypeError, "base_id"),
        ({"timeout": 0}, ValueError, "timeout"),
        ({"timeout": float("nan")}, ValueError, "timeout"),
        ({"calibration_index": 16}, ValueError, "calibration_index"),
        ({"reset_timeout": -1.0}, ValueError, "reset_timeout"),
        ({"buffer_size": 0}, ValueError, "buffer_size"),
        ({"recorder": "log.blf"}, TypeError, "recorder"),
        ({"clock": "wall"}, TypeError, "clock"),
        ({"force_unit": 9}, ValueError, "force_unit"),
        ({"torque_unit": "N_M"}, TypeError, "torque_unit"),
    ],
)
def test_constructor_rejects_bad_arguments(rig, kwargs, error, match):
    with pytest.raises(error, match=match):
        FTSensor(rig.host_bus, **kwargs)


def test_bus_must_be_a_python_can_bus():
    with pytest.raises(TypeError, match="bus"):
        FTSensor("vcan0")


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda s: s.start_polling(0), ValueError, "rate_hz"),
        (lambda s: s.tare(n_samples=0), ValueError, "n_samples"),
        (lambda s: s.latest(-1), ValueError, "n"),
        (lambda s: setattr(s, "bias", [0, 0, 0]), ValueError, "bias"),
        (lambda s: setattr(s, "bias", [np.inf] * 6), ValueError, "bias"),
        (lambda s: s.add_listener(3), TypeError, "listener"),
        (lambda s: s.set_base_id(300), ValueError, "new_base_id"),
        (lambda s: s.set_baud_divisor(256), ValueError, "divisor"),
        (lambda s: s.set_baud_divisor(1.0), TypeError, "divisor"),
        (lambda s: s.set_active_calibration(16), ValueError, "index"),
        (lambda s: s.read_diagnostic(-1), ValueError, "channel"),
    ],
)
def test_methods_reject_bad_arguments(rig, call, error, match):
    with pytest.raises(error, match=match):
        call(rig.sensor)


def test_stats_is_a_snapshot(rig):
    before = rig.sensor.stats
    rig.sensor.read()
    assert isinstance(before, SensorStats) and rig.sensor.stats.samples == before.samples + 1


# ------------------------------------------------------------------- read_log
@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_read_log_round_trip_via_the_recorder(make_rig, tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    with can.Logger(path) as logger:
        r = make_rig(recorder=logger)
        samples = [r.sensor.read() for _ in range(20)]
        r.sensor.close()
    log = read_log(path)
    assert isinstance(log, LogSamples) and len(log) == 20 and log.calibration_source == "log"
    np.testing.assert_array_equal(log.gauges, np.array([s.gauges for s in samples]))
    np.testing.assert_allclose(log.calibration, r.sensor.calibration, rtol=0, atol=0)
    np.testing.assert_allclose(log.wrench, np.array([s.wrench for s in samples]), rtol=1e-12, atol=1e-12)
    t_driver = np.array([s.bus_timestamp for s in samples])
    # BLF keeps nanoseconds; ASC microseconds after a start held to the millisecond
    np.testing.assert_allclose(log.t - log.t[0], t_driver - t_driver[0], atol=2e-6)
    np.testing.assert_allclose(log.t, t_driver, atol=2e-3 if suffix == ".asc" else 1e-6)
    assert np.all(log.status == 0) and not log.saturated.any()


def test_read_log_from_a_second_listening_bus(make_rig, tmp_path):
    path = tmp_path / "sniffed.blf"
    current = {"w": WRENCH}
    r = make_rig(lambda t: current["w"], open_sensor=False)
    sniffer = can.Bus(interface="virtual", channel=r.channel)
    logger = can.Logger(path)
    notifier = can.Notifier(sniffer, [logger])
    try:
        r.sensor = FTSensor(r.host_bus, timeout=0.2)
        samples = [r.sensor.read()]
        current["w"] = np.array([0, 0, 4000.0, 0, 0, 0])
        samples.append(r.sensor.read())
        time.sleep(0.1)
    finally:
        notifier.stop()  # stops the logger too
        sniffer.shutdown()
    log = read_log(path)
    assert len(log) == 2
    np.testing.assert_allclose(log.wrench, np.array([s.wrench for s in samples]), atol=1e-9)
    assert log.saturated.tolist() == [False, True]
    assert StatusFlags(int(log.status[1])) & StatusFlags.GAUGE_OVERLOAD


def test_a_failing_recorder_does_not_break_the_driver(make_rig):
    frames = []

    def recorder(msg):
        frames.append(msg)
        if len(frames) % 2:
            raise RuntimeError("disk full")

    r = make_rig(recorder=recorder)
    assert np.all(np.abs(r.sensor.read().wrench - WRENCH) <= r.bound())
    # opening: 10 requests and 4 + 6 x 3 reply frames; one reading: 1 request, 2 replies
    assert len(frames) == 10 + 22 + 3
    assert r.sensor.stats.recorder_errors == 18  # every odd-numbered frame
    assert sum(not m.is_rx for m in frames) == 11


@pytest.mark.parametrize("faults", [{"swap_gauges_every": 2}, {"swap_gauges_every": 1, "duplicate_every": 3}],
                         ids=["swapped", "swapped-and-duplicated"])
def test_read_log_pairs_gauge_frames_in_either_order(make_rig, tmp_path, faults):
    path = tmp_path / "swapped.blf"
    current = {"w": WRENCH}
    r = make_rig(lambda t: current["w"], open_sensor=False, node_kwargs={"faults": Faults(**faults)})
    sniffer = can.Bus(interface="virtual", channel=r.channel)
    notifier = can.Notifier(sniffer, [can.Logger(path)])
    rng = np.random.default_rng(3)
    try:
        r.sensor = FTSensor(r.host_bus, timeout=0.2)
        samples = []
        for _ in range(12):
            current["w"] = WRENCH + rng.normal(scale=5.0, size=6)  # every reading different
            samples.append(r.sensor.read())
        time.sleep(0.1)
    finally:
        notifier.stop()
        sniffer.shutdown()
    assert r.node.stats.swapped >= 6
    log = read_log(path)
    np.testing.assert_array_equal(log.gauges, np.array([s.gauges for s in samples]))
    np.testing.assert_allclose(log.wrench, np.array([s.wrench for s in samples]), atol=1e-9)


def test_read_log_of_a_node_older_than_firmware_3_7(make_rig, tmp_path):
    """No counts reply in such a log: the manual's 1,000,000 counts rebuild the calibration."""
    path = tmp_path / "old.asc"
    with can.Logger(path) as logger:
        r = make_rig(recorder=logger, node_kwargs={"firmware": (3, 2, 517)})
        samples = [r.sensor.read() for _ in range(5)]
        r.sensor.close()
    log = read_log(path)
    assert log.calibration_source == "log"
    np.testing.assert_allclose(log.calibration, r.sensor.calibration, rtol=0, atol=0)
    np.testing.assert_allclose(log.wrench, np.array([s.wrench for s in samples]), atol=1e-12)


def test_read_log_with_a_calibration_parameter(make_rig, tmp_path):
    path = tmp_path / "gauges-only.asc"
    r = make_rig()
    sniffer = can.Bus(interface="virtual", channel=r.channel)  # listens from after the opening on
    notifier = can.Notifier(sniffer, [can.Logger(path)])
    try:
        samples = [r.sensor.read() for _ in range(5)]
        time.sleep(0.1)
    finally:
        notifier.stop()
        sniffer.shutdown()
    with pytest.raises(FileFormatError, match="calibration"):
        read_log(path)
    log = read_log(path, calibration=r.sensor.calibration)
    assert log.calibration_source == "parameter"
    np.testing.assert_allclose(log.wrench, np.array([s.wrench for s in samples]), atol=1e-12)
    assert len(read_log(path, base_id=0x21, calibration=np.eye(6))) == 0  # another node: nothing


def test_read_log_rejects_bad_input(tmp_path):
    with pytest.raises(FileFormatError, match="does not exist"):
        read_log(tmp_path / "none.blf")
    bad = tmp_path / "garbage.blf"
    bad.write_bytes(b"not a blf file at all")
    with pytest.raises(FileFormatError):
        read_log(bad)
    unknown = tmp_path / "x.unknownformat"
    unknown.write_text("x")
    with pytest.raises(FileFormatError):
        read_log(unknown)
    with pytest.raises(ValueError, match="base_id"):
        read_log(bad, base_id=0x80)
    with pytest.raises(ValueError, match="calibration"):
        read_log(bad, calibration=np.eye(5))
