"""The container world behind the real device adapters: a CAN sensor node, a signed haptic stream, ftkit's loop.

::

    world (MuJoCo) --source(t)--> devices.ftcan.SensorEmulator ==CAN (python-can bus)==> devices.ftcan.FTSensor
      -> ftkit.teleop.TeleopLoop: WrenchConditioner -> HapticMapping -> HapticStream.send_wrench
      ==UDP 127.0.0.1, MAVLink 2 signed==> devices.haptic.HapticEmulator (renders, saturated, watchdog)
      -> the operator's hand (a scripted teacher: feels the rendering, sees the box) -> a handle pose
      ==UDP==> HapticStream -> TeleopLoop: dead-man, clutch, workspace, speed limits -> IKSolver.track
      -> SimArm.send_joint_target -> the world's servos

Two clocks.  ``"simulated"``: one :class:`ftkit.clock.SimulatedClock`; each
period this module sets the time, runs the loop's force cycle (the sample's
request and reply cross the CAN bus, the wrench crosses the socket and is
waited for at the device), ticks the stepped device (its pose crosses the
socket and is waited for at the host) and runs the motion cycle; nothing is
left in flight at the end of a period, so a seed gives one demonstration.
In lockstep every adapter runs in the caller's thread (no thread to wake
per message, see :class:`ContainerTeleop`).  ``"wall"``: the wall clock; the
loop paces itself (:meth:`TeleopLoop.run`), the device paces itself on its
thread, the node answers on its own, and the physics follows the clock (the
node steps it up to each request's time, the arm up to each read of its
joints).
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import time
import weakref
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation

from ftkit.validation import check_integer, check_positive
from ftkit.clock import WALL_CLOCK, SimulatedClock
from ftkit.conditioning import WrenchConditioner
from ftkit.frames import HapticMapping
from ftkit.io import COMMANDERS, CalibrationFile, Channel, Demonstration
from ftkit.protocols import DEADMAN_BUTTON
from ftkit.teleop import SafetyLimits, TeleopLoop, TeleopState, teleop_channels
from sim.container._arm import SimArm, WorldLink, sensor_calibration
from sim.container._sensor import WristSensor
from sim.container._teachers import Percept
from sim.container._world import HOME_Q, BoxConfig, ContainerWorld

__all__ = [
    "ContainerTeleop",
    "run_teleop",
    "TrialReport",
    "CLOCKS",
    "CHANNELS",
    "BALL",
    "BOX",
    "STATUS_CODES",
    "parse_can",
    "demo_channels",
    "duration",
]

logger = logging.getLogger(__name__)

#: The two clocks a runtime runs on.
CLOCKS = ("simulated", "wall")
#: The ball's status codes (the ``box`` channel).
STATUS_IN_BOX, STATUS_EMPTIED, STATUS_TIMEOUT = 0, 1, 2
STATUS_CODES = {"in_box": STATUS_IN_BOX, "emptied": STATUS_EMPTIED, "timeout": STATUS_TIMEOUT}
#: The loop's channels that a container demonstration records (and ``box``, ``ball``).
CHANNELS = ("q", "dq", "raw", "conditioned", "flags", "haptic_pose", "buttons", "target_q", "commander", "status")
BALL = Channel((3,), "float64", "m", "the ball's true centre in the sensor frame (the simulator's, never "
               "seen by the teacher)", ("x", "y", "z"))
BOX = Channel((), "uint8", "code", "the ball: 0 in the box, 1 it has left (last sample), 2 time limit reached "
              "(last sample)")
#: Seconds from a trial's reset to the operator's press of the dead-man button: the filter warms up, the box settles.
WARMUP_S = 1.0
#: The handle's rest position (m, device frame).
HANDLE_REST = (0.0, 0.0, 0.1)
#: Seconds after the warm-up within which the loop must engage (the operator presses again meanwhile).
ENGAGE_TIMEOUT_S = 2.0
#: Real seconds a lockstep message may take before the run fails (a bus or socket that lost it).
IO_TIMEOUT_S = 10.0
#: Redesigned filter length when the sensor runs faster than the calibration's filter (see ContainerTeleop).
FAST_NUMTAPS = 251
#: Where the lockstep clock starts (s): 2**20, so that every trial's origin (a whole second) lies in one
#: binade, [2**20, 2**21), where float64 times are a fixed grid of 2**-32 s (0.23 ns). There a clock time less
#: the trial's origin, or the difference of two clock times, is the same float whatever the origin, so a trial
#: gives the same demonstration bit for bit on a fresh runtime or on one that has already run others (from 0,
#: successive trials' origins crossed binades and the rounding of their times, and with it the physics steps
#: taken per sample, changed with the runtime's history); world times rounded to the nanosecond stay exact. The
#: range holds about 12 days of simulated time (100 of the paper's datasets); a runtime past it refuses trials.
LOCKSTEP_EPOCH_S = 2.0 ** 20

_channel_ids = itertools.count()


def duration(demo: Demonstration) -> float:
    """Length of a demonstration (s): its samples times its sensor period (``metadata['fs_hz']``, 100 Hz)."""
    return demo.n_samples / float(demo.metadata.get("fs_hz", 100.0))


def parse_can(text: str) -> tuple[str, str]:
    """``--can`` to python-can's ``(interface, channel)``: ``virtual`` (a private channel) or ``INTERFACE:CHANNEL``.

    Examples
    --------
    >>> parse_can("socketcan:vcan0")
    ('socketcan', 'vcan0')
    >>> parse_can("virtual")[0]
    'virtual'
    >>> parse_can("vcan0")
    Traceback (most recent call last):
    ...
    ValueError: address must be INTERFACE:CHANNEL (e.g. socketcan:can0, virtual:test), got 'vcan0'
    """
    from devices.ftcan import parse_can_address

    if text == "virtual":
        return "virtual", f"sim.container.teleop-{os.getpid()}-{next(_channel_ids)}"
    return parse_can_address(text)


def demo_channels(robot: Any) -> dict:
    """The channels of a container demonstration, for a :class:`ftkit.io.DemoRecorder`: :data:`CHANNELS`, ``box``, ``ball``.

    Examples
    --------
    >>> from ftkit.kinematics import Robot
    >>> list(demo_channels(Robot.bundled("rx60")))[-3:]
    ['status', 'box', 'ball']
    """
    specs = teleop_channels(robot)
    return {**{name: specs[name] for name in CHANNELS}, "box": BOX, "ball": BALL}


def _rotvec_matrix(r: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation matrix of rotation vector `r`."""
    theta = float(np.sqrt(r @ r))
    if theta < 1e-12:
        return np.eye(3)
    k = r / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * (K @ K)


