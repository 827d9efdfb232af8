"""The same seeds give the same demonstrations through the devices, bit for bit, whatever the runtime did before."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftkit.clock import SimulatedClock
from sim.container._arm import WorldLink
from sim.container._calibration import calibrate_world
from sim.container._demos import INITIAL_POSITIONS, collect_demonstrations
from sim.container._teachers import make_teacher
from sim.container._teleop import LOCKSTEP_EPOCH_S, ContainerTeleop
from sim.container._world import ContainerWorld

CHANNELS = ("t", "q", "dq", "raw", "conditioned", "flags", "haptic_pose", "buttons", "target_q", "commander",
            "status", "box", "ball")


@pytest.fixture(scope="module")
def calibration():
    return calibrate_world(seed=1, n_poses=6, impact_duration=12.0)


def _same(a, b):
    assert a.n_samples == b.n_samples
    for name in CHANNELS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    np.testing.assert_array_equal(a.events.t, b.events.t)
    assert a.events.kind.tolist() == b.events.kind.tolist()
    assert a.labels == b.labels


def _trial(rt, config):
    s_sensor, s_teacher, s_hand = np.random.SeedSequence([7, 0, 2]).spawn(3)
    rt.world.sensor.rng = np.random.default_rng(s_sensor)
    teacher = make_teacher("random", config, np.random.default_rng(s_teacher))
    return rt.run_trial(teacher, INITIAL_POSITIONS[0], time_limit=4.0, rng=np.random.default_rng(s_hand))


def test_a_trial_does_not_depend_on_what_the_runtime_ran_before(calibration):
    """A fresh runtime, and one whose clock has run for hours of trials, give one demonstration."""
    with ContainerTeleop(calibration) as rt:
        first = _trial(rt, rt.config)
        rt.clock.set(rt.clock.now() + 200_000.0)  # as after some 20 datasets of the paper's size
        later = _trial(rt, rt.config)
    _same(first, later)
    assert first.n_samples == 400  # a random teacher that has not emptied the box in 4 s: the whole trial


def test_two_collections_in_one_process_are_the_same(calibration):
    kwargs = dict(n_positions=1, per_position=3, seed=3, time_limit=3.0, calibration=calibration)
    a = collect_demonstrations(**kwargs)
    b = collect_demonstrations(**kwargs)
    assert len(a) == len(b) == 3
    for x, y in zip(a, b):
        _same(x, y)


def test_the_world_takes_the_same_physics_steps_per_sample_whatever_the_origin():
    """Ten 1 ms steps per 10 ms sample, for a trial starting anywhere in (or below) the lockstep clock's range."""
    world = ContainerWorld()
    for origin in (1.0, 4097.0, 200_001.0, LOCKSTEP_EPOCH_S + 1.0, LOCKSTEP_EPOCH_S + 777_777.0,
                   2 * LOCKSTEP_EPOCH_S - 100.0):
        clock = SimulatedClock(start=origin)
        link = WorldLink(world, clock)
        link.reset(None, ball_uv=(0.0, 0.0), origin=origin)
        steps = []
        for j in range(1, 301):
            before = world.time
            link.source(origin + j * 0.01)
            steps.append(round((world.time - before) / world.dt))
        assert steps == [10] * 300
        assert world.time == pytest.approx(3.0, abs=1e-9)
        assert link.world_time(origin + 299 * 0.01) == 2.99  # world times to the nanosecond, exact


def test_a_runtime_refuses_a_trial_past_its_exact_range(calibration):
    with ContainerTeleop(calibration) as rt:
        rt.clock.set(2 * LOCKSTEP_EPOCH_S - 3.0)
        teacher = make_teacher("strategy", rt.config, np.random.default_rng(0))
        with pytest.raises(RuntimeError, match="exact range"):
            rt.run_trial(teacher, INITIAL_POSITIONS[0], time_limit=1.0)
    assert math.log2(LOCKSTEP_EPOCH_S) == 20
