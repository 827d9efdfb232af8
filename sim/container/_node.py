"""The container world as a sensor node of its own: the world, its wrist sensor on a CAN bus, its arm served.

``python -m sim.container node --can socketcan:vcan0 --key arm.key`` runs, in one process, the MuJoCo
world on the wall clock, a :class:`devices.ftcan.SensorEmulator` on the bus whose source is the world's
live wrench (the physics steps up to each request's time, as in :class:`ContainerTeleop`'s wall-clock
mode), and an :class:`~sim.container._armlink.ArmServer` that serves the world's arm to the host over
the authenticated loopback link of :mod:`sim.container._armlink`.  The host side is
``python -m sim.container remote`` (:func:`sim.container._remote.run_remote`): ``FTSensor`` on the same
bus, ``TeleopLoop``, the signed haptic stream and the emulated device in the teacher's hand.  Both use
the one monotonic clock of the machine, so the host's timestamps and the world's are comparable.

``--clock host`` runs the node in lockstep with its host instead (``remote --clock simulated``): the
world's clock is a :class:`ftkit.clock.SimulatedClock` that only the host's ``clock`` requests over the
arm link move (:meth:`sim.container._armlink.RemoteArm.set_clock`), before each period's sensor
request; the physics steps on the sensor's requests as in :class:`ContainerTeleop`'s simulated clock.
Every frame and datagram still crosses the bus and the socket, and a run's outcome no longer depends on
how fast either process runs (a software-emulated VM, a loaded machine), only its duration does.

The node prints one line when it serves, ``READY can=INTERFACE:CHANNEL base_id=0x20 clock=wall arm=HOST:PORT``
(flushed), and stops cleanly on SIGTERM or SIGINT (``STOPPED ...``, exit 0).

``--probe FILE`` (a latency probe, ``bench/teleop.py``'s multi-process rows) keeps the instant of every
sample the node produced, real seconds of :func:`time.perf_counter` (``CLOCK_MONOTONIC`` on Linux, the
clock a host process on the same machine reads too), and at the stop writes them with the node's CPU
time to FILE (``.npz``, atomically: :meth:`WorldNode.probe_arrays`).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from array import array
from typing import Any

from ftkit.clock import WALL_CLOCK, SimulatedClock
from sim.container._arm import SimArm, WorldLink, sensor_calibration
from sim.container._armlink import ArmServer, arm_link_key
from sim.container._teleop import LOCKSTEP_EPOCH_S

__all__ = ["WorldNode", "add_commands", "NODE_CLOCKS"]

#: The node's clocks: its own (the machine's monotonic clock) or the host's, set over the arm link.
NODE_CLOCKS = ("wall", "host")

logger = logging.getLogger(__name__)


class WorldNode:
    """The world, its sensor node on `bus` and its arm's server, on the wall clock or the host's.

    Parameters
    ----------
    bus : can.BusABC
        The bus the sensor node answers on (the caller shuts it down).
    key : bytes
        :func:`~sim.container._armlink.arm_link_key` of the key file the host loads too.
    config : BoxConfig, optional
    seed : int, default 0
        The world sensor's noise.
    base_id : int, default 0x20
        The sensor node's base identifier.
    host : str, default "127.0.0.1"
        The arm server's (loopback) address.
    port : int, default 0
        The arm server's UDP port (0: the system chooses).
    clock : {"wall", "host"}, default "wall"
        The machine's monotonic clock, or lockstep: the host's time, set by its ``clock`` requests
        (see the module notes).
    probe : bool, default False
        Keep the instant of every sample the node produces (:attr:`source_times`).
    threaded : bool, default True
        The sensor node and the arm's server each on a thread of its own (:meth:`start`); False: both
        served by :meth:`serve` in the caller's thread (a bus with a ``fileno``), so that neither waits
        for the other's hold of the interpreter's lock.

    Attributes
    ----------
    world : ContainerWorld
    link : WorldLink
    arm : SimArm
    sensor : devices.ftcan.SensorEmulator
    server : ArmServer
    source_times : array.array
        With `probe`: when each sample was produced (the world asked for its wrench), seconds of
        :func:`time.perf_counter`, in order; empty otherwise.
    """

    def __init__(self, bus: Any, key: bytes, *, config: Any = None, seed: int = 0, base_id: int = 0x20,
                 host: str = "127.0.0.1", port: int = 0, clock: str = "wall", probe: bool = False,
                 threaded: bool = True) -> None:
        from devices.ftcan import SensorEmulator
        from sim.container._sensor import WristSensor
        from sim.container._world import HOME_Q, BoxConfig, ContainerWorld

        if clock not in NODE_CLOCKS:
            raise ValueError(f"clock must be one of {NODE_CLOCKS}, got {clock!r}")
        self.clock_name = clock
        # lockstep: from LOCKSTEP_EPOCH_S, as ContainerTeleop's clock, so that a trial's times round alike
        # however many trials the node served before (see sim.container._teleop.LOCKSTEP_EPOCH_S)
        self.clock = WALL_CLOCK if clock == "wall" else SimulatedClock(start=LOCKSTEP_EPOCH_S)
        self.world = ContainerWorld(BoxConfig() if config is None else config, ball="free",
                                    sensor=WristSensor(seed=seed))
        self.link = WorldLink(self.world, self.clock)
        # on the wall clock the joints an arm reports are those of now, however late they are read; in
        # lockstep those of the world's last step, at the host's time (as in ContainerTeleop's lockstep)
        self.link.follow_clock = clock == "wall"
        self.link.reset(HOME_Q, ball_uv=(0.0, 0.0), origin=self.clock.now())
        self.arm = SimArm(self.link)
        if not isinstance(probe, bool):
            raise TypeError(f"probe must be a bool, got {probe!r}")
        if not isinstance(threaded, bool):
            raise TypeError(f"threaded must be a bool, got {threaded!r}")
        self.threaded = threaded
        self._bus = bus
        self.source_times = array("d")
        self._cpu0 = time.process_time()
        self.sensor = SensorEmulator(bus, self._probed_source if probe else self.link.source, base_id=base_id,
                                     calibration=sensor_calibration(self.world.sensor), gauge_noise=0.0,
                                     clock=self.clock, time_origin=0.0, seed=0, threaded=threaded)
        del self.source_times[:]  # the emulator's check of the source at its construction produced no sample
        self.server = ArmServer(self.arm, key, host=host, port=port,
                                set_clock=None if clock == "wall" else self._set_clock)

    def _probed_source(self, t: float) -> Any:
        """The world's ``source(t)``, its instant kept (the link stamps it as it starts)."""
        value = self.link.source(t)
        self.source_times.append(self.link.last_source_time)
        return value

    def probe_arrays(self) -> dict:
        """What a probe writes: ``source_perf_s`` (:attr:`source_times`) and ``cpu_s`` (this process's CPU time since
        the node was made, :func:`time.process_time`), as arrays.

        Examples
        --------
        >>> import can
        >>> from devices.haptic import SigningKey
        >>> from sim.container._armlink import arm_link_key
        >>> bus = can.Bus(interface="virtual", channel="node-probe-doctest")
        >>> node = WorldNode(bus, arm_link_key(SigningKey.generate()), probe=True)
        >>> reading = node._probed_source(node.clock.now())  # as the sensor node asks for one
        >>> sorted(node.probe_arrays()), node.probe_arrays()["source_perf_s"].shape
        (['cpu_s', 'source_perf_s'], (1,))
        >>> node.stop(); bus.shutdown()
        """
        import numpy as np

        return {"source_perf_s": np.frombuffer(self.source_times, dtype=np.float64).copy(),
                "cpu_s": np.array(time.process_time() - self._cpu0)}

    def _set_clock(self, t: float) -> None:
        """The host's time `t` becomes the world's clock's (never backwards)."""
        with self.link.lock:
            now = self.clock.now()
            if not t >= now:
                raise ValueError(f"t = {t!r} s is before the node's clock, {now!r} s")
            self.clock.set(t)

    def start(self) -> WorldNode:
        self.sensor.start()
        if self.threaded:
            self.server.start()
        return self

    def serve(self, stop: threading.Event, *, until: float | None = None) -> None:
        """Serve the bus and the arm link in this thread until `stop` is set or :func:`time.monotonic` passes `until`.

        For a node made with ``threaded=False`` (and started): one wait on both descriptors, each
        request answered as it comes.
        """
        import select

        if self.threaded:
            raise RuntimeError("serve() serves a node made with threaded=False; this one has its threads")
        bus_fd, arm_fd = self._bus.fileno(), self.server.fileno()
        poller = select.poll()
        poller.register(bus_fd, select.POLLIN)
        poller.register(arm_fd, select.POLLIN)
        while not stop.is_set() and (until is None or time.monotonic() < until):
            for fd, _ in poller.poll(200):
                if fd == bus_fd:
                    self.sensor.service(0.0)
                else:
                    self.server.serve_waiting()

    def stop(self) -> None:
        """Stop the sensor node and the arm's server (twice is safe)."""
        self.server.close()
        if self.sensor.running:
            self.sensor.stop()

    def kill(self) -> None:
        """As when the node's process is killed: from now on nothing answers, neither on the bus nor the link."""
        if self.sensor.running:
            self.sensor.inject_faults(silent=True)
        self.stop()

    def __enter__(self) -> WorldNode:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


