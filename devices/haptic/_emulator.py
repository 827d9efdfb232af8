"""The device end of the haptic stream: an emulated haptic device node on UDP.

:class:`HapticEmulator` behaves like the operator's device (a Force Dimension
delta: workspace about ±0.15 m, 20 N continuous force, a 1-4 kHz haptic
loop): once per period it samples the hand (a scripted trajectory, a replay,
or a *hand* that feels what the device renders), sends a ``HAPTIC_POSE`` to
the host, and renders the latest ``HAPTIC_WRENCH`` it accepted, saturated to
its limits and dropped to zero by a watchdog when the host falls silent.  It
signs what it sends and checks what it receives as the host does.  It paces
itself on a thread, or, *stepped*, runs one period per :meth:`~HapticEmulator.tick`
for a simulation in lockstep on a :class:`ftkit.clock.SimulatedClock`.  It
records what it rendered at every period and the round trip of every pose
that a wrench answered, and injects the faults a teleoperation loop must
survive (:class:`HapticFaults`, :meth:`~HapticEmulator.disappear`).
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib
import logging
import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable, Container
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from devices.haptic._auth import Candidate, Gate
from devices.haptic._codec import (
    DEVICE_COMPONENT_ID,
    DEVICE_SYSTEM_ID,
    HOST_COMPONENT_ID,
    HOST_SYSTEM_ID,
    HapticCodec,
    SequenceTracker,
    check_ids,
)
from devices.haptic._errors import HapticError, HapticTimeout
from devices.haptic._keyfile import SigningKey, check_signing
from devices.haptic._net import (
    bind_udp,
    check_address,
    check_timeout,
    readable,
    receive_waiting,
    require_loopback,
    resolve_address,
    wake,
)
from ftkit.validation import check_array, check_integer, check_positive
from ftkit.clock import Clock, check_clock

__all__ = [
    "HapticEmulator",
    "EmulatorStats",
    "HapticFaults",
    "DeviceWrench",
    "circle_trajectory",
    "FAULT_POSITION",
    "FAULT_BUTTONS",
]

logger = logging.getLogger(__name__)

Trajectory = Callable[[float], tuple[Any, Any, int]]
Hand = Callable[[float, np.ndarray, np.ndarray], tuple[Any, Any, int]]

_MAX_DATAGRAM = 512
_RING = 4096  # poses remembered for round-trip times
_SENT_FRAMES = 64  # genuine frames kept for the replay fault
_UINT32 = 1 << 32
_HALF = 1 << 31
# Saturated vectors are scaled to this fraction of the limit, and vectors
# within it are left alone, so that any accurate norm (a few ulps of error)
# finds them within the limit.
_MARGIN = 1.0 - 8.0 * float(np.finfo(np.float64).eps)

#: The position (m) every injected pose carries: a corner of a delta's workspace.
FAULT_POSITION = (0.149, -0.149, 0.149)
#: The buttons every injected pose carries: all pressed (the dead-man's included).
FAULT_BUTTONS = _UINT32 - 1
#: Injected poses count this far ahead of the device's own, so that one accepted would show.
_FAULT_SEQ_AHEAD = 1 << 20
_MAX_INJECTED = 1000
_MAX_FLOOD = 100


def _ahead(seq: int, than: int) -> bool:
    """Whether counter `seq` is ahead of `than` modulo 2**32."""
    return 0 < (seq - than) % _UINT32 < _HALF


def circle_trajectory(t: float) -> tuple[np.ndarray, np.ndarray, int]:
    """The default hand motion: a gentle circle well inside a ±0.15 m workspace.

    Parameters
    ----------
    t : float
        Time since the device started (s).

    Returns
    -------
    position : numpy.ndarray, shape (3,)
        A 0.05 m circle in x-y at 0.25 Hz, with z moving ±0.02 m at 0.5 Hz (m).
    quaternion : numpy.ndarray, shape (4,)
        A yaw about z swinging ±10 degrees at 0.25 Hz, ordered w, x, y, z.
    buttons : int
        Always 0.

    Examples
    --------
    >>> position, quaternion, buttons = circle_trajectory(1.0)
    >>> position.round(3), quaternion.round(3), buttons
    (array([0.  , 0.05, 0.  ]), array([0.996, 0.   , 0.   , 0.087]), 0)
    """
    phase = 2.0 * math.pi * 0.25 * t
    yaw = math.radians(10.0) * math.sin(phase)
    position = np.array([0.05 * math.cos(phase), 0.05 * math.sin(phase), 0.02 * math.sin(2.0 * phase)])
    quaternion = np.array([math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)])
    return position, quaternion, 0


def _saturate(vector: list[float], limit: float) -> tuple[list[float], bool]:
    """Return `vector` scaled down so its norm is at most `limit`, and whether it was."""
    norm = math.hypot(*vector)
    if norm <= limit * _MARGIN:
        return vector, False
    scale = limit * _MARGIN / norm
    return [x * scale for x in vector], True


def _check_sample(sample: Any, t: float, source: str = "trajectory") -> tuple[list[float], list[float], int]:
    """Check one trajectory or hand sample and return it as plain Python values."""
    try:
        position, quaternion, buttons = sample
    except (TypeError, ValueError):
        call = f"{source}({t}{', ...' if source == 'hand' else ''})"
        raise TypeError(f"{call} must return (position, quaternion, buttons), got {sample!r}") from None
    # the common case on plain floats (once per period); anything else gets the full checks and their messages
    p, q = _floats(position, 3), _floats(quaternion, 4)
    if (p is not None and q is not None and type(buttons) is int and 0 <= buttons < _UINT32
            and math.hypot(*q) > 1e-6):
        return p, q, buttons
    call = f"{source}({t}{', ...' if source == 'hand' else ''})"
    position = check_array(position, f"{call} position", shape=(3,))
    quaternion = check_array(quaternion, f"{call} quaternion", shape=(4,))
    if not math.hypot(*quaternion) > 1e-6:
        raise ValueError(f"{call} quaternion must be non-zero, got {quaternion}")
    buttons = check_integer(buttons, f"{call} buttons", minimum=0)
    if buttons >= _UINT32:
        raise ValueError(f"{call} buttons must be below 2**32, got {buttons}")
    return position.tolist(), quaternion.tolist(), buttons


def _floats(value: Any, n: int) -> list[float] | None:
    """`value` as `n` finite Python floats, or None (not that; the full checks say why)."""
    try:
        out = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if out.shape != (n,):
        return None
    out = out.tolist()
    return out if all(map(math.isfinite, out)) else None


def _check_replay(replay: Any) -> list[tuple[list[float], list[float], int]]:
    if not isinstance(replay, (tuple, list)) or len(replay) not in (2, 3):
        raise TypeError(
            "replay must be a tuple (position (n, 3), quaternion (n, 4)[, buttons (n,)]), "
            f"got {type(replay).__name__}"
        )
    position = check_array(replay[0], "replay position", shape=(None, 3), min_rows=1)
    quaternion = check_array(replay[1], "replay quaternion", shape=(len(position), 4))
    if not np.all(np.linalg.norm(quaternion, axis=1) > 1e-6):
        raise ValueError("replay quaternion must have non-zero rows")
    if len(replay) == 3:
        buttons = np.asarray(replay[2])
        if buttons.shape != (len(position),) or not np.issubdtype(buttons.dtype, np.integer):
            raise ValueError(
                f"replay buttons must be {len(position)} integers, got {buttons.dtype} {buttons.shape}"
            )
        if buttons.size and (buttons.min() < 0 or buttons.max() >= _UINT32):
            raise ValueError("replay buttons must be in [0, 2**32)")
        buttons = buttons.tolist()
    else:
        buttons = [0] * len(position)
    return list(zip(position.tolist(), quaternion.tolist(), buttons))


@dataclass(frozen=True)
class HapticFaults:
    """Faults an emulated device injects into its stream, each haptic period.

    Every injected datagram goes out before the period's own pose, so a host
    that has received that pose has handled them all.  Injected poses carry
    :data:`FAULT_POSITION`, :data:`FAULT_BUTTONS` (every button pressed) and a
    counter far ahead of the device's, so one accepted anywhere would show.
    Each value is an integer: datagrams per period, at most 1000; `flood` is
    a factor, 1 to 100.

    Parameters
    ----------
    garbage : int, default 0
        Datagrams of random bytes (1 to 90 of them, from the emulator's seeded
        generator), sent from the device's socket.
    flood : int, default 1
        Poses the device sends per period, each its own counter and sampled
        at the period's time: 10 is a flood at ten times the rate.
    unsigned : int, default 0
        Poses without a signature, from the device's socket.
    bad_signature : int, default 0
        Poses signed with another key, from the device's socket.
    replayed : int, default 0
        Copies of the device's own earlier frames (oldest kept first), sent
        again from its socket: well signed, but not new.
    foreign : int, default 0
        Well-signed poses (the same key and ids) from a second socket, on
        another port: a second device talking while this one is alive.  They
        start once the host has answered this device (and so has pinned it):
        a second device heard first would be pinned instead.

    Examples
    --------
    >>> HapticFaults(flood=10).flood
    10
    >>> HapticFaults(garbage=-1)
    Traceback (most recent call last):
    ...
    ValueError: garbage must be at least 0, got -1
    """

    garbage: int = 0
    flood: int = 1
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    foreign: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = check_integer(getattr(self, f.name), f.name, minimum=1 if f.name == "flood" else 0)
            bound = _MAX_FLOOD if f.name == "flood" else _MAX_INJECTED
            if value > bound:
                raise ValueError(f"{f.name} must be at most {bound}, got {value}")
            object.__setattr__(self, f.name, value)


@dataclass(frozen=True, eq=False)
class DeviceWrench:
    """A wrench the device accepted, as it renders it.

    Attributes
    ----------
    seq : int
        The host's wrench counter.
    pose_seq : int
        The pose it answers (the latest the host had).
    force, torque : numpy.ndarray, shape (3,)
        What the device renders for it (N, N·m): saturated to its limits, zero
        for a command with a non-finite entry; read-only.
    received : float
        When the device accepted it, on its clock (s).
    """

    seq: int
    pose_seq: int
    force: np.ndarray
    torque: np.ndarray
    received: float


@dataclass(frozen=True)
class EmulatorStats:
    """Counters of a :class:`HapticEmulator` since it started.

    Attributes
    ----------
    sent : int
        Poses sent (the flood's included, injected ones not).
    dropped : int
        Poses withheld on purpose (their ``seq`` was in `drop`).
    received : int
        Wrenches accepted.
    lost : int
        Wrenches missing from the host's sequence (gaps in ``seq``).
    reordered : int
        Wrenches that came late or twice; dropped.
    malformed : int
        Datagrams that are not one valid frame of the dialect (garbage, bad CRC...).
    foreign : int
        Valid frames from other ids than the host's, or not wrenches, or
        from another address than the host's.
    unsigned, bad_signature, replayed : int
        Frames dropped for no signature, a wrong one, or an old signing
        timestamp (MAVLink 2's rule; see :class:`StreamStats`).
    saturated : int
        Accepted wrenches whose force or torque was cut to its limit.
    nonfinite : int
        Accepted wrenches with a NaN or infinite entry, rendered as zero.
    watchdog_trips : int
        Times the rendering fell to zero because no wrench came within ``watchdog_s``.
    overruns : int
        Periods skipped because the loop ran late by more than a period.
    disappearances, reappearances : int
        Calls of :meth:`HapticEmulator.disappear` and :meth:`HapticEmulator.reappear`
        that took effect.
    injected_garbage, injected_unsigned, injected_bad_signature, injected_replayed, injected_foreign : int
        Datagrams injected, per fault of :class:`HapticFaults`.
    """

    sent: int = 0
    dropped: int = 0
    received: int = 0
    lost: int = 0
    reordered: int = 0
    malformed: int = 0
    foreign: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    saturated: int = 0
    nonfinite: int = 0
    watchdog_trips: int = 0
    overruns: int = 0
    disappearances: int = 0
    reappearances: int = 0
    injected_garbage: int = 0
    injected_unsigned: int = 0
    injected_bad_signature: int = 0
    injected_replayed: int = 0
    injected_foreign: int = 0


_STAT_NAMES = tuple(f.name for f in fields(EmulatorStats))


class _Receiver:
    """One socket and the thread that reads it (None: the caller reads it, ``threaded=False``)."""

    __slots__ = ("sock", "thread", "stop", "poller")

    def __init__(self, sock: socket.socket, thread: threading.Thread | None, stop: threading.Event) -> None:
        self.sock, self.thread, self.stop = sock, thread, stop
        self.poller = None
        if thread is None:  # read by the caller: a poll tells whether anything waits
            self.poller = select.poll()
            self.poller.register(sock, select.POLLIN)


class HapticEmulator:
    r"""An emulated haptic device: streams poses to a host and renders its wrenches.

    Parameters
    ----------
    address : tuple of (str, int)
        The host's address (:attr:`HapticStream.address`), where poses go and
        the only one whose wrenches are accepted.
    signing : SigningKey or path-like
        The key both ends sign with (a :class:`SigningKey` or a key file's
        path).  Required: ``None`` is an error unless
        `insecure_unsigned_loopback` is True.
    insecure_unsigned_loopback : bool, default False
        Run unsigned; only with a loopback `address` and `host`.
    trajectory : callable, optional
        ``trajectory(t) -> (position (3,), quaternion (4,) w-x-y-z, buttons)``
        with `t` the time since start (s); default :func:`circle_trajectory`.
    replay : tuple of array_like, optional
        Recorded motion instead: ``(position (n, 3), quaternion (n, 4)
        w-x-y-z[, buttons (n,)])``, one row per period; after the last row no
        more poses are sent (:meth:`wait_done`).
    hand : callable, optional
        The operator's hand instead: ``hand(t, rendered_force (3,),
        rendered_torque (3,)) -> (position, quaternion w-x-y-z, buttons)``,
        called once per period with what the device renders at that moment
        (after saturation and the watchdog), as a person feels it.
    stepped : bool, default False
        No pacing thread: the caller runs each period with :meth:`tick`
        (lockstep simulation).  A :class:`ftkit.clock.SimulatedClock` needs it.
    threaded : bool, default True
        Receive the host's wrenches on a thread.  False (``stepped`` only):
        no thread at all; the caller's thread receives them, at the start of
        each :meth:`tick`, in :meth:`poll` and in the ``wait_*`` methods, so
        that a lockstep simulation pays no thread wake-up per datagram.
    clock : ftkit.clock.Clock, optional
        The device's clock: the time of the motion, the pose's ``time_usec``,
        the watchdog, the rendering history and the round trips; default
        :data:`ftkit.clock.WALL_CLOCK`.
    rate_hz : float, default 1000
        Haptic-loop rate: poses sent and renderings recorded per second (the
        pacing of the thread; a stepped device is paced by its caller).
    max_force : float, default 20
        Largest force norm rendered (N); a delta's continuous force.
    max_torque : float, default 1
        Largest torque norm rendered (N·m); 0 renders no torque.
    watchdog_s : float, default 0.05
        The rendering drops to zero when no wrench was accepted for this long (s).
    link_id : int, default 0
        The link id in this end's signatures (0-255).
    system_id, component_id : int, default 1, 25
        The MAVLink ids of this device.
    host_system_id, host_component_id : int, default 255, 26
        The ids that wrenches must carry; other senders are foreign.
    drop : container of int, optional
        Pose counters (``seq``) to withhold, to make gaps on purpose: the
        counter still advances, so the host sees them lost.
    host : str, default "127.0.0.1"
        The address to bind (port chosen by the system).
    history : int, default 10000
        How many renderings and round trips to keep.
    seed : int, default 0
        Seeds the garbage that :class:`HapticFaults` injects.
    dialect : module, optional
        The generated dialect module; default :func:`load_dialect`'s.

    See Also
    --------
    HapticStream : The host end.
    HapticFaults : What :meth:`inject_faults` sets.

    Notes
    -----
    A wrench is accepted when it is a valid ``HAPTIC_WRENCH`` from the
    host's ids and address, signed with the key and not replayed, whose
    ``seq`` is ahead of the previous one.  What is rendered is, per vector,

    .. math::

        f_r = \begin{cases} 0 & \text{no wrench within } w \text{, or any entry not finite} \\
        f & \lVert f \rVert \le f_{max} \\
        f \, f_{max} / \lVert f \rVert & \text{otherwise,} \end{cases}

    so that :math:`\lVert f_r \rVert \le f_{max}` holds for every command,
    in floating point too (a saturated vector is scaled to the limit times
    :math:`1 - 8\varepsilon`).  Each period renders first, then samples the
    motion (a hand feels that rendering), injects the faults set, sends the
    pose and records the rendering.  One thread reads the wrenches as they
    come; unless `stepped`, another runs the periods on the clock (late
    periods are skipped, not sent in a burst).

    **Lockstep.**  On a :class:`~ftkit.clock.SimulatedClock`, each period
    the simulation advances the clock, calls ``seq = device.tick()`` (the
    pose crosses the real socket), lets the host take it with
    ``stream.wait_for_pose(newer_than=seq - 1)`` (that very pose: with a
    flood, the period's last) and answer, then waits for the answer with
    ``device.wait_for_wrench(answering=seq)``: every message has arrived
    before the next period, so a run is reproducible.

    Examples
    --------
    >>> from devices.haptic import HapticStream, SigningKey
    >>> key = SigningKey.generate()
    >>> with HapticStream(signing=key) as stream, \
    ...         HapticEmulator(stream.address, signing=key, watchdog_s=5.0) as device:
    ...     _ = stream.wait_for_pose(timeout=5.0)
    ...     seq = stream.send_wrench([30.0, 0.0, 40.0])
    ...     device.wait_for_wrench(newer_than=None, timeout=5.0).force.round(6)
    array([12.,  0., 16.])

    Stepped, on a simulated clock, with a hand held 5 cm up that yields
    1 mm per newton it feels:

    >>> from ftkit.clock import SimulatedClock
    >>> clock = SimulatedClock()
    >>> def hand(t, force, torque):
    ...     return [0.0, 0.0, 0.05 - 0.001 * force[2]], [1.0, 0.0, 0.0, 0.0], 0b1
    >>> with HapticStream(signing=key, clock=clock) as stream, \
    ...         HapticEmulator(stream.address, signing=key, hand=hand, stepped=True, clock=clock) as device:
    ...     for k in range(3):
    ...         _ = clock.advance(0.001)
    ...         seq = device.tick()
    ...         pose = stream.wait_for_pose(newer_than=seq - 1, timeout=5.0)
    ...         _ = stream.send_wrench([0.0, 0.0, 2.0])
    ...         _ = device.wait_for_wrench(answering=seq, timeout=5.0)
    >>> pose.position.round(6), pose.timestamp
    (array([0.   , 0.   , 0.048]), 0.003)
    """

    def __init__(
        self,
        address: tuple[str, int],
        *,
        signing: SigningKey | str | os.PathLike | None = None,
        insecure_unsigned_loopback: bool = False,
        trajectory: Trajectory | None = None,
        replay: Any = None,
        hand: Hand | None = None,
        stepped: bool = False,
        threaded: bool = True,
        clock: Clock | None = None,
        rate_hz: float = 1000.0,
        max_force: float = 20.0,
        max_torque: float = 1.0,
        watchdog_s: float = 0.05,
        link_id: int = 0,
        system_id: int = DEVICE_SYSTEM_ID,
        component_id: int = DEVICE_COMPONENT_ID,
        host_system_id: int = HOST_SYSTEM_ID,
        host_component_id: int = HOST_COMPONENT_ID,
        drop: Container[int] | None = None,
        host: str = "127.0.0.1",
        history: int = 10_000,
        seed: int = 0,
        dialect: Any = None,
    ) -> None:
        self._target = check_address(address)
        if not isinstance(host, str):
            raise TypeError(f"host must be a str, got {host!r}")
        self._key = check_signing(signing, insecure_unsigned_loopback)
        if self._key is None:
            require_loopback(self._target[0], "address[0]")
            require_loopback(host, "host")
        if sum(x is not None for x in (trajectory, replay, hand)) > 1:
            raise ValueError("give one of trajectory, replay or hand, not several")
        if trajectory is not None and not callable(trajectory):
            raise TypeError(f"trajectory must be callable, got {trajectory!r}")
        if hand is not None and not callable(hand):
            raise TypeError(f"hand must be callable, got {hand!r}")
        self._hand = hand
        self._trajectory = circle_trajectory if trajectory is None and replay is None and hand is None else trajectory
        self._replay = None if replay is None else _check_replay(replay)
        if not isinstance(stepped, bool):
            raise TypeError(f"stepped must be a bool, got {stepped!r}")
        self._stepped = stepped
        if not isinstance(threaded, bool):
            raise TypeError(f"threaded must be a bool, got {threaded!r}")
        if not threaded and not stepped:
            raise ValueError("threaded=False needs stepped=True: a device that paces itself receives on a thread")
        self._threaded = threaded
        self._clock = check_clock(clock)
        if getattr(self._clock, "simulated", False) and not stepped:
            raise ValueError(
                "a simulated clock needs stepped=True: the emulator's pacing thread would move "
                "the simulation's time (call tick() once per period instead)"
            )
        self._period = 1.0 / check_positive(rate_hz, "rate_hz")
        self.max_force = check_positive(max_force, "max_force")
        self.max_torque = check_positive(max_torque, "max_torque", allow_zero=True)
        self.watchdog_s = check_positive(watchdog_s, "watchdog_s")
        if drop is not None and not hasattr(drop, "__contains__"):
            raise TypeError(f"drop must be a container of pose counters, got {drop!r}")
        self._drop = drop
        self._host = host
        self._history_len = check_integer(history, "history", minimum=1)
        self._seed = check_integer(seed, "seed", minimum=0)
        self._codec = HapticCodec(
            system_id=system_id, component_id=component_id, dialect=dialect, signing=self._key, link_id=link_id
        )
        self._host_ids = check_ids(host_system_id, host_component_id, prefix="host_")
        # The codecs of the injected faults: unsigned, another key, a second device.
        ids = dict(system_id=system_id, component_id=component_id, dialect=self._codec.dialect)
        wrong = SigningKey(hashlib.sha256(b"ftkit haptic wrong key %d" % self._seed).digest())
        self._unsigned_codec = HapticCodec(**ids)
        self._wrong_codec = HapticCodec(**ids, signing=wrong, link_id=link_id)
        self._foreign_codec = HapticCodec(**ids, signing=self._key, link_id=link_id)
        self._faults = HapticFaults()
        self._faults_on = False
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._running = False
        self._receiver: _Receiver | None = None
        self._foreign_socket: socket.socket | None = None
        self._loop_thread: threading.Thread | None = None
        self._address: tuple | None = None
        self._peer: tuple | None = None
        self._error: BaseException | None = None
        self._reset()

    def _reset(self) -> None:
        self._counts = dict.fromkeys(_STAT_NAMES, 0)
        self._seq = 0
        self._row = 0
        self._t0 = self._clock.now()
        self._force = [0.0, 0.0, 0.0]
        self._torque = [0.0, 0.0, 0.0]
        self._command_time: float | None = None
        self._last_wrench: DeviceWrench | None = None
        self._was_fresh = False
        self._tracker = SequenceTracker()
        self._gate = Gate(self._codec, self._key, peer_ids=self._host_ids, message_id=self._codec.wrench_id)
        self._history: collections.deque = collections.deque(maxlen=self._history_len)
        self._round_trips: collections.deque = collections.deque(maxlen=self._history_len)
        self._sent_frames: collections.deque = collections.deque(maxlen=_SENT_FRAMES)
        self._ring_seq = [-1] * _RING
        self._ring_time = [0.0] * _RING
        self._rng = np.random.default_rng(self._seed)
        self._error = None

    # -- life cycle -----------------------------------------------------------

    def start(self) -> HapticEmulator:
        """Bind, then start receiving and (unless stepped) streaming; return self.

        Raises
        ------
        ValueError, TypeError
            The trajectory's first sample is not a valid pose.
        HapticError
            The emulator is already running.
        HapticIOError
            The socket cannot be bound or the host's name does not resolve.
        """
        if self._running:
            raise HapticError("the HapticEmulator is already running")
        if self._trajectory is not None:
            _check_sample(self._trajectory(0.0), 0.0)  # fail here, not on the thread
        self._reset()
        self._stop.clear()
        self._done.clear()
        receiver = self._open_receiver()
        try:
            # The host's address as its datagrams' sender reads, for this socket's family.
            self._peer = resolve_address(self._target, receiver.sock.family)
        except HapticError:
            self._close_receiver(receiver)
            raise
        self._receiver = receiver
        self._address = receiver.sock.getsockname()[:2]
        self._running = True
        self._t0 = self._clock.now()
        if not self._stepped:
            self._loop_thread = threading.Thread(target=self._loop, name="HapticEmulator-loop", daemon=True)
            self._loop_thread.start()
        logger.debug("haptic emulator on %s:%d streaming to %s:%d", *self._address, *self._target)
        return self

    def stop(self) -> None:
        """Stop the threads and close the sockets (safe to call twice).

        Raises
        ------
        HapticError
            The trajectory or hand raised or returned a bad sample on the
            pacing thread (the original exception is the cause).
        """
        if not self._running:
            return
        self._stop.set()
        if self._loop_thread is not None and self._loop_thread is not threading.current_thread():
            self._loop_thread.join(timeout=5.0)
        self._loop_thread = None
        with self._cond:
            receiver, self._receiver = self._receiver, None
            foreign, self._foreign_socket = self._foreign_socket, None
        if receiver is not None:
            self._close_receiver(receiver)
        if foreign is not None:
            foreign.close()
        with self._cond:
            self._running = False
            self._cond.notify_all()
        logger.debug("haptic emulator stopped: %s", self.stats)
        if self._error is not None:
            error, self._error = self._error, None
            raise HapticError(f"the emulator's motion failed: {error}") from error

    def __enter__(self) -> HapticEmulator:
        return self.start()

    def __exit__(self, *exc_info: Any) -> None:
        self.stop()

    def _open_receiver(self, *, avoid_port: int | None = None) -> _Receiver:
        sock = bind_udp(self._host, 0)
        if avoid_port is not None and sock.getsockname()[1] == avoid_port:
            other = bind_udp(self._host, 0)  # the old port is still closing: take another
            sock.close()
            sock = other
        stop = threading.Event()
        if not self._threaded:
            sock.setblocking(False)  # polled by the caller: every read returns at once
            return _Receiver(sock, None, stop)
        thread = threading.Thread(target=self._receive_loop, args=(sock, stop), name="HapticEmulator-rx", daemon=True)
        receiver = _Receiver(sock, thread, stop)
        thread.start()
        return receiver

    @staticmethod
    def _close_receiver(receiver: _Receiver) -> None:
        receiver.stop.set()
        if receiver.thread is not None:
            wake(receiver.sock)
            if receiver.thread is not threading.current_thread():
                receiver.thread.join(timeout=5.0)
        receiver.sock.close()

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) this device is bound to (the last one while it has disappeared)."""
        if self._address is None:
            raise HapticError("the HapticEmulator has not been started: no address is bound")
        return self._address

    @property
    def target(self) -> tuple[str, int]:
        """The host's address, where poses go."""
        return self._target

    @property
    def clock(self) -> Clock:
        """The device's clock."""
        return self._clock

    @property
    def stepped(self) -> bool:
        """Whether the caller runs the periods (:meth:`tick`)."""
        return self._stepped

    @property
    def threaded(self) -> bool:
        """Whether a thread receives the host's wrenches (else the caller does: :meth:`poll`)."""
        return self._threaded

    @property
    def present(self) -> bool:
        """Whether the device is on the network (running and not :meth:`disappear`-ed)."""
        return self._running and self._receiver is not None

    @property
    def done(self) -> bool:
        """True once a replay has sent its last row (never for a trajectory or a hand)."""
        return self._done.is_set()

    # -- faults ---------------------------------------------------------------

    @property
    def faults(self) -> HapticFaults:
        """The faults injected each period."""
        return self._faults

    def inject_faults(self, **changes: Any) -> HapticFaults:
        """Change some fault settings (:class:`HapticFaults`), keeping the others; return them all.

        Examples
        --------
        >>> from devices.haptic import SigningKey
        >>> device = HapticEmulator(("127.0.0.1", 9), signing=SigningKey.generate())
        >>> device.inject_faults(unsigned=2, flood=10)
        HapticFaults(garbage=0, flood=10, unsigned=2, bad_signature=0, replayed=0, foreign=0)
        >>> device.clear_faults() == HapticFaults()
        True
        """
        faults = dataclasses.replace(self._faults, **changes)
        self._faults, self._faults_on = faults, faults != HapticFaults()
        return faults

    def clear_faults(self) -> HapticFaults:
        """Switch every fault off; return the new (empty) :class:`HapticFaults`."""
        self._faults, self._faults_on = HapticFaults(), False
        return self._faults

    def disappear(self) -> None:
        """Leave the network: stop sending and close the socket, as a device unplugged.

        The motion and the rendering go on (the watchdog drops the force to
        zero); no pose is produced, so the counter does not advance.  Nothing
        happens when it has already gone.

        Raises
        ------
        HapticError
            The emulator is not running.
        """
        if not self._running:
            raise HapticError("the HapticEmulator is not running")
        with self._cond:
            receiver, self._receiver = self._receiver, None
            if receiver is not None:
                self._counts["disappearances"] += 1
        if receiver is not None:
            self._close_receiver(receiver)
            logger.info("haptic emulator left %s:%d", *self._address)

    def reappear(self) -> tuple[str, int]:
        """Come back on a new socket and a new port; return the new address.

        The pose counter goes on from where it stopped and the signing
        timestamps stay ahead, so a host that has waited out its re-pin
        timeout takes the new address.  Nothing happens when it is present.

        Raises
        ------
        HapticError
            The emulator is not running.
        HapticIOError
            No socket can be bound.
        """
        if not self._running:
            raise HapticError("the HapticEmulator is not running")
        if self._receiver is not None:
            return self.address
        receiver = self._open_receiver(avoid_port=self._address[1] if self._address else None)
        with self._cond:
            self._receiver = receiver
            self._address = receiver.sock.getsockname()[:2]
            self._counts["reappearances"] += 1
            self._cond.notify_all()
        logger.info("haptic emulator back on %s:%d", *self._address)
        return self._address

    # -- what it renders ------------------------------------------------------

    def _render(self, now: float) -> tuple[list[float], list[float], bool]:
        if self._command_time is None or now - self._command_time > self.watchdog_s:
            return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], False
        return self._force, self._torque, True

    @property
    def rendered_force(self) -> np.ndarray:
        """The force rendered now (N), shape (3,): saturated, or zero after the watchdog."""
        with self._cond:
            return np.array(self._render(self._clock.now())[0])

    @property
    def rendered_torque(self) -> np.ndarray:
        """The torque rendered now (N·m), shape (3,): saturated, or zero after the watchdog."""
        with self._cond:
            return np.array(self._render(self._clock.now())[1])

    def rendered_history(self) -> tuple[np.ndarray, np.ndarray]:
        """Return what was rendered at each period (the latest `history` of them).

        Returns
        -------
        times : numpy.ndarray, shape (n,)
            Device time of each period (s since start, on its clock).
        wrenches : numpy.ndarray, shape (n, 6)
            The rendered ``[Fx, Fy, Fz, Tx, Ty, Tz]``.
        """
        with self._cond:
            rows = np.array(self._history, dtype=np.float64).reshape(-1, 7)
        return rows[:, 0], rows[:, 1:]

    def round_trips(self) -> np.ndarray:
        """Return the round trips (s, device clock): from sending a pose to accepting the first wrench that answers it."""
        with self._cond:
            return np.array(self._round_trips, dtype=np.float64)

    @property
    def stats(self) -> EmulatorStats:
        """A snapshot of the counters."""
        with self._cond:
            return EmulatorStats(**self._counts)

    def last_wrench(self) -> DeviceWrench | None:
        """The latest wrench accepted, or None before the first."""
        with self._cond:
            return self._last_wrench

    def _wait(self, ready: Callable[[], Any], timeout: float, what: str) -> Any:
        timeout = check_timeout(timeout)
        deadline = time.monotonic() + timeout  # real time: datagrams cross a real socket
        if not self._threaded:
            return self._poll_until(ready, deadline, timeout, what)
        with self._cond:
            while True:
                result = ready()
                if result is not None:
                    return result
                if not self._running:
                    raise HapticError(f"the HapticEmulator is not running: no waiting for {what}")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    stats = EmulatorStats(**self._counts)
                    raise HapticTimeout(f"waited {timeout} s for {what} in vain ({stats})")
                self._cond.wait(remaining)

    def _poll_until(self, ready: Callable[[], Any], deadline: float, timeout: float, what: str) -> Any:
        """:meth:`_wait` without a receive thread: poll the socket until `ready()` returns something."""
        while True:
            if not self._running:
                raise HapticError(f"the HapticEmulator is not running: no waiting for {what}")
            self._poll()
            with self._cond:
                result = ready()
                if result is not None:
                    return result
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    stats = EmulatorStats(**self._counts)
                    raise HapticTimeout(f"waited {timeout} s for {what} in vain ({stats})")
            receiver = self._receiver
            if receiver is None:  # gone from the network: nothing can come
                time.sleep(min(remaining, 0.01))
            else:
                readable(receiver.sock, remaining, "the haptic emulator")

    def poll(self, timeout: float = 0.0) -> int:
        """Receive and handle every datagram waiting, in the caller's thread (``threaded=False``).

        :meth:`tick` polls first, so a wrench sent before a period is
        rendered in it.

        Parameters
        ----------
        timeout : float, default 0.0
            Real seconds to wait for a first datagram when none is waiting.

        Returns
        -------
        int
            Datagrams handled (accepted or dropped and counted); 0 while the
            device has :meth:`disappear`-ed.

        Raises
        ------
        HapticError
            The emulator has a receive thread, or is not running.
        HapticIOError
            The socket failed.
        """
        timeout = check_timeout(timeout)
        if self._threaded:
            raise HapticError("poll() receives for an emulator made with threaded=False; this one has a thread")
        if not self._running:
            raise HapticError("the HapticEmulator is not running")
        return self._poll(timeout)

    def _poll(self, timeout: float = 0.0) -> int:
        receiver = self._receiver
        if receiver is None:
            return 0
        return receive_waiting(receiver.sock, self._take, timeout, "the haptic emulator", receiver.poller)

    def _take(self, data: bytes, sender: tuple) -> None:
        self._handle(data, sender, self._clock.now())

    def wait_for(self, predicate: Callable[[EmulatorStats], bool], *, timeout: float = 1.0) -> EmulatorStats:
        """Wait until `predicate(stats)` holds (checked every period and datagram); return those stats.

        Raises
        ------
        HapticTimeout
            The predicate did not hold within `timeout` (s, real time).
        HapticError
            The emulator is not running.
        """
        if not callable(predicate):
            raise TypeError(f"predicate must be callable, got {predicate!r}")

        def ready() -> EmulatorStats | None:
            stats = EmulatorStats(**self._counts)
            return stats if predicate(stats) else None

        return self._wait(ready, timeout, "the condition")

    def wait_for_wrench(
        self, *, newer_than: int | None = None, answering: int | None = None, timeout: float = 1.0
    ) -> DeviceWrench:
        """Wait until a wrench has been accepted (newer than, or answering, a given counter); return it.

        Parameters
        ----------
        newer_than : int, optional
            A wrench counter (the ``seq`` of :meth:`last_wrench`, or of a
            :meth:`HapticStream.send_wrench` before the one awaited): wait for
            a wrench whose ``seq`` is ahead of it (modulo ``2**32``).
        answering : int, optional
            A pose counter (:meth:`tick` returns it): wait for a wrench whose
            ``pose_seq`` is it or ahead of it, i.e. computed after the host
            had that pose.
        timeout : float, default 1.0
            Longest wait (s, real time).

        Returns
        -------
        DeviceWrench
            The latest wrench accepted.

        Raises
        ------
        HapticTimeout
            No such wrench within `timeout`.
        HapticError
            The emulator is not running.
        """
        if newer_than is not None:
            newer_than = (newer_than if type(newer_than) is int else check_integer(newer_than, "newer_than")) % _UINT32
        if answering is not None:
            answering = check_integer(answering, "answering") % _UINT32

        def ready() -> DeviceWrench | None:
            wrench = self._last_wrench
            if wrench is None:
                return None
            if newer_than is not None and not _ahead(wrench.seq, newer_than):
                return None
            if answering is not None and not (wrench.pose_seq == answering or _ahead(wrench.pose_seq, answering)):
                return None
            return wrench

        what = "a wrench" + (f" after seq {newer_than}" if newer_than is not None else "") + (
            f" answering pose {answering}" if answering is not None else ""
        )
        return self._wait(ready, timeout, what)

    def wait_done(self, *, timeout: float = 1.0) -> None:
        """Wait until a replay has sent its last row.

        Raises
        ------
        HapticTimeout
            It did not finish within `timeout` (a trajectory never does).
        """
        if not self._done.wait(check_timeout(timeout)):
            raise HapticTimeout(f"the replay did not finish within {timeout} s")

    # -- the haptic loop ------------------------------------------------------

    def tick(self) -> int | None:
        """Run one haptic period now (stepped mode): render, sample, inject, send, record.

        Returns
        -------
        int or None
            The counter of the last pose sent (the flood's last), or None when
            none went out (withheld by `drop`, the device gone, a replay done).

        Raises
        ------
        HapticError
            The emulator is not running, or is not stepped (it paces itself).
        ValueError, TypeError
            The trajectory or hand returned a bad sample (its own exceptions
            pass through).
        """
        if not self._stepped:
            raise HapticError("tick() runs a stepped emulator (stepped=True); this one paces itself")
        if not self._running:
            raise HapticError("the HapticEmulator is not running")
        if not self._threaded:
            self._poll()  # the wrenches sent before this period
        return self._tick(self._clock.now())

    def _loop(self) -> None:
        clock = self._clock
        next_tick = clock.now()
        while not self._stop.is_set():
            delay = next_tick - clock.now()
            if delay > 0 and self._stop.wait(delay):
                return
            try:
                self._tick(clock.now())
            except Exception as exc:
                logger.error("the haptic emulator's motion failed: %s", exc)
                self._error = exc
                self._done.set()
                return
            next_tick += self._period
            behind = clock.now() - next_tick
            if behind > self._period:
                skipped = int(behind / self._period)
                next_tick += skipped * self._period
                with self._cond:
                    self._counts["overruns"] += skipped

    def _next_sample(self, t: float, force: list[float], torque: list[float]) -> tuple | None:
        if self._hand is not None:
            return _check_sample(self._hand(t, np.array(force), np.array(torque)), t, "hand")
        if self._replay is None:
            return _check_sample(self._trajectory(t), t)
        if self._row >= len(self._replay):
            self._done.set()
            return None
        self._row += 1
        return self._replay[self._row - 1]

    def _tick(self, now: float) -> int | None:
        t = now - self._t0
        with self._cond:
            force, torque, fresh = self._render(now)
            if self._was_fresh and not fresh:
                self._counts["watchdog_trips"] += 1
            self._was_fresh = fresh
        sample = self._next_sample(t, force, torque)
        receiver = self._receiver
        last = None
        sent = dropped = 0
        injected: dict[str, int] | None = None
        if sample is not None and receiver is not None:
            time_usec = max(0, int(t * 1e6))
            faults = self._faults
            if self._faults_on:
                injected = collections.Counter()
                self._inject(receiver.sock, faults, time_usec, injected)
            for _ in range(faults.flood):
                seq = self._seq
                self._seq = (seq + 1) % _UINT32
                if self._drop is not None and seq in self._drop:
                    dropped += 1
                    continue
                frame = self._codec.encode_pose(time_usec, sample[0], sample[1], sample[2], seq)
                # Noted before sending: the answer may come before sendto returns.
                self._ring_time[seq % _RING] = self._clock.now()
                self._ring_seq[seq % _RING] = seq
                self._send(receiver.sock, frame, self._peer)
                self._sent_frames.append(frame)
                sent += 1
                last = seq
        with self._cond:
            self._counts["sent"] += sent
            self._counts["dropped"] += dropped
            if injected:
                for name, n in injected.items():
                    self._counts[name] += n
            self._history.append((t, *force, *torque))
            if self._threaded:  # without a receive thread nobody waits on the condition: they poll
                self._cond.notify_all()
        return last

    @staticmethod
    def _send(sock: socket.socket, frame: bytes, target: tuple) -> None:
        try:
            sock.sendto(frame, target)
        except OSError as exc:
            logger.debug("cannot send to %s: %s", target, exc)

    def _inject(self, sock: socket.socket, faults: HapticFaults, time_usec: int, counts: dict) -> None:
        """Send the period's injected datagrams (before its own pose)."""
        target = self._peer
        seq = (self._seq + _FAULT_SEQ_AHEAD) % _UINT32
        for _ in range(faults.garbage):
            self._send(sock, self._rng.bytes(int(self._rng.integers(1, 91))), target)
        counts["injected_garbage"] += faults.garbage
        for codec, n, name in (
            (self._unsigned_codec, faults.unsigned, "injected_unsigned"),
            (self._wrong_codec, faults.bad_signature, "injected_bad_signature"),
        ):
            for _ in range(n):
                self._send(sock, codec.encode_pose(time_usec, FAULT_POSITION, (1, 0, 0, 0), FAULT_BUTTONS, seq), target)
            counts[name] += n
        old = list(self._sent_frames)[: faults.replayed]
        for frame in old:
            self._send(sock, frame, target)
        counts["injected_replayed"] += len(old)
        if faults.foreign and self._last_wrench is not None:  # once the host has pinned this device
            if self._foreign_socket is None:
                self._foreign_socket = bind_udp(self._host, 0)
            for _ in range(faults.foreign):
                frame = self._foreign_codec.encode_pose(time_usec, FAULT_POSITION, (1, 0, 0, 0), FAULT_BUTTONS, seq)
                self._send(self._foreign_socket, frame, target)
            counts["injected_foreign"] += faults.foreign

    # -- the wrenches ---------------------------------------------------------

    def _receive_loop(self, sock: socket.socket, stop: threading.Event) -> None:
        while not (stop.is_set() or self._stop.is_set()):
            try:
                data, sender = sock.recvfrom(_MAX_DATAGRAM)
            except socket.timeout:
                continue
            except (ConnectionRefusedError, ConnectionResetError):
                continue
            except OSError as exc:
                if not (stop.is_set() or self._stop.is_set()):
                    logger.error("the haptic emulator's socket failed: %s", exc)
                return
            if stop.is_set() or self._stop.is_set():
                return
            self._handle(data, sender[:2], self._clock.now())

    def _handle(self, data: bytes, sender: tuple, received: float) -> None:
        verdict = self._gate.check(data)
        with self._cond:
            if not isinstance(verdict, Candidate):
                kind, detail = verdict
                logger.debug("dropped a datagram from %s (%s): %s", sender, kind, detail)
                self._counts[kind] += 1
            elif sender != self._peer:
                logger.debug("dropped a wrench from %s: the host is %s", sender, self._peer)
                self._counts["foreign"] += 1
            else:
                self._gate.commit(verdict)
                self._accept(verdict.message, received)
            if self._threaded:  # without a receive thread nobody waits on the condition: they poll
                self._cond.notify_all()

    def _accept(self, message: Any, received: float) -> None:
        """Take a wrench from the host (the lock is held)."""
        skipped = self._tracker.update(message.seq)
        if skipped is None:
            self._counts["reordered"] += 1
            return
        self._counts["lost"] += skipped
        self._counts["received"] += 1
        force, torque = list(message.force), list(message.torque)
        if not (all(map(math.isfinite, force)) and all(map(math.isfinite, torque))):
            self._counts["nonfinite"] += 1
            force, torque = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        else:
            force, cut_force = _saturate(force, self.max_force)
            torque, cut_torque = _saturate(torque, self.max_torque)
            self._counts["saturated"] += cut_force or cut_torque
        self._force, self._torque, self._command_time = force, torque, received
        rendered_force, rendered_torque = np.array(force), np.array(torque)
        rendered_force.setflags(write=False)
        rendered_torque.setflags(write=False)
        self._last_wrench = DeviceWrench(
            int(message.seq), int(message.pose_seq), rendered_force, rendered_torque, received
        )
        slot = message.pose_seq % _RING
        if self._ring_seq[slot] == message.pose_seq:
            self._round_trips.append(received - self._ring_time[slot])
            self._ring_seq[slot] = -1