def _wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of rotation matrix `R` (orthonormal).

    The largest-pivot method as scipy's ``Rotation.from_matrix`` applies it
    to an orthonormal matrix, on Python floats (a tenth of its cost).

    Examples
    --------
    >>> R = Rotation.from_rotvec([0.1, -0.2, 0.3]).as_matrix()
    >>> x, y, z, w = Rotation.from_matrix(R).as_quat()
    >>> bool(np.allclose(_wxyz(R), [w, x, y, z], rtol=0, atol=1e-15))
    True
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    trace = m00 + m11 + m22
    decision = [m00, m11, m22, trace]
    choice = decision.index(max(decision))
    if choice == 0:
        x, y, z, w = 1 - trace + 2 * m00, m10 + m01, m20 + m02, m21 - m12
    elif choice == 1:
        x, y, z, w = m10 + m01, 1 - trace + 2 * m11, m21 + m12, m02 - m20
    elif choice == 2:
        x, y, z, w = m20 + m02, m21 + m12, 1 - trace + 2 * m22, m10 - m01
    else:
        x, y, z, w = m21 - m12, m02 - m20, m10 - m01, 1 + trace
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    return np.array([w / norm, x / norm, y / norm, z / norm])


# ---------------------------------------------------------------------------------------------- the operator


class _Hand:
    """The operator's hand on the emulated device: feels the rendering, sees the box, moves the handle.

    Before `press_at` (world time) and until it feels a force it holds the
    handle at rest with the dead-man released; then it presses the dead-man
    (the loop anchors the clutch there) and, with a teacher, tilts the handle
    as the teacher decides (the teacher's clock starts at the press); for a
    policy it lets go one period later, handing control to the policy.
    Every period it also notes what it felt, for the figure and the
    latency probe.
    """

    def __init__(self, link: WorldLink, teacher: Any, *, R_hb: np.ndarray, rng: np.random.Generator,
                 press_at: float, device: Any) -> None:
        self.link, self.teacher, self.R_hb, self.rng = link, teacher, R_hb, rng
        self.press_at = press_at
        self.device = device
        self.t_press: float | None = None
        self.R0: np.ndarray | None = None
        self._R_left = self._R_right = np.eye(3)
        self.drift = [0.0, 0.0, 0.0]  # the handle's positional drift (m, base axes), on Python floats
        self._R_hb_rows = np.asarray(R_hb, dtype=np.float64).tolist()
        self._last_t: float | None = None
        self._released = False
        self._pause = False
        self._blink = False
        self.felt: list[tuple[float, float, float, float]] = []  # (world t, fx, fy, fz) every period
        self.rendered: dict[int, float] = {}  # wrench seq -> the first period that renders it (perf_counter)
        self._last_seq: int | None = None
        self._rest = np.asarray(HANDLE_REST, dtype=np.float64)
        self._q_rest = np.array([1.0, 0.0, 0.0, 0.0])

    def __call__(self, t_device: float, force: np.ndarray, torque: np.ndarray) -> tuple:
        now = self.link.clock.now()
        tau = now - self.link.origin
        fx, fy, fz = force.tolist()
        self.felt.append((tau, fx, fy, fz))
        if self.device is not None:
            w = self.device.last_wrench()
            if w is not None and w.seq != self._last_seq:
                self._last_seq = w.seq
                self.rendered[w.seq] = time.perf_counter()
        dt = 0.0 if self._last_t is None else now - self._last_t
        self._last_t = now
        R = None
        if self.t_press is None:
            if self._pause or tau + 1e-9 < self.press_at or not fx * fx + fy * fy + fz * fz > 0.0:
                self._pause = False
                return self._rest, self._q_rest, 0
            self.t_press = tau
            R = self.R0 = self.link.sensor_pose()[:3, :3]
            R_hb = self.R_hb
            self._R_left, self._R_right = R_hb @ R, R.T @ R_hb.T  # the handle's rotation: left @ Rs @ right
        if self.teacher is None:  # a policy: let go one period after the press
            if not self._released and now - self._last_t_press_clock() <= 0.0:
                return self._rest, self._q_rest, 1 << DEADMAN_BUTTON
            self._released = True
            return self._rest, self._q_rest, 0
        if R is None:
            R = self.link.sensor_pose()[:3, :3]
        R_hb = self.R_hb
        # the operator pictures the felt force in the box's axes, and sees the box's tilt (down = R.T @ -z)
        M = R.T @ R_hb.T
        percept = Percept(tau - self.t_press, M @ force, M @ torque, -R[2, :2])
        step = dt if dt > 0 else 0.01
        u0, u1 = self.teacher.tilt(percept, step).tolist()
        Rs = _rotvec_matrix(np.array([u1, -u0, 0.0]))
        a = math.exp(-step / 0.5)
        b = math.sqrt(1 - a * a)
        self.drift = [a * d + b * n for d, n in zip(self.drift, self.rng.normal(0.0, 0.0005, 3).tolist())]
        R_h = self._R_left @ Rs @ self._R_right
        buttons = 1 << DEADMAN_BUTTON
        if self._blink:  # let go for this period: the next one presses again
            self._blink = False
            buttons = 0
        dx, dy, dz = self.drift
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._R_hb_rows
        x0, y0, z0 = HANDLE_REST
        position = [x0 + (a0 * dx + a1 * dy + a2 * dz), y0 + (b0 * dx + b1 * dy + b2 * dz),
                    z0 + (c0 * dx + c1 * dy + c2 * dz)]
        return position, _wxyz(R_h), buttons

    def _last_t_press_clock(self) -> float:
        return self.link.origin + self.t_press

    def repress(self) -> None:
        """The loop did not engage (a fault when pressed): release for a period, then press again, as a person would."""
        self.t_press = None
        self._released = False
        self._pause = True

    def reengage(self) -> None:
        """The loop dropped out during the demonstration (a fault): release for a period and press again.

        The teacher goes on with its plan, its clock and the anchor of the
        first press unchanged; the loop re-anchors the clutch at the press.
        """
        self._blink = True


