"""The teleoperation loop: force path and motion path at their own rates, on one clock, safety first."""

from __future__ import annotations

import gc
import logging
import math
import numbers
import threading
import time
from collections import Counter, deque
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np

from ftkit.validation import check_integer, check_positive
from ftkit.clock import check_clock
from ftkit.conditioning._flags import INVALID_FLAGS
from ftkit.frames._transforms import _single_pose_rows
from ftkit.protocols import CLUTCH_BUTTON, DEADMAN_BUTTON
from ftkit.teleop._limits import SafetyLimits, limit_pose_step, relative_angle
from ftkit.teleop._policy import FeatureSpec, TargetSmoother, check_model
from ftkit.teleop._state import (
    CONDITION_FAULTS,
    LATCHED_FAULTS,
    SENSOR_FAULTS,
    TERMINAL_FAULTS,
    Commander,
    Fault,
    TeleopEvent,
    TeleopState,
    status_word,
)
from ftkit.teleop._timing import LoopTiming

__all__ = ["TeleopLoop", "Recorder", "teleop_channels", "RECORDED_CHANNELS", "RECORDER_ERROR_MODES",
           "TRAFFIC_COUNTERS", "FLOOD_FACTOR"]

logger = logging.getLogger(__name__)

#: The channels the loop fills, when the recorder records them.
RECORDED_CHANNELS = ("q", "dq", "raw", "conditioned", "flags", "haptic_pose", "buttons", "target_q", "target_pose",
                     "commander", "status", "prediction")
#: What the loop does when the recorder fails.
RECORDER_ERROR_MODES = ("continue", "hold")
#: A watched device's counters of normal traffic: every other counter that goes up is an anomaly (see ``watch``).
TRAFFIC_COUNTERS = frozenset({"requests", "samples", "received", "sent"})
#: A haptic device whose poses come faster than this many times the motion path's rate is flooding (a delta
#: streams at 1-4 kHz to a 1 kHz loop).
FLOOD_FACTOR = 4.0
#: Seconds of the clock over which the haptic device's pose rate is measured.
_FLOOD_WINDOW_S = 0.1

_FORCE_STAGES = ("force.read", "force.condition", "force.map", "force.send", "force.policy", "force.learn",
                 "force.record", "force.total", "force.latency", "force.watch", "policy.gc")
_MOTION_STAGES = ("motion.pose", "motion.command", "motion.ik", "motion.limits", "motion.send", "motion.total")

# ConditionFlag bits (ftkit.conditioning._flags), as plain ints on the per-sample path.
_SATURATED, _SENSOR_FAULT, _NON_FINITE, _NOT_RIGID, _STALE_STATE, _OUT_OF_ORDER = 1, 2, 4, 8, 16, 32
_INVALID_INPUT = _NON_FINITE | _NOT_RIGID | _STALE_STATE
#: Targets are clamped this far inside the workspace box, so that the inverse kinematics' residual stays inside.
_BOX_INSET = 1e-3
#: The pre-IK Cartesian step is cut to this fraction of its limit (room for the IK's residual).
_STEP_SLACK = 0.95
_INVALID = int(INVALID_FLAGS)
_NAN6 = np.full(6, np.nan)
_SENSOR_FAULTS = int(SENSOR_FAULTS)
_POSE_FAULTS = int(Fault.HAPTIC_STALE | Fault.HAPTIC_INVALID)
_HOLDING_FAULTS = int(CONDITION_FAULTS | LATCHED_FAULTS)
_ZERO3 = np.zeros(3)
_RECORDER_FAULT = int(Fault.RECORDER)
_COMMANDER_OF = {TeleopState.ENGAGED: int(Commander.OPERATOR), TeleopState.POLICY: int(Commander.POLICY)}
_NO_COMMANDER = int(Commander.NONE)
_IS_MAPPING: dict[type, bool] = {}  # whether a type of device stats is a Mapping (else its vars are the counters)


@runtime_checkable
class Recorder(Protocol):
    """What the loop needs of a recorder (:class:`ftkit.io.DemoRecorder` is one).

    ``record(t, **channels)`` takes one sample (``t`` strictly increasing);
    ``event(kind, t=..., detail=...)`` a timed event.  A recorder with a
    ``specs`` mapping gets only the channels it declares; one with
    ``flush()`` is flushed to test whether it works again after a failure.
    A failed write raises an :class:`OSError` (``RecorderError`` is one).
    """

    def record(self, t: float, **values: Any) -> None:
        """Record one sample."""
        ...

    def event(self, kind: str, *, t: float | None = None, detail: str = "") -> None:
        """Record one event."""
        ...


def teleop_channels(robot: Any) -> dict:
    """The channel declarations of a teaching session through :class:`TeleopLoop`, for a recorder.

    ``{name: ftkit.io.Channel}`` for every channel of
    :data:`RECORDED_CHANNELS`: the standard ones of
    :func:`ftkit.io.standard_channels` (columns named by the robot's joints)
    and ``prediction``, the online learner's prediction of the commanded
    target (NaN when there is none).  Pass it, or a subset, as
    ``DemoRecorder(channels=...)``.

    Parameters
    ----------
    robot : ftkit.kinematics.Robot
        The arm (its joint names).

    Examples
    --------
    >>> from ftkit.kinematics import Robot
    >>> from ftkit.teleop import teleop_channels
    >>> channels = teleop_channels(Robot.bundled("rx60"))
    >>> channels["prediction"].unit, channels["target_q"].columns[:2]
    ('rad', ('joint_1', 'joint_2'))
    """
    from ftkit.io import Channel, standard_channels

    joints = tuple(robot.joint_names)
    std = standard_channels(len(joints), joints)
    out = {name: std[name] for name in RECORDED_CHANNELS if name in std}
    out["dq"] = Channel((len(joints),), "float64", "rad/s", "joint velocities: measured by the arm, or estimated "
                        "by the loop's JointStateEstimator when it needs them (NaN: neither)", joints)
    out["prediction"] = Channel((len(joints),), "float64", "rad",
                                "the online learner's prediction of the commanded joint target, before it learned "
                                "this sample (NaN: no prediction)", joints)
    return out


def _box_distance(x: float, y: float, z: float, lx: float, ly: float, lz: float, ux: float, uy: float,
                  uz: float) -> float:
    """Distance from (x, y, z) to the box [l, u] (0 inside), on floats."""
    dx = lx - x if x < lx else (x - ux if x > ux else 0.0)
    dy = ly - y if y < ly else (y - uy if y > uy else 0.0)
    dz = lz - z if z < lz else (z - uz if z > uz else 0.0)
    return math.sqrt(dx * dx + dy * dy + dz * dz)


