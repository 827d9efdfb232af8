"""A serial arm's kinematics at its wrist F/T sensor frame, through Pinocchio."""

from __future__ import annotations

import logging
import math
import os
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ftkit.validation import check_array, check_integer, check_positive
from ftkit.errors import FileFormatError
from ftkit.kinematics._models import bundled_urdf

__all__ = ["Robot", "SensorState"]

logger = logging.getLogger(__name__)

#: Standard gravity (m/s^2), the default magnitude of gravity along -z of the base.
STANDARD_GRAVITY = 9.80665

_REFERENCES = {
    "local": pin.ReferenceFrame.LOCAL,
    "local_world_aligned": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
}


@dataclass(frozen=True)
class SensorState:
    """Pose, twist, classical acceleration and gravity of the sensor frame.

    Every field holds one sample, or a batch along a leading axis of length
    ``n`` when the joint state was a batch.

    Attributes
    ----------
    T_base_sensor : numpy.ndarray, shape (4, 4) or (n, 4, 4)
        The sensor frame's pose in the base frame.
    twist : numpy.ndarray, shape (6,) or (n, 6)
        The sensor frame's spatial velocity ``[v, w]`` (m/s, rad/s): the
        velocity of its origin and its angular velocity, expressed in the
        frame asked for (the sensor frame by default).
    acceleration : numpy.ndarray, shape (6,) or (n, 6)
        The classical acceleration ``[a, alpha]`` (m/s^2, rad/s^2): the
        acceleration of the sensor origin and the angular acceleration,
        expressed like `twist`.
    gravity : numpy.ndarray, shape (3,) or (n, 3)
        The gravity vector expressed in the sensor frame,
        ``R_base_sensor.T @ [0, 0, -g]`` (m/s^2).
    """

    T_base_sensor: np.ndarray
    twist: np.ndarray
    acceleration: np.ndarray
    gravity: np.ndarray


