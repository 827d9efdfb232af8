"""The teleoperation host against a world node in another process (:mod:`sim.container._node`).

::

    node process:  world (MuJoCo) -> SensorEmulator ==CAN (vcan0, or a virtual bus in one process)==+
                   SimArm <- ArmServer <==UDP 127.0.0.1, HMAC-signed (sim.container._armlink)==+    |
    host process:  FTSensor <========================================================|====+
                   -> TeleopLoop -> HapticStream ==UDP 127.0.0.1, MAVLink 2 signed==> HapticEmulator
                      (the teacher's hand)  -> the pose back -> TeleopLoop -> RemoteArm ==+

Both processes read the machine's one monotonic clock (:data:`ftkit.clock.WALL_CLOCK`): the world's
joint states, the sensor's samples and the host's events share its time base.  Or, ``clock="simulated"``
against a node started with ``--clock host``, they run in lockstep on the host's
:class:`ftkit.clock.SimulatedClock`: before each period the host sets the node's clock over the arm link
and waits for its ack, then the period's CAN request, haptic exchange and arm requests go as on the wall
clock, each waiting for its answer (the haptic stream and device without threads, as in
:class:`ContainerTeleop`'s lockstep).  The run's outcome then depends on neither process's speed, which is
how it runs in a software-emulated VM; the timeouts stay real seconds (a node that died is found by its
silence, within one period of the world's time).  The trial is the one
:class:`ContainerTeleop` runs on the wall clock (the same operator's hand and the same recording of
the demonstration, its ``box`` and ``ball`` channels from the node's state replies), and the same
:class:`TrialReport` comes back.
"""

from __future__ import annotations

import logging
import math
import sys
import time
import types
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation

from ftkit.clock import WALL_CLOCK, SimulatedClock
from sim.container._armlink import RemoteArm, arm_link_key

__all__ = ["RemoteLink", "run_remote", "add_remote_command", "REMOTE_CLOCKS"]

#: The host's clocks: the machine's (against a node on the wall clock) or lockstep (a node on ``--clock host``).
REMOTE_CLOCKS = ("wall", "simulated")

logger = logging.getLogger(__name__)

#: Real seconds the host waits for the device's first pose.
IO_TIMEOUT_S = 10.0


class _ProbedSensor:
    """The loop's wrench source when probing: the driver, each read's start noted on the link (perf_counter).

    The sample the node produces for that read comes after it (the request goes out in the read), the
    first of the node's probed instants after it (see ``bench/teleop.py``).
    """

    def __init__(self, sensor: Any, link: RemoteLink) -> None:
        self.sensor, self.link = sensor, link

    @property
    def stats(self) -> Any:
        """The driver's counters: the loop watches them."""
        return self.sensor.stats

    def read(self) -> Any:
        self.link.last_source_time = time.perf_counter()
        return self.sensor.read()


class _FarHand:
    """The trial's view of an operator whose hand and device run elsewhere: never pressed here, nothing felt.

    The far hand presses by itself; it is not asked to press again when the loop drops out.
    """

    teacher = "elsewhere"
    t_press = None
    rendered: dict = {}
    felt: list = []

    def repress(self) -> None:
        pass

    def reengage(self) -> None:
        pass


def _device_stats(emulator: Any) -> dict:
    """The emulator's counters (none for a device elsewhere)."""
    from sim.container._teleop import _stats

    return {} if emulator is _FarHand else _stats(emulator.stats)


class RemoteLink:
    """What the host knows of the world, for the operator's hand and the trial: the node's last state reply.

    The hand runs on the device's thread and the trial on the loop's; both read :attr:`RemoteArm.latest`,
    which each of the loop's ``joint_state`` reads refreshes (once per sensor period).
    """

    def __init__(self, arm: RemoteArm, clock: Any, origin: float) -> None:
        self.arm, self.clock, self.origin = arm, clock, float(origin)
        self.last_source_time = math.nan

    def world_time(self, t: float) -> float:
        return round(t - self.origin, 9)

    def sensor_pose(self) -> np.ndarray:
        return self.arm.latest.T_base_sensor.copy()

    def ball(self) -> tuple[bool, np.ndarray]:
        state = self.arm.latest
        return state.inside, state.ball.copy()


