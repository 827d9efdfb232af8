"""The container-emptying world: an RX-60 holding a box with a ball inside.

The arm comes from ftkit's bundled URDF (the one source of truth for its
kinematics and inertias); the box, its compliant mount, the wrist F/T sensor,
the position servos and the ball are added with :class:`mujoco.MjSpec`.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any, Literal

import mujoco
import numpy as np

from ftkit.validation import check_array, check_positive
from ftkit.kinematics import Robot, bundled_urdf

__all__ = ["BoxConfig", "build_spec", "build_model", "ContainerWorld", "ModalResult", "modal_analysis",
           "HOME_Q", "BallStatus"]

logger = logging.getLogger(__name__)

#: Standard gravity (m/s^2), as in ftkit.
GRAVITY = 9.80665

#: Sliding friction between the ball and the baffle (a smooth plate); see build_spec.
BAFFLE_FRICTION = 0.3

#: The home configuration (rad): the flange points straight down, the wrist
#: 0.48 m in front of the base, the box floor level and about 0.24 m above
#: the base's mounting plane.
HOME_Q = np.array([0.0, 0.6, 1.4, 0.0, 1.14159265, 0.0])

BallStatus = Literal["free", "fixed", "none"]


@dataclass(frozen=True)
class BoxConfig:
    """Geometry, masses and compliance of the box, and the ball.

    All lengths in metres, masses in kg, in the sensor frame: the box hangs
    below the flange along the sensor's +z axis (the tool direction), its
    floor at ``z = depth`` with its inner face towards the flange.

    Parameters
    ----------
    size_x, size_y : float
        Inner length and width of the box floor.
    height : float
        Inner height of the box (floor to lid).
    depth : float
        Distance from the sensor origin to the floor's inner face.
    wall : float
        Thickness of the walls, floor and lid.
    hole : float
        Side of the square cut out of the floor at its (+x, +y) corner.
    hole_width : float
        Width (across the +y wall) of the hole's opening: the cut-out's inner
        strip of ``hole - hole_width`` is covered, flush with the floor, so
        the hole is a ``hole`` x ``hole_width`` slot along the +y wall.
        Above the ball's diameter, so a ball rolling along the wall drops
        through (see Notes).
    baffle_y : float
        y of the mid-plane of the baffle: a plate ``baffle_thickness``
        thick, parallel to the +y wall (the wall next to the hole), hanging from
        the lid and running from the +x wall back towards -x for
        `baffle_length`.  Between it and the +y wall runs a channel that
        leads to the hole; the hole can be reached only through it (see
        Notes).
    baffle_length : float
        Length of the baffle along x, from the +x wall; its free end, the
        channel's mouth, is at ``x = size_x/2 - baffle_length``
        (:attr:`mouth_x`).  Zero removes the baffle (the open box of earlier
        versions, where any tilt towards the hole empties it).
    baffle_gap : float
        Height of the baffle's lower edge above the floor's inner face.
        Below the ball's diameter, so the ball cannot pass under it.
    baffle_thickness : float
        Thickness of the baffle.
    box_mass : float
        Mass of the box shell (walls, floor, lid), spread over them by volume.
    bracket_mass : float
        Mass of the bracket between the sensor and the lid.
    ball_radius, ball_mass : float
        The ball (a solid sphere).
    stiffness_axial : float
        Stiffness (N/m) of the mount's translational spring along the sensor
        z axis (the tool direction), tuned so that the fundamental of
        box + ball (the bouncing mode) is 7.5 Hz.
    stiffness_lateral : float
        Stiffness (N/m) of the two translational springs across it (x, y):
        stiffer, so that the swaying modes, whose frequency a rolling ball
        changes, lie above the fundamental.
    stiffness_rotation : float
        Stiffness (N m/rad) of each of the three rotational springs.
    damping_ratio : float
        Damping of each spring, as a ratio of its critical damping with the
        box + ball's mass (translations) or inertia (rotations).
    servo_kp : tuple of 6 floats
        Position gains of the joint servos (N m/rad).
    servo_dampratio : float
        Damping ratio of each servo (MuJoCo's ``dampratio``).
    timestep : float
        Physics time step (s).

    Notes
    -----
    **Why the baffle and the slot.**  The paper's operators emptied the box
    with a strategy: bring the ball to the wall next to the hole, then roll
    it along that wall into the hole.  In an open box with a square hole in
    a corner that strategy is not needed: the corner's two walls stop the
    ball over the hole whatever the direction it comes from, so any tilt
    towards the hole empties the box, and an operator tilting at random
    succeeded nearly as often as one with the strategy (110/110 and 109/110
    before this change).  Here the strategy is needed by geometry:

    - a ball rolled straight (or diagonally) towards the hole from the
      floor's larger part, the side of the baffle away from the hole, where
      8 of the 11 initial positions lie, meets the baffle, slides along it
      into the corner it makes with the +x wall and stays there;
    - a ball brought first round the baffle's free end to the +y wall, then
      rolled along that wall, runs through the channel into the hole;
    - in the channel the ball must be kept at the wall: the hole is a slot
      ``hole_width`` = 44 mm wide against the wall, so a ball rolled along
      the channel pressed against the baffle passes beside it on the
      covered strip.

    **Physics.**  The baffle's lower edge is ``baffle_gap`` = 35 mm above
    the floor, below the ball's 40 mm diameter: a ball pushed against it
    touches the edge 15 mm above its own centre, so the contact pushes it
    back and down onto the floor, never under the baffle, whatever its speed.
    (A lip standing on the floor, lower than the ball's radius so that it
    misses the initial positions, would be climbed by a ball rolling at
    about ``sqrt(g h / 0.7) / (1 - 5 h / 7 r)``, 0.58 m/s for a 10 mm lip,
    which a 10° tilt gives a ball in 14 cm.)  The baffle hangs from the lid
    so that it can lie at ``baffle_y`` = 20 mm, midway between the initial
    positions at ``v = 0`` and ``v = 0.5``
    (:data:`sim.container.INITIAL_POSITIONS`): a ball resting 20 mm from
    its mid-plane clears the 3 mm baffle's edge by 3.8 mm (by 1.3 mm when
    :meth:`ContainerWorld.reset` puts it down 4.3 mm above the floor that
    the mount's sag has lowered), so none of them starts against it.  Its
    free end is 45 mm from the -x wall, room for the 40 mm ball to
    pass round it.  The slot (60 mm along the wall, 44 mm across) lets a
    ball that rolls along the wall drop straight through: touching the
    wall, the ball is 4 mm clear of the slot's inner edge; a ball whose
    centre stays on the covered side of that edge (more than 24 mm from the
    wall) rolls past.  Baffle and cover are massless in
    the model (in 3 mm plastic they would weigh about 30 g, 3 % of the
    shell): the box's mass, centre of mass and inertia, hence the mount's
    calibrated modes (the box + ball fundamental at 7.5 Hz), the payload
    calibration and the bundled impact recording, are those of the box
    without them.  They have the walls' friction.
    """

    size_x: float = 0.30
    size_y: float = 0.20
    height: float = 0.06
    depth: float = 0.13
    wall: float = 0.006
    hole: float = 0.06
    hole_width: float = 0.044
    baffle_y: float = 0.02
    baffle_length: float = 0.255
    baffle_gap: float = 0.035
    baffle_thickness: float = 0.003
    box_mass: float = 0.9
    bracket_mass: float = 0.2
    ball_radius: float = 0.02
    ball_mass: float = 0.15
    stiffness_axial: float = 2888.0
    stiffness_lateral: float = 4500.0
    stiffness_rotation: float = 1500.0
    damping_ratio: float = 0.03
    servo_kp: tuple[float, ...] = (30000.0, 30000.0, 15000.0, 3000.0, 3000.0, 1500.0)
    servo_dampratio: float = 1.0
    timestep: float = 0.001

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name == "servo_kp":
                if len(value) != 6 or not all(np.isfinite(v) and v > 0 for v in value):
                    raise ValueError(f"servo_kp must be 6 positive gains, got {value!r}")
                continue
            if field.name == "baffle_y":  # any side of the middle
                if not np.isfinite(value):
                    raise ValueError(f"baffle_y must be finite, got {value!r}")
                continue
            if field.name == "baffle_length":  # zero: no baffle
                if not (np.isfinite(value) and value >= 0):
                    raise ValueError(f"baffle_length must be zero or positive, got {value!r}")
                continue
            check_positive(value, field.name)
        if self.hole >= min(self.size_x, self.size_y):
            raise ValueError(f"hole must be smaller than the floor, got {self.hole!r}")
        if not 2 * self.ball_radius < self.hole:
            raise ValueError(
                f"ball_radius must be below hole / 2 = {self.hole / 2:g} so the ball can leave, "
                f"got {self.ball_radius!r}"
            )
        if not 2 * self.ball_radius < self.hole_width <= self.hole:
            raise ValueError(
                f"hole_width must lie above the ball's diameter {2 * self.ball_radius:g} and at most "
                f"hole = {self.hole:g}, got {self.hole_width!r}"
            )
        if 2 * self.ball_radius >= self.height:
            raise ValueError(f"ball_radius must be below height / 2, got {self.ball_radius!r}")
        room = self.size_y / 2 - self.baffle_thickness / 2 - 2 * self.ball_radius
        if not abs(self.baffle_y) < room:
            raise ValueError(
                f"baffle_y must leave room for the ball on both sides of the baffle (|baffle_y| < {room:g}), "
                f"got {self.baffle_y!r}"
            )
        if self.baffle_length >= self.size_x - 2 * self.ball_radius:
            raise ValueError(
                f"baffle_length must be below size_x - 2 ball_radius = "
                f"{self.size_x - 2 * self.ball_radius:g} (the ball must pass its end), got {self.baffle_length!r}"
            )
        if self.baffle_gap >= self.height:
            raise ValueError(f"baffle_gap must be below the box's height {self.height:g}, got {self.baffle_gap!r}")

    @property
    def total_mass(self) -> float:
        """Mass of box + bracket (the empty payload), kg."""
        return self.box_mass + self.bracket_mass

    def hole_centre(self) -> np.ndarray:
        """Centre of the hole's opening in the sensor frame (on the floor's inner face)."""
        return np.array([self.size_x / 2 - self.hole / 2, self.size_y / 2 - self.hole_width / 2, self.depth])

    @property
    def mouth_x(self) -> float:
        """x of the baffle's free end (the channel's mouth), sensor frame (m)."""
        return self.size_x / 2 - self.baffle_length

    def floor_point(self, u: float, v: float) -> np.ndarray:
        """Resting centre of the ball at normalised floor coordinates.

        Parameters
        ----------
        u, v : float
            In ``[-1, 1]``: -1 and 1 put the ball against the walls at
            ``x = -size_x/2`` and ``+size_x/2`` (``u``), ``y`` likewise.
        """
        r = self.ball_radius
        return np.array([u * (self.size_x / 2 - r), v * (self.size_y / 2 - r), self.depth - r])


def _shell_geoms(cfg: BoxConfig) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, centre, half-sizes) of the box's plates, in the sensor frame."""
    lx, ly, w, h, hole = cfg.size_x / 2, cfg.size_y / 2, cfg.wall, cfg.height, cfg.hole
    z_floor = cfg.depth + w / 2
    z_lid = cfg.depth - h - w / 2
    z_mid = cfg.depth - h / 2
    plates = [
        # floor: the whole width except a strip along +x, then that strip except the hole
        ("floor_main", [-hole / 2, 0.0, z_floor], [lx - hole / 2 + w, ly + w, w / 2]),
        ("floor_strip", [lx - hole / 2, -hole / 2, z_floor], [hole / 2, ly - hole / 2, w / 2]),
        ("lid", [0.0, 0.0, z_lid], [lx + w, ly + w, w / 2]),
        ("wall_px", [lx + w / 2, 0.0, z_mid], [w / 2, ly + w, h / 2]),
        ("wall_nx", [-lx - w / 2, 0.0, z_mid], [w / 2, ly + w, h / 2]),
        ("wall_py", [0.0, ly + w / 2, z_mid], [lx, w / 2, h / 2]),
        ("wall_ny", [0.0, -ly - w / 2, z_mid], [lx, w / 2, h / 2]),
    ]
    return [(n, np.asarray(c, float), np.asarray(s, float)) for n, c, s in plates]