class _IdleHand:
    """The hand between trials: at rest, nothing pressed."""

    def __call__(self, t: float, force: np.ndarray, torque: np.ndarray) -> tuple:
        return HANDLE_REST, (1.0, 0.0, 0.0, 0.0), 0


class _Stream:
    """The loop's haptic device: the stream, noting each wrench's counter and (probing) its sample and send times.

    Times of the probe are real seconds of :func:`time.perf_counter`.
    """

    def __init__(self, stream: Any, link: WorldLink) -> None:
        self.stream, self.link = stream, link
        self.last_seq: int | None = None
        self.sent: dict[int, tuple[float, float, float]] = {}  # seq -> (sample asked for, send start, send end)
        self.probe = False

    def latest_pose(self) -> Any:
        return self.stream.latest_pose()

    @property
    def stats(self) -> Any:
        """The stream's counters: the loop watches them (garbage, unsigned, foreign senders... become events)."""
        return self.stream.stats

    def send_wrench(self, force: Any, torque: Any = None) -> int:
        if not self.probe:
            seq = self.last_seq = self.stream.send_wrench(force, torque)
            return seq
        t0 = time.perf_counter()
        seq = self.last_seq = self.stream.send_wrench(force, torque)
        self.sent[seq] = (self.link.last_source_time, t0, time.perf_counter())
        return seq


def rate_ratio(haptic_rate_hz: float, sensor_rate_hz: float) -> int:
    """The device periods per sensor period, a whole number in lockstep (``ValueError`` otherwise)."""
    ratio = haptic_rate_hz / sensor_rate_hz
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ValueError(f"haptic_rate_hz must be a whole multiple of sensor_rate_hz={sensor_rate_hz:g}, "
                         f"got {haptic_rate_hz:g}")
    return round(ratio)


def run_lockstep(loop: TeleopLoop, *, clock: Any, device: Any, stream: Any, haptic: Any, origin: float,
                 period: float, ratio: int, done: Callable[[], bool], after_motion: Callable[[], Any],
                 set_node_clock: Callable[[float], Any] | None = None) -> None:
    """Drive `loop` in lockstep on `clock` until `done()`: every message answered before the next goes.

    Each device period ``j`` (clock time ``origin + j * period``): `set_node_clock` (a node in another
    process takes the time), every `ratio`-th period the force cycle and the device's taking of its
    wrench, then the device's pose and the loop's taking of it, the motion cycle and `after_motion`.
    `done` is asked after the force cycle and after `after_motion`. `haptic` is the loop's
    :class:`_Stream` (its ``last_seq``), `stream` the :class:`devices.haptic.HapticStream` under it and
    `device` the stepped :class:`devices.haptic.HapticEmulator`.
    """
    for j in itertools.count():
        t = origin + j * period
        clock.set(t)
        if set_node_clock is not None:
            set_node_clock(t)
        if j % ratio == 0:
            sent = haptic.last_seq
            loop.force_cycle()
            if haptic.last_seq != sent:
                device.wait_for_wrench(newer_than=(haptic.last_seq - 1) % (1 << 32), timeout=IO_TIMEOUT_S)
            if done():
                return
        seq = device.tick()
        if seq is not None:
            stream.wait_for_pose(newer_than=seq - 1, timeout=IO_TIMEOUT_S)
        loop.motion_cycle()
        after_motion()
        if done():
            return


# ---------------------------------------------------------------------------------------------- one trial


