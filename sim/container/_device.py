"""The operator's haptic device in a process of its own: the emulated device and the hand that holds it.

``python -m sim.container device --stream HOST:PORT --key KEY --node HOST:PORT`` runs, in one process,
a :class:`devices.haptic.HapticEmulator` (on its own threads, paced at ``--rate``) that streams its
signed poses to a host's :class:`devices.haptic.HapticStream` at ``--stream`` and renders the wrenches
that come back, held by the scripted operator's hand (the one :class:`ContainerTeleop` and
:func:`~sim.container._remote.run_remote` use): it feels what the device renders and sees the world,
the box's pose and the ball, as a person beside the robot would.  The sight is the arm's state read
over the arm link from the world node (``--node``, :class:`OperatorView`, at most every 10 ms), a read-only
watcher beside the host (:class:`~sim.container._armlink.ArmServer` serves several).

So the host process keeps only the loop and its drivers (``run_remote(device=...)``): the device's two
threads no longer take the host's interpreter lock, as a real haptic device's servo loop runs on its own
controller.  The hand's clock starts with the process: it presses the dead-man 1 s after it starts and
once it feels a force; it does not press again after the loop drops out (the host's trial goes on).

The process prints ``READY device=HOST:PORT`` (flushed) once the device streams, stops on SIGTERM or
SIGINT or after ``--duration`` (``STOPPED ...``, exit 0), and with ``--probe FILE`` writes the first
instant each wrench was rendered (``seq``, ``rendered_perf_s``: :func:`time.perf_counter` seconds,
comparable with the host's on one machine), the device's counters and its CPU time (``.npz``, atomically).
"""

from __future__ import annotations

import logging
import math
import signal
import sys
import threading
import time
from typing import Any

import numpy as np

from ftkit.clock import WALL_CLOCK

__all__ = ["LevelTeacher", "OperatorView", "DeviceProcess", "add_device_command", "TEACHERS"]

logger = logging.getLogger(__name__)

#: The hands the device command can hold: the scripted teachers, and one that keeps the box level.
TEACHERS = ("strategy", "random", "level")

#: Seconds between two looks at the world (a person's sight, not the servo loop's rate).
VIEW_PERIOD_S = 0.01


class LevelTeacher:
    """A hand that keeps the box nearly level (a 0.5 degree circle at 0.2 Hz): a trial that lasts (benchmarks).

    Examples
    --------
    >>> from sim.container._teachers import Percept
    >>> u = LevelTeacher().tilt(Percept(1.25, np.zeros(3), np.zeros(3), np.zeros(2)), 0.001)
    >>> bool(np.isclose(np.hypot(*u), np.deg2rad(0.5)))
    True
    """

    kind = "level"

    def tilt(self, percept: Any, dt: float) -> np.ndarray:
        a = 2 * math.pi * 0.2 * percept.t
        return np.deg2rad(0.5) * np.array([math.cos(a), math.sin(a)])


class OperatorView:
    """What the operator sees of the world from the device's process: the arm's state over the arm link.

    The hand's ``link``: :meth:`sensor_pose` and :meth:`ball` from the latest state, read again when it
    is older than `period`; a read that fails (the node gone, a late reply) keeps the last sight
    (:attr:`misses`), and before any sight there is none (:class:`~sim.container._armlink.ArmLinkError`).

    Parameters
    ----------
    arm : sim.container._armlink.RemoteArm
        A watcher of the node's arm (its own socket; it sends nothing but state requests).
    clock : ftkit.clock.Clock, optional
        The hand's clock (the wall clock).
    period : float, default VIEW_PERIOD_S
    """

    def __init__(self, arm: Any, clock: Any = WALL_CLOCK, *, period: float = VIEW_PERIOD_S) -> None:
        from ftkit.validation import check_positive

        self.arm, self.clock = arm, clock
        self.period = check_positive(period, "period")
        self.origin = clock.now()
        self.misses = 0
        self._state: Any = None
        self._seen = -math.inf

    def _look(self) -> Any:
        from sim.container._armlink import ArmLinkError

        now = self.clock.now()
        if now - self._seen >= self.period:
            try:
                self._state = self.arm.state()
                self._seen = now
            except ArmLinkError:
                self.misses += 1
                if self._state is None:
                    raise
        return self._state

    def world_time(self, t: float) -> float:
        return round(t - self.origin, 9)

    def sensor_pose(self) -> np.ndarray:
        return self._look().T_base_sensor.copy()

    def ball(self) -> tuple[bool, np.ndarray]:
        state = self._look()
        return state.inside, state.ball.copy()