# ---------------------------------------------------------------------------------------------- command line


def add_commands(sub: Any) -> None:
    """Add ``node``, ``remote`` and ``device`` to the container world's command line (each sets its ``handler``)."""
    from sim.container._remote import _positive, add_remote_command

    p = sub.add_parser("node", help="the world as its own process: its wrist sensor as a CAN node, its arm "
                       "served to a host on loopback (prints READY, stops on SIGTERM)")
    p.add_argument("--can", required=True, metavar="INTERFACE:CHANNEL",
                   help="the sensor's bus, e.g. socketcan:vcan0")
    p.add_argument("--key", required=True, help="key file both ends load (devices.haptic.create_key_file)")
    p.add_argument("--port", type=_port, default=0, help="the arm server's UDP port on 127.0.0.1 (default: any)")
    p.add_argument("--base-id", type=lambda s: int(s, 0), default=0x20, help="the sensor node's base id")
    p.add_argument("--seed", type=int, default=0, help="the world sensor's noise")
    p.add_argument("--duration", type=_positive, help="stop after this many seconds")
    p.add_argument("--clock", choices=NODE_CLOCKS, default="wall",
                   help="wall: the machine's clock; host: lockstep, the host sets the time (remote --clock simulated)")
    p.add_argument("--probe", metavar="FILE", help="at the stop, write when each sample was produced "
                   "(perf_counter seconds) and the node's CPU time to FILE (.npz)")
    p.set_defaults(handler=_node)
    add_remote_command(sub)
    from sim.container._device import add_device_command

    add_device_command(sub)


