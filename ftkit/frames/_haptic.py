"""The bilateral mapping between a robot and a haptic device.

Robot to operator: the external wrench sensed at the robot's tool, in the
robot base frame, becomes a force (and torque) rendered at the device's
handle, in the device frame: rotated, scaled, saturated, rate-limited, and
zeroed when the data are stale or corrupt.

Operator to robot: the handle's pose becomes the robot's target pose, by
scaled increments about an anchor, with a clutch for indexing.
"""

from __future__ import annotations

import logging
import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftkit.validation import check_finite_scalar, check_positive
from ftkit.frames._transforms import _single_pose_rows, check_transform

__all__ = ["HapticMapping", "HapticRendering"]

logger = logging.getLogger(__name__)

# Relative shrink applied when rounding leaves a saturated vector a hair above
# its limit, so that the limit holds exactly in floating point.
_SHRINK = 1.0 - 4.0 * np.finfo(np.float64).eps


@dataclass(frozen=True)
class HapticRendering:
    """What :meth:`HapticMapping.render` sends to the device.

    Attributes
    ----------
    force : numpy.ndarray, shape (3,)
        Force to render at the handle, in the haptic frame (N).
    torque : numpy.ndarray, shape (3,)
        Torque to render at the handle, in the haptic frame (N·m).
    saturated : bool
        The force or the torque was cut to its limit.
    rate_limited : bool
        The force or the torque was slowed by its rate limit.
    stale : bool
        The wrench was not fresh: older than the watchdog allows, or stamped
        in the future (see `future`); zero is rendered.
    invalid : bool
        The wrench or its timestamp was not finite, or the rendering clock
        went back (a broken clock); zero is rendered.
    future : bool
        The wrench was stamped later than `now` by more than the mapping's
        `future_tolerance_s` (a broken clock); `stale` is set too.
    """

    force: np.ndarray
    torque: np.ndarray
    saturated: bool = False
    rate_limited: bool = False
    stale: bool = False
    invalid: bool = False
    future: bool = False


def _norm(v: np.ndarray) -> float:
    return math.sqrt(float(v @ v))