class Robot:
    """A serial arm with a wrist force/torque sensor, modelled by Pinocchio.

    Parameters
    ----------
    model : pinocchio.Model
        The arm's kinematic tree; it is copied.  Only joints whose
        configuration is a plain vector (``nq == nv``: revolute, prismatic)
        are supported.
    sensor_frame : str, default "ft_sensor"
        The name of the model frame that is the sensor frame.
    gravity : float, default 9.80665
        The magnitude of gravity (m/s^2), along -z of the base frame.

    Attributes
    ----------
    model : pinocchio.Model
        The model (do not modify it).
    sensor_frame : str
        The sensor frame's name.
    gravity : float
        The magnitude of gravity (m/s^2).
    source : pathlib.Path or None
        The URDF file the model was read from, if any.

    Raises
    ------
    TypeError
        If `model` is not a :class:`pinocchio.Model` or `sensor_frame` not a
        string.
    ValueError
        If the model has joints whose configuration is not a plain vector,
        `sensor_frame` is not one of its frames (the message lists them), or
        `gravity` is negative or not finite.

    See Also
    --------
    Robot.from_urdf : Load a model from a URDF file.
    Robot.bundled : Load one of the bundled models.

    Notes
    -----
    Joint states are either one sample, shape ``(nq,)``, or a batch, shape
    ``(n, nq)``; results follow the same convention.  Each quantity is
    computed by Pinocchio's recursive algorithms (``forwardKinematics``,
    ``updateFramePlacement``, ``getFrameVelocity``,
    ``getFrameClassicalAcceleration``), one sample at a time.

    A ``Robot`` may be shared between threads: each thread gets its own
    ``pinocchio.Data`` work space, created on its first call.

    Examples
    --------
    >>> import numpy as np
    >>> from ftkit.kinematics import Robot
    >>> robot = Robot.bundled("rx60")
    >>> robot.nq
    6
    >>> np.round(robot.sensor_pose(np.zeros(6))[:3, 3], 3)  # arm straight up
    array([0.   , 0.049, 1.006])
    """

    def __init__(
        self,
        model: pin.Model,
        sensor_frame: str = "ft_sensor",
        *,
        gravity: float = STANDARD_GRAVITY,
    ) -> None:
        if not isinstance(model, pin.Model):
            raise TypeError(f"model must be a pinocchio.Model, got {type(model).__name__}")
        if not isinstance(sensor_frame, str):
            raise TypeError(f"sensor_frame must be a string, got {sensor_frame!r}")
        problem = _unsupported_joints(model)
        if problem:
            raise ValueError(f"model {problem}")
        frames = tuple(frame.name for frame in model.frames)
        if sensor_frame not in frames:
            raise ValueError(
                f"sensor_frame must be one of the model's frames ({', '.join(frames)}), "
                f"got {sensor_frame!r}"
            )
        self.gravity = check_positive(gravity, "gravity", allow_zero=True)
        self.model = pin.Model(model)
        self.model.gravity.linear = np.array([0.0, 0.0, -self.gravity])
        self.sensor_frame = sensor_frame
        self.source: Path | None = None
        self._frame_id = self.model.getFrameId(sensor_frame)
        self._g_base = np.array([0.0, 0.0, -self.gravity])
        self._local = threading.local()
        self._ik_solvers: dict[tuple[Any, ...], Any] = {}
        self._frame_ids: dict[str, int] = {}  # frame name -> index, filled as frames are asked for

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike[str],
        sensor_frame: str = "ft_sensor",
        *,
        gravity: float = STANDARD_GRAVITY,
    ) -> Robot:
        """Load a robot from a URDF file.

        Parameters
        ----------
        path : str or path-like
            The URDF file.  The root link is the base frame, fixed.
        sensor_frame : str, default "ft_sensor"
            The name of the link (or joint) that is the sensor frame.
        gravity : float, default 9.80665
            The magnitude of gravity (m/s^2), along -z of the base frame.

        Returns
        -------
        Robot

        Raises
        ------
        ftkit.FileFormatError
            If the file is missing, is not well-formed XML, has no
            ``<robot>`` root, is not a valid URDF model, or has joints other
            than revolute, prismatic and fixed ones.
        ValueError
            If `sensor_frame` is not a frame of the model (the message lists
            them).

        See Also
        --------
        Robot.bundled : Load one of the bundled models.

        Examples
        --------
        >>> from ftkit.kinematics import Robot, bundled_urdf
        >>> robot = Robot.from_urdf(bundled_urdf("ur5"), "flange")
        >>> robot.sensor_frame
        'flange'
        """
        try:
            path = Path(os.fspath(path))
        except TypeError:
            raise TypeError(f"path must be a string or path-like, got {path!r}") from None
        if not path.is_file():
            raise FileFormatError(f"URDF file {str(path)!r} does not exist or is not a file")
        try:
            root = ET.parse(path).getroot()
        except ET.ParseError as exc:
            raise FileFormatError(f"URDF file {str(path)!r} is not well-formed XML: {exc}") from exc
        if root.tag != "robot":
            raise FileFormatError(
                f"URDF file {str(path)!r} must have a <robot> root element, got <{root.tag}>"
            )
        try:
            model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise FileFormatError(f"URDF file {str(path)!r} is not a valid URDF model: {exc}") from exc
        problem = _unsupported_joints(model)
        if problem:
            raise FileFormatError(f"URDF file {str(path)!r}: model {problem}")
        robot = cls(model, sensor_frame, gravity=gravity)
        robot.source = path
        logger.debug("loaded %s from %s (nq=%d)", model.name, path, model.nq)
        return robot

    @classmethod
    def bundled(
        cls,
        name: str,
        *,
        sensor_frame: str = "ft_sensor",
        gravity: float = STANDARD_GRAVITY,
    ) -> Robot:
        """Load one of the bundled robot models.

        Parameters
        ----------
        name : str
            ``"rx60"`` or ``"ur5"`` (see
            :func:`~ftkit.kinematics.available_models`).
        sensor_frame : str, default "ft_sensor"
            The sensor frame; the bundled models also have ``"flange"``.
        gravity : float, default 9.80665
            The magnitude of gravity (m/s^2), along -z of the base frame.

        Returns
        -------
        Robot

        Raises
        ------
        ValueError
            If there is no bundled model of that name.

        See Also
        --------
        ftkit.kinematics.bundled_urdf : The URDF file itself.

        Examples
        --------
        >>> from ftkit.kinematics import Robot
        >>> Robot.bundled("ur5").joint_names[:2]
        ('shoulder_pan_joint', 'shoulder_lift_joint')
        """
        return cls.from_urdf(bundled_urdf(name), sensor_frame, gravity=gravity)

    # --------------------------------------------------------------- properties
    @property
    def name(self) -> str:
        """The model's name (the URDF ``<robot name>``)."""
        return self.model.name

    @property
    def nq(self) -> int:
        """The number of joint coordinates."""
        return int(self.model.nq)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The names of the joints, in the order of the joint coordinates."""
        return tuple(self.model.names[1:])

    @property
    def frame_names(self) -> tuple[str, ...]:
        """The names of all frames of the model (links, joints, fixed frames)."""
        return tuple(frame.name for frame in self.model.frames)

    @property
    def lower_limits(self) -> np.ndarray:
        """The lower joint position limits, shape ``(nq,)`` (rad or m)."""
        return np.array(self.model.lowerPositionLimit, dtype=float)

    @property
    def upper_limits(self) -> np.ndarray:
        """The upper joint position limits, shape ``(nq,)`` (rad or m)."""
        return np.array(self.model.upperPositionLimit, dtype=float)

    @property
    def velocity_limits(self) -> np.ndarray:
        """The joint speed limits, shape ``(nq,)`` (rad/s or m/s)."""
        return np.array(self.model.velocityLimit, dtype=float)

    @property
    def effort_limits(self) -> np.ndarray:
        """The joint effort limits, shape ``(nq,)`` (N·m or N)."""
        return np.array(self.model.effortLimit, dtype=float)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nq={self.nq}, sensor_frame={self.sensor_frame!r})"

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["_local"]
        state.pop("_ik_solvers", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._local = threading.local()
        self._ik_solvers = {}
        self._frame_ids = {}

    # --------------------------------------------------------------- kinematics
    def sensor_pose(self, q: Any) -> np.ndarray:
        """Return the sensor frame's pose in the base frame.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).

        Returns
        -------
        T_base_sensor : numpy.ndarray, shape (4, 4) or (n, 4, 4)
            Homogeneous transforms; ``T[:3, :3]`` is ``R_base_sensor`` and
            ``T[:3, 3]`` the sensor origin in the base frame (m).

        Raises
        ------
        ValueError
            If `q` has the wrong shape, is empty or is not finite.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("ur5")
        >>> robot.sensor_pose(np.zeros((3, 6))).shape
        (3, 4, 4)
        """
        return self._evaluate(q, None, None, pin.ReferenceFrame.LOCAL)[0]

    def sensor_twist(self, q: Any, dq: Any, *, reference: str = "local") -> np.ndarray:
        """Return the sensor frame's spatial velocity ``[v, w]``.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).
        dq : array_like, same shape as `q`
            Joint velocities (rad/s or m/s).
        reference : {"local", "local_world_aligned"}, default "local"
            The frame the twist is expressed in: the sensor frame, or a frame
            at the sensor origin with the base frame's axes.

        Returns
        -------
        twist : numpy.ndarray, shape (6,) or (n, 6)
            ``[vx, vy, vz, wx, wy, wz]`` (m/s, rad/s).

        Raises
        ------
        ValueError
            If an input has the wrong shape or is not finite, or `reference`
            is unknown.

        See Also
        --------
        Robot.sensor_state : Pose, twist, acceleration and gravity at once.

        Notes
        -----
        With ``p(t)`` and ``R(t)`` the sensor origin and orientation in the
        base frame and ``[w_b]_x = dR/dt R^T`` the angular velocity in base
        axes, the ``"local"`` twist is ``[R^T dp/dt, R^T w_b]`` and the
        ``"local_world_aligned"`` twist is ``[dp/dt, w_b]``.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("rx60")
        >>> dq = np.array([1.0, 0, 0, 0, 0, 0])  # turn about the vertical axis
        >>> np.round(robot.sensor_twist(np.zeros(6), dq, reference="local_world_aligned"), 3)
        array([-0.049,  0.   ,  0.   ,  0.   ,  0.   ,  1.   ])
        """
        ref = _reference(reference)
        return self._evaluate(q, dq, None, ref)[1]

    def sensor_acceleration(
        self, q: Any, dq: Any, ddq: Any, *, reference: str = "local"
    ) -> np.ndarray:
        """Return the sensor frame's classical acceleration ``[a, alpha]``.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).
        dq : array_like, same shape as `q`
            Joint velocities (rad/s or m/s).
        ddq : array_like, same shape as `q`
            Joint accelerations (rad/s^2 or m/s^2).
        reference : {"local", "local_world_aligned"}, default "local"
            The frame the acceleration is expressed in (see
            :meth:`sensor_twist`).

        Returns
        -------
        acceleration : numpy.ndarray, shape (6,) or (n, 6)
            ``[ax, ay, az, alphax, alphay, alphaz]`` (m/s^2, rad/s^2).

        Raises
        ------
        ValueError
            If an input has the wrong shape or is not finite, or `reference`
            is unknown.

        Notes
        -----
        The classical acceleration is the second time derivative of the
        sensor origin and the derivative of the angular velocity, both taken
        in the base frame: ``"local"`` gives ``[R^T d2p/dt2, R^T dw_b/dt]``
        and ``"local_world_aligned"`` gives ``[d2p/dt2, dw_b/dt]``.  It differs
        from Pinocchio's spatial acceleration by ``w x v`` in its linear part.
        This is the acceleration that loads a payload held by the sensor.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("rx60")
        >>> dq = np.array([1.0, 0, 0, 0, 0, 0])  # centripetal acceleration
        >>> acc = robot.sensor_acceleration(np.zeros(6), dq, np.zeros(6),
        ...                                 reference="local_world_aligned")
        >>> np.round(acc, 3)
        array([ 0.   , -0.049,  0.   ,  0.   ,  0.   ,  0.   ])
        """
        ref = _reference(reference)
        return self._evaluate(q, dq, ddq, ref)[2]

    def gravity_in_sensor(self, q: Any) -> np.ndarray:
        """Return the gravity vector expressed in the sensor frame.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).

        Returns
        -------
        g_sensor : numpy.ndarray, shape (3,) or (n, 3)
            ``R_base_sensor.T @ [0, 0, -g]`` (m/s^2).

        Raises
        ------
        ValueError
            If `q` has the wrong shape, is empty or is not finite.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("rx60")
        >>> np.round(robot.gravity_in_sensor(np.zeros(6)), 5)  # flange facing up
        array([ 0.     ,  0.     , -9.80665])
        """
        return self._gravity(self.sensor_pose(q))

    def sensor_state(
        self,
        q: Any,
        dq: Any = None,
        ddq: Any = None,
        *,
        reference: str = "local",
    ) -> SensorState:
        """Return pose, twist, classical acceleration and gravity of the sensor.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).
        dq : array_like, same shape as `q`, optional
            Joint velocities; zero when omitted.
        ddq : array_like, same shape as `q`, optional
            Joint accelerations; zero when omitted.
        reference : {"local", "local_world_aligned"}, default "local"
            The frame twist and acceleration are expressed in (gravity is
            always expressed in the sensor frame).

        Returns
        -------
        SensorState
            One sample, or a batch when `q` is ``(n, nq)``.

        Raises
        ------
        ValueError
            If an input has the wrong shape or is not finite, the batch sizes
            differ, or `reference` is unknown.

        See Also
        --------
        Robot.sensor_pose, Robot.sensor_twist, Robot.sensor_acceleration,
        Robot.gravity_in_sensor

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("ur5")
        >>> q = robot.random_configuration(10, rng=0)
        >>> state = robot.sensor_state(q, np.zeros_like(q), np.zeros_like(q))
        >>> state.T_base_sensor.shape, state.twist.shape, state.gravity.shape
        ((10, 4, 4), (10, 6), (10, 3))
        """
        ref = _reference(reference)
        if dq is None or ddq is None:
            q_arr, single = self._joint_array(q, "q")
            rest = np.zeros(self.nq) if single else np.zeros_like(q_arr)
            dq = rest if dq is None else dq
            ddq = rest if ddq is None else ddq
        T, twist, acc = self._evaluate(q, dq, ddq, ref)
        return SensorState(T, twist, acc, self._gravity(T))

    # ------------------------------------------------------------ other frames
    def frame_pose(self, q: Any, frame: str | None = None) -> np.ndarray:
        """Return the pose of a model frame in the base frame.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).
        frame : str, optional
            A frame of the model (see :attr:`frame_names`); the sensor frame
            by default.

        Returns
        -------
        T_base_frame : numpy.ndarray, shape (4, 4) or (n, 4, 4)

        Raises
        ------
        ValueError
            If `q` has the wrong shape or is not finite, or `frame` is not a
            frame of the model.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("rx60")
        >>> T = robot.frame_pose(np.zeros(6), "link_3")   # the elbow, arm straight up
        >>> round(float(T[2, 3]), 3)                        # 0.341 + 0.290 m
        0.631
        """
        fid = self._frame_id if frame is None else self._frame_index(frame, "frame")
        return self._evaluate(q, None, None, pin.ReferenceFrame.LOCAL, fid)[0]

    def with_frame(self, name: str, parent: str, T_parent_frame: Any) -> Robot:
        """Return a copy of this robot with one more frame, rigidly on another.

        A tool point (a bat's striking point, a gripper's centre) that the
        URDF does not name becomes a frame that :meth:`frame_pose` and
        :meth:`inverse_kinematics` accept by name.

        Parameters
        ----------
        name : str
            The new frame's name; not one of the model's frames.
        parent : str
            The frame it is fixed to (``"flange"``, ``"ft_sensor"``...).
        T_parent_frame : array_like, shape (4, 4), or pinocchio.SE3
            The new frame's pose in the parent frame (a rigid transform).

        Returns
        -------
        Robot
            A new robot with the same sensor frame, gravity and source; this
            one is unchanged.

        Raises
        ------
        TypeError
            If `name` is not a string.
        ValueError
            If `name` is empty or already a frame, `parent` is not a frame, or
            `T_parent_frame` is not one rigid transform.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> T = np.eye(4); T[2, 3] = 0.1                 # 10 cm along the flange's z
        >>> robot = Robot.bundled("ur5").with_frame("tool", "flange", T)
        >>> q = np.zeros(6)
        >>> offset = robot.frame_pose(q, "tool")[:3, 3] - robot.frame_pose(q, "flange")[:3, 3]
        >>> float(np.linalg.norm(offset))
        0.1
        """
        from ftkit.frames._transforms import check_transform

        if not isinstance(name, str):
            raise TypeError(f"name must be a string, got {name!r}")
        if not name or name in self.frame_names:
            raise ValueError(f"name must be a new, non-empty frame name, got {name!r}")
        pid = self._frame_index(parent, "parent")
        T = check_transform(T_parent_frame, "T_parent_frame")
        if T.shape != (4, 4):
            raise ValueError(f"T_parent_frame must be one pose of shape (4, 4), got shape {T.shape}")
        model = pin.Model(self.model)
        parent_frame = model.frames[pid]
        placement = parent_frame.placement * pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
        model.addFrame(pin.Frame(name, parent_frame.parentJoint, pid, placement, pin.FrameType.OP_FRAME))
        robot = type(self)(model, self.sensor_frame, gravity=self.gravity)
        robot.source = self.source
        return robot

    # ----------------------------------------------------------- inverse kinematics
    def inverse_kinematics(
        self,
        T_base_target: Any,
        q0: Any,
        *,
        frame: str | None = None,
        position_weight: float = 1.0,
        orientation_weight: float = 1.0,
        position_tolerance: float = 1e-6,
        orientation_tolerance: float = 1e-6,
        max_iterations: int = 100,
        max_step: float = 0.5,
        damping: float = 1e-9,
        singular_threshold: float = 1e-2,
        joint_limits: bool = True,
        best_effort: bool = False,
    ) -> Any:
        """Return joint positions that put a frame at a target pose.

        Damped least squares (Levenberg-Marquardt) from the seed `q0`, within
        the joint limits; see :class:`~ftkit.kinematics.IKSolver` for the
        method and the options, which are the same keywords.

        Parameters
        ----------
        T_base_target : array_like, shape (4, 4), or pinocchio.SE3
            The frame's target pose in the base frame (a rigid transform).
        q0 : array_like, shape (nq,)
            The seed: the current configuration, usually (rad or m).
        frame : str, optional
            The frame to place: the sensor frame by default, or any frame of
            the model by name (see :meth:`with_frame` for a tool point).
        position_weight, orientation_weight : float, default 1.0
            Weights of the position (1/m) and orientation (1/rad) errors; a
            zero leaves that part free.
        position_tolerance, orientation_tolerance : float, default 1e-6
            Largest accepted errors (m, rad).
        max_iterations : int, default 100
            Most damped least-squares steps.  A teleoperation loop tracking a
            moving target from its previous solution needs one or two per
            tick: ``max_iterations=3, best_effort=True`` (or
            :meth:`IKSolver.track <ftkit.kinematics.IKSolver.track>`).
        max_step : float, default 0.5
            Largest change of a joint in one step (rad or m).
        damping : float, default 1e-9
            Floor of the adaptive damping.
        singular_threshold : float, default 1e-2
            Smallest singular value of the weighted Jacobian below which a
            pose counts as near-singular (more damping, flagged).
        joint_limits : bool, default True
            Keep the joints within their position limits.
        best_effort : bool, default False
            Return the best configuration reached, flagged
            ``converged=False``, instead of raising when the target is not
            reached.

        Returns
        -------
        IKResult
            ``q``, ``converged``, ``iterations``, ``position_error`` (m),
            ``orientation_error`` (rad), ``joints_at_limit``, ``singular``,
            ``min_singular_value``.

        Raises
        ------
        ValueError
            If `T_base_target` is not one finite rigid transform, `q0` has
            the wrong length or is not finite, or an option is out of range
            (each message names the parameter).
        ftkit.errors.IKError
            If the target is not reached (out of reach, a joint limit, a
            singularity, too few iterations) and `best_effort` is False; its
            ``result`` holds the best configuration reached.

        See Also
        --------
        IKSolver : The solver, built once for a control loop.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("ur5")
        >>> q_true = np.array([0.3, -1.2, 1.5, -1.8, -1.5, 0.4])
        >>> T = robot.sensor_pose(q_true)
        >>> result = robot.inverse_kinematics(T, q_true + 0.1)
        >>> result.converged, bool(np.allclose(robot.sensor_pose(result.q), T, atol=1e-6))
        (True, True)
        >>> far = T.copy(); far[:3, 3] = [2.0, 0.0, 0.5]    # beyond the arm's reach
        >>> robot.inverse_kinematics(far, q_true, best_effort=True).converged
        False
        """
        options = (
            frame, position_weight, orientation_weight, position_tolerance, orientation_tolerance,
            max_iterations, max_step, damping, singular_threshold, joint_limits,
        )
        try:
            solver = self._ik_solvers.get(options)
        except TypeError:  # an unhashable option: let the solver's checks name it
            solver, options = None, None
        if solver is None:
            from ftkit.kinematics._ik import IKSolver

            solver = IKSolver(
                self, frame=frame, position_weight=position_weight,
                orientation_weight=orientation_weight, position_tolerance=position_tolerance,
                orientation_tolerance=orientation_tolerance, max_iterations=max_iterations,
                max_step=max_step, damping=damping, singular_threshold=singular_threshold,
                joint_limits=joint_limits,
            )
            if options is not None:
                if len(self._ik_solvers) >= 16:
                    self._ik_solvers.pop(next(iter(self._ik_solvers)))
                self._ik_solvers[options] = solver
        if not isinstance(best_effort, (bool, np.bool_)):
            raise TypeError(f"best_effort must be True or False, got {best_effort!r}")
        return solver.solve(T_base_target, q0, best_effort=bool(best_effort))

    # ------------------------------------------------------------ configurations
    def random_configuration(
        self, n: int | None = None, *, rng: int | np.random.Generator | None = None
    ) -> np.ndarray:
        """Draw joint positions uniformly within the position limits.

        Parameters
        ----------
        n : int, optional
            The number of configurations; one ``(nq,)`` array when omitted.
        rng : int or numpy.random.Generator, optional
            The random generator, or a seed for :func:`numpy.random.default_rng`.

        Returns
        -------
        q : numpy.ndarray, shape (nq,) or (n, nq)

        Raises
        ------
        TypeError
            If `n` is not an integer or `rng` is not a seed or a Generator.
        ValueError
            If `n` is less than 1, or a joint's limits are not finite.

        Examples
        --------
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("rx60")
        >>> q = robot.random_configuration(100, rng=1)
        >>> q.shape, bool(robot.within_limits(q).all())
        ((100, 6), True)
        """
        size = None if n is None else check_integer(n, "n", minimum=1)
        lower, upper = self.lower_limits, self.upper_limits
        unbounded = ~(np.isfinite(lower) & np.isfinite(upper))
        if unbounded.any():
            names = [self.joint_names[i] for i in np.flatnonzero(unbounded)]
            raise ValueError(f"joint limits must be finite to sample them; not so for {names}")
        generator = _generator(rng)
        shape = (self.nq,) if size is None else (size, self.nq)
        return lower + (upper - lower) * generator.random(shape)

    def within_limits(self, q: Any) -> bool | np.ndarray:
        """Tell whether joint positions are within the position limits.

        Parameters
        ----------
        q : array_like, shape (nq,) or (n, nq)
            Joint positions (rad or m).

        Returns
        -------
        bool or numpy.ndarray of bool, shape (n,)
            True where every coordinate lies in ``[lower, upper]``.

        Raises
        ------
        ValueError
            If `q` has the wrong shape, is empty or is not finite.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.kinematics import Robot
        >>> robot = Robot.bundled("rx60")
        >>> robot.within_limits(np.zeros(6)), robot.within_limits(np.full(6, 3.0))
        (True, False)
        """
        q2, single = self._joint_array(q, "q")
        lower, upper = self.model.lowerPositionLimit, self.model.upperPositionLimit
        inside = np.all((q2 >= lower) & (q2 <= upper), axis=1)
        return bool(inside[0]) if single else inside

    # ------------------------------------------------------------------ private
    def _frame_index(self, name: Any, param: str) -> int:
        """The index of frame `name`, or a ValueError naming `param` and listing the frames."""
        fid = self._frame_ids.get(name) if type(name) is str else None
        if fid is not None:
            return fid
        if isinstance(name, str) and self.model.existFrame(name):
            fid = self._frame_ids[str(name)] = int(self.model.getFrameId(name))
            return fid
        raise ValueError(
            f"{param} must be one of the model's frames ({', '.join(self.frame_names)}), got {name!r}"
        )

    def _data(self) -> pin.Data:
        data = getattr(self._local, "data", None)
        if data is None:
            data = self.model.createData()
            self._local.data = data
        return data

    def _joint_array(self, value: Any, name: str) -> tuple[np.ndarray, bool]:
        arr = check_array(value, name, ndim=(1, 2))
        if arr.shape[-1] != self.nq:
            raise ValueError(f"{name} must have shape ({self.nq},) or (n, {self.nq}), got {arr.shape}")
        if arr.ndim == 2 and arr.shape[0] == 0:
            raise ValueError(f"{name} must hold at least one sample, got shape {arr.shape}")
        single = arr.ndim == 1
        return (arr[None, :] if single else arr), single

    def _companion(self, value: Any, name: str, q_shape: tuple[int, ...]) -> np.ndarray:
        arr = check_array(value, name, ndim=(1, 2))
        if arr.shape != q_shape:
            raise ValueError(f"{name} must have the shape of q, {q_shape}, got {arr.shape}")
        return arr.reshape(-1, self.nq)

    def _single_joint(self, value: Any) -> np.ndarray | None:
        """`value` if it is one finite float64 ``(nq,)`` array, else None (general path)."""
        if type(value) is not np.ndarray or value.shape != (self.nq,) or value.dtype != np.float64:
            return None
        return value if math.isfinite(sum(value.tolist())) else None

    def _evaluate(
        self, q: Any, dq: Any, ddq: Any, ref: pin.ReferenceFrame, fid: int | None = None
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        # Fast path for the 1 kHz loop: one sample of checked float64 arrays
        # goes straight to Pinocchio, without the batch machinery.
        q1 = self._single_joint(q)
        if q1 is not None:
            dq1 = None if dq is None else self._single_joint(dq)
            ddq1 = None if ddq is None else self._single_joint(ddq)
            if (dq is None or dq1 is not None) and (ddq is None or ddq1 is not None) and (
                ddq1 is None or dq1 is not None
            ):
                return self._evaluate_single(q1, dq1, ddq1, ref, fid)
        q2, single = self._joint_array(q, "q")
        q_shape = (self.nq,) if single else q2.shape
        dq2 = None if dq is None else self._companion(dq, "dq", q_shape)
        ddq2 = None if ddq is None else self._companion(ddq, "ddq", q_shape)
        model, data = self.model, self._data()
        fid = self._frame_id if fid is None else fid
        n = q2.shape[0]
        T = np.empty((n, 4, 4))
        twist = None if dq2 is None else np.empty((n, 6))
        acc = None if ddq2 is None else np.empty((n, 6))
        for i in range(n):
            if dq2 is None:
                pin.forwardKinematics(model, data, q2[i])
            elif ddq2 is None:
                pin.forwardKinematics(model, data, q2[i], dq2[i])
            else:
                pin.forwardKinematics(model, data, q2[i], dq2[i], ddq2[i])
            T[i] = pin.updateFramePlacement(model, data, fid).homogeneous
            if twist is not None:
                twist[i] = pin.getFrameVelocity(model, data, fid, ref).vector
            if acc is not None:
                acc[i] = pin.getFrameClassicalAcceleration(model, data, fid, ref).vector
        if single:
            return T[0], None if twist is None else twist[0], None if acc is None else acc[0]
        return T, twist, acc

    def _evaluate_single(
        self,
        q: np.ndarray,
        dq: np.ndarray | None,
        ddq: np.ndarray | None,
        ref: pin.ReferenceFrame,
        fid: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        model, data = self.model, self._data()
        fid = self._frame_id if fid is None else fid
        if dq is None:
            pin.forwardKinematics(model, data, q)
        elif ddq is None:
            pin.forwardKinematics(model, data, q, dq)
        else:
            pin.forwardKinematics(model, data, q, dq, ddq)
        T = np.array(pin.updateFramePlacement(model, data, fid).homogeneous)
        twist = None if dq is None else np.array(pin.getFrameVelocity(model, data, fid, ref).vector)
        acc = (
            None
            if ddq is None
            else np.array(pin.getFrameClassicalAcceleration(model, data, fid, ref).vector)
        )
        return T, twist, acc

    def _gravity(self, T_base_sensor: np.ndarray) -> np.ndarray:
        # g_sensor = R^T g_base, for one pose or a batch.
        if T_base_sensor.ndim == 2:
            return self._g_base @ T_base_sensor[:3, :3]  # the same sum, cheaper for one pose
        return np.einsum("...ji,j->...i", T_base_sensor[..., :3, :3], self._g_base)


def _unsupported_joints(model: pin.Model) -> str:
    """Describe the joints whose configuration is not a plain vector, or ''."""
    bad = [
        f"{name} ({joint.shortname()})"
        for name, joint in zip(model.names[1:], model.joints[1:])
        if joint.nq != joint.nv
    ]
    if not bad:
        return ""
    return (
        "must have only revolute, prismatic and fixed joints (nq == nv); "
        f"unsupported: {', '.join(bad)}"
    )


def _reference(reference: Any) -> pin.ReferenceFrame:
    key = reference.lower() if isinstance(reference, str) else None
    if key not in _REFERENCES:
        raise ValueError(
            f"reference must be one of {', '.join(map(repr, _REFERENCES))}, got {reference!r}"
        )
    return _REFERENCES[key]


def _generator(rng: Any) -> np.random.Generator:
    accepted = (int, np.integer, np.random.Generator, np.random.SeedSequence)
    if isinstance(rng, (bool, np.bool_)) or not (rng is None or isinstance(rng, accepted)):
        raise TypeError(f"rng must be None, an int seed or a numpy.random.Generator, got {rng!r}")
    try:
        return np.random.default_rng(rng)
    except ValueError as exc:
        raise ValueError(f"rng must be a non-negative seed, got {rng!r}") from exc
