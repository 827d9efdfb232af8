"""Work a lockstep period no longer does twice gives what doing it again gives, bit for bit."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from ftkit.kinematics import IKSolver, Robot
from sim.container._world import HOME_Q, ContainerWorld


@pytest.fixture(scope="module")
def robot():
    return Robot.bundled("rx60")


def _path(robot, q0, n, rng, scale):
    """Targets along a random walk of the joints from q0 (some through the wrist's singularity)."""
    q = np.array(q0, dtype=np.float64)
    for _ in range(n):
        q = np.clip(q + rng.normal(0.0, scale, 6), robot.lower_limits, robot.upper_limits)
        yield robot.sensor_pose(q)


@pytest.mark.parametrize("q0", [HOME_Q, np.array([0.0, 0.3, 1.2, 0.0, 0.0, 0.0])])  # the second: q5 = 0, singular
def test_tracking_from_the_last_answer_is_what_a_fresh_solver_gives(robot, q0):
    rng = np.random.default_rng(5)
    kept = IKSolver(robot)
    q_prev = np.array(q0, dtype=np.float64)
    hits = 0
    for T in _path(robot, q0, 150, rng, 0.004):
        hits += kept._at is not None and kept._at[0] == q_prev.tobytes()
        a = kept.track(T, q_prev)
        b = IKSolver(robot).track(T, q_prev)  # nothing known beforehand
        np.testing.assert_array_equal(a.q, b.q)
        assert (a.iterations, a.converged, a.singular, a.joints_at_limit) == (
            b.iterations, b.converged, b.singular, b.joints_at_limit)
        assert a.min_singular_value == b.min_singular_value
        assert (a.position_error, a.orientation_error) == (b.position_error, b.orientation_error)
        q_prev = a.q
    assert hits >= 149  # every solve after the first started from what the solver knew


def test_the_answers_pose_is_the_forward_kinematics_and_only_for_that_q(robot):
    solver = IKSolver(robot)
    q_true = np.array([0.2, 0.5, 1.1, -0.3, 0.7, 0.1])
    assert solver._pose_at(q_true) is None  # nothing solved yet
    r = solver.track(robot.sensor_pose(q_true), q_true + 0.01)
    T = solver._pose_at(r.q)
    np.testing.assert_array_equal(T, robot.frame_pose(r.q))
    T[0, 0] = 99.0  # a copy: the solver's is kept
    np.testing.assert_array_equal(solver._pose_at(r.q), robot.frame_pose(r.q))
    assert solver._pose_at(np.nextafter(r.q, 10.0)) is None  # one ulp off: not the answer
    rng = np.random.default_rng(0)  # and the placement the Jacobians leave is the forward kinematics' at any q
    for q in robot.random_configuration(200, rng=rng):
        s = IKSolver(robot)
        r = s.track(robot.sensor_pose(q), q)
        np.testing.assert_array_equal(s._pose_at(r.q), robot.frame_pose(r.q))


def test_frame_indices_are_kept_and_unknown_frames_still_refused(robot):
    for name in robot.frame_names:
        assert robot._frame_index(name, "frame") == robot.model.getFrameId(name)
        assert robot._frame_index(name, "frame") == robot.model.getFrameId(name)  # the second from the cache
    with pytest.raises(ValueError, match="frame must be one of the model's frames"):
        robot._frame_index("nowhere", "frame")
    with pytest.raises(ValueError, match="frame must be one of"):
        robot.frame_pose(HOME_Q, "nowhere")
    back = pickle.loads(pickle.dumps(robot))
    np.testing.assert_array_equal(back.frame_pose(HOME_Q, "link_3"), robot.frame_pose(HOME_Q, "link_3"))


def test_the_balls_state_is_inside_and_place_from_one_reading():
    world = ContainerWorld()
    for uv in ((0.0, 0.0), (0.9, 0.9)):
        world.reset(HOME_Q, ball_uv=uv)
        world.step(50)
        inside, b = world.ball_state()
        assert inside is world.ball_inside()
        np.testing.assert_array_equal(b, world.ball_in_sensor())
    inside, b = ContainerWorld(ball="fixed").ball_state()
    assert inside is False and np.isnan(b).all()


def test_the_mappings_command_takes_an_array_pose_as_the_general_check_does():
    import pinocchio as pin

    from ftkit.frames import HapticMapping

    rng = np.random.default_rng(3)
    a = HapticMapping(np.eye(4), force_scale=1.0, max_force=20.0, position_scale=0.5)
    b = HapticMapping(np.eye(4), force_scale=1.0, max_force=20.0, position_scale=0.5)
    a.reset(np.eye(4), np.eye(4))
    b.reset(np.eye(4), np.eye(4))
    for _ in range(20):
        T = pin.SE3.Random().homogeneous
        T[:3, 3] = rng.uniform(-0.1, 0.1, 3)
        np.testing.assert_array_equal(a.command(T, clutch=False), b.command(T.tolist(), clutch=False))
        np.testing.assert_array_equal(a.command(pin.SE3(T), clutch=False), b.command(T, clutch=False))
    bad = np.eye(4)
    bad[0, 0] = 1.5  # not rigid: the general check names it
    with pytest.raises(ValueError, match="T_haptic_handle is not a rigid transform"):
        a.command(bad, clutch=False)
    with pytest.raises(ValueError, match="T_haptic_handle must be one pose"):
        a.command(np.stack([np.eye(4)] * 2), clutch=False)


def test_a_recorded_array_is_checked_and_copied_as_any_value(tmp_path):
    from ftkit.io import DemoRecorder, DemoSet
    from ftkit.io._demo import Channel

    channels = {"raw": Channel((6,), "float64", "N", "raw"), "flags": Channel((), "uint8", "bits", "flags")}
    with DemoRecorder(tmp_path / "r.npz", channels=channels) as rec:
        w = np.arange(6.0)
        rec.record(0.0, raw=w, flags=1)
        w[:] = -1.0  # the recorder keeps the value it was given, not the caller's array
        rec.record(0.01, raw=[1.0, 2, 3, 4, 5, 6], flags=np.uint8(2))
        with pytest.raises(ValueError, match="raw must have shape"):
            rec.record(0.02, raw=np.zeros(5))
    d = DemoSet.load(tmp_path / "r.npz")[0]
    np.testing.assert_array_equal(d.raw, [np.arange(6.0), [1, 2, 3, 4, 5, 6]])
    assert d.flags.tolist() == [1, 2]


def test_the_servo_targets_are_clipped_to_the_robots_limits():
    world = ContainerWorld()
    lo, hi = world.robot.lower_limits, world.robot.upper_limits
    q = np.array([10.0, -10.0, 0.1, np.nan, hi[4], lo[5] - 1e-9])
    world.set_target(q)
    np.testing.assert_array_equal(world.data.ctrl[:6], np.clip(q, lo, hi))


def test_the_joints_at_a_limit_are_named_as_the_array_test_names_them(robot):
    solver = IKSolver(robot)
    lo, hi = robot.lower_limits, robot.upper_limits
    q_edge = np.array([lo[0], 0.3, 1.2, 0.0, hi[4], 0.0])
    r = solver.track(robot.sensor_pose(q_edge), q_edge)  # reached where it starts: two joints on their limits
    bound = (r.q <= lo) | (r.q >= hi)
    assert r.joints_at_limit == tuple(robot.joint_names[i] for i in np.flatnonzero(bound))
    assert len(r.joints_at_limit) == 2