def _hole_cover_geom(cfg: BoxConfig) -> tuple[str, np.ndarray, np.ndarray] | None:
    """(name, centre, half-sizes) of the plate narrowing the hole to `hole_width`; None if it is square."""
    strip = cfg.hole - cfg.hole_width
    if strip <= 0:
        return None
    lx, ly = cfg.size_x / 2, cfg.size_y / 2
    centre = [lx - cfg.hole / 2, ly - cfg.hole + strip / 2, cfg.depth + cfg.wall / 2]
    return "hole_cover", np.asarray(centre, float), np.array([cfg.hole / 2, strip / 2, cfg.wall / 2])


def _baffle_geom(cfg: BoxConfig) -> tuple[str, np.ndarray, np.ndarray] | None:
    """(name, centre, half-sizes) of the baffle, sensor frame; None without one."""
    if cfg.baffle_length == 0:
        return None
    lx, length = cfg.size_x / 2, cfg.baffle_length
    z_top, z_edge = cfg.depth - cfg.height, cfg.depth - cfg.baffle_gap  # the lid's inner face, the lower edge
    centre = [lx - length / 2, cfg.baffle_y, (z_top + z_edge) / 2]
    return "baffle", np.asarray(centre, float), np.array([length / 2, cfg.baffle_thickness / 2, (z_edge - z_top) / 2])


