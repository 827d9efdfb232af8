"""The container world as devices see it: one lock, one time origin, the sensor's source and the arm.

The world is shared by three parties that may run on three threads: the
emulated sensor node (which steps the physics when it is asked for a
sample), the teleoperation loop (which reads the arm and sends it targets)
and the operator's hand (which looks at the box).  :class:`WorldLink` holds
the world, its lock and the clock time that is the world's zero;
:class:`SimArm` is the arm of :class:`ftkit.protocols.RobotArm` on it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np

from ftkit.errors import FtkitError
from ftkit.protocols import JointState

__all__ = ["WorldLink", "SimArm", "ArmStopped", "sensor_calibration"]

logger = logging.getLogger(__name__)


class ArmStopped(FtkitError):
    """A target was sent to a :class:`SimArm` that is stopped or reports a fault."""


def sensor_calibration(sensor: Any) -> np.ndarray:
    """The calibration matrix that makes an emulated CAN node read as the world's :class:`WristSensor`.

    ``diag(1 / counts_per_unit)``: each gauge is one channel's int16 count,
    so the node rounds and saturates (at ±32767 counts, with the overload
    bit) exactly where the world's sensor model does.

    Examples
    --------
    >>> from sim.container._sensor import WristSensor
    >>> np.diag(sensor_calibration(WristSensor(seed=0))).tolist()
    [0.001, 0.001, 0.001, 0.000125, 0.000125, 0.000125]
    """
    return np.diag(1.0 / np.asarray(sensor.counts_per_unit, dtype=np.float64))


class WorldLink:
    """The world behind the devices: a lock, the clock, and the clock time of the world's zero.

    Parameters
    ----------
    world : ContainerWorld
        The world (its :attr:`~ContainerWorld.sensor` gives the bias and the
        noise of the readings).
    clock : ftkit.clock.Clock
        The one clock of the devices and the loop.

    Attributes
    ----------
    origin : float
        The clock time at which the world's time was zero (set by :meth:`reset`).
    follow_clock : bool
        Whether :meth:`SimArm.joint_state` first steps the world up to the
        clock's time (:meth:`advance`), so that the joints it reports are
        those of now, as a real arm's are, however late the loop reads them;
        False by default (the world moves at the node's requests only).
        The wall-clock runtime sets it.
    last_source_time : float
        When the node last asked for a sample (:meth:`source`): real seconds
        of :func:`time.perf_counter` (for latency probes, whatever the clock).
    lock : threading.RLock
        Held by every access to the world.
    """

    def __init__(self, world: Any, clock: Any) -> None:
        self.world = world
        self.clock = clock
        self.lock = threading.RLock()
        self.origin = clock.now()
        self.follow_clock = False
        self._last = np.zeros(6)
        self._acc = np.zeros(6)  # the true wrench summed over the steps since the last sample
        self._n_acc = 0
        self.n_samples = 0
        self.last_source_time = math.nan

    def reset(self, q: Any, *, ball_uv: Any, origin: float) -> None:
        """Reset the world (arm at `q`, ball at `ball_uv`); its time zero is clock time `origin`."""
        with self.lock:
            self.world.reset(q, ball_uv=ball_uv)
            self.origin = float(origin)
            self._last = self.world.true_wrench()
            self._acc = np.zeros(6)
            self._n_acc = 0

    def world_time(self, t: float) -> float:
        """The world's time at clock time `t`, to the nanosecond (the same whatever the trial's origin)."""
        return round(t - self.origin, 9)

    def advance(self, t: float) -> None:
        """Step the world by the whole physics steps up to clock time `t` (none when it is there already).

        The true wrench of each step is summed for the next :meth:`source`.
        """
        with self.lock:
            self._advance(t)

    def _advance(self, t: float) -> None:
        w = self.world
        # whole steps from the world's zero to `t`, less those taken: a clock time within a thousandth of a step
        # of a step's end reaches it (a lockstep clock's times sit on a grid of 2**-32 s, see LOCKSTEP_EPOCH_S), and
        # the world's time (a sum of steps) counts as the whole number of steps it is
        dt = w.dt
        n = int(math.floor((t - self.origin) / dt + 1e-3)) - round(w.time / dt)
        if n <= 0:
            return
        acc, step, wrench = self._acc, w.step, w.data.sensordata[:6]  # a view: each step's wrench in place
        for _ in range(n):
            step()
            acc += wrench
        self._n_acc += n

    def source(self, t: float) -> np.ndarray:
        """A sensor node's ``source(t)``: step the world to clock time `t`, return the reading before quantisation.

        The physics advances by the whole steps up to `t`; the wrench is the
        mean of the true wrench over the steps since the last sample (the
        sensor's anti-alias mean, as :func:`sim.container._impact.record`
        takes it; steps :meth:`advance` made count), plus the world's sensor
        bias and white noise.  The node rounds it to counts.  A request
        before the next step returns the last mean with new noise.
        """
        self.last_source_time = time.perf_counter()
        with self.lock:
            w = self.world
            self._advance(t)
            if self._n_acc:
                self._last = -self._acc / self._n_acc  # MuJoCo's sign to ftkit's (see ContainerWorld)
                self._acc = np.zeros(6)
                self._n_acc = 0
            s = w.sensor
            self.n_samples += 1
            return self._last + s.bias + s.noise_std * s.rng.standard_normal(6)

    def sensor_pose(self) -> np.ndarray:
        """``T_base_sensor`` from the measured joints (what the operator sees of the box)."""
        with self.lock:
            return self.world.measured_sensor_pose().copy()

    def ball(self) -> tuple[bool, np.ndarray]:
        """Whether the ball is in the box, and its centre in the sensor frame (the simulator's truth)."""
        with self.lock:
            return self.world.ball_state()


class SimArm:
    """The world's arm as an :class:`ftkit.protocols.RobotArm`.

    Measured joints (positions and velocities) stamped with the clock time
    of the world's state; joint targets to the position servos (PD in
    MuJoCo, clipped to the joint limits); :meth:`hold` keeps the last target;
    :meth:`stop` brakes where the arm is and refuses targets until
    :meth:`enable`; :attr:`fault` is reported in every joint state and makes
    targets fail, as an arm's protective stop does.

    Parameters
    ----------
    link : WorldLink

    Attributes
    ----------
    fault : str or None
        Set it to make the arm report an error.
    n_targets : int
        Targets accepted.

    Examples
    --------
    >>> from ftkit.clock import SimulatedClock
    >>> from sim.container import ContainerWorld, HOME_Q
    >>> link = WorldLink(ContainerWorld(), SimulatedClock())
    >>> arm = SimArm(link)
    >>> link.reset(HOME_Q, ball_uv=(0.0, 0.0), origin=0.0)
    >>> arm.send_joint_target(HOME_Q + 0.01)
    >>> arm.stop(); arm.stopped
    True
    >>> arm.send_joint_target(HOME_Q)
    Traceback (most recent call last):
    ...
    sim.container._arm.ArmStopped: the arm is stopped: enable() it first
    """

    def __init__(self, link: WorldLink) -> None:
        self.link = link
        self.fault: str | None = None
        self._stopped = False
        self._target: np.ndarray | None = None
        self.n_targets = 0

    @property
    def stopped(self) -> bool:
        """Whether :meth:`stop` was called since the last :meth:`enable`."""
        return self._stopped

    def joint_state(self) -> JointState:
        """The measured joints, stamped with the clock time of the world's state.

        With ``link.follow_clock`` the world is first stepped up to the
        clock's time (:meth:`WorldLink.advance`).
        """
        link = self.link
        with link.lock:
            if link.follow_clock:
                link._advance(link.clock.now())
            w = link.world
            return JointState(w.q, timestamp=link.origin + w.time, dq=w.dq, fault=self.fault)

    def send_joint_target(self, q: Any) -> None:
        """Servo the joints towards `q` (rad).

        Raises
        ------
        ArmStopped
            The arm is stopped or reports a fault.
        ValueError
            `q` is not six finite joint positions.
        """
        if self._stopped:
            raise ArmStopped("the arm is stopped: enable() it first")
        if self.fault:
            raise ArmStopped(f"the arm reports a fault: {self.fault}")
        target = np.array(q, dtype=np.float64)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise ValueError(f"q must be six finite joint positions, got {np.asarray(q).tolist()!r:.80}")
        with self.link.lock:
            self.link.world.set_target(target)
        self._target = target
        self.n_targets += 1

    def hold(self) -> None:
        """Keep the last target (the servos hold it)."""
        if self._target is not None:
            with self.link.lock:
                self.link.world.set_target(self._target)

    def stop(self) -> None:
        """Brake: the servos hold the measured position; further targets are refused."""
        self._stopped = True
        with self.link.lock:
            q = self.link.world.q
            self.link.world.set_target(q)
        self._target = q

    def enable(self) -> None:
        """Accept targets again (after :meth:`stop`), and clear :attr:`fault`; hold where the arm is."""
        self._stopped = False
        self.fault = None
        with self.link.lock:
            self._target = self.link.world.q
            self.link.world.set_target(self._target)