def probe_path_ok(path: Any) -> bool:
    """Whether ``--probe``'s file can be written (None: no probe asked for); a one-line error on stderr if not."""
    if path is None:
        return True
    from ftkit.io import check_output_path

    try:
        check_output_path(path)
    except (ValueError, OSError) as exc:
        print(f"error: --probe: {exc}", file=sys.stderr)
        return False
    return True


def wait_until(stop: threading.Event, deadline: float | None) -> None:
    """Return when `stop` is set or at `deadline` (``time.monotonic()``; None: never), in short waits that let signals in."""
    while not stop.wait(0.2):
        if deadline is not None and time.monotonic() >= deadline:
            return


def _has_fileno(bus: Any) -> bool:
    try:
        return bus.fileno() >= 0
    except (NotImplementedError, OSError, ValueError, AttributeError):
        return False


def _port(text: str) -> int:
    import argparse

    if not text.isdigit() or not 0 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"must be a UDP port, 0 to 65535, got {text!r}")
    return int(text)


def _node(args: Any) -> int:
    import can

    from devices.ftcan import echo_free, parse_can_address

    try:
        interface, channel = parse_can_address(args.can)
    except ValueError as exc:
        print(f"error: --can: {exc}", file=sys.stderr)
        return 2
    key = arm_link_key(args.key)
    if not probe_path_ok(args.probe):
        return 2
    try:  # the node's view of the bus (udp_multicast: without its own frames), owning the bus
        bus = echo_free(can.Bus(interface=interface, channel=channel), interface, own=True)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        print(f"error: cannot open {interface} channel {channel!r}: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        threaded = not _has_fileno(bus)  # one thread serves both where the bus can be waited on with the socket
        with WorldNode(bus, key, seed=args.seed, base_id=args.base_id, port=args.port,
                       clock=args.clock, probe=args.probe is not None, threaded=threaded) as node:
            host, port = node.server.address
            print(f"READY can={interface}:{channel} base_id={args.base_id:#04x} clock={args.clock} arm={host}:{port}",
                  flush=True)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            if not threaded:
                node.serve(stop, until=deadline)
            wait_until(stop, deadline)
        s = node.sensor.stats
        if args.probe is not None:
            from ftkit.io import atomic_write_npz

            atomic_write_npz(args.probe, node.probe_arrays())
        print(f"STOPPED requests={s.requests} frames_sent={s.frames_sent} arm={node.server.counts}", flush=True)
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        bus.shutdown()