def build_spec(
    config: BoxConfig | None = None,
    *,
    ball: BallStatus = "free",
    ball_position: Any = None,
) -> mujoco.MjSpec:
    """Build the world's :class:`mujoco.MjSpec` around the bundled RX-60 URDF.

    Parameters
    ----------
    config : BoxConfig, optional
        Box, mount and servo parameters; the defaults otherwise.
    ball : {"free", "fixed", "none"}, default "free"
        A ball rolling freely (free joint, contacts with the box), a ball
        welded to the box at `ball_position` (for the modal analysis of
        box + ball), or no ball (the empty box of the payload calibration).
    ball_position : array_like, shape (3,), optional
        The ball's centre in the sensor frame for ``ball="fixed"``; the
        floor's centre by default.  (A free ball is placed by
        :meth:`ContainerWorld.reset`.)

    Returns
    -------
    mujoco.MjSpec

    Raises
    ------
    ValueError
        If `ball` is not one of the three choices.

    Notes
    -----
    The tree is ``... link_6 -> flange -> ft_sensor -> box``.  The sensor
    site ``ft_site`` sits at the origin of the ``ft_sensor`` body (rigidly on
    the flange); MuJoCo's ``force``/``torque`` sensors there report the
    interaction between ``ft_sensor`` and its parent, which is everything the
    subtree below (mount, box, the ball's contacts) exerts.  The ``box`` body
    hangs from ``ft_sensor`` by three slide and three hinge joints with
    springs at the sensor origin: the compliant mount.  The arm's own geoms
    do not collide; box plates and ball collide only with each other.
    """
    cfg = BoxConfig() if config is None else config
    if ball not in ("free", "fixed", "none"):
        raise ValueError(f"ball must be 'free', 'fixed' or 'none', got {ball!r}")
    spec = mujoco.MjSpec.from_file(str(bundled_urdf("rx60")))
    spec.modelname = "container_rx60"
    spec.option.timestep = cfg.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -GRAVITY]
    spec.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    spec.option.iterations = 20  # a ball and a box: the solver converges in a few
    spec.option.ls_iterations = 10
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0

    sensor_body = spec.body("ft_sensor")
    sensor_body.add_site(name="ft_site", pos=[0.0, 0.0, 0.0], size=[0.01, 0.01, 0.01])

    box = sensor_body.add_body(name="box", pos=[0.0, 0.0, 0.0])
    plates = _shell_geoms(cfg)
    volumes = np.array([np.prod(2 * half) for _, _, half in plates])
    density = cfg.box_mass / volumes.sum()
    for name, centre, half in plates:
        box.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre, size=half,
            density=density, contype=1, conaffinity=0, friction=[0.6, 0.005, 0.0001],
            rgba=[0.55, 0.4, 0.25, 0.35 if name == "lid" else 1.0],
        )
    for extra in (_hole_cover_geom(cfg), _baffle_geom(cfg)):
        # massless (see BoxConfig's Notes): the calibrated box is the same with or without them
        if extra is None:
            continue
        name, centre, half = extra
        collides = name != "baffle"  # the baffle touches the ball through its own contact pair (below)
        box.add_geom(
            name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre, size=half, density=0.0,
            contype=int(collides), conaffinity=0, friction=[0.6, 0.005, 0.0001], rgba=[0.45, 0.3, 0.2, 1.0],
        )
    bracket_len = cfg.depth - cfg.height - cfg.wall
    box.add_geom(
        name="bracket", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[0.0, 0.0, bracket_len / 2],
        size=[0.02, bracket_len / 2, 0.0], mass=cfg.bracket_mass, contype=0, conaffinity=0,
        rgba=[0.3, 0.3, 0.3, 1.0],
    )
    if ball == "fixed":
        p = cfg.floor_point(0.0, 0.0) if ball_position is None else check_array(ball_position, "ball_position", shape=(3,))
        box.add_geom(
            name="ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=p, size=[cfg.ball_radius, 0, 0],
            mass=cfg.ball_mass, contype=0, conaffinity=0, rgba=[0.8, 0.1, 0.1, 1.0],
        )

    # the compliant mount: mass and inertia of what it carries set the damping
    m_carried = cfg.total_mass + (cfg.ball_mass if ball != "none" else 0.0)
    i_carried = _approx_inertia_about_origin(cfg, m_carried)
    k_t = (cfg.stiffness_lateral, cfg.stiffness_lateral, cfg.stiffness_axial)
    c_r = 2 * cfg.damping_ratio * np.sqrt(cfg.stiffness_rotation * i_carried)
    for axis, label, k in zip(np.eye(3), "xyz", k_t):
        box.add_joint(name=f"mount_t{label}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis,
                      stiffness=k, damping=2 * cfg.damping_ratio * np.sqrt(k * m_carried))
    for axis, label in zip(np.eye(3), "xyz"):
        box.add_joint(name=f"mount_r{label}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis,
                      stiffness=cfg.stiffness_rotation, damping=c_r)

    if ball == "free":
        body = spec.worldbody.add_body(name="ball", pos=[0.5, 0.0, 0.5])
        body.add_freejoint(name="ball_free")
        body.add_geom(
            name="ball", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[cfg.ball_radius, 0, 0],
            mass=cfg.ball_mass, contype=0, conaffinity=1, condim=6,
            friction=[0.6, 0.005, 0.0001], solref=[0.003, 1.0], rgba=[0.8, 0.1, 0.1, 1.0],
        )
        if cfg.baffle_length > 0:
            # A smooth baffle: sliding friction 0.3, no spin or rolling friction.  Its edge meets the ball
            # above the centre and presses it onto the floor; with the plates' friction (0.6, spin 5 mm)
            # the ball wedges there and hardly moves along it.  solref is what MuJoCo mixes for the ball
            # and a plate (the mean of 0.003 and 0.02 s).
            spec.add_pair(name="ball_baffle", geomname1="ball", geomname2="baffle", condim=6,
                          friction=[BAFFLE_FRICTION, BAFFLE_FRICTION, 0.0, 0.0, 0.0], solref=[0.0115, 1.0])

    for i, kp in enumerate(cfg.servo_kp, start=1):
        joint = spec.joint(f"joint_{i}")
        act = spec.add_actuator(name=f"servo_{i}", target=f"joint_{i}",
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=kp, dampratio=cfg.servo_dampratio)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = joint.range
        joint.armature = 0.05  # reflected rotor inertia of a geared joint, kg m^2

    for kind, name in ((mujoco.mjtSensor.mjSENS_FORCE, "ft_force"), (mujoco.mjtSensor.mjSENS_TORQUE, "ft_torque")):
        spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="ft_site")
    return spec


