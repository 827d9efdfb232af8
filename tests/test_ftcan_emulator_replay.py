"""``python -m devices.ftcan.emulator --replay``: a recording played back on the node's clock."""

from __future__ import annotations

import contextlib
import io
import threading
import time
import uuid
from typing import Callable

import can
import numpy as np
import pytest

from devices.ftcan import FTSensor, SensorTimeout, default_calibration
from devices.ftcan.emulator import _FromFirstRead, _PerRequest, main, make_source

# half a count of rounding per gauge, per axis: the node's only error with --noise 0
BOUND = 0.5 * np.abs(default_calibration()).sum(axis=1) + 1e-9


@pytest.fixture
def ramp(tmp_path):
    path = tmp_path / "ramp.csv"
    path.write_text("t,fx,fy,fz,tx,ty,tz\n10.0,0,0,10,0,0,0\n10.5,0,0,20,0,0,0.5\n11.0,0,0,30,0,0,1\n")
    return path


def test_a_replay_is_interpolated_in_time_from_its_first_sample_then_holds_or_plays_the_constant(ramp):
    held = make_source(recording=str(ramp))
    np.testing.assert_allclose(held(0.25), [0, 0, 15, 0, 0, 0.25])  # t = 10.25 s of the file
    np.testing.assert_allclose(held(5.0), [0, 0, 30, 0, 0, 1])
    after = make_source(recording=str(ramp), after="0,0,50,0,0,0")
    np.testing.assert_allclose(after(1.0), [0, 0, 30, 0, 0, 1])  # the last sample still plays
    np.testing.assert_allclose(after(1.0 + 1e-6), [0, 0, 50, 0, 0, 0])
    looped = make_source(recording=str(ramp), loop=True)
    np.testing.assert_allclose(looped(1.25), [0, 0, 15, 0, 0, 0.25])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"loop": True, "after": "0,0,0,0,0,0"}, "loop or after"),
    ({"after": "1,2,3"}, "after must be six"),
    ({"after": "0,0,0,0,0,nan"}, "after must be six finite"),
])
def test_bad_replay_options(ramp, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_source(recording=str(ramp), **kwargs)


def test_loop_and_after_need_a_recording():
    with pytest.raises(ValueError, match="recording only"):
        make_source(constant="0,0,0,0,0,0", after="0,0,1,0,0,0")


def test_from_first_read_starts_the_replay_at_the_first_call_after_arming():
    source = _FromFirstRead(lambda t: np.array([t, 0, 0, 0, 0, 0]))
    assert source(7.0)[0] == 0.0  # the node's check, before it runs
    source.arm()
    assert [source(t)[0] for t in (3.0, 3.5, 4.25)] == [0.0, 0.5, 1.25]


def test_per_request_time_is_k_steps_at_the_kth_call_after_arming_whatever_the_nodes_clock():
    source = _PerRequest(lambda t: np.array([t, 0, 0, 0, 0, 0]), 0.01)
    assert source(7.0)[0] == 0.0  # the node's check, before it runs
    source.arm()
    assert [source(t)[0] for t in (3.0, 3.0, 900.0, 2.0)] == [0.0, 0.01, 0.02, 0.03]


@pytest.mark.parametrize("argv", [
    ["-c", "x", "--constant", "0,0,0,0,0,0", "--after", "0,0,0,0,0,0"],
    ["-c", "x", "--replay", "r.csv", "--time-per-request", "0"],
    ["-c", "x", "--replay", "r.csv", "--time-per-request", "-0.01"],
    ["-c", "x", "--replay", "r.csv", "--time-per-request", "nan"],
    ["-c", "x", "--replay", "r.csv", "--time-per-request", "inf"],
    ["-c", "x", "--replay", "r.csv", "--time-per-request", "fast"],
    ["-c", "x", "--constant", "0,0,0,0,0,0", "--replay-start", "first-read"],
    ["-c", "x", "--replay", "r.csv", "--loop", "--after", "0,0,0,0,0,0"],
    ["-c", "x", "--replay", "r.csv", "--after", "0,0"],
    ["-c", "x", "--replay", "r.csv", "--replay-start", "later"],
])
def test_replay_usage_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2 and "usage" in capsys.readouterr().err


def _node_and_host(argv: list[str], reads: Callable[[FTSensor], list]) -> tuple[int, str, list]:
    """Run the process entry on a virtual bus with `argv`, a host in a thread doing `reads`; (status, stdout, readings)."""
    channel = f"replay-{uuid.uuid4().hex}"
    got: dict = {}

    def host() -> None:
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            deadline = time.monotonic() + 60
            while True:  # until the node started below answers
                try:
                    sensor = FTSensor(bus, timeout=0.2)
                    break
                except SensorTimeout:
                    if time.monotonic() > deadline:
                        raise
            with sensor:
                got["readings"] = reads(sensor)
        except Exception as exc:  # reported by the test, not lost in the thread
            got["error"] = exc
        finally:
            bus.shutdown()

    thread = threading.Thread(target=host)
    thread.start()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["-i", "virtual", "-c", channel, *argv])
    thread.join()
    assert "error" not in got, got.get("error")
    return code, out.getvalue(), got["readings"]


def test_the_process_entry_replays_from_the_first_read_then_plays_the_constant(ramp):
    """The node up first, the host later: with first-read the host still reads the file's start."""

    def reads(sensor: FTSensor) -> list:
        time.sleep(0.5)  # a replay from "ready" would be half-way through by now
        first = sensor.read().wrench
        time.sleep(1.2)  # past the file's 1 s
        return [first, sensor.read().wrench]

    code, out, (first, after) = _node_and_host(["--replay", str(ramp), "--replay-start", "first-read",
                                                "--after", "0,0,50,0,0,0", "--noise", "0", "--duration", "4"], reads)
    assert code == 0 and out.startswith("READY base_id=0x20 interface=virtual channel=replay-")
    assert np.all(np.abs(first - [0, 0, 10, 0, 0, 0]) <= BOUND)
    assert np.all(np.abs(after - [0, 0, 50, 0, 0, 0]) <= BOUND)


def test_the_process_entry_with_a_time_per_request_answers_each_request_at_its_tick_however_late(ramp):
    """A host in lockstep: its k-th read is the file at k steps, whatever real time passed between reads."""

    def reads(sensor: FTSensor) -> list:
        got = []
        for pause in (0.3, 0.0, 0.05, 0.4, 0.0):  # real time means nothing to the replay
            time.sleep(pause)
            got.append(sensor.read().wrench)
        return got

    code, out, got = _node_and_host(["--replay", str(ramp), "--time-per-request", "0.25", "--noise", "0",
                                     "--duration", "4"], reads)
    assert code == 0 and out.startswith("READY ")
    truth = [[0, 0, 10 + 5 * k, 0, 0, 0.25 * k] for k in range(5)]  # the ramp at t = 0, 0.25, ... 1 s
    assert np.all(np.abs(np.array(got) - truth) <= BOUND)