def run_remote(
    calibration: Any,
    *,
    node: tuple[str, int],
    key: Any,
    can: str,
    base_id: int = 0x20,
    teacher: str = "strategy",
    position: int = 0,
    seed: int = 0,
    time_limit: float = 10.0,
    sensor_rate_hz: float = 100.0,
    haptic_rate_hz: float = 200.0,
    can_timeout: float | None = None,
    arm_timeout: float | None = None,
    state_tolerance_s: float = 0.05,
    record: Any = None,
    on_begin: Callable[[float], Any] | None = None,
    clock: str = "wall",
    controller: Any = None,
    conditioner: Any = None,
    probe: bool = False,
    timing_window: int = 8192,
    arm_prefetch: bool | None = None,
    device: Callable[[tuple[str, int]], Callable[[], Any]] | None = None,
    max_real_s: float | None = None,
) -> Any:
    """One teleoperated demonstration against a world node in another process, on the wall clock or in lockstep.

    Parameters
    ----------
    calibration : ftkit.io.CalibrationFile
        The world's calibration (its filter at `sensor_rate_hz`).
    node : (str, int)
        The node's arm server (its READY line's ``arm=``).
    key : path-like or devices.haptic.SigningKey
        The key file the node loads too; it also signs the haptic stream (this process's two ends).
    can : str
        ``INTERFACE:CHANNEL`` of the node's bus (``socketcan:vcan0``).
    base_id : int, default 0x20
    teacher : {"strategy", "random"}, default "strategy"
    position : int, default 0
        Index into :data:`~sim.container.INITIAL_POSITIONS`.
    seed : int, default 0
        Seeds the teacher and the hand.
    time_limit : float, default 10.0
        Longest demonstration (s) after the engagement.
    sensor_rate_hz, haptic_rate_hz : float
        The force path's rate (the calibration's) and the motion path's and device's.
    can_timeout, arm_timeout : float, optional
        Real seconds a sensor request and an arm request may take (default: 0.05 and 0.1 on the wall
        clock, 1 s each in lockstep, where nothing is late and only a dead node is silent).
    state_tolerance_s : float, default 0.05
        The conditioner's: how far apart a sample and the joint state it is conditioned with may be
        measured (the joints cross a second link after the sample; 20 ms in one process).
    record : path-like, optional
        Write the demonstration here as it happens (:class:`ftkit.io.DemoRecorder`, crash-safe).
    on_begin : callable, optional
        Called with the world's time when the operator engages (the recording starts).
    clock : {"wall", "simulated"}, default "wall"
        The machine's clock, or lockstep on the host's simulated clock against a node started with
        ``--clock host`` (see the module notes); `haptic_rate_hz` is then a whole multiple of
        `sensor_rate_hz`.
    controller : Teacher, optional
        The operator's teacher (``tilt(percept, dt)``, its ``kind`` the label) instead of the one
        `teacher` names.
    conditioner : ftkit.conditioning.WrenchConditioner, optional
        The conditioning chain (reset here), at `sensor_rate_hz`, instead of the calibration's (whose
        filter's rate must then be `sensor_rate_hz`); e.g. :class:`ContainerTeleop`'s at 1 kHz, its
        filter redesigned.
    probe : bool, default False
        Time every wrench: ``latency`` rows ``(send start, send end, rendered)`` in real seconds after the
        start of the sensor read it came from, and ``extra["probe"]`` rows ``(seq, read start, send start,
        send end, rendered)`` per wrench sent (NaN: not seen rendered), seconds of :func:`time.perf_counter`,
        which a node started with ``--probe`` on this machine reads too (its sample is the first of its
        instants after the read start).
    timing_window : int, default 8192
        Runs per stage kept for the loop's percentiles.
    arm_prefetch : bool, optional
        Whether the arm's state for the next sensor period is asked for as each one is taken
        (:class:`~sim.container._armlink.RemoteArm`'s `prefetch`, the joints then up to half the
        conditioner's ``state_tolerance_s`` old, stamped with their time): the link's round trip leaves
        the force path.  By default on the wall clock; never in lockstep (each request is answered at the
        host's time before the next goes).
    device : callable, optional
        The operator's device elsewhere (wall clock only): ``device(stream_address)`` starts it (e.g.
        ``python -m sim.container device``, :mod:`sim.container._device`, in a process of its own) and
        returns the function that stops it; this process then runs no device and no hand (the report's
        ``device`` counters and ``felt`` are empty, the probe's renderings NaN: the device notes them).
    max_real_s : float, optional
        End the trial after this many real seconds of the loop (wall clock), whatever `time_limit`
        says: a benchmark's row lasts as long whatever rate the loop keeps.

    Returns
    -------
    TrialReport
        ``lost_samples``: sensor requests left unanswered; ``extra``: ``late`` (force periods the loop
        missed), ``arm_timeouts``, ``state`` and ``faults`` at the end, ``origin`` (the clock time of
        the world's zero), ``recorded`` (samples handed to the recorder), and on the world's time
        ``last_sample_at`` (the last recorded), ``zero_force_at`` (the first device period after it
        that rendered no force: NaN when it never stopped rendering) and ``stopped_at`` (the loop's
        stop event).
    """
    import can as python_can

    from devices.ftcan import FTSensor, parse_can_address
    from devices.haptic import HapticEmulator, HapticStream, SigningKey, load_key_file
    from ftkit.conditioning import WrenchConditioner
    from ftkit.frames import HapticMapping
    from ftkit.io import COMMANDERS, DemoRecorder
    from ftkit.kinematics import Robot
    from ftkit.teleop import SafetyLimits, TeleopLoop, teleop_channels
    from ftkit.validation import check_positive
    from devices.ftcan._bus import echo_free
    from sim.container._demos import INITIAL_POSITIONS
    from sim.container._sensor import WristSensor
    from sim.container._teachers import make_teacher
    from sim.container._teleop import (
        STATUS_CODES,
        STATUS_EMPTIED,
        WARMUP_S,
        TrialReport,
        _Hand,
        _stats,
        _Stream,
        _Trial,
        demo_channels,
        rate_ratio,
        run_lockstep,
    )
    from sim.container._world import HOME_Q, BoxConfig

    if clock not in REMOTE_CLOCKS:
        raise ValueError(f"clock must be one of {REMOTE_CLOCKS}, got {clock!r}")
    lockstep = clock == "simulated"
    ratio = rate_ratio(haptic_rate_hz, sensor_rate_hz) if lockstep else None
    can_timeout = (1.0 if lockstep else 0.05) if can_timeout is None else can_timeout
    arm_timeout = (1.0 if lockstep else 0.1) if arm_timeout is None else arm_timeout
    host_clock = SimulatedClock() if lockstep else WALL_CLOCK
    robot = Robot.bundled("rx60")
    if conditioner is None:
        conditioner = WrenchConditioner.from_calibration(calibration, robot=robot,
                                                         saturation=WristSensor().full_scale,
                                                         state_tolerance_s=state_tolerance_s)
    elif not isinstance(conditioner, WrenchConditioner):
        raise TypeError(f"conditioner must be a WrenchConditioner or None, got {type(conditioner).__name__}")
    if not isinstance(probe, bool):
        raise TypeError(f"probe must be a bool, got {probe!r}")
    if max_real_s is not None:
        max_real_s = check_positive(max_real_s, "max_real_s")
        if clock != "wall":
            raise ValueError("max_real_s bounds a trial on the wall clock only")
    conditioner.reset()
    if abs(conditioner.fs - sensor_rate_hz) > 1e-9 * sensor_rate_hz:
        raise ValueError(f"sensor_rate_hz={sensor_rate_hz:g} is not the calibration filter's {conditioner.fs:g} Hz")
    T_haptic_base = np.eye(4)
    T_haptic_base[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    p0 = robot.sensor_pose(HOME_Q)[:3, 3]
    limits = SafetyLimits(workspace=(p0 - 0.15, p0 + 0.15))
    signing = key if isinstance(key, SigningKey) else load_key_file(key)
    s_teacher, s_hand = np.random.SeedSequence([seed, position]).spawn(2)
    if controller is None:
        controller = make_teacher(teacher, BoxConfig(), np.random.default_rng(s_teacher))
    elif not callable(getattr(controller, "tilt", None)):
        raise TypeError(f"controller must be a teacher (tilt), got {type(controller).__name__}")
    labels = {"kind": str(getattr(controller, "kind", teacher)), "initial_position": int(position), "seed": int(seed),
              "initial_uv": [float(v) for v in INITIAL_POSITIONS[position]]}
    closers: list[Callable[[], Any]] = []
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        interface, channel = parse_can_address(can)
        bus = python_can.Bus(interface=interface, channel=channel)
        closers.append(bus.shutdown)
        if arm_prefetch is None:
            arm_prefetch = not lockstep
        if arm_prefetch and lockstep:
            raise ValueError("arm_prefetch=True needs the wall clock: in lockstep every request is answered in turn")
        prefetch = conditioner.state_tolerance_s / 2 if arm_prefetch else None
        arm = RemoteArm(node, arm_link_key(signing), timeout=arm_timeout, prefetch=prefetch)
        closers.append(arm.close)
        if lockstep:  # start on the node's time, and find now a node that keeps its own (it refuses the clock)
            host_clock.set(arm.state().t)
            arm.set_clock(host_clock.now())
        sensor_bus = echo_free(bus, interface)
        if sensor_bus is not bus:
            closers.append(sensor_bus.shutdown)
        sensor = FTSensor(sensor_bus, base_id=base_id, timeout=can_timeout, clock=host_clock)
        closers.append(sensor.close)
        stream = HapticStream(signing=signing, clock=host_clock, threaded=not lockstep).open()
        closers.append(stream.close)
        if device is not None:  # the operator's device elsewhere: started now, its first pose pins it
            if lockstep:
                raise ValueError("device= runs the operator's device elsewhere on the wall clock only")
            closers.append(device(stream.address))
            stream.wait_for_pose(timeout=IO_TIMEOUT_S)
        recorder = None
        if record is not None:
            recorder = DemoRecorder(record, channels=demo_channels(robot), calibration=calibration, overwrite=True,
                                    metadata={"world": "sim.container", "through": "a world node in another "
                                              "process: CAN sensor node and the arm link"})
            closers.append(recorder.close)
        origin = arm.reset(INITIAL_POSITIONS[position])
        if lockstep:
            host_clock.set(origin)
        arm.state()
        link = RemoteLink(arm, host_clock, origin)
        labels["origin_s"] = origin
        if device is not None:
            hand: Any = _FarHand()
            emulator: Any = _FarHand
        else:
            hand = _Hand(link, controller, R_hb=T_haptic_base[:3, :3], rng=np.random.default_rng(s_hand),
                         press_at=WARMUP_S, device=None)
            emulator = HapticEmulator(stream.address, signing=signing, hand=hand, clock=host_clock,
                                      rate_hz=haptic_rate_hz, max_force=20.0, max_torque=2.0, watchdog_s=0.05,
                                      history=1, stepped=lockstep, threaded=not lockstep).start()
            closers.append(emulator.stop)
            if probe:
                hand.device = emulator  # the hand notes the first period that renders each wrench
            if lockstep:  # pin the device: one pose crosses before the loop starts
                seq = emulator.tick()
                stream.wait_for_pose(newer_than=seq - 1, timeout=IO_TIMEOUT_S)
            else:
                stream.wait_for_pose(timeout=IO_TIMEOUT_S)
        # the trial of ContainerTeleop on the same clock: on the wall clock the operator presses again when
        # the loop drops out; in lockstep nothing drops out but a dead node, and the trial ends with the loop
        shim = types.SimpleNamespace(link=link, specs=teleop_channels(robot), clock_name=clock, reengage=not lockstep)
        trial = _Trial(shim, n_max=int(round(time_limit * sensor_rate_hz)), labels=labels, recorder=recorder,
                       policy=None, hand=hand)
        mapping = HapticMapping(T_haptic_base, force_scale=1.0, max_force=20.0, torque_scale=1.0, max_torque=2.0,
                                watchdog_s=0.05)
        haptic = _Stream(stream, link)
        haptic.probe = probe
        loop = TeleopLoop(_ProbedSensor(sensor, link) if probe else sensor, haptic, arm, robot=robot,
                          conditioner=conditioner, mapping=mapping, limits=limits, recorder=trial, clock=host_clock,
                          sensor_rate_hz=sensor_rate_hz, haptic_rate_hz=haptic_rate_hz, estimator=False,
                          timing_window=timing_window)
        trial.loop = loop
        before = (_stats(sensor.stats), _stats(stream.stats), _device_stats(emulator))
        begun = [False]

        def until(lp: Any) -> bool:
            trial.check(lp)
            if trial.begun and not begun[0]:
                begun[0] = True
                if on_begin is not None:
                    on_begin(link.world_time(host_clock.now()))
            if max_real_s is not None and time.perf_counter() - started > max_real_s:
                return True  # the trial's real time is up (a benchmark's row): it ends as a timeout would
            return trial.done

        started = time.perf_counter()
        try:
            if lockstep:
                run_lockstep(loop, clock=host_clock, device=emulator, stream=stream, haptic=haptic, origin=origin,
                             period=1.0 / haptic_rate_hz, ratio=ratio, done=lambda: trial.done,
                             after_motion=lambda: until(loop), set_node_clock=_node_clock_setter(arm, origin))
            else:
                loop.run(until=until)
        finally:
            loop.stop("trial over")
            if lockstep:  # the stop's zero wrench reaches the device now, as its thread would take it
                emulator.poll()
        success = trial.status == STATUS_EMPTIED
        if recorder is not None and trial.begun:
            recorder.end(success=success)
        metadata = {"world": "sim.container", "fs_hz": sensor_rate_hz, "haptic_hz": haptic_rate_hz,
                    "clock": clock, "can": interface, "status_codes": STATUS_CODES, "commanders": COMMANDERS,
                    "through": "a world node in another process (CAN sensor node, arm link) by "
                               "ftkit.teleop.TeleopLoop"}
        demo = trial.demonstration(success, metadata, calibration)
        felt = np.array(hand.felt, dtype=np.float64).reshape(-1, 4)
        last = trial.rows["t"][-1] if trial.rows["t"] else -math.inf
        zero = felt[(felt[:, 0] > last) & ~np.any(felt[:, 1:], axis=1), 0]
        stops = [t for t, kind, _ in trial.events if kind == "stop"]
        after = (_stats(sensor.stats), _stats(stream.stats), _device_stats(emulator))
        rendered = hand.rendered
        probed = np.array([(seq, *sent, rendered.get(seq, math.nan)) for seq, sent in haptic.sent.items()],
                          dtype=np.float64).reshape(-1, 5)
        sensor_d, stream_d, device_d = ({k: int(a[k]) - int(b.get(k, 0)) for k in a} for a, b in zip(after, before))
        return TrialReport(
            demonstration=demo, clock=clock, sensor_rate_hz=sensor_rate_hz, haptic_rate_hz=haptic_rate_hz,
            felt=felt, events=list(trial.events),
            counts=dict(loop.counts), timing={k: loop.timing[k] for k in loop.timing}, sensor=sensor_d,
            stream=stream_d, device=device_d, latency=(probed[:, 2:] - probed[:, 1:2])[np.isfinite(probed[:, 4])], lost_samples=int(sensor_d["timeouts"]),
            real_s=time.perf_counter() - w0, cpu_s=time.process_time() - c0,
            extra={"late": int(loop.counts.get("deadline.force_missed", 0)), "arm_timeouts": arm.timeouts,
                   "state": loop.state.name, "faults": loop.faults.name or "NONE", "origin": origin,
                   "recorded": len(trial.rows["t"]), "last_sample_at": last,
                   "zero_force_at": float(zero[0]) if zero.size else math.nan,
                   "stopped_at": stops[0] if stops else math.nan, "probe": probed,
                   "arm_prefetched": arm.prefetched})
    finally:
        for close in reversed(closers):
            try:
                close()
            except Exception:  # noqa: BLE001 - closing as much as possible
                logger.exception("closing the remote teleoperation")


def _node_clock_setter(arm: Any, origin: float) -> Callable[[float], None]:
    """``set_node_clock`` for :func:`run_lockstep`: the node takes the host's time, until it is silent.

    A node that does not answer is not this function's to judge: the loop's own watchdogs find it silent
    (the sensor read times out, the arm's requests fail) and it stops; until it does the clock moves on.
    """
    from sim.container._armlink import ArmLinkTimeout

    gone = False

    def set_node_clock(t: float) -> None:
        nonlocal gone
        if gone:
            return
        try:
            arm.set_clock(t)
        except ArmLinkTimeout as exc:  # once silent, a SIGKILLed node stays so: not asked again
            logger.warning("the node did not take the clock at %.3f s (%s): the loop's watchdogs take over",
                           t - origin, exc)
            gone = True

    return set_node_clock


# ---------------------------------------------------------------------------------------------- command line


def _positive(text: str) -> float:
    import argparse

    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def add_remote_command(sub: Any) -> None:
    """Add ``remote`` to the container world's command line."""
    from pathlib import Path

    p = sub.add_parser("remote", help="one demonstration against a world node in another process (see 'node'): "
                       "the host's FTSensor on the node's bus, the loop, the signed haptic stream, the arm link")
    p.add_argument("--node", required=True, metavar="HOST:PORT", help="the node's arm server (its READY line)")
    p.add_argument("--key", required=True, type=Path, help="the key file the node loads too")
    p.add_argument("--can", required=True, metavar="INTERFACE:CHANNEL", help="the node's bus, e.g. socketcan:vcan0")
    p.add_argument("--base-id", type=lambda s: int(s, 0), default=0x20)
    p.add_argument("--calibration", type=Path, help="calibration file (JSON); by default one is made (some seconds)")
    p.add_argument("--teacher", choices=("strategy", "random"), default="strategy")
    p.add_argument("--position", type=int, default=0, help="initial ball position, 0-10 (default: 0)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--time-limit", type=_positive, default=10.0, help="longest demonstration, s (default: 10)")
    p.add_argument("--haptic-rate", type=_positive, default=200.0, help="Hz (default: 200)")
    p.add_argument("--can-timeout", type=_positive, help="s a sensor request may take (default: 0.05, lockstep 1)")
    p.add_argument("--arm-timeout", type=_positive, help="s an arm request may take (default: 0.1, lockstep 1)")
    p.add_argument("--clock", choices=REMOTE_CLOCKS, default="wall",
                   help="wall: the machine's clock; simulated: lockstep with a node started with --clock host")
    p.add_argument("--record", type=Path, help="write the demonstration (.npz) as it happens")
    p.set_defaults(handler=_remote)


def _remote(args: Any) -> int:
    import can as python_can

    from devices.ftcan import parse_can_address
    from ftkit.io import check_output_path, load_calibration
    from sim.container._armlink import _is_loopback
    from sim.container._calibration import calibrate_world
    from sim.container._liveview import summary_lines

    host, sep, port = args.node.rpartition(":")
    if not sep or not port.isdigit() or not 1 <= int(port) <= 65535 or not _is_loopback(host.strip("[]")):
        print(f"error: --node must be HOST:PORT with a loopback HOST and a port 1 to 65535, got {args.node!r}",
              file=sys.stderr)
        return 2
    try:
        parse_can_address(args.can)
    except ValueError as exc:
        print(f"error: --can: {exc}", file=sys.stderr)
        return 2
    if not 0 <= args.position <= 10:
        print(f"error: --position must be 0 to 10, got {args.position}", file=sys.stderr)
        return 2
    if args.record is not None:
        check_output_path(args.record)
    calibration = calibrate_world(seed=args.seed) if args.calibration is None else load_calibration(args.calibration)
    try:
        report = run_remote(calibration, node=(host.strip("[]"), int(port)), key=args.key, can=args.can,
                            base_id=args.base_id, teacher=args.teacher, position=args.position, seed=args.seed,
                            time_limit=args.time_limit, haptic_rate_hz=args.haptic_rate,
                            can_timeout=args.can_timeout, arm_timeout=args.arm_timeout, record=args.record,
                            clock=args.clock,
                            on_begin=lambda t: print(f"engaged at {t:.3f} s", flush=True))
    except python_can.CanError as exc:  # not an OSError: the bus would not open (python-can's own error)
        print(f"error: the CAN bus {args.can}: {exc}", file=sys.stderr)
        return 1
    x = report.extra
    print(f"remote: {args.teacher} teacher from position {args.position} against the node at {args.node}, CAN "
          f"{args.can}, sensor {report.sensor_rate_hz:g} Hz, haptic {report.haptic_rate_hz:g} Hz, signed stream")
    for line in summary_lines(report):
        print(line)
    print(f"loop: {x['state']} (faults {x['faults']}); {x['late']} late periods, {x['arm_timeouts']} arm requests "
          f"unanswered; {x['recorded']} samples recorded, the last at {x['last_sample_at']:.3f} s; zero force "
          f"rendered at {x['zero_force_at']:.3f} s; stopped at {x['stopped_at']:.3f} s; world zero at "
          f"{x['origin']:.6f} s on the clock")
    if args.record is not None:
        print(f"wrote {args.record}")
    if not report.demonstration.labels.get("success"):
        print(f"error: the box was not emptied (the loop ended {x['state']}, faults {x['faults']})", file=sys.stderr)
        return 1
    return 0