class _Trial:
    """One demonstration (or policy trial): the loop's recorder, and when it starts and ends.

    The loop records every sensor sample; rows count from the moment the
    operator engages (or, for a policy, takes over), with the world's time
    as ``t``, the ball's place and the ``box`` status; events are kept from
    the loop's start, on the world's time.  A streaming recorder
    (:class:`ftkit.io.DemoRecorder`) gets the same rows and events.
    """

    def __init__(self, runtime: ContainerTeleop, *, n_max: int, labels: dict, recorder: Any, policy: Any,
                 hand: _Hand) -> None:
        self.rt = runtime
        self.hand = hand
        self.link = runtime.link
        self.n_max = n_max
        self.labels = labels
        self.recorder = recorder
        self.policy = policy
        names = [c for c in CHANNELS if c in runtime.specs]
        self.specs = {**{name: runtime.specs[name] for name in names}, "box": BOX, "ball": BALL}
        self.rows: dict[str, list] = {name: [] for name in ("t", *self.specs)}
        self.events: list[tuple[float, str, str]] = []
        self.begun = False
        self.done = False
        self.status = STATUS_IN_BOX
        self.policy_set = False
        self.loop: TeleopLoop | None = None
        self.reengaged = 0
        self._dropped_at: float | None = None

    # the loop's Recorder protocol
    def record(self, t: float, **values: Any) -> None:
        if not self.begun or self.done:
            return
        inside, ball = self.link.ball()
        n = len(self.rows["t"])
        status = STATUS_IN_BOX if inside else STATUS_EMPTIED
        if inside and n == self.n_max - 1:
            status = STATUS_TIMEOUT
        values["box"] = status
        values["ball"] = ball
        tw = self.link.world_time(t)
        self.rows["t"].append(tw)
        for name in self.specs:
            self.rows[name].append(values[name])
        if self.recorder is not None:
            self.recorder.record(tw, **values)
        if status != STATUS_IN_BOX:
            self.status = status
            self.done = True
            self._event(t, "trial.end", "emptied" if status == STATUS_EMPTIED else "timeout")

    def event(self, kind: str, *, t: float | None = None, detail: str = "") -> None:
        self._event(self.link.clock.now() if t is None else t, kind, detail)

    def _event(self, t: float, kind: str, detail: str) -> None:
        item = (self.link.world_time(t), kind, str(detail)[:200])
        self.events.append(item)
        if self.recorder is not None and self.begun:
            self.recorder.event(item[1], t=item[0], detail=item[2])

    def check(self, loop: TeleopLoop) -> None:
        """After a motion cycle: start recording at the engagement (or the policy's takeover); end when the loop stops."""
        state = loop.state
        if state is TeleopState.STOPPED:
            self.done = True
        if self.begun:
            if self.rt.reengage and self.hand.teacher is not None:
                self._reengage(state)
            return
        if self.policy is not None:
            if not self.policy_set and state is TeleopState.ENGAGED:
                loop.set_policy(self.policy)  # in control once the operator lets go
                self.policy_set = True
            if state is TeleopState.POLICY:
                self._begin()
        elif state is TeleopState.ENGAGED:
            self._begin()
        if self.begun:
            return
        now = self.link.world_time(self.link.clock.now())
        hand = self.hand
        if (hand.t_press is not None and now - hand.t_press > 0.1
                and state not in (TeleopState.ENGAGED, TeleopState.POLICY)):
            hand.repress()
        if now > WARMUP_S + ENGAGE_TIMEOUT_S:
            detail = (f"the loop did not engage within {WARMUP_S + ENGAGE_TIMEOUT_S:g} s (state {state.name}, "
                      f"faults {loop.faults!r}; events: {[e.kind for e in loop.events][-8:]})")
            if self.rt.clock_name == "simulated":  # lockstep cannot miss a message: something is broken
                raise RuntimeError(detail)
            logger.warning("%s", detail)  # a loaded machine on the wall clock: the trial ends, empty
            self._event(self.link.clock.now(), "trial.not_engaged", detail)
            self.done = True

    def _reengage(self, state: TeleopState) -> None:
        """Out of control for 0.1 s during the demonstration (a fault came and went): press again, as a person would."""
        if state is TeleopState.ENGAGED:
            self._dropped_at = None
            return
        now = self.link.world_time(self.link.clock.now())
        if self._dropped_at is None:
            self._dropped_at = now
        elif now - self._dropped_at > 0.1:
            self.hand.reengage()
            self._dropped_at = now
            self.reengaged += 1

    def _begin(self) -> None:
        self.begun = True
        if self.recorder is not None:
            self.recorder.begin(**self.labels)
            for t, kind, detail in self.events:
                self.recorder.event(kind, t=t, detail=detail)
        self._event(self.link.clock.now(), "trial.begin", str(self.labels.get("kind", "")))

    def demonstration(self, success: bool, metadata: dict, calibration: CalibrationFile) -> Demonstration:
        channels = {}
        for name, rows in self.rows.items():
            spec = self.specs.get(name)
            channels[name] = np.asarray(rows, dtype=None if spec is None else spec.dtype)
            if spec is not None and len(rows) == 0:
                channels[name] = np.zeros((0, *spec.shape), dtype=spec.dtype)
        t_spec = Channel((), "float64", "s", "the world's time of the sensor sample (the clock's time less the "
                         "trial's origin)")
        specs = {"t": t_spec, **self.specs}
        return Demonstration(channels, specs=specs, events=self.events, labels={**self.labels, "success": success},
                             metadata=metadata, calibration=calibration)


@dataclass
class TrialReport:
    """What a trial through the devices measured, beside its demonstration.

    Attributes
    ----------
    demonstration : ftkit.io.Demonstration
    clock : str
        ``"simulated"`` or ``"wall"``.
    sensor_rate_hz, haptic_rate_hz : float
    felt : numpy.ndarray, shape (n, 4)
        Per haptic period: world time (s) and the force the device rendered
        (N, device frame), as the hand felt it.
    events : list of (float, str, str)
        Every event of the loop (world time, kind, detail).
    counts : dict
        The loop's event counts.
    timing : dict
        The loop's per-stage :class:`ftkit.teleop.StageStats` (s).
    sensor, stream, device : dict
        The counters of the driver, the stream and the device during the trial.
    latency : numpy.ndarray, shape (m, 3)
        Per wrench (probed runs only), real seconds from the node's sample
        (its request reaching the node) to the start of ``send_wrench``, to
        its end, and to the first device period that renders it.
    lost_samples : int
        Sensor reads that failed (timeouts) and sensor periods the loop missed.
    real_s, cpu_s : float
        Wall and process CPU time of the trial.
    extra : dict
        ``reengaged``: times the operator pressed the dead-man again after
        the loop dropped out during the demonstration (see
        :attr:`ContainerTeleop.reengage`).
    """

    demonstration: Demonstration
    clock: str
    sensor_rate_hz: float
    haptic_rate_hz: float
    felt: np.ndarray
    events: list
    counts: dict
    timing: dict
    sensor: dict
    stream: dict
    device: dict
    latency: np.ndarray
    lost_samples: int
    real_s: float
    cpu_s: float
    extra: dict = field(default_factory=dict)


def _check_lockstep_range(origin: float, time_limit: float) -> None:
    """Refuse a lockstep trial whose times would leave :data:`LOCKSTEP_EPOCH_S`'s binade (results would change).

    Examples
    --------
    >>> _check_lockstep_range(LOCKSTEP_EPOCH_S + 1.0, 40.0)
    >>> _check_lockstep_range(2 * LOCKSTEP_EPOCH_S - 10.0, 40.0)
    Traceback (most recent call last):
    ...
    RuntimeError: this lockstep runtime's clock has run through its exact range (...); make a new ContainerTeleop
    """
    end = origin + WARMUP_S + ENGAGE_TIMEOUT_S + time_limit + 1.0
    if not (LOCKSTEP_EPOCH_S <= origin and end < 2 * LOCKSTEP_EPOCH_S):
        raise RuntimeError(f"this lockstep runtime's clock has run through its exact range (a trial to {end:.0f} s "
                           f"of [{LOCKSTEP_EPOCH_S:.0f}, {2 * LOCKSTEP_EPOCH_S:.0f}) s); make a new ContainerTeleop")