class TeleopLoop:
    """Teleoperation with force feedback: a sensor, a haptic device and an arm, on the protocols only.

    **Force path**, every sensor period: ``sensor.read()`` → the arm's
    measured joints (``arm.joint_state()``; velocities and accelerations
    from a :class:`~ftkit.estimation.JointStateEstimator` when the payload
    compensation needs them and the arm gives none) → the sensor's pose
    (``robot.sensor_pose``, or ``robot.sensor_state`` for Newton-Euler) →
    ``conditioner.process`` → the external wrench in base axes about the
    tool point → ``mapping.render(..., t=sample.timestamp, now=clock.now())``
    → ``haptic.send_wrench``; then the policy's query (policy mode), the
    online learner's update, and the recording.

    **Motion path**, every haptic period: ``haptic.latest_pose()`` →
    staleness and validity → dead-man button (no button, no motion) →
    clutch and workspace scaling (``mapping.command``) → the workspace box
    → the Cartesian speed limit → :meth:`IKSolver.track
    <ftkit.kinematics.IKSolver.track>` from the last target → joint limits
    (with a margin) and the joint speed limit → the same limits checked on
    the forward kinematics of the joint target → ``arm.send_joint_target``.

    Both paths run at their own rates on the one clock, earliest deadline
    first (:meth:`step`, :meth:`run`); a simulation that steps its physics
    in lockstep calls :meth:`force_cycle` and :meth:`motion_cycle` itself.
    With a :class:`~ftkit.clock.SimulatedClock`, ``sleep_until`` advances
    time, so the same code runs on simulated time.

    Parameters
    ----------
    sensor : ftkit.protocols.WrenchSource
        ``read()`` returns a :class:`~ftkit.protocols.WrenchSample` (raises a
        :class:`TimeoutError` when the sensor is silent).
    haptic : ftkit.protocols.HapticDevice
        ``latest_pose()`` and ``send_wrench(force, torque)``.
    arm : ftkit.protocols.RobotArm
        ``joint_state()``, ``send_joint_target(q)``, ``hold()``, ``stop()``.
    robot : ftkit.kinematics.Robot
        The arm's model (kinematics, joint limits, velocity limits).
    conditioner : ftkit.conditioning.WrenchConditioner
        The sensor's chain; its `fs` must be `sensor_rate_hz`.
    mapping : ftkit.frames.HapticMapping
        Force rendering (scaling, saturation, watchdog) and pose mapping
        (workspace scaling, clutch).
    limits : SafetyLimits
        Speed limits, the workspace box, joint margins, watchdog times.
    recorder : Recorder, optional
        Receives every sensor sample and every event (e.g. a
        :class:`ftkit.io.DemoRecorder` declared with
        :func:`teleop_channels`).
    clock : ftkit.clock.Clock, optional
        The one clock (the wall clock by default).
    sensor_rate_hz : float, default 100.0
        The force path's rate.
    haptic_rate_hz : float, default 1000.0
        The motion path's rate.
    deadman_button, clutch_button : int
        Bit indices in the handle's buttons
        (:data:`ftkit.protocols.DEADMAN_BUTTON`, ``CLUTCH_BUTTON``).
    frame : str, optional
        The robot frame the handle moves (the mapping's target frame and
        the IK's); the sensor frame by default.
    tool_point : array_like of shape (3,), optional
        Where the rendered torque is taken about: a point fixed to the
        sensor (m, sensor coordinates); the sensor origin by default.
    ik_iterations : int, default 3
        Damped least-squares steps per motion period.
    estimator : ftkit.estimation.JointStateEstimator or bool, optional
        Joint velocities and accelerations when the arm gives none.  By
        default (None) one is made when something needs them (Newton-Euler
        compensation, a ``dq`` feature); False never.
    policy : object with ``predict(X)``, optional
        A fitted learner (loaded by the caller, e.g. ``learners.load``):
        the loop starts in policy mode.  See Notes.
    features : sequence of str, default ("conditioned",)
        The policy's and the learner's input vector, by column names (see
        :class:`FeatureSpec`); checked against the model's recorded
        ``n_features_in_`` and ``feature_names_in_`` before anything runs.
    smoothing_hz : float, default 2.0
        Bandwidth of the :class:`TargetSmoother` between the policy and the
        arm.
    learner : object with ``partial_fit(X, y)``, optional
        An incremental learner taught online: every operator-commanded
        sample updates it, and its prediction (before the update) is
        recorded in the ``prediction`` channel.  It may be the policy.
    learner_target : {"target_q", "q"}, default "target_q"
        What the learner learns: the operator's commanded targets, or the
        measured joints.
    on_recorder_error : {"continue", "hold"}, default "continue"
        See Notes.
    recorder_retry_s : float, default 1.0
        With ``"hold"``: how often the recorder is flushed to see whether it
        works again.
    timer : callable, default time.perf_counter
        The performance counter the stages are timed with (and the policy's
        budget measured on).
    watch : mapping of str to object, optional
        Devices whose anomaly counters the loop records, by name: each has a
        ``stats`` attribute, a snapshot of integer counters (a dataclass,
        as ``devices.ftcan.FTSensor.stats`` and
        ``devices.haptic.HapticStream.stats``, or a mapping).  By default
        the sensor and the haptic device, as ``"sensor"`` and ``"haptic"``,
        those of them that have one; ``{}`` watches nothing.  See Notes.
    timing_window : int, default 8192
        Runs kept per stage for the percentiles.
    max_events : int, default 10000
        Events kept in :attr:`events` (all are counted, logged and
        recorded).

    Attributes
    ----------
    state : TeleopState
    faults : Fault
        The active faults.
    commander : Commander
        Who is in control now.
    counts : collections.Counter
        How often each event kind (and each limit, see Notes) occurred.
    events : list of TeleopEvent
        The last `max_events` events.
    timing : LoopTiming
        Per stage: ``force.read``, ``force.condition`` (kinematics and
        conditioner), ``force.map``, ``force.send``, ``force.policy``,
        ``force.learn``, ``force.record``, ``force.total`` (and, after it,
        ``force.watch``: the devices' counters, see Notes), ``policy.gc``
        (garbage collections that ran during a policy query, left out of
        its budget); ``motion.pose``,
        ``motion.command`` (mapping, box, Cartesian limit), ``motion.ik``,
        ``motion.limits`` (joint limits and the forward-kinematics check),
        ``motion.send``, ``motion.total`` -- seconds of `timer`; and
        ``force.latency``, from the sample's timestamp to the wrench sent,
        in seconds of the loop's clock.
    last_target : numpy.ndarray or None
        The last joint target sent.

    Raises
    ------
    TypeError
        A device without the protocol's methods, a `robot`, `conditioner`,
        `mapping` or `limits` of the wrong type.
    ValueError
        A bad option (the message names it), the conditioner's rate not the
        sensor's, a `policy` or `learner` trained on other inputs than
        `features` or for another arm.

    See Also
    --------
    SafetyLimits, TeleopState, Fault, teleop_channels

    Notes
    -----
    **Safety.**  Every reaction is counted (:attr:`counts`), logged, kept
    in :attr:`events` and written to the recording with its time:

    ======================================  =========================================================
    fault                                   reaction
    ======================================  =========================================================
    sensor silent (``read`` times out or    zero force in the same period (``HapticMapping.render``'s
    raises; no fresh sample for             invalid path, which also forgets the rate limiter); the
    ``sensor_timeout_s``; a sample older    arm holds (``SENSOR_SILENT``)
    than the mapping's watchdog)
    sensor saturated / status error /       zero force at once, the arm holds (``SENSOR_SATURATED``,
    NaN, non-rigid pose, stale joints       ``SENSOR_FAULT``, ``SENSOR_INVALID``); cleared by the first
                                            valid conditioned sample (after the filter's warm-up)
    repeated sample, or ``read`` returns    not rendered nor recorded, counted (``sensor.out_of_order``,
    None                                    ``sensor.no_sample``); silent after ``sensor_timeout_s``
    handle pose stale (older than           the arm holds (``HAPTIC_STALE``)
    ``haptic_timeout_s``, or none yet)
    handle pose garbage                     the arm holds (``HAPTIC_INVALID``)
    ``latest_pose``/``send_wrench`` raises  the arm holds (``HAPTIC_ERROR``)
    arm reports ``JointState.fault`` or     ``arm.stop()``, zero force, the loop stops (``STOPPED``)
    garbage joints; ``joint_state``,
    ``send_joint_target`` or ``hold``
    raises
    dead-man released                       the arm holds (``DISENGAGED``), or the policy resumes
    target outside the workspace box        clamped 1 mm inside it, or refused (the arm holds its
                                            target), per ``workspace_mode`` (``limit.workspace``)
    target too fast (Cartesian, joints)     cut to the limit along the same direction
                                            (``limit.speed``, ``limit.joint_speed``)
    target beyond a joint's margin          that joint stays at the margin (``limit.joint_range``)
    IK not converged beyond tolerance       no new target this period (``ik.not_converged``)
    a target whose forward kinematics       its step shortened until it passes, or no new target
    breaks a limit                          (``limit.refused``)
    policy raises / NaN / wrong size /      the arm holds (``POLICY``, latched until the operator
    outside the joint limits / overrun      presses the dead-man button); ``policy.<what>``
    recorder fails                          ``"continue"``: teleoperation goes on (``recorder.error``)
                                            and samples keep going to the recorder, which keeps them
                                            in memory and retries; ``"hold"``: the arm holds
                                            (``RECORDER``) until a flush succeeds
    ======================================  =========================================================

    After a fault has gone, motion resumes only when the operator presses
    the dead-man button, seen released and then pressed (a button held
    through the fault must be released first), and only while the force
    path renders valid forces.  Engaging re-anchors the clutch
    (``mapping.reanchor`` at the arm's measured pose and the handle's pose),
    so nothing jumps: the first target equals the measured joints.  The
    limits are checked on the forward kinematics of each joint target sent,
    whoever commanded it, against the previous target (or the anchor), with
    ``dt`` the time between them on the loop's clock, at most one period.

    Limits that bind at many periods in a row (a fast hand, a wall) are
    counted at each, but an event is recorded only at the first period of
    each run.

    **Policy mode.**  A policy is queried once when it is given, its answer
    discarded, so that a learner that compiles on first use does not
    overrun its first real query.  While it is in control (``POLICY``), it
    is queried once per valid sensor sample with the vector of `features`; its
    output, one target per joint, must be finite and within the joint
    limits, and come within ``limits.policy_budget_s`` (default the sensor
    period); it goes through the :class:`TargetSmoother` and then the same
    limits as the operator's.  The haptic device keeps rendering what the
    robot feels.  Pressing the dead-man hands control to the operator
    (``handover`` event; the clutch re-anchored at the last target, so the
    commands stay continuous); releasing it hands control back to the policy
    (the smoother restarted at the last target, at rest).  A policy fault
    holds the arm until the operator presses the dead-man (then the operator
    is in control; releasing hands back).

    **Online learning.**  With a `learner`, every sample while the operator
    is in control and the wrench is valid costs one ``predict`` and one
    ``partial_fit`` of one row (a few to some tens of µs for LWPR), inline
    in the force path but after the wrench is sent, so it never delays the
    rendered force (stage ``force.learn``; see ``bench/teleop_loop.py``).  A
    learner that raises is counted (``learner.error``) and never stops the
    loop.

    **Recording.**  Each sensor sample gives one row: ``t`` (the sample's
    timestamp), ``q``, ``dq`` (measured or estimated; NaN when neither),
    ``raw``, ``conditioned``, ``flags``, ``haptic_pose`` and ``buttons`` (the
    last valid ones), ``target_q`` and ``target_pose`` (the last target
    sent), ``commander`` (who is in control: :class:`Commander`),
    ``status`` (:func:`status_word`) and ``prediction``.  A recorder that
    fails (a full disk) raises an :class:`OSError`; what it flushed before
    is on disk and stays there (the recorder's guarantee).  The default
    ``"continue"`` keeps teleoperating, because the arm's safety does not
    depend on the recording and a hold in contact is a surprise for the
    operator; ``"hold"`` is for sessions where an unrecorded motion is
    worthless.

    **Device counters.**  What a driver drops on its own (a duplicated or
    malformed CAN frame, a haptic datagram that is garbage, unsigned,
    wrongly signed, replayed or from a foreign sender, a re-pinned device)
    never reaches the loop as a fault, so the loop reads the `watch`
    devices' counters once per force period: every counter that went up
    while it ran, except the traffic ones (:data:`TRAFFIC_COUNTERS`), is
    added to :attr:`counts` as ``<name>.<counter>`` (``sensor.duplicates``,
    ``haptic.unsigned``) and recorded as an event of that kind (detail
    ``+n, m in all``) at the first period of each run of periods in which
    it rose.  A ``"haptic"`` device whose ``received`` counter rises faster
    than :data:`FLOOD_FACTOR` times the motion rate over 0.1 s is noted as
    ``haptic.flood`` (once per episode): the loop keeps taking the latest
    pose at its own rate, the rest are never seen, so a flood changes
    nothing else.  A ``stats`` that raises is skipped.

    **Timing.**  One thread runs both paths; a blocking ``read`` delays the
    motion path (missed deadlines are skipped, counted as
    ``deadline.force_missed``/``deadline.motion_missed``, never caught up in
    a burst).

    Examples
    --------
    Fake devices (a constant sensor, a handle pushed 1 cm along x with the
    dead-man pressed after 0.1 s, an arm that reaches its targets) on
    simulated time:

    >>> import types
    >>> import numpy as np
    >>> from ftkit.clock import SimulatedClock
    >>> from ftkit.conditioning import WrenchConditioner
    >>> from ftkit.frames import HapticMapping
    >>> from ftkit.kinematics import Robot
    >>> from ftkit.protocols import JointState, WrenchReading
    >>> from ftkit.teleop import SafetyLimits, TeleopLoop, TeleopState
    >>> clock, robot = SimulatedClock(), Robot.bundled("rx60")
    >>> class Sensor:
    ...     def read(self):
    ...         return WrenchReading([2.0, 0, 0, 0, 0, 0], timestamp=clock.now())
    >>> class Handle:
    ...     sent = []
    ...     def latest_pose(self):
    ...         T = np.eye(4); T[0, 3] = 0.01 if clock.now() > 0.2 else 0.0
    ...         return types.SimpleNamespace(T_haptic_handle=T, timestamp=clock.now(),
    ...                                      buttons=1 if clock.now() > 0.1 else 0)
    ...     def send_wrench(self, force, torque=None):
    ...         self.sent.append(force)
    >>> class Arm:
    ...     q = np.array([0.0, 0.3, 1.2, 0.0, 1.0, 0.0])
    ...     def joint_state(self):
    ...         return JointState(self.q, timestamp=clock.now())
    ...     def send_joint_target(self, q):
    ...         self.q = np.array(q)
    ...     def hold(self): pass
    ...     def stop(self): pass
    >>> arm, handle = Arm(), Handle()
    >>> T0 = robot.sensor_pose(arm.q)
    >>> loop = TeleopLoop(Sensor(), handle, arm, robot=robot, clock=clock,
    ...                   conditioner=WrenchConditioner(np.full(4, 0.25), fs=100.0),
    ...                   mapping=HapticMapping(np.eye(4), force_scale=0.5),
    ...                   limits=SafetyLimits(workspace=(T0[:3, 3] - 0.2, T0[:3, 3] + 0.2)))
    >>> loop.run(duration=0.5)
    <TeleopState.ENGAGED: 1>
    >>> moved = robot.sensor_pose(arm.q)[:3, 3] - T0[:3, 3]
    >>> (np.round(moved, 4) + 0.0).tolist(), round(float(np.linalg.norm(handle.sent[-1])), 6)
    ([0.01, 0.0, 0.0], 1.0)
    """

    def __init__(
        self,
        sensor: Any,
        haptic: Any,
        arm: Any,
        *,
        robot: Any,
        conditioner: Any,
        mapping: Any,
        limits: SafetyLimits,
        recorder: Any = None,
        clock: Any = None,
        sensor_rate_hz: float = 100.0,
        haptic_rate_hz: float = 1000.0,
        deadman_button: int = DEADMAN_BUTTON,
        clutch_button: int = CLUTCH_BUTTON,
        frame: str | None = None,
        tool_point: Any = None,
        ik_iterations: int = 3,
        estimator: Any = None,
        policy: Any = None,
        features: Any = ("conditioned",),
        smoothing_hz: float = 2.0,
        learner: Any = None,
        learner_target: str = "target_q",
        on_recorder_error: str = "continue",
        recorder_retry_s: float = 1.0,
        timer: Callable[[], float] = time.perf_counter,
        watch: Any = None,
        timing_window: int = 8192,
        max_events: int = 10000,
    ) -> None:
        from ftkit.conditioning import WrenchConditioner
        from ftkit.frames import HapticMapping
        from ftkit.kinematics import IKSolver, Robot

        for name, obj, methods in (("sensor", sensor, ("read",)), ("haptic", haptic, ("latest_pose", "send_wrench")),
                                   ("arm", arm, ("joint_state", "send_joint_target", "hold", "stop"))):
            missing = [m for m in methods if not callable(getattr(obj, m, None))]
            if missing:
                raise TypeError(f"{name} must provide {', '.join(methods)}; {type(obj).__name__} lacks "
                                f"{', '.join(missing)}")
        if not isinstance(robot, Robot):
            raise TypeError(f"robot must be an ftkit.kinematics.Robot, got {type(robot).__name__}")
        if not isinstance(conditioner, WrenchConditioner):
            raise TypeError(f"conditioner must be an ftkit.conditioning.WrenchConditioner, "
                            f"got {type(conditioner).__name__}")
        if not isinstance(mapping, HapticMapping):
            raise TypeError(f"mapping must be an ftkit.frames.HapticMapping, got {type(mapping).__name__}")
        if not isinstance(limits, SafetyLimits):
            raise TypeError(f"limits must be a SafetyLimits, got {type(limits).__name__}")
        if recorder is not None and not isinstance(recorder, Recorder):
            raise TypeError(f"recorder must provide record(t, **values) and event(kind, t=, detail=), "
                            f"got {type(recorder).__name__}")
        self._sensor, self._haptic, self._arm = sensor, haptic, arm
        self.robot, self.conditioner, self.mapping, self.limits = robot, conditioner, mapping, limits
        self.recorder = recorder
        self._clock = check_clock(clock)
        self.sensor_rate_hz = check_positive(sensor_rate_hz, "sensor_rate_hz")
        self.haptic_rate_hz = check_positive(haptic_rate_hz, "haptic_rate_hz")
        if abs(conditioner.fs - self.sensor_rate_hz) > 1e-9 * self.sensor_rate_hz:
            raise ValueError(f"sensor_rate_hz={self.sensor_rate_hz:g} Hz disagrees with the conditioner's "
                             f"fs={conditioner.fs:g} Hz")
        self._force_period = 1.0 / self.sensor_rate_hz
        self._motion_period = 1.0 / self.haptic_rate_hz
        self.deadman_button = check_integer(deadman_button, "deadman_button", minimum=0)
        self.clutch_button = check_integer(clutch_button, "clutch_button", minimum=0)
        if self.deadman_button == self.clutch_button:
            raise ValueError(f"deadman_button and clutch_button must differ, both are {self.deadman_button}")
        self.frame = robot.sensor_frame if frame is None else frame
        self._ik = IKSolver(robot, frame=self.frame)
        self.ik_iterations = check_integer(ik_iterations, "ik_iterations", minimum=1)
        if tool_point is None:
            self._point: Any = "sensor"
        else:
            from ftkit.validation import check_array

            self._point = check_array(tool_point, "tool_point", shape=(3,)).copy()
        nq = robot.nq
        self._nq = nq
        margin = limits.joint_margin
        lo, hi = robot.lower_limits, robot.upper_limits
        if not np.all(hi - lo > 2 * margin):
            j = int(np.argmin(hi - lo))
            raise ValueError(f"limits.joint_margin={margin:g} leaves no range for joint {robot.joint_names[j]!r} "
                             f"({lo[j]:g} to {hi[j]:g})")
        self._q_lo, self._q_hi = lo + margin, hi - margin
        self._q_min, self._q_max = lo, hi
        self._qd_max = limits.joint_speeds(robot.velocity_limits)
        self._box_lo, self._box_hi = limits.lower, limits.upper
        # the same, as Python floats for the per-period checks
        self._q_lo_list, self._q_hi_list = self._q_lo.tolist(), self._q_hi.tolist()
        self._qd_list = self._qd_max.tolist()
        self._box_lo_list, self._box_hi_list = self._box_lo.tolist(), self._box_hi.tolist()
        inset = min(_BOX_INSET, 0.25 * float(np.min(self._box_hi - self._box_lo)))
        self._clamp_lo, self._clamp_hi = self._box_lo + inset, self._box_hi - inset
        self._clamp_lo_list, self._clamp_hi_list = self._clamp_lo.tolist(), self._clamp_hi.tolist()
        self._policy_budget = limits.policy_budget_s if limits.policy_budget_s is not None else self._force_period
        # models
        self.features = FeatureSpec(features, robot.joint_names)
        self._smoother = TargetSmoother(nq, bandwidth_hz=smoothing_hz, dt=self._force_period)
        self.smoothing_hz = self._smoother.bandwidth_hz
        self._policy = None
        if policy is not None:
            check_model(policy, self.features, what="policy")
            self._policy = policy
        if learner is not None:
            check_model(learner, self.features, what="learner", need_partial_fit=True)
        self.learner = learner
        if learner_target not in ("target_q", "q"):
            raise ValueError(f"learner_target must be 'target_q' or 'q', got {learner_target!r}")
        self.learner_target = learner_target
        if on_recorder_error not in RECORDER_ERROR_MODES:
            raise ValueError(f"on_recorder_error must be one of {', '.join(map(repr, RECORDER_ERROR_MODES))}, "
                             f"got {on_recorder_error!r}")
        self.on_recorder_error = on_recorder_error
        self.recorder_retry_s = check_positive(recorder_retry_s, "recorder_retry_s")
        if not callable(timer):
            raise TypeError(f"timer must be callable, got {timer!r}")
        self._timer = timer
        self._gc_pause = _GCPause(timer)
        self.timing = LoopTiming(_FORCE_STAGES + _MOTION_STAGES, window=timing_window)
        self._events: deque[TeleopEvent] = deque(maxlen=check_integer(max_events, "max_events", minimum=1))
        self.counts: Counter = Counter()
        # recorded channels
        specs = getattr(recorder, "specs", None)
        wanted = RECORDED_CHANNELS if specs is None else tuple(c for c in RECORDED_CHANNELS if c in specs)
        self._rec_names = wanted
        # joint rates
        payload = conditioner.payload
        self._dynamic = payload is not None and payload.inertia is not None
        need_rates = self._dynamic or self.features.uses_dq
        if estimator is None:
            estimator = need_rates
        if estimator is True:
            from ftkit.estimation import JointStateEstimator

            estimator = JointStateEstimator(self._force_period, nq)
        elif estimator is False:
            estimator = None
        elif not (callable(getattr(estimator, "update", None)) and getattr(estimator, "n_joints", nq) == nq):
            raise TypeError(f"estimator must be a JointStateEstimator for {nq} joints, True, False or None, "
                            f"got {estimator!r:.60}")
        self.estimator = estimator
        # run-time state
        self._state = TeleopState.DISENGAGED
        self._faults = 0  # Fault bits, a plain int on the per-period path (enum arithmetic is slow)
        self._fault_detail: dict[Fault, str] = {}
        self._started = False
        self._t_start = math.nan
        self._next_force = self._next_motion = math.nan
        self._q_ref: np.ndarray | None = None
        self._T_ref: np.ndarray | None = None
        self._t_ref = -math.inf
        self.last_target: np.ndarray | None = None
        self._last_target_pose = np.full((4, 4), np.nan)
        self._last_commander = Commander.NONE
        self._deadman_prev = True  # unknown counts as pressed: an engagement needs a release first
        self._buttons_prev: int | None = None
        self._last_pose = np.full((4, 4), np.nan)
        self._last_buttons = 0
        self._force_ready = False
        self._last_fresh = -math.inf
        self._pose_error = self._send_error = False
        self._js_t: float | None = None
        self._rates: tuple[Any, Any] = (None, None)
        self._edges: dict[str, int] = {}
        self._cycle = {"force": 0, "motion": 0, "watch": 0}
        self._watched = self._watch_list(watch)
        self._flood = [math.nan, 0]  # the haptic pose window: start time, `received` then
        self._ticks = {"force": 0, "motion": 0}
        self._pending_events: list[TeleopEvent] = []
        self._recorder_failed_at = -math.inf
        self._nan_q = np.full(nq, np.nan)
        if self._policy is not None:
            self._warm_up(self._policy)

    # ------------------------------------------------------------------ read-only state
    @property
    def state(self) -> TeleopState:
        """What the loop is doing now."""
        return self._state

    @property
    def faults(self) -> Fault:
        """The active faults."""
        return Fault(self._faults)

    @property
    def fault_details(self) -> dict[str, str]:
        """The last message of each active fault, by name."""
        return {f.name: self._fault_detail.get(f, "") for f in Fault if f & self._faults}

    @property
    def commander(self) -> Commander:
        """Who is in control now."""
        return Commander(_COMMANDER_OF.get(self._state, _NO_COMMANDER))

    @property
    def events(self) -> list[TeleopEvent]:
        """The last events, oldest first."""
        return list(self._events)

    @property
    def status(self) -> int:
        """The status word (:func:`status_word`) of now."""
        return status_word(self._state, self._faults)

    @property
    def policy(self) -> Any:
        """The policy in use (None: the operator only)."""
        return self._policy

    def set_policy(self, policy: Any) -> None:
        """Use `policy` from the next release of the dead-man button (None: no policy).

        It is checked against :attr:`features` as at construction.  Removing
        the policy while it is in control holds the arm (``DISENGAGED``).
        """
        if policy is not None:
            check_model(policy, self.features, what="policy")
            self._warm_up(policy)
        self._policy = policy
        if policy is None and self._state is TeleopState.POLICY:
            self._set_state(TeleopState.DISENGAGED, "the policy was removed")
            self._arm_hold()

    def __repr__(self) -> str:
        policy = None if self._policy is None else type(self._policy).__name__
        return (f"TeleopLoop(state={self._state.name}, faults={self.faults!r}, sensor={self.sensor_rate_hz:g} Hz, "
                f"haptic={self.haptic_rate_hz:g} Hz, frame={self.frame!r}, policy={policy})")

    # ------------------------------------------------------------------ events
    def _emit(self, kind: str, detail: str, t: float, level: int) -> None:
        event = TeleopEvent(float(t), kind, str(detail))
        self._events.append(event)
        logger.log(level, "teleop %s at %.4f s: %s", kind, event.t, detail)
        if self.recorder is not None:
            self._pending_events.append(event)
            self._deliver_events()

    def _deliver_events(self) -> None:
        while self._pending_events:
            event = self._pending_events[0]
            try:
                self.recorder.event(event.kind, t=event.t, detail=event.detail)
            except RuntimeError:  # no demonstration begun yet: delivered after the next sample
                if len(self._pending_events) > 1000:
                    self._pending_events.pop(0)
                return
            except (OSError, ValueError) as exc:
                self.counts["recorder.event_error"] += 1
                logger.error("teleop: the recorder refused event %s: %s", event.kind, exc)
            self._pending_events.pop(0)

    def _event(self, kind: str, detail: str = "", *, level: int = logging.INFO) -> None:
        self.counts[kind] += 1
        self._emit(kind, detail, self._clock.now(), level)

    def _note(self, kind: str, detail: str, path: str, n: int = 1) -> None:
        """Count `kind` (`n` times); record an event only at the first of a run of consecutive cycles of `path`."""
        self.counts[kind] += n
        n = self._cycle[path]
        last = self._edges.get(kind)
        self._edges[kind] = n
        if last is None or last < n - 1:
            self._emit(kind, detail, self._clock.now(), logging.DEBUG)

    # ------------------------------------------------------------------ device counters
    def _watch_list(self, watch: Any) -> list[list]:
        """``[name, device, counters at the last look]`` for each watched device."""
        from collections.abc import Mapping

        if watch is None:
            watch = {name: dev for name, dev in (("sensor", self._sensor), ("haptic", self._haptic))
                     if self._counters(dev) is not None}
        elif not isinstance(watch, Mapping) or not all(isinstance(k, str) for k in watch):
            raise TypeError(f"watch must map names to devices with a stats attribute, got {watch!r:.80}")
        return [[name, dev, None] for name, dev in watch.items()]

    @staticmethod
    def _counters(device: Any) -> dict | None:
        """The device's counters now (a dict), or None when it has none or they cannot be read."""
        try:
            stats = device.stats
            kind = type(stats)
            mapping = _IS_MAPPING.get(kind)
            if mapping is None:
                from collections.abc import Mapping

                mapping = _IS_MAPPING[kind] = issubclass(kind, Mapping)
            return dict(stats) if mapping else vars(stats)
        except Exception:  # noqa: BLE001 - no stats, or a device whose stats fail: nothing to watch
            return None

    def _watch_devices(self, now: float) -> None:
        """Count and record the watched devices' anomaly counters that went up since the last look."""
        for entry in self._watched:
            name, device, before = entry
            after = self._counters(device)
            if after is None:
                continue
            entry[2] = after
            if before is None:
                continue
            try:  # the counters that moved, found at C speed (the traffic counters move every cycle)
                moved = [key for key, _ in after.items() - before.items() if key not in TRAFFIC_COUNTERS]
            except TypeError:  # a value that cannot be hashed: look at them all
                moved = [key for key in after if key not in TRAFFIC_COUNTERS]
            if len(moved) > 1:
                order = {key: i for i, key in enumerate(after)}
                moved.sort(key=order.__getitem__)
            for key in moved:
                value, old = after[key], before.get(key)
                if type(value) is int and type(old) is int and value > old:
                    self._note(f"{name}.{key}", f"+{value - old}, {value} in all", "force", value - old)
            if name == "haptic" and type(after.get("received")) is int:
                self._watch_rate(after["received"], now)

    def _watch_rate(self, received: int, now: float) -> None:
        t0, n0 = self._flood
        if not now - t0 >= _FLOOD_WINDOW_S:  # NaN at the first look
            if t0 != t0:
                self._flood = [now, received]
            return
        rate = (received - n0) / (now - t0)
        self._flood = [now, received]
        self._cycle["watch"] += 1  # one window: consecutive flooded windows are one episode
        if rate > FLOOD_FACTOR * self.haptic_rate_hz:
            self._note("haptic.flood", f"{rate:.0f} poses/s, {rate / self.haptic_rate_hz:.1f}x the motion rate: "
                                       "the latest pose is used", "watch")

    # ------------------------------------------------------------------ state machine
    def _set_state(self, new: TeleopState, detail: str = "") -> None:
        old = self._state
        if new is old:
            return
        self._state = new
        self._event("state", f"{old.name}->{new.name}" + (f": {detail}" if detail else ""))

    def _raise_fault(self, fault: Fault, detail: str) -> None:
        self._fault_detail[fault] = detail
        if not fault & self._faults:
            self._faults |= int(fault)
            self._event(f"fault.{fault.name.lower()}", detail, level=logging.WARNING)
        if fault & TERMINAL_FAULTS:
            self._terminate(f"{fault.name}: {detail}")
        elif self._state is not TeleopState.STOPPED and self._state is not TeleopState.HOLDING:
            self._set_state(TeleopState.HOLDING, fault.name)
            self._arm_hold()

    def _clear_faults(self, faults: int) -> None:
        active = self._faults & faults
        if not active:
            return
        for f in Fault:
            if f & active:
                self._event(f"fault_cleared.{f.name.lower()}", self._fault_detail.pop(f, ""))
        self._faults &= ~active
        if self._state is TeleopState.HOLDING and not self._faults & _HOLDING_FAULTS:
            self._set_state(TeleopState.DISENGAGED, "faults cleared; press the dead-man button to resume")

    def _arm_hold(self) -> None:
        try:
            self._arm.hold()
        except Exception as exc:  # noqa: BLE001 - any failure of the arm stops it
            self._raise_fault(Fault.ARM_ERROR, f"hold() raised {exc!r}")

    def _terminate(self, reason: str) -> None:
        self._shut_down(reason, brake=True)

    def _shut_down(self, reason: str, *, brake: bool) -> None:
        """Zero force, then ``arm.stop()`` (`brake`) or ``arm.hold()``, and ``STOPPED``."""
        if self._state is TeleopState.STOPPED:
            return
        self._send_zero()
        name = "stop" if brake else "hold"
        try:
            getattr(self._arm, name)()
        except Exception as exc:  # noqa: BLE001
            logger.error("teleop: arm.%s() raised %r while stopping", name, exc)
            self.counts[f"arm.{name}_error"] += 1
        self._set_state(TeleopState.STOPPED, reason)
        self._event("stop", reason, level=logging.WARNING if brake else logging.INFO)

    def _send_zero(self) -> None:
        try:
            self._haptic.send_wrench(_ZERO3.copy(), _ZERO3.copy())
        except Exception as exc:  # noqa: BLE001
            logger.error("teleop: send_wrench(0) raised %r", exc)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Read the arm, anchor the limits at its pose and start (policy mode when there is a policy).

        Called by :meth:`step`, :meth:`run` and the cycles if needed; a
        second call does nothing.
        """
        if self._started:
            return
        self._started = True
        now = self._clock.now()
        self._t_start = now
        self._last_fresh = now
        self._next_force = self._next_motion = now
        self._event("start", f"sensor {self.sensor_rate_hz:g} Hz, haptic {self.haptic_rate_hz:g} Hz, "
                             f"{'policy' if self._policy is not None else 'operator'}")
        if self._watched:
            self._watch_devices(now)  # what the devices counted before the loop is not the loop's
        arm_state = self._read_arm()
        if arm_state is None:
            return
        self._anchor(arm_state[0], now)
        if self._policy is not None:
            self._smoother.reset(arm_state[0])
            self._set_state(TeleopState.POLICY, "the policy is in control")

    def stop(self, reason: str = "asked to stop") -> None:
        """Render zero force, hold the arm and stop (``STOPPED``); a second call does nothing."""
        self._shut_down(reason, brake=False)

    def close(self) -> None:
        """:meth:`stop`."""
        self.stop()

    def __enter__(self) -> TeleopLoop:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def step(self) -> str | None:
        """Wait for the earliest deadline on the clock and run that path's cycle.

        Returns
        -------
        str or None
            ``"force"`` or ``"motion"``; None once stopped.
        """
        self.start()
        if self._state is TeleopState.STOPPED:
            return None
        if self._next_force <= self._next_motion:
            which, deadline, period = "force", self._next_force, self._force_period
        else:
            which, deadline, period = "motion", self._next_motion, self._motion_period
        self._clock.sleep_until(deadline)
        if which == "force":
            self.force_cycle()
        else:
            self.motion_cycle()
        if self._state is TeleopState.STOPPED:  # that cycle stopped the loop: no deadline is missed any more
            return which
        # deadlines on a grid from the start (no drift); late: skip the missed ones, never catch up in a burst
        k = self._ticks[which] + 1
        now = self._clock.now()
        nxt = self._t_start + k * period
        if nxt <= now:
            late = math.floor((now - self._t_start) / period) + 1
            self._note(f"deadline.{which}_missed", f"{late - k} period(s) skipped", which)
            k = late
            nxt = self._t_start + k * period
        self._ticks[which] = k
        if which == "force":
            self._next_force = nxt
        else:
            self._next_motion = nxt
        return which

    def run(self, duration: float | None = None, *, until: Callable[[TeleopLoop], bool] | None = None,
            max_cycles: int | None = None) -> TeleopState:
        """Run both paths until `duration` has passed on the clock, `until(loop)` is true, or the loop stops.

        Parameters
        ----------
        duration : float, optional
            Seconds of the loop's clock from now.
        until : callable, optional
            Checked before each cycle.
        max_cycles : int, optional
            Most cycles (both paths together).

        Returns
        -------
        TeleopState
            The state at the end (the loop is not stopped by the end of
            `duration`; call :meth:`stop`).
        """
        self.start()
        t_end = None if duration is None else self._clock.now() + check_positive(duration, "duration",
                                                                                  allow_zero=True)
        n_max = None if max_cycles is None else check_integer(max_cycles, "max_cycles", minimum=0)
        n = 0
        while self._state is not TeleopState.STOPPED:
            if until is not None and until(self):
                break
            if n_max is not None and n >= n_max:
                break
            if t_end is not None and min(self._next_force, self._next_motion) > t_end:
                self._clock.sleep_until(t_end)
                break
            self.step()
            n += 1
        return self._state

    # ------------------------------------------------------------------ helpers
    def _read_arm(self) -> tuple[np.ndarray, float, np.ndarray | None] | None:
        """The arm's ``(q, timestamp, dq)``, checked; None after stopping it (a fault, garbage, an exception)."""
        try:
            js = self._arm.joint_state()
        except Exception as exc:  # noqa: BLE001
            self._raise_fault(Fault.ARM_ERROR, f"joint_state() raised {exc!r}")
            return None
        fault = getattr(js, "fault", None)
        if fault:
            self._raise_fault(Fault.ARM_FAULT, f"the arm reports: {fault}")
            return None
        try:
            q = js.q
            if type(q) is not np.ndarray or q.dtype != np.float64:
                q = np.array(q, dtype=np.float64)
            ts = float(js.timestamp)
            dq = getattr(js, "dq", None)
            if dq is not None and (type(dq) is not np.ndarray or dq.dtype != np.float64):
                dq = np.array(dq, dtype=np.float64)
        except (AttributeError, TypeError, ValueError) as exc:
            self._raise_fault(Fault.ARM_FAULT, f"unreadable joint state: {exc}")
            return None
        n = self._nq
        if (q.shape != (n,) or not math.isfinite(sum(q.tolist()) + ts)
                or (dq is not None and (dq.shape != (n,) or not math.isfinite(sum(dq.tolist()))))):
            self._raise_fault(Fault.ARM_FAULT, f"joint state with q of shape {q.shape} (finite: "
                                               f"{bool(np.all(np.isfinite(q)))}), timestamp {ts!r}, dq "
                                               f"{None if dq is None else dq.shape}")
            return None
        return q.copy(), ts, dq

    def _fk(self, q: np.ndarray) -> np.ndarray:
        return self.robot.frame_pose(q, self.frame)

    def _anchor(self, q: Any, now: float) -> None:
        self._q_ref = np.array(q, dtype=np.float64)
        self._T_ref = self._fk(self._q_ref)
        self._t_ref = now

    def _rates_of(self, q: np.ndarray, ts: float, dq_measured: Any) -> tuple[Any, Any]:
        """Joint velocities and accelerations for this state: measured, estimated, or None."""
        est = self.estimator
        if est is None:
            return dq_measured, None
        if self._js_t is None or ts > self._js_t:
            dt = None if self._js_t is None else ts - self._js_t
            _, dq, ddq = est.update(q, dt=dt)
            self._rates = (dq, ddq)
            self._js_t = ts
        dq, ddq = self._rates
        return (dq_measured if dq_measured is not None else dq), ddq

    def _fit_step(self, q_new: np.ndarray, dt: float, path: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Bring `q_new` within every limit from the reference target; None when no step passes.

        Joints: each kept inside its margin (or where it already was, never
        deeper), then the whole step scaled down to the joint speed limits.
        Then the forward kinematics of the result: the tool inside the box
        (or no farther from it than the reference) and within the Cartesian
        limits, else the step is shortened (at most 10 times) or refused.
        On Python floats: a handful of scalars cost less than numpy's
        temporaries.
        """
        q_prev = self._q_ref.tolist()
        q_try_list = q_new.tolist()
        q: list[float] = []
        clipped = False
        for a, b, lo, hi in zip(q_prev, q_try_list, self._q_lo_list, self._q_hi_list):
            if a < lo:
                lo = a
            if a > hi:
                hi = a
            c = lo if b < lo else (hi if b > hi else b)
            clipped |= c != b
            q.append(c)
        if clipped:
            self._note("limit.joint_range", "a joint target held at its margin", path)
        step = [c - a for c, a in zip(q, q_prev)]
        ratio = max(abs(d) / (v * dt) for d, v in zip(step, self._qd_list))
        if ratio > 1.0:
            shrink = (1.0 / ratio) * (1.0 - 1e-12)
            step = [d * shrink for d in step]
            self._note("limit.joint_speed", f"joint step cut by {ratio:.3g}x", path)
        rows_prev = self._T_ref.tolist()
        px, py, pz = rows_prev[0][3], rows_prev[1][3], rows_prev[2][3]
        (lx, ly, lz), (ux, uy, uz) = self._box_lo_list, self._box_hi_list
        d_prev = _box_distance(px, py, pz, lx, ly, lz, ux, uy, uz)
        v_lim, w_lim = self.limits.max_speed * dt, self.limits.max_angular_speed * dt
        k = 1.0
        for _ in range(10):
            q_try = np.array([a + k * d for a, d in zip(q_prev, step)])
            T = self._ik._pose_at(q_try)  # the inverse kinematics' answer, unchanged: its pose is known
            if T is None:
                T = self._fk(q_try)
            rows = T.tolist()
            x, y, z = rows[0][3], rows[1][3], rows[2][3]
            dist = math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)
            angle = relative_angle(rows, rows_prev)
            fast = max(dist / v_lim, angle / w_lim)
            outside = _box_distance(x, y, z, lx, ly, lz, ux, uy, uz) > d_prev
            if fast <= 1.0 and not outside:
                if k < 1.0:
                    self._note("limit.fk_scaled", f"step shortened to {k:.3g} on the forward kinematics", path)
                return q_try, T
            k *= 0.5 if (outside or fast <= 1.0) else min(0.5, 0.95 / fast)
        self._note("limit.refused", "no step within the limits: the arm holds its target", path)
        return None

    def _send_target(self, q: np.ndarray, T: np.ndarray, now: float, who: Commander) -> bool:
        try:
            self._arm.send_joint_target(q.copy())
        except Exception as exc:  # noqa: BLE001
            self._raise_fault(Fault.ARM_ERROR, f"send_joint_target() raised {exc!r}")
            return False
        self._q_ref, self._T_ref, self._t_ref = q, T, now
        self.last_target = q
        self._last_target_pose = T
        self._last_commander = who
        return True

    def _warm_up(self, model: Any) -> None:
        """Query `model` once, answer discarded: a learner that compiles on first use does so now."""
        x = self.features.build(np.zeros(6), 0.5 * (self._q_lo + self._q_hi), np.zeros(self._nq))
        t0 = self._timer()
        try:
            self._query(model, x)
        except Exception as exc:  # noqa: BLE001 - it is asked again, and judged, in the loop
            logger.info("teleop: the policy's warm-up query raised %r", exc)
        logger.debug("teleop: the policy's warm-up query took %.3g s", self._timer() - t0)

    @staticmethod
    def _query(model: Any, x: np.ndarray) -> np.ndarray:
        one = getattr(model, "predict_one", None)  # a learner's one-sample fast path
        if callable(one):
            try:
                return np.asarray(one(x), dtype=np.float64).reshape(-1)
            except NotImplementedError:
                pass
        return np.asarray(model.predict(x[None, :]), dtype=np.float64).reshape(-1)

    # ------------------------------------------------------------------ force path
    def force_cycle(self) -> None:
        """One period of the force path (see the class notes); never raises for a device's fault."""
        self.start()
        if self._state is TeleopState.STOPPED:
            return
        self._force_cycle()
        if self._watched and self._state is not TeleopState.STOPPED:
            t0 = self._timer()
            self._watch_devices(self._clock.now())
            self.timing.add("force.watch", self._timer() - t0)

    def _force_cycle(self) -> None:
        timer, timing = self._timer, self.timing
        self._cycle["force"] += 1
        t0 = timer()
        try:
            sample = self._sensor.read()
        except Exception as exc:  # noqa: BLE001 - TimeoutError: silent; anything else: a sensor fault all the same
            self._sensor_lost(f"read() raised {exc!r}")
            timing.add("force.total", timer() - t0)
            return
        t1 = timer()
        timing.add("force.read", t1 - t0)
        now = self._clock.now()
        if sample is None:  # a source with nothing new: silent once it has been for sensor_timeout_s
            self._note("sensor.no_sample", "read() returned no sample", "force")
            if now - self._last_fresh > self.limits.sensor_timeout_s:
                self._sensor_lost(f"no new sample for {now - self._last_fresh:.3f} s")
            timing.add("force.total", timer() - t0)
            return
        arm_state = self._read_arm()
        if arm_state is None:
            return
        q, q_ts, dq_measured = arm_state
        dq, ddq = self._rates_of(q, q_ts, dq_measured)
        robot = self.robot
        try:
            if self._dynamic:
                zeros = np.zeros(self._nq)
                state = robot.sensor_state(q, zeros if dq is None else dq, zeros if ddq is None else ddq)
                out = self.conditioner.process(sample, state=state, state_timestamp=q_ts)
            else:
                out = self.conditioner.process(sample, T_base_sensor=robot.sensor_pose(q),
                                               state_timestamp=q_ts)
        except (TypeError, ValueError, AttributeError) as exc:  # a sample of the wrong shape or type
            self._sensor_lost(f"unusable sample: {exc}", kind=Fault.SENSOR_INVALID)
            timing.add("force.total", timer() - t0)
            return
        t2 = timer()
        timing.add("force.condition", t2 - t1)
        flags = int(out.flags)
        valid = not flags & _INVALID
        ts = out.timestamp
        if flags & _OUT_OF_ORDER and not flags & (_SATURATED | _SENSOR_FAULT | _INVALID_INPUT):
            self._note("sensor.out_of_order", f"sample at {ts!r} s not after the previous one", "force")
            if now - self._last_fresh > self.limits.sensor_timeout_s:
                self._sensor_lost(f"no new sample for {now - self._last_fresh:.3f} s")
            timing.add("force.total", timer() - t0)
            return
        mapping = self.mapping
        if flags & (_SATURATED | _SENSOR_FAULT | _INVALID_INPUT):
            rendering = mapping.render(_NAN6, t=now, now=now)  # zero, and the rate limiter forgets
            self._force_ready = False
            if flags & _SATURATED:
                self._raise_fault(Fault.SENSOR_SATURATED, f"saturated sample at {ts:.4f} s")
            if flags & _SENSOR_FAULT:
                self._raise_fault(Fault.SENSOR_FAULT, f"the sensor's status reports an error at {ts:.4f} s")
            invalid = flags & _INVALID_INPUT
            if invalid & _STALE_STATE and now - ts > self.conditioner.state_tolerance_s:
                # the sample itself is old (a delayed or repeated one): no fresh sample
                self._raise_fault(Fault.SENSOR_SILENT, f"the newest sample is {now - ts:.3f} s old")
                invalid &= ~_STALE_STATE
            if invalid:
                self._raise_fault(Fault.SENSOR_INVALID, f"flags {out.flags!r} at {ts!r} s")
        elif valid:
            wrench_base = out.express(axes="base", point=self._point)
            rendering = mapping.render(wrench_base, t=ts, now=now)
            if rendering.stale:
                self._force_ready = False
                self._raise_fault(Fault.SENSOR_SILENT, f"sample {now - ts:.3f} s old")
            else:
                self._force_ready = True
                self._last_fresh = now
                self._clear_faults(_SENSOR_FAULTS)
                if rendering.saturated:
                    self._note("render.saturated", "the rendered force or torque was cut to its limit", "force")
        else:  # warming up: nothing trustworthy to render yet
            rendering = mapping.render(_NAN6, t=now, now=now) if self._force_ready else None
            self._force_ready = False
        t3 = timer()
        timing.add("force.map", t3 - t2)
        try:
            if rendering is None:
                self._haptic.send_wrench(_ZERO3.copy(), _ZERO3.copy())
            else:
                self._haptic.send_wrench(rendering.force, rendering.torque)
        except Exception as exc:  # noqa: BLE001
            self._send_error = True
            self._raise_fault(Fault.HAPTIC_ERROR, f"send_wrench() raised {exc!r}")
        else:
            if self._send_error:
                self._send_error = False
                if not self._pose_error:
                    self._clear_faults(Fault.HAPTIC_ERROR)
        t4 = timer()
        timing.add("force.send", t4 - t3)
        if math.isfinite(ts):
            timing.add("force.latency", self._clock.now() - ts)
        prediction = None
        if self._state is TeleopState.POLICY and valid and self._policy is not None:
            self._policy_step(out.wrench, q, dq, now)
            t5 = timer()
            timing.add("force.policy", t5 - t4)
            t4 = t5
        if (self.learner is not None and valid and self._state is TeleopState.ENGAGED
                and self._last_commander is Commander.OPERATOR and self.last_target is not None):
            prediction = self._learn(out.wrench, q, dq)
            t5 = timer()
            timing.add("force.learn", t5 - t4)
            t4 = t5
        if self.recorder is not None:
            self._record(ts, q, dq, sample, out, prediction, now)
            t5 = timer()
            timing.add("force.record", t5 - t4)
        timing.add("force.total", timer() - t0)

    def _sensor_lost(self, detail: str, *, kind: Fault = Fault.SENSOR_SILENT) -> None:
        """No usable sample: zero force at once, the arm holds."""
        now = self._clock.now()
        self._force_ready = False
        rendering = self.mapping.render(_NAN6, t=now, now=now)
        try:
            self._haptic.send_wrench(rendering.force, rendering.torque)
        except Exception as exc:  # noqa: BLE001
            self._send_error = True
            self._raise_fault(Fault.HAPTIC_ERROR, f"send_wrench() raised {exc!r}")
        self._raise_fault(kind, detail)

    def _policy_step(self, wrench: np.ndarray, q: np.ndarray, dq: Any, now: float) -> None:
        x = self.features.build(wrench, q, dq)
        timer, pause = self._timer, self._gc_pause
        t0 = timer()
        gc.callbacks.append(pause.arm())  # only around the query: nothing to unregister if the loop is never stopped
        try:
            y = self._query(self._policy, x)
        except Exception as exc:  # noqa: BLE001
            self._policy_fault("error", f"predict raised {exc!r}")
            return
        finally:
            gc.callbacks.remove(pause)
        collected = pause.take()
        elapsed = timer() - t0 - collected
        if collected:
            self.timing.add("policy.gc", collected)
        if elapsed > self._policy_budget:
            self._policy_fault("overrun", f"the query took {elapsed * 1e3:.2f} ms, the budget is "
                                          f"{self._policy_budget * 1e3:.2f} ms")
            return
        if y.shape != (self._nq,):
            self._policy_fault("shape", f"{y.size} outputs, the arm has {self._nq} joints")
            return
        if not np.all(np.isfinite(y)):
            self._policy_fault("nan", f"non-finite target {np.round(y, 4).tolist()}")
            return
        if np.any(y < self._q_min) or np.any(y > self._q_max):
            j = int(np.argmax((y < self._q_min) | (y > self._q_max)))
            self._policy_fault("limits", f"target {y[j]:.4g} for joint {self.robot.joint_names[j]!r} outside "
                                         f"[{self._q_min[j]:.4g}, {self._q_max[j]:.4g}]")
            return
        q_smooth = self._smoother.update(y)
        dt = min(now - self._t_ref, self._force_period)
        if dt <= 0.0:
            return
        fitted = self._fit_step(q_smooth, dt, "force")
        if fitted is not None:
            self._send_target(fitted[0], fitted[1], now, Commander.POLICY)

    def _policy_fault(self, what: str, detail: str) -> None:
        self._event(f"policy.{what}", detail, level=logging.WARNING)
        self._raise_fault(Fault.POLICY, f"{what}: {detail}")

    def _learn(self, wrench: np.ndarray, q: np.ndarray, dq: Any) -> np.ndarray:
        x = self.features.build(wrench, q, dq)
        learner = self.learner
        try:
            prediction = self._query(learner, x)
            if prediction.shape != (self._nq,):
                raise ValueError(f"{prediction.size} outputs for {self._nq} joints")
        except Exception as exc:  # noqa: BLE001 - an unfitted learner has nothing to say yet
            self._note("learner.no_prediction", f"{exc!r}"[:120], "force")
            prediction = self._nan_q
        y = self.last_target if self.learner_target == "target_q" else q
        try:
            learner.partial_fit(x[None, :], np.asarray(y, dtype=np.float64)[None, :])
        except Exception as exc:  # noqa: BLE001
            self._note("learner.error", f"partial_fit raised {exc!r}"[:200], "force")
        return prediction

    def _record(self, ts: float, q: np.ndarray, dq: Any, sample: Any, out: Any, prediction: Any, now: float) -> None:
        if not math.isfinite(ts):
            self.counts["recorder.skipped"] += 1
            return
        if self._faults & _RECORDER_FAULT and now - self._recorder_failed_at >= self.recorder_retry_s:
            self._retry_recorder(now)
        names = self._rec_names
        values = {
            "q": q,
            "dq": self._nan_q if dq is None else dq,
            "raw": sample.wrench,
            "conditioned": out.wrench,
            "flags": int(out.flags),
            "haptic_pose": self._last_pose,
            "buttons": self._last_buttons,
            "target_q": self._nan_q if self.last_target is None else self.last_target,
            "target_pose": self._last_target_pose,
            "commander": _COMMANDER_OF.get(self._state, _NO_COMMANDER),
            "status": self.status,
            "prediction": self._nan_q if prediction is None else prediction,
        }
        try:
            self.recorder.record(ts, **{name: values[name] for name in names})
        except (OSError, RuntimeError) as exc:
            self._recorder_failed(exc, now)
            return
        except ValueError as exc:
            self._note("recorder.rejected", f"{exc}"[:200], "force")
            return
        if self._pending_events:
            self._deliver_events()

    def _recorder_failed(self, exc: BaseException, now: float) -> None:
        self._recorder_failed_at = now
        self._note("recorder.error", f"{exc}"[:200], "force")
        if self.on_recorder_error == "hold":
            self._raise_fault(Fault.RECORDER, f"{exc}"[:200])

    def _retry_recorder(self, now: float) -> None:
        flush = getattr(self.recorder, "flush", None)
        if not callable(flush):
            self._clear_faults(Fault.RECORDER)
            return
        try:
            flush()
        except (OSError, RuntimeError) as exc:
            self._recorder_failed_at = now
            self.counts["recorder.retry_failed"] += 1
            logger.debug("teleop: the recorder still fails: %s", exc)
            return
        self._event("recorder.resumed", "a flush succeeded")
        self._clear_faults(Fault.RECORDER)

    # ------------------------------------------------------------------ motion path
    def motion_cycle(self) -> None:
        """One period of the motion path (see the class notes); never raises for a device's fault."""
        self.start()
        if self._state is TeleopState.STOPPED:
            return
        timer, timing = self._timer, self.timing
        self._cycle["motion"] += 1
        t0 = timer()
        now = self._clock.now()
        try:
            hs = self._haptic.latest_pose()
        except Exception as exc:  # noqa: BLE001
            self._pose_error = True
            self._deadman_prev = True
            self._raise_fault(Fault.HAPTIC_ERROR, f"latest_pose() raised {exc!r}")
            timing.add("motion.total", timer() - t0)
            return
        if self._pose_error:
            self._pose_error = False
            if not self._send_error:
                self._clear_faults(Fault.HAPTIC_ERROR)
        checked = self._check_pose(hs, now)
        t1 = timer()
        timing.add("motion.pose", t1 - t0)
        if checked is None:
            self._deadman_prev = True
            timing.add("motion.total", timer() - t0)
            return
        self._clear_faults(_POSE_FAULTS)
        T_handle, buttons = checked
        self._last_pose, self._last_buttons = T_handle, buttons
        deadman = bool((buttons >> self.deadman_button) & 1)
        clutch = bool((buttons >> self.clutch_button) & 1)
        prev = self._buttons_prev
        if prev is None or bool((prev >> self.deadman_button) & 1) != deadman:
            if prev is not None or deadman:
                self._event("deadman_on" if deadman else "deadman_off")
        if prev is not None and bool((prev >> self.clutch_button) & 1) != clutch:
            self._event("clutch_on" if clutch else "clutch_off")
        self._buttons_prev = buttons
        edge = deadman and not self._deadman_prev
        self._deadman_prev = deadman
        if edge:
            self._engage(T_handle, now)
        elif self._state is TeleopState.ENGAGED and not deadman:
            self._release()
        if self._state is TeleopState.ENGAGED:
            self._operator_command(T_handle, clutch, now, t1)
        timing.add("motion.total", timer() - t0)

    def _check_pose(self, hs: Any, now: float) -> tuple[np.ndarray, int] | None:
        """The handle's pose and buttons, or None (a fault raised, or no pose yet)."""
        timeout = self.limits.haptic_timeout_s
        if hs is None:
            if now - self._t_start > timeout:
                self._raise_fault(Fault.HAPTIC_STALE, "no handle pose received")
            return None
        try:
            ts = float(hs.timestamp)
            T = np.array(hs.T_haptic_handle, dtype=np.float64)
            buttons = hs.buttons
        except (AttributeError, TypeError, ValueError) as exc:
            self._raise_fault(Fault.HAPTIC_INVALID, f"unreadable handle state: {exc}")
            return None
        if not math.isfinite(ts) or ts > now + timeout:
            self._raise_fault(Fault.HAPTIC_INVALID, f"handle pose stamped {ts!r} s at {now:.4f} s")
            return None
        if type(buttons) is not int and (not isinstance(buttons, numbers.Integral) or isinstance(buttons, bool)) \
                or buttons < 0:
            self._raise_fault(Fault.HAPTIC_INVALID, f"buttons must be a non-negative integer, got {buttons!r:.40}")
            return None
        if T.shape != (4, 4) or _single_pose_rows(T) is None:
            self._raise_fault(Fault.HAPTIC_INVALID, "the handle pose is not a finite rigid transform")
            return None
        if now - ts > timeout:
            self._raise_fault(Fault.HAPTIC_STALE, f"handle pose {now - ts:.3f} s old")
            return None
        return T, int(buttons)

    def _engage(self, T_handle: np.ndarray, now: float) -> None:
        """A press of the dead-man button: the operator takes control, the clutch re-anchored."""
        if self._faults & CONDITION_FAULTS:
            names = ", ".join(f.name for f in Fault if f & self._faults & CONDITION_FAULTS)
            self._note("engage.refused", f"active faults: {names}", "motion")
            return
        if not self._force_ready:
            self._note("engage.refused", "no valid force feedback yet: release and press again", "motion")
            return
        from_policy = self._state is TeleopState.POLICY
        if from_policy:
            q0 = self._q_ref  # the last target: the commands stay continuous
        else:
            arm_state = self._read_arm()
            if arm_state is None:
                return
            q0 = arm_state[0]
        self._clear_faults(LATCHED_FAULTS)
        self._anchor(q0, now)
        self.mapping.reanchor(self._T_ref, T_handle)
        if from_policy:
            self._event("handover", "policy->operator")
        self._set_state(TeleopState.ENGAGED, "dead-man pressed; clutch anchored at the arm's pose")

    def _release(self) -> None:
        if self._policy is not None:
            self._smoother.reset(self._q_ref)
            self._event("handover", "operator->policy")
            self._set_state(TeleopState.POLICY, "dead-man released")
        else:
            self._set_state(TeleopState.DISENGAGED, "dead-man released")
            self._arm_hold()

    def _operator_command(self, T_handle: np.ndarray, clutch: bool, now: float, t0: float) -> None:
        timer, timing = self._timer, self.timing
        T_target = self.mapping.command(T_handle, clutch=clutch)
        p = T_target[:3, 3]
        x, y, z = p.tolist()
        (lx, ly, lz), (ux, uy, uz) = self._clamp_lo_list, self._clamp_hi_list
        if not (lx <= x <= ux and ly <= y <= uy and lz <= z <= uz):
            if self.limits.workspace_mode == "refuse":
                self._note("limit.workspace", f"target {np.round(p, 4).tolist()} outside the box: refused", "motion")
                timing.add("motion.command", timer() - t0)
                return
            T_target[:3, 3] = np.clip(p, self._clamp_lo, self._clamp_hi)
            self._note("limit.workspace", f"target {np.round(p, 4).tolist()} clamped into the box", "motion")
        dt = min(now - self._t_ref, self._motion_period)
        if dt <= 0.0:
            timing.add("motion.command", timer() - t0)
            return
        T_step, limited = limit_pose_step(self._T_ref, T_target, _STEP_SLACK * self.limits.max_speed * dt,
                                          _STEP_SLACK * self.limits.max_angular_speed * dt)
        if limited:
            self._note("limit.speed", "the target moves faster than the Cartesian limits", "motion")
        t1 = timer()
        timing.add("motion.command", t1 - t0)
        result = self._ik.track(T_step, self._q_ref, iterations=self.ik_iterations)
        t2 = timer()
        timing.add("motion.ik", t2 - t1)
        if result.singular:
            self._note("ik.singular", f"smallest singular value {result.min_singular_value:.3g}", "motion")
        if not result.converged and (result.position_error > self.limits.ik_position_tolerance
                                     or result.orientation_error > self.limits.ik_orientation_tolerance):
            self._note("ik.not_converged", f"errors {result.position_error:.3g} m, {result.orientation_error:.3g} rad: "
                                           "the arm holds its target", "motion")
            timing.add("motion.limits", timer() - t2)
            return
        fitted = self._fit_step(result.q, dt, "motion")
        t3 = timer()
        timing.add("motion.limits", t3 - t2)
        if fitted is None:
            return
        self._send_target(fitted[0], fitted[1], now, Commander.OPERATOR)
        timing.add("motion.send", timer() - t3)


class _GCPause:
    """A :data:`gc.callbacks` entry: the `timer` seconds the interpreter spent collecting garbage in one thread.

    A full collection of a large heap takes tens of milliseconds, whichever
    code happened to allocate when it was due; charged to the policy query
    that triggered it, it would make a 4 µs LWPR query overrun a 2 ms budget
    now and then.  The loop leaves it out of the budget and times it apart.
    """

    __slots__ = ("_timer", "_thread", "_t", "_total")

    def __init__(self, timer: Callable[[], float]) -> None:
        self._timer, self._thread, self._t, self._total = timer, None, None, 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if threading.get_ident() != self._thread:  # another thread's collection: not on the query's timer
            return
        if phase == "start":
            self._t = self._timer()
        elif self._t is not None:
            self._total += self._timer() - self._t
            self._t = None

    def arm(self) -> _GCPause:
        """Count from now the collections of the calling thread (the one that runs the query)."""
        self._thread, self._t, self._total = threading.get_ident(), None, 0.0
        return self

    def take(self) -> float:
        """The time collected since :meth:`arm` (the query's)."""
        total, self._total, self._t = self._total, 0.0, None
        return total