def _approx_inertia_about_origin(cfg: BoxConfig, mass: float) -> float:
    """A rotational inertia scale of the carried body about the sensor origin (kg m^2)."""
    zc = cfg.depth - cfg.height / 2
    lateral = (cfg.size_x ** 2 + cfg.size_y ** 2) / 24
    return mass * (zc ** 2 + lateral)


def build_model(config: BoxConfig | None = None, *, ball: BallStatus = "free", ball_position: Any = None) -> mujoco.MjModel:
    """Compile :func:`build_spec` into a :class:`mujoco.MjModel` (same parameters)."""
    return build_spec(config, ball=ball, ball_position=ball_position).compile()


@dataclass(frozen=True)
class ModalResult:
    """Vibration modes of the world linearised about a still pose.

    Attributes
    ----------
    frequencies_hz : numpy.ndarray
        Undamped natural frequencies of the underdamped modes, ascending.
    damping_ratios : numpy.ndarray
        Their damping ratios.
    fundamental_hz : float
        The lowest frequency with damping ratio below 0.3.
    fundamental_damping : float
        Its damping ratio.
    """

    frequencies_hz: np.ndarray
    damping_ratios: np.ndarray
    fundamental_hz: float
    fundamental_damping: float


def modal_analysis(
    config: BoxConfig | None = None,
    *,
    q: Any = None,
    ball_position: Any = None,
    ball: bool = True,
    settle_s: float = 2.0,
) -> ModalResult:
    """The world's vibration modes, from MuJoCo's finite-difference linearisation.

    Parameters
    ----------
    config : BoxConfig, optional
        The world's parameters.
    q : array_like, shape (6,), optional
        Arm configuration held by the servos; :data:`HOME_Q` by default.
    ball_position : array_like, shape (3,), optional
        Where the ball rests in the sensor frame (welded to the box for the
        analysis); the floor's centre by default.
    settle_s : float, default 2.0
        Simulated time to let the servos and the mount settle under gravity
        before linearising.

    Returns
    -------
    ModalResult

    Notes
    -----
    ``mujoco.mjd_transitionFD`` gives the discrete-time transition matrix
    ``A`` of the state ``(q, v)`` over one time step ``h`` (centred
    differences).  Each eigenvalue ``λ`` maps to a continuous pole
    ``s = log(λ) / h``; an underdamped mode has ``f = |s| / 2π`` and
    ``ζ = -Re(s) / |s|``.  The ball is welded at its resting place because a
    free ball on a floor has zero-frequency (rolling) modes and contacts
    make the linearisation non-smooth; vertically it moves with the floor
    as long as the floor accelerates by less than g.
    """
    cfg = BoxConfig() if config is None else config
    q = HOME_Q if q is None else check_array(q, "q", shape=(6,))
    model = build_model(cfg, ball="fixed" if ball else "none", ball_position=ball_position)
    data = mujoco.MjData(model)
    data.qpos[:6] = q
    data.ctrl[:] = q
    mujoco.mj_forward(model, data)
    mujoco.mj_step(model, data, nstep=int(round(settle_s / model.opt.timestep)))
    n = 2 * model.nv + model.na
    A = np.zeros((n, n))
    mujoco.mjd_transitionFD(model, data, 1e-6, True, A, None, None, None)
    lam = np.linalg.eigvals(A).astype(complex)
    s = np.log(lam[np.abs(lam) > 0]) / model.opt.timestep
    s = s[s.imag > 1e-6]
    wn = np.abs(s)
    zeta = -s.real / wn
    order = np.argsort(wn)
    f, z = wn[order] / (2 * np.pi), zeta[order]
    light = np.flatnonzero(z < 0.3)
    if light.size == 0:
        raise RuntimeError("no lightly damped mode: the mount is overdamped")
    k = light[0]
    return ModalResult(f, z, float(f[k]), float(z[k]))