def _close_all(closers: list[Callable[[], Any]]) -> None:
    """Call and forget the closers, last first, as many as possible."""
    while closers:
        close = closers.pop()
        try:
            close()
        except Exception:  # noqa: BLE001 - closing as much as possible
            logger.exception("closing the container teleoperation")


def _delta(after: Any, before: Any) -> dict:
    a, b = vars(after) if not isinstance(after, dict) else after, vars(before) if not isinstance(before, dict) else before
    return {k: int(a[k]) - int(b.get(k, 0)) for k in a}


def _stats(obj: Any) -> dict:
    import dataclasses

    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


# ---------------------------------------------------------------------------------------------- the runtime


class ContainerTeleop:
    """The container world behind the real device adapters, ready for trials.

    Parameters
    ----------
    calibration : ftkit.io.CalibrationFile
        Filter, payload and arm model for the conditioning chain (refused
        when made for another arm).
    config : BoxConfig, optional
        The world.
    clock : {"simulated", "wall"}, default "simulated"
        Lockstep on simulated time (fast, reproducible) or real time.
    can : str, default "virtual"
        The CAN bus between the node and the driver: ``"virtual"`` (a
        private python-can virtual channel) or ``INTERFACE:CHANNEL``
        (``"socketcan:vcan0"``).  Two buses are opened on it, one per end.
    sensor_rate_hz : float, default 100.0
        The sensor's rate (the paper's 100 Hz; 1000 runs it at 1 kHz, with
        the chain's filter redesigned, see Notes).
    haptic_rate_hz : float, optional
        The haptic loop's rate: a multiple of the sensor's.  Default 1000 Hz
        on the wall clock (a delta's loop), and the sensor's rate on the
        simulated clock (see Notes).
    signing : devices.haptic.SigningKey or path-like, optional
        The key both haptic ends load (a key file's path, or a key); a
        fresh random key by default.
    seed : int or numpy.random.Generator, optional
        The sensor's noise (re-seeded per trial by :meth:`run_trial`'s callers).
    can_timeout : float, optional
        Seconds a sensor request may take (real time): 1 s in lockstep
        (a loaded machine never changes a simulated run), 50 ms on the wall
        clock (the loop's sensor watchdog).
    timing_window : int, default 8192
        Runs per stage kept for the loop's percentiles (:class:`ftkit.teleop.LoopTiming`).
    threaded : bool, optional
        Whether the adapters run their own threads.  By default they do on
        the wall clock (the node answers, the stream and the device receive,
        the device paces itself, each on its thread, as hardware would) and
        do not in lockstep (see Notes); ``threaded=True`` runs lockstep with
        the threads (the same demonstrations, slower).  The wall clock needs
        them.

    Attributes
    ----------
    world : ContainerWorld
    link : WorldLink
    arm : SimArm
    node : devices.ftcan.SensorEmulator
    sensor : devices.ftcan.FTSensor
    stream : devices.haptic.HapticStream
    device : devices.haptic.HapticEmulator
    conditioner : ftkit.conditioning.WrenchConditioner
    clock : ftkit.clock.Clock
    last_report : TrialReport or None
        The last trial's measurements.
    loop : ftkit.teleop.TeleopLoop or None
        The last trial's loop.
    reengage : bool
        Whether the scripted operator presses the dead-man again when the
        loop drops out of control during a demonstration (a fault came and
        went: ``TrialReport.extra["reengaged"]``), as a person would; by
        default on the wall clock only (in lockstep nothing is ever late,
        and a fault is one injected on purpose).

    Notes
    -----
    **Lockstep without threads.**  On the simulated clock the node is a
    :class:`~devices.ftcan.SensorEmulator` with ``threaded=False`` and the
    driver talks to it through :meth:`~devices.ftcan.SensorEmulator.lockstep`
    (each request crosses the bus and is answered before ``send`` returns;
    the reply crosses back), and the stream and the stepped device receive
    in the caller's thread (``threaded=False``: a datagram sent on loopback
    is waiting at once).  Every message still crosses the real bus and the
    real socket, in the order the threads gave them, so a seed gives the
    same demonstration either way, without the six thread wake-ups per
    period (each a millisecond or more on a loaded machine) that the
    threaded adapters cost.

    **The sensor node reads as the world's sensor.**  Its source is the mean
    of the true wrench over the physics steps since the last request plus
    the world sensor's bias and noise, and its calibration matrix is
    ``diag(1 / counts_per_unit)`` (:func:`sensor_calibration`): each gauge
    is one channel's int16 count, so the node quantises and saturates where
    :class:`WristSensor` does, and the calibration identified on the world
    fits the readings that cross the bus.

    **Rates.**  On the simulated clock the haptic loop runs at the
    sensor's rate by default (100 Hz): the teacher decides at 100 Hz as in
    the in-process loop it replaced, the handle's pose crosses the socket
    once per sensor sample, and a dataset takes about the time it took
    in-process; 1 kHz is possible (``haptic_rate_hz=1000``) and costs ten
    poses and ten inverse-kinematics steps per sample.  At a sensor rate
    above the calibration filter's, the chain's filter is redesigned at the
    calibration's cutoff with :data:`FAST_NUMTAPS` taps (fircls1 at 751 taps,
    the 100 Hz filter's length in time, takes about a minute to design).
    """

    def __init__(
        self,
        calibration: CalibrationFile,
        config: BoxConfig | None = None,
        *,
        clock: str = "simulated",
        can: str = "virtual",
        sensor_rate_hz: float = 100.0,
        haptic_rate_hz: float | None = None,
        signing: Any = None,
        seed: Any = None,
        can_timeout: float | None = None,
        timing_window: int = 8192,
        threaded: bool | None = None,
    ) -> None:
        import can as python_can

        from devices.ftcan import FTSensor, SensorEmulator
        from devices.haptic import HapticEmulator, HapticStream, SigningKey

        if not isinstance(calibration, CalibrationFile):
            raise TypeError(f"calibration must be a ftkit.io.CalibrationFile, got {type(calibration).__name__}")
        if clock not in CLOCKS:
            raise ValueError(f"clock must be one of {', '.join(map(repr, CLOCKS))}, got {clock!r}")
        interface, channel = parse_can(can)
        self.sensor_rate_hz = check_positive(sensor_rate_hz, "sensor_rate_hz")
        simulated = clock == "simulated"
        if haptic_rate_hz is None:
            haptic_rate_hz = self.sensor_rate_hz if simulated else max(1000.0, self.sensor_rate_hz)
        self.haptic_rate_hz = check_positive(haptic_rate_hz, "haptic_rate_hz")
        self._ratio = rate_ratio(self.haptic_rate_hz, self.sensor_rate_hz)
        if threaded is None:
            threaded = not simulated
        if not isinstance(threaded, bool):
            raise TypeError(f"threaded must be a bool or None, got {threaded!r}")
        if not threaded and not simulated:
            raise ValueError("threaded=False runs in lockstep only (clock='simulated'): on the wall clock the "
                             "node, the stream and the device work on their own threads")
        self.threaded = threaded
        self.reengage = not simulated
        self.clock_name = clock
        self.can = f"{interface}:{channel}"
        self.calibration = calibration
        self.config = BoxConfig() if config is None else config
        self.clock = SimulatedClock(start=LOCKSTEP_EPOCH_S) if simulated else WALL_CLOCK
        self.world = ContainerWorld(self.config, ball="free", sensor=WristSensor(seed=seed))
        self.robot = self.world.robot
        self.link = WorldLink(self.world, self.clock)
        self.link.follow_clock = not simulated  # the arm's joints are read as they are now, however late
        self.link.reset(HOME_Q, ball_uv=(0.0, 0.0), origin=self.clock.now())
        self.arm = SimArm(self.link)
        self.conditioner = self._conditioner(calibration)
        self.T_haptic_base = np.eye(4)
        self.T_haptic_base[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
        p0 = self.robot.sensor_pose(HOME_Q)[:3, 3]
        self.limits = SafetyLimits(workspace=(p0 - 0.15, p0 + 0.15))
        self.specs = teleop_channels(self.robot)
        self.timing_window = check_integer(timing_window, "timing_window", minimum=1)
        self.can_timeout = check_positive(can_timeout, "can_timeout") if can_timeout is not None else (
            1.0 if simulated else 0.05)
        if signing is None:
            signing = SigningKey.generate()
        self._closers: list[Callable[[], Any]] = []
        weakref.finalize(self, _close_all, self._closers)  # at exit at the latest: buses shut down, not left
        self.loop: TeleopLoop | None = None
        self.last_report: TrialReport | None = None
        try:
            self._node_bus = python_can.Bus(interface=interface, channel=channel)
            self._closers.append(self._node_bus.shutdown)
            self._host_bus = python_can.Bus(interface=interface, channel=channel)
            self._closers.append(self._host_bus.shutdown)
            self.node = SensorEmulator(self._node_bus, self.link.source, calibration=sensor_calibration(self.world.sensor),
                                       gauge_noise=0.0, clock=self.clock, time_origin=0.0, seed=0, threaded=threaded)
            self.node.start()
            self._closers.append(self.node.stop)
            sensor_bus = self._host_bus
            if not threaded:  # the driver's every request is answered before its send returns
                sensor_bus = self.node.lockstep(self._host_bus, timeout=IO_TIMEOUT_S)
                self._closers.append(sensor_bus.shutdown)
            self.sensor = FTSensor(sensor_bus, clock=self.clock, timeout=self.can_timeout)
            self._closers.append(self.sensor.close)
            self.stream = HapticStream(signing=signing, clock=self.clock, threaded=threaded).open()
            self._closers.append(self.stream.close)
            self._hand: Any = _IdleHand()
            self.device = HapticEmulator(self.stream.address, signing=signing, hand=self._hand_call, stepped=simulated,
                                         threaded=threaded, clock=self.clock, rate_hz=self.haptic_rate_hz,
                                         max_force=20.0, max_torque=2.0, watchdog_s=0.05, history=1)
            self.device.start()
            self._closers.append(self.device.stop)
            self.haptic = _Stream(self.stream, self.link)
            if simulated:  # pin the device: one pose crosses before the first trial
                seq = self.device.tick()
                self.stream.wait_for_pose(newer_than=seq - 1, timeout=IO_TIMEOUT_S)
            else:
                self.stream.wait_for_pose(timeout=IO_TIMEOUT_S)
        except BaseException:
            self.close()
            raise

    # -- construction helpers ---------------------------------------------------------------

    def _conditioner(self, calibration: CalibrationFile) -> WrenchConditioner:
        full_scale = self.world.sensor.full_scale
        f = calibration.filter
        if abs(f.fs - self.sensor_rate_hz) <= 1e-9 * self.sensor_rate_hz:
            return WrenchConditioner.from_calibration(calibration, robot=self.robot, saturation=full_scale)
        from ftkit import fircls1

        calibration.check_robot(self.robot)
        taps = fircls1(FAST_NUMTAPS, f.cutoff_hz, f.dp, f.ds, fs=self.sensor_rate_hz)
        cond = WrenchConditioner(taps, calibration.payload, fs=self.sensor_rate_hz, saturation=full_scale)
        cond.calibration = calibration
        cond.T_flange_sensor = calibration.T_flange_sensor
        return cond

    def _hand_call(self, t: float, force: np.ndarray, torque: np.ndarray) -> tuple:
        return self._hand(t, force, torque)

    # -- life cycle -----------------------------------------------------------------------

    def close(self) -> None:
        """Stop the device and the node, close the driver and the stream, shut the buses down (twice is safe).

        A runtime never closed (one kept per process) is closed when the
        interpreter exits.
        """
        _close_all(self._closers)

    def __enter__(self) -> ContainerTeleop:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"ContainerTeleop(clock={self.clock_name!r}, can={self.can!r}, sensor={self.sensor_rate_hz:g} Hz, "
                f"haptic={self.haptic_rate_hz:g} Hz, threaded={self.threaded})")

    # -- trials ---------------------------------------------------------------------------

    def run_trial(
        self,
        controller: Any,
        ball_uv: Any,
        *,
        time_limit: float = 40.0,
        rng: np.random.Generator | None = None,
        kind: str | None = None,
        labels: dict | None = None,
        recorder: Any = None,
        live: Any = None,
        probe: bool = False,
    ) -> Demonstration:
        """Run one demonstration through the devices (or one trial of a learned policy).

        Parameters
        ----------
        controller : Teacher or policy
            A teacher (``tilt(percept, dt)``), whose hand drives the
            emulated device; or a policy with ``predict(X) -> joint targets``
            (inputs: the conditioned wrench), which takes control when the
            operator lets go of the dead-man after the warm-up.
        ball_uv : (float, float)
            Initial ball position (normalised floor coordinates).
        time_limit : float, default 40.0
            Longest demonstration (s), from the engagement.
        rng : numpy.random.Generator, optional
            The hand's positional drift.
        kind : str, optional
            The ``kind`` label; the teacher's own ``kind`` (or ``"policy"``) by default.
        labels : dict, optional
            Further labels.
        recorder : ftkit.io.DemoRecorder, optional
            Stream the demonstration to it too (declared with
            ``self.specs`` for :data:`CHANNELS`, :data:`BOX` and :data:`BALL`:
            see :meth:`recorder_channels`).
        live : callable, optional
            ``live(runtime, loop, trial)`` every period (a progress line).
        probe : bool, default False
            Time every wrench from the node's sample to its rendering
            (:attr:`TrialReport.latency`).

        Returns
        -------
        ftkit.io.Demonstration
            Channels ``t`` (the world's time, s), :data:`CHANNELS`, ``box``
            and ``ball``, from the operator's engagement (a policy's
            takeover) to the sample where the ball left or the time ran
            out; labels ``kind``, ``initial_uv``, ``success`` and `labels`;
            the loop's events; the calibration.  :attr:`last_report` holds
            the trial's measurements.

        Raises
        ------
        RuntimeError
            The loop did not engage (a fault at the start), or a message was
            lost in lockstep.
        """
        time_limit = check_positive(time_limit, "time_limit")
        rng = np.random.default_rng(0) if rng is None else rng
        is_teacher = hasattr(controller, "tilt")
        if not is_teacher and not callable(getattr(controller, "predict", None)):
            raise TypeError(f"controller must be a teacher (tilt) or a policy (predict), got {type(controller).__name__}")
        kind = (getattr(controller, "kind", "policy") if is_teacher else "policy") if kind is None else kind
        all_labels = {"kind": kind, "initial_uv": [float(v) for v in ball_uv], **(labels or {})}
        clock, link = self.clock, self.link
        origin = math.ceil(clock.now()) + 1.0 if self.clock_name == "simulated" else clock.now()
        if self.clock_name == "simulated":
            _check_lockstep_range(origin, time_limit)
            clock.set(origin)
        link.reset(HOME_Q, ball_uv=ball_uv, origin=origin)
        self.arm.enable()
        self.conditioner.reset()
        mapping = HapticMapping(self.T_haptic_base, force_scale=1.0, max_force=20.0, torque_scale=1.0,
                                max_torque=2.0, watchdog_s=0.05)
        n_max = int(round(time_limit * self.sensor_rate_hz))
        hand = _Hand(link, controller if is_teacher else None, R_hb=self.T_haptic_base[:3, :3], rng=rng,
                     press_at=WARMUP_S, device=self.device if probe else None)
        trial = _Trial(self, n_max=n_max, labels=all_labels, recorder=recorder,
                       policy=None if is_teacher else controller, hand=hand)
        self.haptic.probe = probe
        self.haptic.sent.clear()
        loop = TeleopLoop(self.sensor, self.haptic, self.arm, robot=self.robot, conditioner=self.conditioner,
                          mapping=mapping, limits=self.limits, recorder=trial, clock=clock,
                          sensor_rate_hz=self.sensor_rate_hz, haptic_rate_hz=self.haptic_rate_hz, estimator=False,
                          timing_window=self.timing_window)
        trial.loop = self.loop = loop
        before = (_stats(self.sensor.stats), _stats(self.stream.stats), _stats(self.device.stats))
        w0, c0 = time.perf_counter(), time.process_time()
        self._hand = hand
        try:
            if self.clock_name == "simulated":
                self._lockstep(loop, trial, live)
            else:
                self._paced(loop, trial, live)
        finally:
            self._hand = _IdleHand()
            loop.stop("trial over")
            if not self.threaded:  # the stop's zero wrench reaches the device now, as its thread would take it
                self.device.poll()
        real_s, cpu_s = time.perf_counter() - w0, time.process_time() - c0
        success = trial.status == STATUS_EMPTIED
        if recorder is not None and trial.begun:
            recorder.end(success=success)
        demo = trial.demonstration(success, self.metadata(), self.calibration)
        sensor = _delta(_stats(self.sensor.stats), before[0])
        lost = sensor["timeouts"] + loop.counts.get("deadline.force_missed", 0)
        self.last_report = TrialReport(
            demonstration=demo, clock=self.clock_name, sensor_rate_hz=self.sensor_rate_hz,
            haptic_rate_hz=self.haptic_rate_hz, felt=np.array(hand.felt, dtype=np.float64).reshape(-1, 4),
            events=list(trial.events), counts=dict(loop.counts), timing={k: loop.timing[k] for k in loop.timing},
            sensor=sensor, stream=_delta(_stats(self.stream.stats), before[1]),
            device=_delta(_stats(self.device.stats), before[2]),
            latency=self._latencies(hand) if probe else np.zeros((0, 3)), lost_samples=int(lost),
            real_s=real_s, cpu_s=cpu_s, extra={"reengaged": trial.reengaged})
        return demo

    def metadata(self) -> dict:
        """The metadata of these trials' demonstrations (rates, clock, bus, codes, the conditioner, the path)."""
        return {"world": "sim.container", "fs_hz": self.sensor_rate_hz, "haptic_hz": self.haptic_rate_hz,
                "clock": self.clock_name, "can": self.can.split(":")[0], "status_codes": STATUS_CODES,
                "commanders": COMMANDERS, "conditioner": repr(self.conditioner),
                "through": "devices.ftcan (CAN) and devices.haptic (MAVLink 2, signed) by ftkit.teleop.TeleopLoop"}

    def recorder_channels(self) -> dict:
        """The channel declarations for a :class:`ftkit.io.DemoRecorder` of these trials (:func:`demo_channels`)."""
        return demo_channels(self.robot)

    def _latencies(self, hand: _Hand) -> np.ndarray:
        rows = []
        for seq, (t_sample, t_send, t_sent) in self.haptic.sent.items():
            rendered = hand.rendered.get(seq)
            if rendered is not None:
                rows.append((t_send - t_sample, t_sent - t_sample, rendered - t_sample))
        return np.array(rows, dtype=np.float64).reshape(-1, 3)

    def _lockstep(self, loop: TeleopLoop, trial: _Trial, live: Any) -> None:
        def after_motion() -> None:
            trial.check(loop)
            if live is not None:
                live(self, loop, trial)

        run_lockstep(loop, clock=self.clock, device=self.device, stream=self.stream, haptic=self.haptic,
                     origin=self.link.origin, period=1.0 / self.haptic_rate_hz, ratio=self._ratio,
                     done=lambda: trial.done, after_motion=after_motion)

    def _paced(self, loop: TeleopLoop, trial: _Trial, live: Any) -> None:
        def until(lp: TeleopLoop) -> bool:
            trial.check(lp)
            if live is not None:
                live(self, lp, trial)
            return trial.done

        loop.run(until=until)