class DeviceProcess:
    """The emulated device and the operator's hand, in this process: the ``device`` command's body.

    Parameters
    ----------
    stream : (str, int)
        The host's :class:`~devices.haptic.HapticStream` address.
    key : path-like or devices.haptic.SigningKey
        The key file the host loads too (the stream's signing, the arm link's key).
    node : (str, int)
        The world node's arm server (the operator's sight).
    teacher : {"strategy", "random", "level"} or Teacher, default "level"
    seed : int, default 0
        Seeds the teacher and the hand's drift.
    rate_hz : float, default 1000
        The device's servo rate.
    probe : bool, default False
        Note the first instant each wrench is rendered (:meth:`probe_arrays`).
    """

    def __init__(self, stream: tuple[str, int], *, key: Any, node: tuple[str, int], teacher: Any = "level",
                 seed: int = 0, rate_hz: float = 1000.0, probe: bool = False) -> None:
        from scipy.spatial.transform import Rotation

        from devices.haptic import HapticEmulator, SigningKey, load_key_file
        from sim.container._armlink import RemoteArm, arm_link_key
        from sim.container._teachers import make_teacher
        from sim.container._teleop import WARMUP_S, _Hand
        from sim.container._world import BoxConfig

        signing = key if isinstance(key, SigningKey) else load_key_file(key)
        s_teacher, s_hand = np.random.SeedSequence([seed]).spawn(2)
        if isinstance(teacher, str):
            if teacher not in TEACHERS:
                raise ValueError(f"teacher must be one of {TEACHERS} or a teacher, got {teacher!r}")
            teacher = LevelTeacher() if teacher == "level" else make_teacher(teacher, BoxConfig(),
                                                                             np.random.default_rng(s_teacher))
        elif not callable(getattr(teacher, "tilt", None)):
            raise TypeError(f"teacher must be a name or a teacher (tilt), got {type(teacher).__name__}")
        self._cpu0 = time.process_time()
        self.arm = RemoteArm(node, arm_link_key(signing), timeout=0.1)
        self.view = OperatorView(self.arm)
        R_hb = Rotation.from_euler("z", 90, degrees=True).as_matrix()  # the device's mounting, as the host's
        self.hand = _Hand(self.view, teacher, R_hb=R_hb, rng=np.random.default_rng(s_hand), press_at=WARMUP_S,
                          device=None)
        try:
            self.device = HapticEmulator(stream, signing=signing, hand=self.hand, clock=WALL_CLOCK, rate_hz=rate_hz,
                                         max_force=20.0, max_torque=2.0, watchdog_s=0.05, history=1)
        except BaseException:
            self.arm.close()
            raise
        if probe:
            self.hand.device = self.device

    def start(self) -> DeviceProcess:
        self.view.origin = self.view.clock.now()  # the hand's clock starts with the stream
        self.device.start()
        return self

    def stop(self) -> None:
        """Stop the device and close the watcher's socket (twice is safe)."""
        try:
            self.device.stop()
        finally:
            self.arm.close()

    def probe_arrays(self) -> dict:
        """``seq`` and ``rendered_perf_s`` (each wrench's first rendering), ``cpu_s``, and the device's counters."""
        rendered = self.hand.rendered
        stats = self.device.stats
        counters = {f"device_{k}": np.array(v) for k, v in vars(stats).items() if type(v) is int}
        return {"seq": np.fromiter(rendered.keys(), dtype=np.int64, count=len(rendered)),
                "rendered_perf_s": np.fromiter(rendered.values(), dtype=np.float64, count=len(rendered)),
                "cpu_s": np.array(time.process_time() - self._cpu0), "view_misses": np.array(self.view.misses),
                **counters}


# ---------------------------------------------------------------------------------------------- command line


def _address(text: str) -> tuple[str, int]:
    import argparse

    from sim.container._armlink import _is_loopback

    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not port.isdigit() or not 1 <= int(port) <= 65535 or not _is_loopback(host):
        raise argparse.ArgumentTypeError(f"must be HOST:PORT with a loopback HOST and a port 1 to 65535, got {text!r}")
    return host, int(port)


def add_device_command(sub: Any) -> None:
    """Add ``device`` to the container world's command line."""
    from sim.container._remote import _positive

    p = sub.add_parser("device", help="the operator's haptic device in a process of its own: the emulated device "
                       "streaming to a host's haptic stream, held by the scripted hand (prints READY)")
    p.add_argument("--stream", required=True, type=_address, metavar="HOST:PORT", help="the host's haptic stream")
    p.add_argument("--key", required=True, help="the key file the host and the node load too")
    p.add_argument("--node", required=True, type=_address, metavar="HOST:PORT",
                   help="the world node's arm server (the operator's sight of the world)")
    p.add_argument("--teacher", choices=TEACHERS, default="level", help="the hand (default: level)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rate", type=_positive, default=1000.0, help="the device's servo rate, Hz (default: 1000)")
    p.add_argument("--duration", type=_positive, help="stop after this many seconds")
    p.add_argument("--probe", metavar="FILE", help="at the stop, write each wrench's first rendering (.npz)")
    p.set_defaults(handler=_device)


def _device(args: Any) -> int:
    from devices.haptic import HapticError
    from sim.container._node import probe_path_ok, wait_until

    if not probe_path_ok(args.probe):
        return 2
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            dev = DeviceProcess(args.stream, key=args.key, node=args.node, teacher=args.teacher, seed=args.seed,
                                rate_hz=args.rate, probe=args.probe is not None).start()
        except (HapticError, OSError) as exc:
            print(f"error: the device could not start: {exc}", file=sys.stderr)
            return 1
        try:
            host, port = dev.device.address
            print(f"READY device={host}:{port} stream={args.stream[0]}:{args.stream[1]} rate={args.rate:g}",
                  flush=True)
            wait_until(stop, None if args.duration is None else time.monotonic() + args.duration)
        finally:
            dev.stop()
        if args.probe is not None:
            from ftkit.io import atomic_write_npz

            atomic_write_npz(args.probe, dev.probe_arrays())
        s = dev.device.stats
        print(f"STOPPED sent={s.sent} received={s.received} view_misses={dev.view.misses}", flush=True)
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