class ContainerWorld:
    """The arm, the box and the ball, stepped by MuJoCo.

    Parameters
    ----------
    config : BoxConfig, optional
        The world's parameters.
    ball : {"free", "fixed", "none"}, default "free"
        See :func:`build_spec`.
    sensor : WristSensor, optional
        The sensor model (bias, noise, quantisation) applied to the true
        wrench; :class:`~sim.container.WristSensor` with ``seed`` otherwise.
    seed : int, optional
        Seed of the default sensor's noise.

    Attributes
    ----------
    model : mujoco.MjModel
    data : mujoco.MjData
    robot : ftkit.kinematics.Robot
        The same arm in Pinocchio (for inverse kinematics and compensation).
    config : BoxConfig

    Notes
    -----
    **Sign convention.**  MuJoCo's ``force``/``torque`` sensors at
    ``ft_site`` report the force and torque that the parent (the flange side)
    exerts *on* the child subtree (the box side), in the site frame, torque
    about the site.  ftkit's convention is the reverse: a reading is the
    wrench the payload exerts on the sensor.  :meth:`true_wrench` therefore
    negates MuJoCo's values (checked by a static test: a hanging box reads
    ``m g_s``, gravity expressed in the sensor frame).
    """

    def __init__(
        self,
        config: BoxConfig | None = None,
        *,
        ball: BallStatus = "free",
        sensor: Any = None,
        seed: int | None = None,
    ) -> None:
        from sim.container._sensor import WristSensor

        self.config = BoxConfig() if config is None else config
        if not isinstance(self.config, BoxConfig):
            raise TypeError(f"config must be a BoxConfig, got {type(config).__name__}")
        self.ball = ball
        self.model = build_model(self.config, ball=ball)
        self.data = mujoco.MjData(self.model)
        self.robot = Robot.bundled("rx60")
        self.sensor = WristSensor(seed=seed) if sensor is None else sensor
        m = self.model
        self._arm_qadr = np.array([m.jnt_qposadr[m.joint(f"joint_{i}").id] for i in range(1, 7)])
        self._arm_dofadr = np.array([m.jnt_dofadr[m.joint(f"joint_{i}").id] for i in range(1, 7)])
        # the same entries as basic slices when they follow each other (a copy of a slice is cheaper than a
        # gather, read at every sample)
        self._q_index = _as_slice(self._arm_qadr)
        self._ctrl_lo, self._ctrl_hi = self.robot.lower_limits, self.robot.upper_limits  # the servos' range
        self._dq_index = _as_slice(self._arm_dofadr)
        self._site = m.site("ft_site").id
        self._sensor_body = m.body("ft_sensor").id
        self._box_body = m.body("box").id
        fs, ts = m.sensor("ft_force"), m.sensor("ft_torque")
        self._force_adr = slice(m.sensor_adr[fs.id], m.sensor_adr[fs.id] + 3)
        self._torque_adr = slice(m.sensor_adr[ts.id], m.sensor_adr[ts.id] + 3)
        # the loops read sensordata[:6] as [force, torque] directly
        assert m.sensor_adr[fs.id] == 0 and m.sensor_adr[ts.id] == 3
        if ball == "free":
            j = m.joint("ball_free").id
            self._ball_qadr = m.jnt_qposadr[j]
            self._ball_dofadr = m.jnt_dofadr[j]
            self._ball_body = m.body("ball").id
        self._mount_qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in
                                     ("mount_tx", "mount_ty", "mount_tz", "mount_rx", "mount_ry", "mount_rz")])
        self.reset()

    # ------------------------------------------------------------------ state
    @property
    def dt(self) -> float:
        """Physics time step (s)."""
        return float(self.model.opt.timestep)

    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        """The six arm joint positions (rad), a copy."""
        return self.data.qpos[self._q_index].copy()

    @property
    def dq(self) -> np.ndarray:
        """The six arm joint velocities (rad/s), a copy."""
        return self.data.qvel[self._dq_index].copy()

    def reset(self, q: Any = None, *, ball_uv: tuple[float, float] = (0.0, 0.0), settle_s: float = 0.0) -> None:
        """Put the arm at `q` (held by the servos) and the ball at rest on the floor.

        Parameters
        ----------
        q : array_like, shape (6,), optional
            Arm configuration; :data:`HOME_Q` by default.
        ball_uv : (float, float), default (0, 0)
            The ball's place on the floor, see :meth:`BoxConfig.floor_point`.
        settle_s : float, default 0
            Simulated time to let everything settle, with the mount
            critically damped meanwhile (its springs' damping divided by
            ``damping_ratio``); the clock is then reset to zero.

        Raises
        ------
        ValueError
            If `q` has the wrong shape or is out of the joint limits, or
            `ball_uv` is outside ``[-1, 1]²``.
        """
        q = HOME_Q if q is None else check_array(q, "q", shape=(6,))
        if not self.robot.within_limits(q):
            raise ValueError(f"q must be within the joint limits, got {np.round(q, 4).tolist()}")
        uv = check_array(ball_uv, "ball_uv", shape=(2,))
        if np.any(np.abs(uv) > 1):
            raise ValueError(f"ball_uv must lie in [-1, 1]^2, got {uv.tolist()}")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._arm_qadr] = q
        self.data.ctrl[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        if self.ball == "free":
            p_sensor = self.config.floor_point(*uv)
            R, p = self._sensor_pose_world()
            self.data.qpos[self._ball_qadr:self._ball_qadr + 3] = p + R @ p_sensor
            self.data.qpos[self._ball_qadr + 3:self._ball_qadr + 7] = [1.0, 0.0, 0.0, 0.0]
        self._preload_mount()
        if settle_s > 0:
            # settle with the mount critically damped, then give it back its light damping
            m = self.model
            dofs = m.jnt_dofadr[m.jnt_bodyid == self._box_body]
            light = m.dof_damping[dofs].copy()
            m.dof_damping[dofs] = light / self.config.damping_ratio
            try:
                self.step(int(round(settle_s / self.dt)))
            finally:
                m.dof_damping[dofs] = light
            self.data.time = 0.0
        self.sensor.reset()

    def _preload_mount(self) -> None:
        # Put the mount at its static deflection under gravity (two fixed-point
        # passes of k q = -bias force), so a world starts nearly at rest.
        m, d = self.model, self.data
        dof = np.array([m.jnt_dofadr[m.jnt_bodyid == self._box_body]]).ravel()
        k = m.jnt_stiffness[m.jnt_bodyid == self._box_body]
        extra = np.zeros(len(dof))
        if self.ball == "free":  # the ball's weight rests on the floor
            extra[:3] = self.config.ball_mass * self._sensor_pose_world()[0].T @ m.opt.gravity
        for _ in range(3):
            mujoco.mj_forward(m, d)
            d.qpos[self._mount_qadr] = (-d.qfrc_bias[dof] + np.r_[extra[:3], 0, 0, 0]) / k
        mujoco.mj_forward(m, d)

    def _sensor_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        return self.data.site_xmat[self._site].reshape(3, 3).copy(), self.data.site_xpos[self._site].copy()

    def T_base_sensor(self) -> np.ndarray:
        """The sensor frame's pose in the base (world) frame, 4x4."""
        R, p = self._sensor_pose_world()
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, p
        return T

    def set_target(self, q: Any) -> None:
        """Command the six joint servos to `q` (rad), clipped to the joint limits."""
        self.data.ctrl[:] = np.clip(q, self._ctrl_lo, self._ctrl_hi)

    def step(self, n: int = 1) -> None:
        """Advance the physics by `n` time steps."""
        mujoco.mj_step(self.model, self.data, nstep=int(n))

    def _pinocchio(self) -> tuple[Any, Any, int]:
        if not hasattr(self, "_pin_data"):
            self._pin_data = self.robot.model.createData()
            self._pin_frame = self.robot.model.getFrameId(self.robot.sensor_frame)
        return self.robot.model, self._pin_data, self._pin_frame

    def measured_sensor_pose(self, q: Any = None) -> np.ndarray:
        """``T_base_sensor`` from joint positions (the measured ones by default) by ftkit's model.

        The same as ``self.robot.sensor_pose(q)`` without its input checks,
        for the control loop.
        """
        import pinocchio as pin

        model, data, fid = self._pinocchio()
        pin.framesForwardKinematics(model, data, self.q if q is None else np.asarray(q, float))
        return data.oMf[fid].homogeneous

    def inverse_kinematics(self, T_base_sensor: Any, q0: Any, *, iterations: int = 10) -> np.ndarray:
        """Joint positions that put the sensor frame at `T_base_sensor`: ftkit's inverse kinematics.

        A thin wrapper of :meth:`ftkit.kinematics.Robot.inverse_kinematics`
        on :attr:`robot` (damped least squares within the joint limits),
        solved to 1 nm and 1 nrad; code that wants the whole outcome (errors,
        limit and singularity flags) calls that method directly.

        Parameters
        ----------
        T_base_sensor : numpy.ndarray, shape (4, 4)
            Target pose of the sensor frame in the base frame.
        q0 : array_like, shape (6,)
            Starting guess (the current configuration: targets move little
            per control period).
        iterations : int, default 10
            Most damped least-squares steps (a teleoperation step takes two).

        Returns
        -------
        numpy.ndarray, shape (6,)
            Within the joint limits.

        Raises
        ------
        ValueError
            If `T_base_sensor` is not a rigid transform or `q0` not six
            finite joint positions.
        ftkit.errors.IKError
            If the target is not reached in `iterations` steps (out of reach,
            held by a joint limit, or too far from `q0`).
        """
        return self.robot.inverse_kinematics(
            T_base_sensor, q0, max_iterations=iterations, position_tolerance=1e-9,
            orientation_tolerance=1e-9,
        ).q

    # ------------------------------------------------------------------ wrench
    def true_wrench(self) -> np.ndarray:
        """The wrench the payload (box, mount, ball) exerts on the sensor, sensor frame.

        Noise- and bias-free; ftkit's sign convention (see the class Notes).
        Valid after a step (MuJoCo evaluates its sensors during the step).
        """
        s = self.data.sensordata
        return -np.concatenate([s[self._force_adr], s[self._torque_adr]])

    def reading(self) -> np.ndarray:
        """A sensor reading now: :meth:`true_wrench` through the sensor model."""
        return self.sensor.measure(self.true_wrench())

    def source(self, t: float) -> np.ndarray:
        """The true wrench for a sensor emulator: ``source(t) -> (6,)``.

        Steps the physics (with the current servo targets) up to time `t`
        and returns :meth:`true_wrench`; `t` earlier than the world's clock
        returns the current wrench.  Bias, noise and quantisation are the
        emulator's to add; use :meth:`reading` for a complete sensor here.
        """
        n = int(np.floor((float(t) - self.data.time) / self.dt + 1e-9))
        if n > 0:
            self.step(n)
        return self.true_wrench()

    # ------------------------------------------------------------------ ball
    def ball_in_sensor(self) -> np.ndarray:
        """The ball's centre in the sensor frame (m); NaN without a free ball."""
        if self.ball != "free":
            return np.full(3, np.nan)
        R, p = self._sensor_pose_world()
        return R.T @ (self.data.xpos[self._ball_body] - p)

    def ball_inside(self) -> bool:
        """Whether the ball is still in the box (not through the floor's plane)."""
        return self.ball_state()[0]

    def ball_state(self) -> tuple[bool, np.ndarray]:
        """:meth:`ball_inside` and :meth:`ball_in_sensor` from one reading of the ball's place."""
        b = self.ball_in_sensor()
        if self.ball != "free":
            return False, b
        c = self.config
        return bool(b[2] < c.depth + c.wall + c.ball_radius), b

    def payload_truth(self, *, deflected: bool = False) -> dict[str, Any]:
        """Mass and centre of mass of box + mount (+ a fixed ball), sensor frame.

        Parameters
        ----------
        deflected : bool, default False
            The centre of mass where the mount's deflection has put it now,
            or (default) with the mount at rest: the payload's nominal
            geometry, what an identification should find.

        Returns
        -------
        dict
            ``mass`` (kg) and ``com`` (m, sensor frame) of the carried
            subtree computed from the model with the mount at rest.
        """
        m = self.model
        mass = float(m.body_subtreemass[self._box_body])
        d = mujoco.MjData(m)
        d.qpos[:] = self.data.qpos
        if not deflected:
            d.qpos[self._mount_qadr] = 0.0
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        R = d.site_xmat[self._site].reshape(3, 3)
        p = d.site_xpos[self._site]
        com = R.T @ (d.subtree_com[self._box_body] - p)
        return {"mass": mass, "com": com}


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """`index` (integers) as ``slice(first, last + 1)`` when they are consecutive, else itself.

    Examples
    --------
    >>> _as_slice(np.array([7, 8, 9]))
    slice(7, 10, None)
    >>> _as_slice(np.array([7, 9])).tolist()
    [7, 9]
    """
    first = int(index[0])
    if index.tolist() == list(range(first, first + len(index))):
        return slice(first, first + len(index))
    return index
