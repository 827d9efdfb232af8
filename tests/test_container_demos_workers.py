"""Worker processes of sim.container.collect_demonstrations: forked when it is safe, the same demonstrations either way."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from sim.container._calibration import calibrate_world
from sim.container._demos import INITIAL_POSITIONS, _context, collect_demonstrations, run_trial


@pytest.fixture(scope="module")
def calibration():
    return calibrate_world(seed=1, n_poses=6, impact_duration=12.0)


def _collect(calibration, workers):
    return collect_demonstrations(n_positions=1, per_position=2, seed=4, time_limit=1.5, calibration=calibration,
                                  workers=workers)


def test_workers_are_forked_only_from_a_process_without_other_threads(monkeypatch):
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        assert _context().get_start_method() == "forkserver"
    finally:
        stop.set()
        thread.join()
    monkeypatch.setattr(threading, "active_count", lambda: 1)  # whatever another test left running
    assert _context().get_start_method() == "fork"


def test_forked_and_forkserver_workers_record_what_one_process_records(calibration):
    # a runtime of this process, inherited by forked workers: they must leave its bus and sockets alone
    before = run_trial(calibration, "strategy", INITIAL_POSITIONS[0], seed=[4, 0, 0], time_limit=1.5)
    one = _collect(calibration, 1)
    forked = _collect(calibration, 2)
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        served = _collect(calibration, 2)  # a thread here: the workers come from a fresh server process
    finally:
        stop.set()
        thread.join()
    assert len(one) == len(forked) == len(served) == 2
    for a, b, c in zip(one, forked, served):
        assert a.labels == b.labels == c.labels
        for name in ("q", "raw", "conditioned", "target_q", "haptic_pose"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
            np.testing.assert_array_equal(getattr(a, name), getattr(c, name))
    # this process's runtime still works after the forked workers exited, and still gives the same trial
    after = run_trial(calibration, "strategy", INITIAL_POSITIONS[0], seed=[4, 0, 0], time_limit=1.5)
    np.testing.assert_array_equal(before.q, after.q)
    np.testing.assert_array_equal(before.conditioned, one[0].conditioned)
