"""Inverse kinematics of one frame of a :class:`~ftkit.kinematics.Robot`.

Damped least squares with an adaptive (Levenberg-Marquardt) damping, a
manipulability-based damping near singularities, joint limits by a projected
step, position and orientation weights and tolerances, and an outcome that
says what it reached and what bound it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ftkit.validation import check_array, check_integer, check_positive
from ftkit.errors import IKError
from ftkit.frames._transforms import _single_pose_rows, check_transform

if TYPE_CHECKING:  # pragma: no cover
    from ftkit.kinematics._robot import Robot

__all__ = ["IKResult", "IKSolver"]

logger = logging.getLogger(__name__)

_LOCAL = pin.ReferenceFrame.LOCAL

#: A solve stops when an accepted step lowers the weighted cost by less than
#: this fraction of it, or the adaptive damping factor grows past _MU_MAX
#: (every step tried makes things worse): a local minimum, the best reachable.
_STALL_DECREASE = 1e-12
_MU_MAX = 1e12


@dataclass(frozen=True)
class IKResult:
    """The outcome of an inverse kinematics solve.

    Attributes
    ----------
    q : numpy.ndarray, shape (nq,)
        The joint positions found (rad or m): the solution when `converged`,
        otherwise the best configuration reached (the least weighted error).
    converged : bool
        Whether both errors are within their tolerances.
    iterations : int
        The damped least-squares steps computed (0 when `q0` already
        reached the target).
    position_error : float
        ``|p_target - p(q)|`` (m), the distance between the frame origins.
    orientation_error : float
        The angle of ``R_target R(q)^T`` (rad), in ``[0, pi]``.
    joints_at_limit : tuple of str
        The joints that sit on one of their position limits in `q`.
    singular : bool
        Whether `q` is near a singularity: the weighted Jacobian's smallest
        singular value is below the solver's ``singular_threshold``.
    min_singular_value : float
        That smallest singular value, at `q`.
    frame : str
        The frame that was placed at the target.
    """

    q: np.ndarray
    converged: bool
    iterations: int
    position_error: float
    orientation_error: float
    joints_at_limit: tuple[str, ...]
    singular: bool
    min_singular_value: float
    frame: str

    @property
    def limited(self) -> bool:
        """Whether a joint limit binds the answer (some joint sits on a limit)."""
        return bool(self.joints_at_limit)


class IKSolver:
    """Damped least-squares inverse kinematics of one frame of a robot.

    Options are checked once, here; :meth:`solve` and :meth:`track` then
    only check their inputs, which keeps the per-call cost low enough for a
    1 kHz teleoperation loop.  :meth:`Robot.inverse_kinematics
    <ftkit.kinematics.Robot.inverse_kinematics>` builds (and keeps) one.

    Parameters
    ----------
    robot : Robot
        The arm.
    frame : str, optional
        The model frame to place at the target: the robot's sensor frame by
        default; any frame of the model by name (``"flange"``, or a tool
        point added by :meth:`Robot.with_frame
        <ftkit.kinematics.Robot.with_frame>`).
    position_weight : float, default 1.0
        Weight of the position error (1/m).
    orientation_weight : float, default 1.0
        Weight of the orientation error (1/rad).  With the defaults, an
        error of 1 mm counts as much as one of 1 mrad.  A zero weight leaves
        that part of the pose free (position-only or orientation-only IK);
        they cannot both be zero.
    position_tolerance : float, default 1e-6
        Largest accepted position error (m).
    orientation_tolerance : float, default 1e-6
        Largest accepted orientation error (rad).
    max_iterations : int, default 100
        Most damped least-squares steps per solve.
    max_step : float, default 0.5
        Largest change of any joint in one step (rad or m): a trust region
        for targets far from the seed.
    damping : float, default 1e-9
        The floor of the adaptive damping (in the weighted units squared).
    singular_threshold : float, default 1e-2
        Smallest singular value of the weighted Jacobian below which a pose
        counts as near-singular: the result is flagged, and in the tracking
        mode (:meth:`track`) the damping grows there, to
        ``singular_threshold**2`` at the singularity itself.
    joint_limits : bool, default True
        Keep every joint within its position limits (the seed is clipped
        into them first); False ignores the limits.

    Raises
    ------
    TypeError
        If `robot` is not a :class:`Robot` or an option has the wrong type.
    ValueError
        If `frame` is not a frame of the model (the message lists them), a
        weight is negative or both are zero, or another option is not
        positive and finite.

    See Also
    --------
    Robot.inverse_kinematics : One solve, with the options as keywords.
    IKResult : What a solve returns.

    Notes
    -----
    With ``e = [p_t - p(q), log(R_t R(q)^T)]`` (position and rotation-vector
    errors in base axes), ``J(q)`` the frame's Jacobian in base axes and
    ``W = diag(w_p I3, w_o I3)``, each step solves

    .. math:: (J_w^T J_w + \\lambda I)\\, \\delta q = J_w^T e_w,
              \\qquad J_w = W J,\\ e_w = W e,

    with ``lambda = mu E + damping + lambda_s``: ``E = |e_w|^2 / 2`` is
    Sugihara's adaptive term (large far from the target, vanishing at it, so
    the last steps are Newton's), ``mu`` the Levenberg-Marquardt factor
    (1, raised tenfold whenever a step would increase ``E`` and the step is
    then retried from the same point, lowered again after a success).  In
    the tracking mode ``lambda_s = s^2 (1 - (sigma / s)^2)`` for
    ``sigma < s`` is added, the manipulability damping of Nakamura and
    Chiaverini in the weighted Jacobian's smallest singular value ``sigma``
    (``s`` the `singular_threshold`): it keeps each tick's joint step
    bounded near a singularity, at the price of lagging the target there
    (a solve leaves it out, since it would slow the last steps; the
    trust region and the step rejection keep a solve's steps sane).  Joint
    limits are a projected step: a joint on a limit that the step would push
    out is held and the step recomputed for the others; the new point is
    clipped into the limits.  The largest joint change is capped to
    `max_step`.  The computation runs in the frame's own axes (Pinocchio's
    ``LOCAL`` Jacobian and ``log3(R^T R_t)``), which gives the same step,
    since the weights are the same along every axis of a block.  The iteration stops when both errors
    are within tolerance (converged), at `max_iterations`, or when no step
    lowers ``E`` any more (the best reachable, which is then the answer of a
    best effort).

    References
    ----------
    T. Sugihara, "Solvability-unconcerned inverse kinematics by the
    Levenberg-Marquardt method", IEEE Trans. Robotics 27(5), 2011.
    S. Chiaverini, "Singularity-robust task-priority redundancy resolution
    for real-time kinematic control of robot manipulators", IEEE Trans.
    Robotics and Automation 13(3), 1997.

    Examples
    --------
    >>> import numpy as np
    >>> from ftkit.kinematics import IKSolver, Robot
    >>> robot = Robot.bundled("rx60")
    >>> solver = IKSolver(robot, frame="flange")
    >>> q_true = np.array([0.1, 0.5, 1.2, 0.2, 1.0, -0.3])
    >>> T = robot.frame_pose(q_true, "flange")
    >>> result = solver.solve(T, q_true + 0.05)
    >>> result.converged, result.position_error < 1e-6
    (True, True)
    >>> step = solver.track(T, result.q)    # the 1 kHz tracking mode
    >>> step.iterations
    0
    """

    def __init__(
        self,
        robot: Robot,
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
    ) -> None:
        from ftkit.kinematics._robot import Robot

        if not isinstance(robot, Robot):
            raise TypeError(f"robot must be an ftkit.kinematics.Robot, got {type(robot).__name__}")
        self.robot = robot
        self.frame = robot.sensor_frame if frame is None else frame
        self._fid = robot._frame_index(self.frame, "frame")
        wp = check_positive(position_weight, "position_weight", allow_zero=True)
        wo = check_positive(orientation_weight, "orientation_weight", allow_zero=True)
        if wp == 0.0 and wo == 0.0:
            raise ValueError("position_weight and orientation_weight must not both be zero")
        self.position_weight, self.orientation_weight = wp, wo
        self.position_tolerance = check_positive(position_tolerance, "position_tolerance")
        self.orientation_tolerance = check_positive(orientation_tolerance, "orientation_tolerance")
        self.max_iterations = check_integer(max_iterations, "max_iterations", minimum=1)
        self.max_step = check_positive(max_step, "max_step")
        self.damping = check_positive(damping, "damping")
        self.singular_threshold = check_positive(singular_threshold, "singular_threshold")
        if not isinstance(joint_limits, (bool, np.bool_)):
            raise TypeError(f"joint_limits must be True or False, got {joint_limits!r}")
        self.joint_limits = bool(joint_limits)
        # The weighted rows: all six, or the three of the part whose weight is not zero.
        weights = np.array([wp, wp, wp, wo, wo, wo])
        rows = np.flatnonzero(weights)
        self._rows = None if rows.size == 6 else rows
        self._w = weights[rows]
        self._wcol = self._w[:, None]
        self._unit = bool(np.all(self._w == 1.0))  # the default weights: no scaling at all
        n, m = robot.nq, rows.size
        self._dual = n > m  # solve in the smaller space (the results are equal)
        self._eye = np.eye(min(n, m))
        self._check_p, self._check_o = wp > 0.0, wo > 0.0
        self._names = robot.joint_names
        if self.joint_limits:
            self._lo, self._hi = robot.lower_limits, robot.upper_limits
        else:
            self._lo, self._hi = np.full(n, -np.inf), np.full(n, np.inf)
        self._bounds = tuple(zip(self._lo.tolist(), self._hi.tolist()))
        # (q's bytes, weighted Jacobian, Gram matrix, smallest singular value, the frame's pose or None) at the
        # last answer: they depend on q only, and a tracking loop seeds the next solve with it (and checks the
        # answer's pose against its limits)
        self._at: tuple[bytes, np.ndarray, np.ndarray, float, np.ndarray | None] | None = None

    def __repr__(self) -> str:
        return f"IKSolver({self.robot!r}, frame={self.frame!r})"

    # ------------------------------------------------------------------ public
    def solve(
        self,
        T_base_target: Any,
        q0: Any,
        *,
        best_effort: bool = False,
        max_iterations: int | None = None,
        tracking: bool = False,
    ) -> IKResult:
        """Return joint positions that put the frame at `T_base_target`.

        Parameters
        ----------
        T_base_target : array_like, shape (4, 4), or pinocchio.SE3
            The frame's target pose in the base frame (a rigid transform).
        q0 : array_like, shape (nq,)
            The seed (rad or m): the current configuration, usually; the
            solution found is the one the seed leads to.
        best_effort : bool, default False
            Return the best configuration reached, flagged
            ``converged=False``, instead of raising when the target is not
            reached.
        max_iterations : int, optional
            This solve's iteration cap; the solver's otherwise.
        tracking : bool, default False
            Add the damping near singularities that keeps joint steps
            bounded there (what :meth:`track` does); it slows the last steps
            of a solve near a singularity, so a solve leaves it out.

        Returns
        -------
        IKResult

        Raises
        ------
        ValueError
            If `T_base_target` is not one finite rigid transform (the message
            names the defect) or `q0` has the wrong length or is not finite.
        ftkit.errors.IKError
            If the target was not reached within the tolerances (out of
            reach, held by a joint limit, stuck at a singularity, or too few
            iterations) and `best_effort` is False; its ``result`` attribute
            holds the best configuration reached and the message says what
            bound it.
        """
        target = self._target(T_base_target)
        q = self._seed(q0)
        if max_iterations is None:
            cap = self.max_iterations
        elif type(max_iterations) is int and max_iterations >= 1:
            cap = max_iterations
        else:
            cap = check_integer(max_iterations, "max_iterations", minimum=1)
        result = self._run(target, q, cap, tracking)
        if not result.converged and not best_effort:
            raise IKError(self._failure(result, cap), result)
        return result

    def track(self, T_base_target: Any, q_prev: Any, *, iterations: int = 3) -> IKResult:
        """Follow a moving target from the previous solution (teleoperation).

        A few damped least-squares steps from `q_prev`, as a control loop
        calls at every tick: a target that moved little since the last tick
        is reached in one or two.  It never raises for an unmet target: the
        result says whether it converged, and the loop decides (a target
        out of reach, for one, is followed to its edge and flagged).

        Parameters
        ----------
        T_base_target : array_like, shape (4, 4), or pinocchio.SE3
            The frame's target pose in the base frame.
        q_prev : array_like, shape (nq,)
            The previous solution (or the measured joints).
        iterations : int, default 3
            Most steps this tick.

        Returns
        -------
        IKResult

        Raises
        ------
        TypeError
            If `iterations` is not an integer.
        ValueError
            If an input is malformed, as for :meth:`solve`, or `iterations`
            is below 1.
        """
        cap = iterations if type(iterations) is int and iterations >= 1 else check_integer(
            iterations, "iterations", minimum=1)
        return self.solve(T_base_target, q_prev, best_effort=True, max_iterations=cap, tracking=True)

    # ------------------------------------------------------------------ private
    def _target(self, T: Any) -> pin.SE3:
        if hasattr(T, "homogeneous"):
            T = T.homogeneous
        if _single_pose_rows(T) is None:  # not one float64 rigid pose: check it, naming the defect
            T = check_transform(T, "T_base_target")
            if T.shape != (4, 4):
                raise ValueError(f"T_base_target must be one pose of shape (4, 4), got shape {T.shape}")
        return pin.SE3(T)

    def _seed(self, q0: Any) -> np.ndarray:
        q = self.robot._single_joint(q0)
        if q is None:
            q = check_array(q0, "q0", ndim=1)
            if q.shape != (self.robot.nq,):
                raise ValueError(f"q0 must have shape ({self.robot.nq},), got {q.shape}")
        return np.minimum(np.maximum(q, self._lo), self._hi)  # a new array: the caller's is kept

    def _jacobian(self, data: pin.Data) -> np.ndarray:
        J = pin.getFrameJacobian(self.robot.model, data, self._fid, _LOCAL)
        if self._rows is not None:
            J = J[self._rows]
        return J if self._unit else J * self._wcol

    def _gram(self, Jw: np.ndarray) -> np.ndarray:
        return Jw @ Jw.T if self._dual else Jw.T @ Jw

    def _step(self, Jw: np.ndarray, G: np.ndarray, ew: np.ndarray, lam: float) -> np.ndarray:
        """The damped least-squares step for damping `lam`."""
        if self._dual:
            return Jw.T @ lapack.dposv(G + lam * self._eye, ew)[1]
        return lapack.dposv(G + lam * self._eye, Jw.T @ ew)[1]

    def _run(self, target: pin.SE3, q: np.ndarray, cap: int, tracking: bool) -> IKResult:
        # The error is taken in the frame's own axes, e = [R^T (p_t - p), log(R^T R_t)],
        # with the LOCAL Jacobian: the same step as in base axes (the weights are
        # isotropic per block), and one SE3 product in Pinocchio instead of numpy
        # arithmetic.  The norms are those of the base-axes errors.
        model, data, fid = self.robot.model, self.robot._data(), self._fid
        limits, lo, hi, bounds = self.joint_limits, self._lo, self._hi, self._bounds
        rows, unit, w = self._rows, self._unit, self._w
        wp2, wo2 = self.position_weight**2, self.orientation_weight**2
        tol_p = self.position_tolerance if self._check_p else math.inf
        tol_o = self.orientation_tolerance if self._check_o else math.inf
        s2 = self.singular_threshold**2 if tracking else 0.0
        max_step, floor = self.max_step, self.damping

        def evaluate(qq: np.ndarray) -> tuple[np.ndarray, float, float, float]:
            pin.computeJointJacobians(model, data, qq)
            error = pin.updateFramePlacement(model, data, fid).actInv(target)
            e = np.empty(6)
            e[:3] = error.translation
            e[3:] = pin.log3(error.rotation)
            a, b, c, x, y, z = e.tolist()
            pe2, oe2 = a * a + b * b + c * c, x * x + y * y + z * z
            if rows is not None:
                e = e[rows]
            return (e if unit else e * w), math.sqrt(pe2), math.sqrt(oe2), 0.5 * (wp2 * pe2 + wo2 * oe2)

        ew, pe, oe, E = evaluate(q)
        converged = pe <= tol_p and oe <= tol_o
        fresh = True  # `data` holds the kinematics of q (not of a rejected trial point)
        Jw = G = sigma = None  # at q; sigma only where the damping needs it
        at = self._at
        if at is not None and at[0] == q.tobytes():  # the last answer (a tracking loop's next seed): known at q
            Jw, G, sigma = at[1], at[2], at[3]
        mu, it = 1.0, 0
        while not converged and it < cap:
            if Jw is None:
                Jw = self._jacobian(data)
                G = self._gram(Jw)
                sigma = _sigma_min(G) if tracking else None
            lam = mu * E + floor
            if sigma is not None and sigma * sigma < s2:
                lam += s2 - sigma * sigma
            dq = self._step(Jw, G, ew, lam)
            q_new = q + dq
            if limits and _outside(q_new.tolist(), bounds):
                # a projected step: hold the joints on a limit that the step pushes out
                pinned = ((q <= lo) & (dq < 0.0)) | ((q >= hi) & (dq > 0.0))
                if pinned.any():
                    Jp = Jw.copy()
                    Jp[:, pinned] = 0.0
                    dq = self._step(Jp, self._gram(Jp), ew, lam)
                    dq[pinned] = 0.0
            largest = max(map(abs, dq.tolist()))
            if largest > max_step:
                dq *= max_step / largest
                q_new = q + dq
            elif limits:
                q_new = q + dq
            if limits:
                q_new = np.minimum(np.maximum(q_new, lo), hi)
            it += 1
            ew_new, pe_new, oe_new, E_new = evaluate(q_new)
            if E_new < E:  # accept
                decrease = E - E_new
                q, ew, pe, oe, E = q_new, ew_new, pe_new, oe_new, E_new
                fresh, Jw, G, sigma = True, None, None, None
                mu = max(1.0, 0.1 * mu)
                converged = pe <= tol_p and oe <= tol_o
                if decrease <= _STALL_DECREASE * (E + decrease):
                    break
            else:  # reject: retry from q with more damping
                fresh = False
                mu *= 10.0
                if mu > _MU_MAX:
                    break
        # `data` holds the frame's placement at q when the last point evaluated was q
        T_at = data.oMf[fid].homogeneous if fresh else None
        if sigma is None:  # the singularity flag needs sigma at the answer
            if G is None:
                if not fresh:
                    pin.computeJointJacobians(model, data, q)
                Jw = self._jacobian(data)
                G = self._gram(Jw)
            sigma = _sigma_min(G)
        if Jw is not None:
            self._at = (q.tobytes(), Jw, G, sigma, T_at)  # one tuple: a reader sees all of it or none
        at_limit: tuple[str, ...] = ()
        if limits:
            at_limit = tuple(name for x, (lower, upper), name in zip(q.tolist(), bounds, self._names)
                             if x <= lower or x >= upper)
        return IKResult(
            q=q,
            converged=converged,
            iterations=it,
            position_error=pe,
            orientation_error=oe,
            joints_at_limit=at_limit,
            singular=sigma < self.singular_threshold,
            min_singular_value=sigma,
            frame=self.frame,
        )

    def _pose_at(self, q: np.ndarray) -> np.ndarray | None:
        """The frame's pose (4x4, a new array) at `q` if `q` is the last answer, bit for bit; else None.

        The same array as ``robot.frame_pose(q, frame)`` (Pinocchio's
        placement after the answer's Jacobians, without a second forward
        kinematics).
        """
        at = self._at
        if at is None or at[4] is None or at[0] != q.tobytes():
            return None
        return at[4].copy()

    def _failure(self, r: IKResult, cap: int) -> str:
        reasons = []
        if r.joints_at_limit:
            reasons.append(f"joints at a limit: {', '.join(r.joints_at_limit)}")
        if r.singular:
            reasons.append(f"near a singularity (smallest singular value {r.min_singular_value:.2e})")
        if r.iterations >= cap:
            reasons.append(f"the {r.iterations} iterations allowed were used")
        else:
            reasons.append("no step lowers the error any more: the target is out of reach from this seed")
        return (
            f"inverse kinematics did not reach T_base_target with frame {self.frame!r} after "
            f"{r.iterations} iterations: position error {r.position_error:.3g} m "
            f"(tolerance {self.position_tolerance:g}), orientation error {r.orientation_error:.3g} rad "
            f"(tolerance {self.orientation_tolerance:g}); {'; '.join(reasons)}"
        )


def _sigma_min(G: np.ndarray) -> float:
    """The square root of the smallest eigenvalue of a Gram matrix (0 if it is not positive)."""
    w = lapack.dsyevr(G, compute_v=0, range="I", il=1, iu=1)[0][0]
    return math.sqrt(w) if w > 0.0 else 0.0


def _outside(q: list[float], bounds: tuple[tuple[float, float], ...]) -> bool:
    """Whether any coordinate of `q` lies outside its ``(lower, upper)`` bounds (NaN does)."""
    for x, (lower, upper) in zip(q, bounds):
        if not lower <= x <= upper:
            return True
    return False