def _clamp_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Return `v`, scaled down if needed so that ``norm(v) <= limit`` holds in floating point.

    `v` is finite with a norm within a few ulps of `limit` or below it; a
    non-finite norm (which the callers rule out) gives zero rather than a guess.
    """
    length = _norm(v)
    if length <= limit:
        return v
    if not math.isfinite(length):
        return np.zeros_like(v)
    v = v * (limit / length)
    for _ in range(8):  # rounding can leave a few ulps too many
        if _norm(v) <= limit:
            return v
        v = v * _SHRINK
    return v * 0.5


# The per-sample arithmetic of HapticMapping.render runs on Python floats: a
# handful of scalar operations cost less than creating numpy temporaries.
# The last word on the limit stays with numpy: a result whose norm comes
# within _NEAR of its limit goes through _clamp_norm, so that
# ``np.linalg.norm(out) <= limit`` holds exactly whatever rounding the two
# norms make.
_NEAR = 1.0 - 1e-9


def _map_vector(
    R: tuple[tuple[float, ...], ...], v: list[float], scale: float, limit: float
) -> tuple[list[float], bool]:
    """Return ``scale R v`` saturated to norm `limit`, and whether it was saturated.

    Works for every finite `v`, however large: the vector is normalised by its
    largest entry before anything is multiplied, so nothing overflows.  The
    result may exceed `limit` by rounding; :func:`_finish` settles that.
    """
    if scale == 0.0:
        return [0.0, 0.0, 0.0], False
    x, y, z = v
    largest = max(abs(x), abs(y), abs(z))
    if largest == 0.0:
        return [0.0, 0.0, 0.0], False
    x, y, z = x / largest, y / largest, z / largest
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    d0 = r00 * x + r01 * y + r02 * z
    d1 = r10 * x + r11 * y + r12 * z
    d2 = r20 * x + r21 * y + r22 * z
    length = math.hypot(d0, d1, d2)
    gain = scale * largest  # Python floats: overflow gives inf, silently
    saturated = not gain * length <= limit
    k = limit / length if saturated else gain
    return [d0 * k, d1 * k, d2 * k], saturated


def _finish(v: list[float], limit: float) -> np.ndarray:
    """`v` as an array, guaranteed within `limit` by the numpy norm."""
    out = np.array(v)
    if math.hypot(*v) >= limit * _NEAR:
        out = _clamp_norm(out, limit)
    return out


def _limit_rate(target: list[float], previous: list[float], max_step: float) -> tuple[list[float], bool]:
    """Move from `previous` towards `target` by at most `max_step` (in norm)."""
    s0, s1, s2 = target[0] - previous[0], target[1] - previous[1], target[2] - previous[2]
    length = math.hypot(s0, s1, s2)
    if length <= max_step:
        return target, False
    k = max_step / length
    return [previous[0] + s0 * k, previous[1] + s1 * k, previous[2] + s2 * k], True


def _rotation_power(R: np.ndarray, power: float) -> np.ndarray:
    """``exp(power log R)``: the rotation about `R`'s axis by `power` times its angle.

    The angle of `R` is taken in ``[0, π]``.  The axis comes from the
    antisymmetric part of `R` (``sin θ a``) while ``θ <= π/2``, and from its
    symmetric part (``cos θ 1 + (1 - cos θ) a aᵀ``) beyond, where the first
    vanishes; so it is accurate to rounding at every angle.  Python floats,
    no :class:`scipy.spatial.transform.Rotation` object per call.
    """
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    vx, vy, vz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # sin θ · axis
    sin = math.hypot(vx, vy, vz)
    cos = 0.5 * (r00 + r11 + r22 - 1.0)
    angle = math.atan2(sin, cos)
    if sin == 0.0 and cos > 0.0:
        return np.eye(3)
    if cos >= 0.0:
        ax, ay, az = vx / sin, vy / sin, vz / sin
    else:
        # a aᵀ = (sym(R) - cos 1) / (1 - cos): take the column of the largest diagonal entry.
        k = 1.0 - cos
        sym = (
            (r00 - cos, 0.5 * (r01 + r10), 0.5 * (r02 + r20)),
            (0.5 * (r01 + r10), r11 - cos, 0.5 * (r12 + r21)),
            (0.5 * (r02 + r20), 0.5 * (r12 + r21), r22 - cos),
        )
        i = max(range(3), key=lambda j: sym[j][j])
        ai = math.sqrt(max(sym[i][i], 0.0) / k)
        ax, ay, az = (sym[i][j] / (k * ai) for j in range(3))
        if ax * vx + ay * vy + az * vz < 0.0:  # sin θ >= 0: the axis points along v
            ax, ay, az = -ax, -ay, -az
        norm = math.hypot(ax, ay, az)
        ax, ay, az = ax / norm, ay / norm, az / norm
    theta = power * angle
    c, s_, t = math.cos(theta), math.sin(theta), 1.0 - math.cos(theta)
    return np.array(
        [
            [c + t * ax * ax, t * ax * ay - s_ * az, t * ax * az + s_ * ay],
            [t * ax * ay + s_ * az, c + t * ay * ay, t * ay * az - s_ * ax],
            [t * ax * az - s_ * ay, t * ay * az + s_ * ax, c + t * az * az],
        ]
    )


def _optional_positive(value: Any, name: str) -> float | None:
    return None if value is None else check_positive(value, name)


class HapticMapping:
    """Map robot wrenches to haptic forces, and haptic poses to robot targets.

    Parameters
    ----------
    T_haptic_base : array_like, shape (4, 4), or pinocchio.SE3
        The robot base frame's pose in the haptic device's frame: how the
        device is mounted with respect to the robot.  Only its rotation is
        used (see Notes).
    force_scale : float
        Rendered force per newton sensed at the robot (>= 0; 0 renders no
        force).
    max_force : float, default 20.0
        Largest force norm ever rendered (N, > 0).
    torque_scale : float, default 0.0
        Rendered torque per N·m sensed (>= 0).  The default renders no torque,
        for devices with three actuated axes.
    max_torque : float, default 1.0
        Largest torque norm ever rendered (N·m, > 0).
    position_scale : float, default 1.0
        Robot displacement per metre of handle displacement (> 0).
    rotation_scale : float, default 1.0
        Robot rotation angle per radian of handle rotation (>= 0; 0 keeps
        the robot's orientation fixed).
    max_force_rate : float or None, default None
        Largest change of the rendered force per second (N/s, > 0), or no
        limit.
    max_torque_rate : float or None, default None
        Largest change of the rendered torque per second (N·m/s, > 0), or no
        limit.
    watchdog_s : float, default 0.05
        Oldest wrench that is still rendered (s, > 0); older data render zero.
    future_tolerance_s : float, default 0.005
        How far a wrench's timestamp may lie after the rendering time `now`
        (s, >= 0; the jitter between two clocks); a later one is not fresh
        and renders zero.  The rendering time itself may go back by as much
        (the rate limits then hold); further back is a fault.

    Raises
    ------
    ValueError
        If a scale is negative, a limit is not positive, or `T_haptic_base`
        is not a rigid transform (the message names the parameter).
    TypeError
        If an option is not a real number.

    See Also
    --------
    HapticRendering : What :meth:`render` returns.
    ftkit.frames.transform_wrench : The full change of frame of a wrench.

    Notes
    -----
    **Force rendering.**  With ``R = R_haptic_base`` the rotation of
    `T_haptic_base`, an external wrench ``[f, t]`` in base axes renders

    .. math::

        f_h = \\mathrm{sat}_{F}(k_f R f), \\qquad
        \\tau_h = \\mathrm{sat}_{T}(k_t R \\tau), \\qquad
        \\mathrm{sat}_L(x) = x \\min(1, L / \\lVert x \\rVert),

    then, when a rate limit ``r`` is set, each output moves from the previous
    one by at most ``r Δt`` in norm, with ``Δt`` the time between renderings.
    Saturation by norm keeps the direction; the output lies between two
    vectors inside the ball, so the limit holds after rate limiting as well.
    Non-finite wrenches or timestamps render zero and are counted in
    :attr:`n_invalid`; wrenches older than `watchdog_s` render zero and are
    counted in :attr:`n_stale`.  A wrench stamped more than
    `future_tolerance_s` after `now` is not fresh either (a clock is
    broken, and a sample from the future would stay "fresh" for as long as
    the clocks disagree): it renders zero, is flagged ``stale`` and
    ``future``, and is counted in :attr:`n_stale` and in :attr:`n_future`.
    A rendering time `now` that goes back by more than `future_tolerance_s`
    renders zero and is counted in :attr:`n_invalid` (the rate limits would
    otherwise hold the last force for as long as the clock stays behind);
    the rate limits then start afresh from it.  Zero is rendered at once,
    bypassing the rate limit: on a fault the device lets go.

    **Why the torque only rotates.**  The dual adjoint of
    :func:`~ftkit.frames.transform_wrench` adds ``p × f`` to the torque: the
    moment of the force about another point, here the haptic frame's origin.
    But the device renders its force *at the handle*, and teleoperation pairs
    points, not frame origins: the handle stands for the robot's tool point.
    The force and the moment about the tool point are therefore rendered as
    the force and the moment about the handle, which only changes their axes.
    The offset between the two frames' origins is a mounting choice with no
    lever behind it; adding ``p × f`` would make the operator feel a torque
    that grows with that arbitrary distance.  So the wrench must be referred
    to the tool point (base axes, torque about the tool point: move it with
    :func:`~ftkit.frames.wrench_about_point` if needed).

    **Pose mapping.**  After :meth:`reset`, with anchors ``(p_r0, R_r0)`` for
    the robot and ``(p_h0, R_h0)`` for the handle, a handle pose ``(p_h, R_h)``
    commands

    .. math::

        p_t = p_{r0} + s_p R^T (p_h - p_{h0}), \\qquad
        R_t = \\exp\\big(s_r \\log(R^T R_h R_{h0}^T R)\\big) R_{r0},

    increments expressed in the robot base, and rotations about base-fixed
    axes as the operator sees them.  While the clutch is held the target
    stays; on release both anchors move to the current poses (indexing), so
    the target never jumps.  A handle rotation beyond π from its anchor wraps
    around when `rotation_scale` differs from 1: index with the clutch first.

    Examples
    --------
    >>> import numpy as np
    >>> mapping = HapticMapping(np.eye(4), force_scale=0.5, max_force=5.0)
    >>> out = mapping.render([30.0, 0.0, 0.0, 0.0, 0.0, 0.0], t=0.0)
    >>> out.force, out.saturated
    (array([5., 0., 0.]), True)
    >>> mapping.reset(np.eye(4), np.eye(4))
    >>> T_haptic_handle = np.eye(4)
    >>> T_haptic_handle[:3, 3] = [0.01, 0.0, 0.0]
    >>> mapping.command(T_haptic_handle, clutch=False)[:3, 3]
    array([0.01, 0.  , 0.  ])
    """

    def __init__(
        self,
        T_haptic_base: Any,
        *,
        force_scale: float,
        max_force: float = 20.0,
        torque_scale: float = 0.0,
        max_torque: float = 1.0,
        position_scale: float = 1.0,
        rotation_scale: float = 1.0,
        max_force_rate: float | None = None,
        max_torque_rate: float | None = None,
        watchdog_s: float = 0.05,
        future_tolerance_s: float = 0.005,
    ) -> None:
        T = check_transform(T_haptic_base, "T_haptic_base")
        if T.ndim != 2:
            raise ValueError(f"T_haptic_base must be one pose of shape (4, 4), got {T.shape}")
        self._T_haptic_base = np.array(T)
        self._R_haptic_base = self._T_haptic_base[:3, :3].copy()
        self._R_base_haptic = self._R_haptic_base.T.copy()
        # Validated once here; render() uses these Python floats per sample.
        self._R_rows = tuple(tuple(row) for row in self._R_haptic_base.tolist())
        self._force_scale = check_positive(force_scale, "force_scale", allow_zero=True)
        self._max_force = check_positive(max_force, "max_force")
        self._torque_scale = check_positive(torque_scale, "torque_scale", allow_zero=True)
        self._max_torque = check_positive(max_torque, "max_torque")
        self._position_scale = check_positive(position_scale, "position_scale")
        self._rotation_scale = check_positive(rotation_scale, "rotation_scale", allow_zero=True)
        self._max_force_rate = _optional_positive(max_force_rate, "max_force_rate")
        self._max_torque_rate = _optional_positive(max_torque_rate, "max_torque_rate")
        self._watchdog_s = check_positive(watchdog_s, "watchdog_s")
        self._future_tolerance_s = check_positive(future_tolerance_s, "future_tolerance_s", allow_zero=True)
        self._clear()

    # -- configuration, read-only ------------------------------------------

    @property
    def T_haptic_base(self) -> np.ndarray:
        """The base frame's pose in the haptic frame (a copy)."""
        return self._T_haptic_base.copy()

    @property
    def force_scale(self) -> float:
        """Rendered newtons per sensed newton."""
        return self._force_scale

    @property
    def max_force(self) -> float:
        """Largest rendered force norm (N)."""
        return self._max_force

    @property
    def torque_scale(self) -> float:
        """Rendered N·m per sensed N·m."""
        return self._torque_scale

    @property
    def max_torque(self) -> float:
        """Largest rendered torque norm (N·m)."""
        return self._max_torque

    @property
    def position_scale(self) -> float:
        """Robot metres per handle metre."""
        return self._position_scale

    @property
    def rotation_scale(self) -> float:
        """Robot radians per handle radian."""
        return self._rotation_scale

    @property
    def max_force_rate(self) -> float | None:
        """Largest change of rendered force per second (N/s), or None."""
        return self._max_force_rate

    @property
    def max_torque_rate(self) -> float | None:
        """Largest change of rendered torque per second (N·m/s), or None."""
        return self._max_torque_rate

    @property
    def watchdog_s(self) -> float:
        """Oldest wrench still rendered (s)."""
        return self._watchdog_s

    @property
    def future_tolerance_s(self) -> float:
        """How far after `now` a wrench may be stamped and still be rendered (s)."""
        return self._future_tolerance_s

    # -- state ----------------------------------------------------------------

    @property
    def n_saturated(self) -> int:
        """Renderings whose force or torque was cut to its limit."""
        return self._n_saturated

    @property
    def n_rate_limited(self) -> int:
        """Renderings slowed by a rate limit."""
        return self._n_rate_limited

    @property
    def n_invalid(self) -> int:
        """Renderings of a non-finite wrench or timestamp (zero rendered)."""
        return self._n_invalid

    @property
    def n_stale(self) -> int:
        """Renderings of a wrench that was not fresh (zero rendered); :attr:`n_future` included."""
        return self._n_stale

    @property
    def n_future(self) -> int:
        """Renderings of a wrench stamped in the future beyond `future_tolerance_s` (zero rendered)."""
        return self._n_future

    @property
    def n_invalid_commands(self) -> int:
        """Handle poses whose target would not be finite (the target held)."""
        return self._n_invalid_commands

    @property
    def clutched(self) -> bool:
        """Whether the last :meth:`command` had the clutch held."""
        return self._clutched

    @property
    def target(self) -> np.ndarray | None:
        """The last commanded robot target ``T_base_target``, or None before :meth:`reset`."""
        return None if self._target is None else self._target.copy()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(force_scale={self._force_scale!r}, "
            f"max_force={self._max_force!r}, torque_scale={self._torque_scale!r}, "
            f"max_torque={self._max_torque!r}, position_scale={self._position_scale!r}, "
            f"rotation_scale={self._rotation_scale!r}, max_force_rate={self._max_force_rate!r}, "
            f"max_torque_rate={self._max_torque_rate!r}, watchdog_s={self._watchdog_s!r}, "
            f"future_tolerance_s={self._future_tolerance_s!r})"
        )

    def _clear(self) -> None:
        self._last_force = np.zeros(3)
        self._last_torque = np.zeros(3)
        self._last_now: float | None = None
        self._fault: str | None = None
        self._n_saturated = 0
        self._n_rate_limited = 0
        self._n_invalid = 0
        self._n_stale = 0
        self._n_future = 0
        self._n_invalid_commands = 0
        self._anchor_base: np.ndarray | None = None
        self._anchor_haptic: np.ndarray | None = None
        self._target: np.ndarray | None = None
        self._clutched = False

    def reset(self, T_base_robot_start: Any, T_haptic_handle_start: Any) -> None:
        """Anchor the robot and the handle, and forget all past renderings.

        Parameters
        ----------
        T_base_robot_start : array_like, shape (4, 4), or pinocchio.SE3
            The robot's current pose (tool frame in the base frame).
        T_haptic_handle_start : array_like, shape (4, 4), or pinocchio.SE3
            The handle's current pose in the haptic frame.

        Raises
        ------
        ValueError
            If a pose is not one rigid transform.

        Notes
        -----
        The counters, the rate limiter's memory (the next rendering starts
        from zero force) and the clutch state are cleared as well.
        """
        T_robot = self._one_pose(T_base_robot_start, "T_base_robot_start")
        T_handle = self._one_pose(T_haptic_handle_start, "T_haptic_handle_start")
        self._clear()
        self._anchor_base = T_robot.copy()
        self._anchor_haptic = T_handle.copy()
        self._target = T_robot.copy()

    def reanchor(self, T_base_robot: Any, T_haptic_handle: Any) -> None:
        """Anchor the robot and the handle again, leaving the force rendering alone.

        What a teleoperation loop calls when the operator re-engages (after
        the dead-man, a fault or a policy's turn): the motion restarts from
        the robot's and the handle's current poses, so nothing jumps, while
        the rendering keeps its rate limiter's memory and its counters, so the
        force the operator feels does not dip to zero and ramp up again.
        The clutch is released.

        Parameters
        ----------
        T_base_robot : array_like, shape (4, 4), or pinocchio.SE3
            The robot's current pose (tool frame in the base frame).
        T_haptic_handle : array_like, shape (4, 4), or pinocchio.SE3
            The handle's current pose in the haptic frame.

        Raises
        ------
        ValueError
            If a pose is not one rigid transform (the anchors are then left
            as they were).

        See Also
        --------
        reset : anchor and forget every past rendering.

        Examples
        --------
        >>> import numpy as np
        >>> from ftkit.frames import HapticMapping
        >>> mapping = HapticMapping(np.eye(4), force_scale=1.0, max_force=20.0, max_force_rate=1000.0)
        >>> mapping.reset(np.eye(4), np.eye(4))
        >>> _ = mapping.render([10.0, 0, 0, 0, 0, 0], t=0.0, now=0.0)
        >>> f1 = mapping.render([10.0, 0, 0, 0, 0, 0], t=0.01, now=0.01).force
        >>> T_robot = np.eye(4); T_robot[:3, 3] = [0.4, 0.0, 0.3]
        >>> mapping.reanchor(T_robot, np.eye(4))
        >>> mapping.command(np.eye(4), clutch=False)[:3, 3]           # no jump
        array([0.4, 0. , 0.3])
        >>> f2 = mapping.render([10.0, 0, 0, 0, 0, 0], t=0.02, now=0.02).force
        >>> bool(f2[0] >= f1[0])                                       # no dip in the force
        True
        """
        T_robot = self._one_pose(T_base_robot, "T_base_robot")
        T_handle = self._one_pose(T_haptic_handle, "T_haptic_handle")
        self._anchor_base = T_robot.copy()
        self._anchor_haptic = T_handle.copy()
        self._target = T_robot.copy()
        self._clutched = False

    @staticmethod
    def _one_pose(T: Any, name: str) -> np.ndarray:
        if type(T) is np.ndarray and _single_pose_rows(T) is not None:
            return T  # one float64 rigid pose, as check_transform returns it, without its general checks
        arr = check_transform(T, name)
        if arr.ndim != 2:
            raise ValueError(f"{name} must be one pose of shape (4, 4), got {arr.shape}")
        return arr

    # -- robot -> operator --------------------------------------------------

    def render(self, wrench_base: Any, *, t: float, now: float | None = None) -> HapticRendering:
        """Return the force and torque to render for one external wrench.

        Parameters
        ----------
        wrench_base : array_like, shape (6,)
            External wrench ``[Fx, Fy, Fz, Tx, Ty, Tz]`` in base axes, torque
            about the tool point (N, N·m).  Non-finite entries are a fault,
            not an error: zero is rendered.
        t : float
            When the wrench was measured (s).
        now : float, optional
            When it is rendered (s, same clock as `t`); defaults to `t`, which
            vouches that the sample is fresh.  The sample is fresh when
            ``-future_tolerance_s <= now - t <= watchdog_s``; the rate limits
            use the time since the previous rendering's `now` (none elapses
            when it goes back by up to `future_tolerance_s`; further back is
            a fault).

        Returns
        -------
        HapticRendering
            Force and torque in the haptic frame, with what happened to them.

        Raises
        ------
        ValueError
            If `wrench_base` does not have shape ``(6,)`` or `now` is not
            finite.
        TypeError
            If `wrench_base` is not numeric, or `t` or `now` is not a real
            number.

        Examples
        --------
        A sample stamped 20 ms after the rendering time is not fresh:

        >>> import numpy as np
        >>> mapping = HapticMapping(np.eye(4), force_scale=1.0)
        >>> out = mapping.render([5.0, 0, 0, 0, 0, 0], t=100.02, now=100.0)
        >>> out.force, out.stale, out.future, mapping.n_future
        (array([0., 0., 0.]), True, True, 1)

        Notes
        -----
        With a rate limit set, the first rendering after construction or
        :meth:`reset` is zero (no time has elapsed) and the force then ramps
        up.
        """
        if type(wrench_base) is np.ndarray and wrench_base.dtype == np.float64:
            wrench = wrench_base
        else:
            try:
                wrench = np.asarray(wrench_base, dtype=np.float64)
            except OverflowError:  # an integer beyond float64: not finite (rendered as a fault)
                wrench = np.full(len(wrench_base), np.inf)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"wrench_base must be numeric, got {wrench_base!r}") from exc
        if wrench.shape != (6,):
            raise ValueError(f"wrench_base must have shape (6,), got {wrench.shape}")
        if type(t) is not float and (isinstance(t, (bool, np.bool_)) or not isinstance(t, numbers.Real)):
            raise TypeError(f"t must be a real number, got {t!r}")
        try:
            t = float(t)
        except OverflowError:
            t = math.inf
        try:
            now = t if now is None else (now if type(now) is float and math.isfinite(now)
                                         else check_finite_scalar(now, "now"))
        except OverflowError:
            raise ValueError(f"now must be finite, got {now!r:.60}") from None
        last = self._last_now
        # The rendering clock going back beyond the tolerance is a fault; the rate limits restart from it.
        back = last is not None and now < last - self._future_tolerance_s
        dt = 0.0 if (last is None or not math.isfinite(now)) else max(0.0, now - last)
        if math.isfinite(now):
            self._last_now = now if (last is None or back) else max(now, last)

        values = wrench.tolist()
        if not (all(map(math.isfinite, values)) and math.isfinite(t)):
            self._n_invalid += 1
            return self._fail("invalid", HapticRendering(np.zeros(3), np.zeros(3), invalid=True))
        if back:
            self._n_invalid += 1
            return self._fail(
                "stamped on a clock that went back", HapticRendering(np.zeros(3), np.zeros(3), invalid=True)
            )
        age = now - t
        if age > self._watchdog_s:
            self._n_stale += 1
            return self._fail("stale", HapticRendering(np.zeros(3), np.zeros(3), stale=True))
        if age < -self._future_tolerance_s:
            self._n_stale += 1
            self._n_future += 1
            return self._fail(
                "stamped in the future", HapticRendering(np.zeros(3), np.zeros(3), stale=True, future=True)
            )
        if self._fault is not None:
            logger.info("wrench data are valid and fresh again: rendering resumes")
            self._fault = None

        R = self._R_rows
        force3, force_saturated = _map_vector(R, values[:3], self._force_scale, self._max_force)
        torque3, torque_saturated = _map_vector(R, values[3:], self._torque_scale, self._max_torque)
        force_limited = torque_limited = False
        if self._max_force_rate is not None:
            force3, force_limited = _limit_rate(force3, self._last_force.tolist(), self._max_force_rate * dt)
        if self._max_torque_rate is not None:
            torque3, torque_limited = _limit_rate(torque3, self._last_torque.tolist(), self._max_torque_rate * dt)
        force = _finish(force3, self._max_force)
        torque = _finish(torque3, self._max_torque)
        saturated = force_saturated or torque_saturated
        rate_limited = force_limited or torque_limited
        self._n_saturated += saturated
        self._n_rate_limited += rate_limited
        self._last_force, self._last_torque = force, torque
        return HapticRendering(force.copy(), torque.copy(), saturated=saturated, rate_limited=rate_limited)

    def _fail(self, kind: str, rendering: HapticRendering) -> HapticRendering:
        if self._fault != kind:
            logger.warning("wrench data are %s: rendering zero force", kind)
            self._fault = kind
        self._last_force = np.zeros(3)
        self._last_torque = np.zeros(3)
        return rendering

    # -- operator -> robot --------------------------------------------------

    def command(self, T_haptic_handle: Any, *, clutch: bool) -> np.ndarray:
        """Return the robot's target pose for the handle's pose.

        Parameters
        ----------
        T_haptic_handle : array_like, shape (4, 4), or pinocchio.SE3
            The handle's pose in the haptic frame.
        clutch : bool
            Whether the clutch button is held: the robot then stays, and the
            mapping re-anchors when it is released.

        Returns
        -------
        T_base_target : numpy.ndarray, shape (4, 4)
            The robot tool's target pose in the base frame, always finite: a
            handle pose so far from its anchor that the scaled displacement
            overflows gives the last target again (counted in
            :attr:`n_invalid_commands`, logged).

        Raises
        ------
        RuntimeError
            If :meth:`reset` was never called.
        ValueError
            If `T_haptic_handle` is not one rigid transform.
        TypeError
            If `clutch` is not a bool.
        """
        if not isinstance(clutch, (bool, np.bool_)):
            raise TypeError(f"clutch must be a bool, got {clutch!r}")
        T_handle = self._one_pose(T_haptic_handle, "T_haptic_handle")
        if self._target is None or self._anchor_base is None or self._anchor_haptic is None:
            raise RuntimeError("call reset(T_base_robot_start, T_haptic_handle_start) before command()")
        if clutch:
            self._clutched = True
            return self._target.copy()
        if self._clutched:
            # Indexing: the robot stays where it is and the handle starts afresh.
            self._anchor_base = self._target.copy()
            self._anchor_haptic = T_handle.copy()
            self._clutched = False
            return self._target.copy()

        R_bh = self._R_base_haptic
        anchor_b, anchor_h = self._anchor_base, self._anchor_haptic
        target = np.eye(4)
        with np.errstate(over="ignore", invalid="ignore"):  # a huge handle displacement: refused below
            target[:3, 3] = anchor_b[:3, 3] + self._position_scale * (R_bh @ (T_handle[:3, 3] - anchor_h[:3, 3]))
        if not all(map(math.isfinite, target[:3, 3].tolist())):
            # A finite pose whose displacement overflows: no target to follow, the robot holds.
            self._n_invalid_commands += 1
            logger.warning("handle pose %s gives no finite target: the target holds", T_handle[:3, 3].tolist())
            return self._target.copy()
        turn = R_bh @ (T_handle[:3, :3] @ anchor_h[:3, :3].T) @ R_bh.T
        if self._rotation_scale != 1.0:
            turn = _rotation_power(turn, self._rotation_scale)
        target[:3, :3] = turn @ anchor_b[:3, :3]
        self._target = target
        return target.copy()