def run_teleop(
    calibration: Any = None,
    *,
    teacher: str = "strategy",
    position: int = 5,
    seed: int = 0,
    time_limit: float = 20.0,
    clock: str = "simulated",
    can: str = "virtual",
    sensor_rate_hz: float = 100.0,
    haptic_rate_hz: float | None = None,
    signing: Any = None,
    record: Any = None,
    plot: Any = None,
    live: Any = None,
    config: BoxConfig | None = None,
) -> TrialReport:
    """One teleoperated demonstration of the container world through the real device adapters.

    The entry point of ``python -m sim.container teleop``: builds a
    :class:`ContainerTeleop`, runs one teacher from one initial position,
    optionally records it (crash-safe, :class:`ftkit.io.DemoRecorder`) and
    draws its figure.

    Parameters
    ----------
    calibration : ftkit.io.CalibrationFile or path-like, optional
        The world's calibration; :func:`~sim.container.calibrate_world` with
        `seed` by default (some seconds).
    teacher : {"strategy", "random"}, default "strategy"
    position : int, default 5
        Index into :data:`~sim.container.INITIAL_POSITIONS` (0 to 10).
    seed : int, default 0
        Seeds the sensor noise, the teacher and the hand (and the calibration).
    time_limit : float, default 20.0
        Longest demonstration (s) after the 1 s warm-up.
    clock, can, sensor_rate_hz, haptic_rate_hz, signing
        See :class:`ContainerTeleop`.
    record : path-like, optional
        Write the demonstration here as it happens.
    plot : path-like, optional
        Draw the rendered force against time with the events, and the latency
        histogram (PNG; needs matplotlib, the ``plot`` extra).
    live : callable or bool, optional
        True: a :class:`~sim.container._liveview.LiveView` progress line on
        stderr; or any ``live(runtime, loop, trial)``.
    config : BoxConfig, optional

    Returns
    -------
    TrialReport
        With the demonstration; the node -> rendering latency is probed.

    Raises
    ------
    ValueError
        A bad option (the message names it).
    ftkit.errors.OutputPathError
        `record` or `plot` cannot be written (checked before anything runs).
    ImportError
        `plot` without matplotlib.
    """
    from ftkit.io import DemoRecorder, check_output_path, load_calibration
    from sim.container._calibration import calibrate_world
    from sim.container._demos import INITIAL_POSITIONS
    from sim.container._liveview import LiveView, plot_report, require_matplotlib
    from sim.container._teachers import make_teacher

    position = check_integer(position, "position", minimum=0)
    if position >= len(INITIAL_POSITIONS):
        raise ValueError(f"position must be at most {len(INITIAL_POSITIONS) - 1}, got {position}")
    seed = check_integer(seed, "seed", minimum=0)
    time_limit = check_positive(time_limit, "time_limit")
    if teacher not in ("strategy", "random"):
        raise ValueError(f"teacher must be 'strategy' or 'random', got {teacher!r}")
    if clock not in CLOCKS:
        raise ValueError(f"clock must be one of {', '.join(map(repr, CLOCKS))}, got {clock!r}")
    parse_can(can)  # refuse a bad address before anything runs
    inputs = [calibration] if isinstance(calibration, (str, os.PathLike)) else []
    if record is not None:
        check_output_path(record, inputs=inputs)
    if plot is not None:
        check_output_path(plot, inputs=inputs + ([record] if record is not None else []))
        require_matplotlib()
    config = BoxConfig() if config is None else config
    if calibration is None:
        calibration = calibrate_world(config, seed=seed)
    elif isinstance(calibration, (str, os.PathLike)):
        calibration = load_calibration(calibration)
    view = LiveView() if live is True else (live or None)
    with ContainerTeleop(calibration, config, clock=clock, can=can, sensor_rate_hz=sensor_rate_hz,
                         haptic_rate_hz=haptic_rate_hz, signing=signing) as rt:
        s_sensor, s_teacher, s_hand = np.random.SeedSequence([seed, position]).spawn(3)
        rt.world.sensor.rng = np.random.default_rng(s_sensor)
        controller = make_teacher(teacher, config, np.random.default_rng(s_teacher))
        labels = {"initial_position": position, "seed": seed}
        recorder = None
        try:
            if record is not None:
                recorder = DemoRecorder(record, channels=rt.recorder_channels(), calibration=calibration,
                                        overwrite=True, metadata=rt.metadata())
            rt.run_trial(controller, INITIAL_POSITIONS[position], time_limit=time_limit,
                         rng=np.random.default_rng(s_hand), labels=labels, recorder=recorder, live=view,
                         probe=True)
        finally:
            if view is not None and hasattr(view, "close"):
                view.close()
            if recorder is not None:
                recorder.close()
        report = rt.last_report
    if plot is not None:
        plot_report(report, plot)
    return report
