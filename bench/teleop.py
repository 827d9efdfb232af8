"""Benchmark: the container world through the device adapters against in-process loops, in the same run.

**Wall clock** (``--seconds`` of real time per row, default 60), sensor at 1 kHz and at 100 Hz, haptic
at 1 kHz, the operator's hand keeping the box nearly level (:class:`sim.container._device.LevelTeacher`),
four rows per sensor rate:

- **in-process** (the baseline): the same loop, world, arm, conditioner, mapping and hand with the
  devices replaced by direct calls (a sensor that reads the world, a device that renders what it is
  sent and asks the hand for the pose): the processing alone;
- **devices**: everything behind the real adapters in this one process
  (:class:`sim.container.ContainerTeleop`: the sensor node on a python-can bus, ``FTSensor``,
  ``TeleopLoop``, the signed MAVLink 2 stream over UDP 127.0.0.1 to the emulated device);
- **node | host+device**: the world node in a process of its own (``python -m sim.container node``:
  the world, its sensor node, the arm served over the signed arm link), the host here
  (:func:`sim.container._remote.run_remote`: ``FTSensor``, ``TeleopLoop``, the stream, the device
  and the hand), over a bus both processes open: ``udp_multicast`` (``--can`` another, e.g.
  ``socketcan:vcan0``);
- **node | host | device**: the device and the hand in a third process too (``python -m
  sim.container device``; the hand sees the world as a watcher of the arm link).

Columns: latency from the node producing a sample (its ``source`` call) to the emulated device
rendering its force (the first device period that renders it), p50/p99/max; per stage: CAN request ->
reply (the loop's ``force.read``), conditioning (with the arm's joints), mapping, ``send_wrench``, and
MAVLink send -> render; lost (requests unanswered + sensor periods the loop skipped); the force
cycles per second the loop kept; each process's CPU per force cycle.  Every instant is
:func:`time.perf_counter` (``CLOCK_MONOTONIC`` on Linux), which every process on the machine reads
alike: the node writes when it produced each sample (``--probe``), the device when it rendered each
wrench, the host when each read began and each send went; a wrench's sample is the node's first
after its read began (python-can's own frame stamps are Unix time, not used).  ``--load`` runs the
rows again while another process keeps one core busy.

**Simulated clock**: demonstrations per minute through the devices
(:func:`sim.container.collect_demonstrations`) against the in-process path
that it replaced (``InProcessTeleoperation``, a faithful copy of the deleted
``sim.container.Teleoperation`` and its collection loop), the same jobs and
seeds, the same number of worker processes.  ``--demos`` sets the size (the
CI preset's 2 x 4 by default), ``--full`` the paper's 11 x 20.

Usage::

    python bench/teleop.py                    # 60 s per wall row, 8 demonstrations
    python bench/teleop.py --seconds 20 --load --skip-sim   # take /tmp/ftkit-bench.lock on a shared machine
    python bench/teleop.py --skip-wall --full --workers 2
    python bench/teleop.py --skip-wall --repeat 3   # the ratio's median over three back-to-back runs

The machine is shared: figures are medians and percentiles of one run, and
the load average is printed with them.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import os
import subprocess
import sys
import time

from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ftkit.conditioning import WrenchConditioner
from ftkit.frames import HapticMapping
from ftkit.io import COMMANDERS, CalibrationFile, Channel, Demonstration, standard_channels
from ftkit.protocols import WrenchReading
from ftkit.teleop import TeleopLoop
from sim.container import HOME_Q, BoxConfig, ContainerTeleop, ContainerWorld, WristSensor, collect_demonstrations
from sim.container._calibration import calibrate_world
from sim.container._demos import INITIAL_POSITIONS, KINDS
from sim.container._device import LevelTeacher
from sim.container._teachers import Percept, make_teacher
from sim.container._teleop import _Hand, _rotvec_matrix

# ------------------------------------------------------------------ the baseline: the deleted in-process path

FS = 100.0
CHANNELS = ("q", "raw", "conditioned", "flags", "haptic_pose", "buttons", "target_q", "commander", "status")
BALL = Channel((3,), "float64", "m", "the ball's true centre in the sensor frame", ("x", "y", "z"))
STATUS_IN_BOX, STATUS_EMPTIED, STATUS_TIMEOUT = 0, 1, 2
STATUS_CODES = {"in_box": STATUS_IN_BOX, "emptied": STATUS_EMPTIED, "timeout": STATUS_TIMEOUT}


class InProcessTeleoperation:
    """The deleted in-process loop (sim/container/_demos.py before the devices path), copied as the baseline.

    sensor -> conditioning -> haptic rendering -> operator -> arm, in one
    thread, with no bus and no socket.

    Parameters
    ----------
    calibration : ftkit.io.CalibrationFile
        Filter, identified payload and the arm's model, for the conditioning
        chain (:meth:`ftkit.conditioning.WrenchConditioner.from_calibration`,
        which refuses a calibration made for another arm).
    config : BoxConfig, optional
        The world's parameters.
    seed : int, optional
        Seed of the sensor noise.

    Notes
    -----
    Every 10 ms: the sensor sample (mean of the true wrench over the ten
    1 ms physics steps, biased, noisy, quantised) goes through the
    :class:`~ftkit.conditioning.WrenchConditioner` with the sensor's pose
    computed by ftkit's kinematics from the measured joints; the external
    wrench, expressed in base axes about the sensor origin
    (:meth:`~ftkit.conditioning.ConditionedWrench.express`), is rendered by
    :class:`ftkit.frames.HapticMapping` (``force_scale = torque_scale =
    1``); the operator perceives the rendering and the box, moves the
    handle, and the mapping's :meth:`~ftkit.frames.HapticMapping.command`
    pose becomes joint targets through inverse kinematics.  The haptic
    device is mounted turned by 90° about the vertical (``T_haptic_base``),
    so the frame change is not a no-op.  Timestamps are the world's
    simulated time.
    """

    def __init__(self, calibration: CalibrationFile, config: BoxConfig | None = None, *,
                 seed: int | None = None) -> None:
        if not isinstance(calibration, CalibrationFile):
            raise TypeError(f"calibration must be a ftkit.io.CalibrationFile, got {type(calibration).__name__}")
        self.config = BoxConfig() if config is None else config
        self.calibration = calibration
        self.world = ContainerWorld(self.config, ball="free", sensor=WristSensor(seed=seed))
        self.conditioner = WrenchConditioner.from_calibration(calibration, robot=self.world.robot,
                                                              saturation=self.world.sensor.full_scale)
        self.T_haptic_base = np.eye(4)
        self.T_haptic_base[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
        self.per = int(round(1.0 / (FS * self.world.dt)))
        self.specs = standard_channels(6, self.world.robot.joint_names)

    def _sample(self) -> np.ndarray:
        w = self.world
        acc = np.zeros(6)
        for _ in range(self.per):
            w.step()
            acc += w.data.sensordata[:6]
        return w.sensor.measure(-acc / self.per)  # MuJoCo's sign to ftkit's (see ContainerWorld)

    def run(
        self,
        controller: Any,
        ball_uv: Any,
        *,
        time_limit: float = 40.0,
        rng: np.random.Generator | None = None,
        kind: str = "policy",
        labels: dict | None = None,
        recorder: Any = None,
    ) -> Demonstration:
        """Run one demonstration (or one trial of a learned policy).

        Parameters
        ----------
        controller : Teacher or callable
            A teacher (``tilt(percept, dt)``), or a policy
            ``policy(conditioned_wrench) -> q_target (6,)`` that commands the
            joints directly; while the conditioned wrench is invalid (the
            sensor saturates when a policy jerks the box, and the filter then
            warms up again) the policy is not asked and the arm holds its
            last target.
        ball_uv : (float, float)
            Initial ball position (normalised floor coordinates).
        time_limit : float, default 40.0
            Longest demonstration (s).
        rng : numpy.random.Generator, optional
            The hand's positional drift.
        kind : str
            The ``kind`` label stored in the result.
        labels : dict, optional
            Further labels (``initial_position``...).
        recorder : ftkit.io.DemoRecorder, optional
            Also stream the demonstration to this recorder (crash-safe); it
            must record :data:`CHANNELS` and ``ball``.

        Returns
        -------
        ftkit.io.Demonstration
            Channels ``t`` (the world's time, s), ``q``, ``raw``,
            ``conditioned``, ``flags``, ``haptic_pose`` (NaN for a policy),
            ``buttons``, ``target_q``, ``commander``, ``status`` (0 ball in the
            box, 1 the ball has left (last sample), 2 time limit reached
            (last sample)) and ``ball``; labels ``kind``, ``initial_uv``,
            ``success`` and `labels`; events ``start`` and ``stop``; the
            calibration.
        """
        rng = np.random.default_rng(0) if rng is None else rng
        w = self.world
        w.reset(HOME_Q, ball_uv=ball_uv)
        cond = self.conditioner
        cond.reset()
        # warm the filter while the box settles (1 s, not recorded)
        for _ in range(int(FS)):
            raw = self._sample()
            cond.process(raw, T_base_sensor=w.measured_sensor_pose(), timestamp=w.time)
        T_start = w.measured_sensor_pose().copy()
        R0 = T_start[:3, :3]
        mapping = HapticMapping(self.T_haptic_base, force_scale=1.0, max_force=20.0, torque_scale=1.0,
                                max_torque=2.0, watchdog_s=0.05)
        T_h0 = np.eye(4)
        T_h0[:3, 3] = [0.0, 0.0, 0.1]
        mapping.reset(T_start, T_h0)
        R_hb = self.T_haptic_base[:3, :3]
        is_teacher = hasattr(controller, "tilt")
        commander = COMMANDERS["operator" if is_teacher else "policy"]
        n_max = int(round(time_limit * FS))
        rec: dict[str, list] = {k: [] for k in ("t", *CHANNELS, "ball")}
        all_labels = {"kind": kind, "initial_uv": [float(v) for v in ball_uv], **(labels or {})}
        if recorder is not None:
            recorder.begin(**all_labels)
        drift = np.zeros(3)
        q_cmd = w.q
        status = STATUS_IN_BOX
        no_pose = np.full((4, 4), np.nan)
        events = []
        for k in range(n_max):
            raw = self._sample()
            t = w.time
            q = w.q
            T = w.measured_sensor_pose(q).copy()
            out = cond.process(raw, T_base_sensor=T, timestamp=t)
            inside = w.ball_inside()
            status = STATUS_IN_BOX if inside else STATUS_EMPTIED
            if k == n_max - 1 and inside:
                status = STATUS_TIMEOUT
            if k == 0:
                events.append((t, "start", kind))
            T_h = no_pose
            if status == STATUS_IN_BOX:
                if is_teacher:
                    R = T[:3, :3]
                    felt = mapping.render(out.express(axes="base"), t=t, now=t)
                    down = R.T @ np.array([0.0, 0.0, -1.0])
                    # the operator pictures the felt force in the box's axes
                    percept = Percept(k / FS, R.T @ (R_hb.T @ felt.force), R.T @ (R_hb.T @ felt.torque),
                                      down[:2])  # the teacher's clock starts with the demonstration
                    u = controller.tilt(percept, 1.0 / FS)
                    Rs = _rotvec_matrix(np.array([u[1], -u[0], 0.0]))
                    a = np.exp(-1.0 / (FS * 0.5))
                    drift = a * drift + np.sqrt(1 - a * a) * rng.normal(0.0, 0.0005, 3)
                    T_h = np.eye(4)
                    T_h[:3, :3] = R_hb @ R0 @ Rs @ R0.T @ R_hb.T @ T_h0[:3, :3]
                    T_h[:3, 3] = T_h0[:3, 3] + R_hb @ drift
                    T_target = mapping.command(T_h, clutch=False)
                    q_cmd = w.inverse_kinematics(T_target, q_cmd)
                elif out.valid:
                    q_cmd = np.asarray(controller(out.wrench), float)
                # a policy holds its last target while the wrench is invalid (a saturated sensor, the
                # filter warming up again after it): it never acts on a wrench computed from garbage
            row = {"t": t, "q": q, "raw": raw, "conditioned": out.wrench, "flags": int(out.flags),
                   "haptic_pose": T_h, "buttons": 0, "target_q": np.array(q_cmd, float), "commander": commander,
                   "status": status, "ball": w.ball_in_sensor()}
            for key, value in row.items():
                rec[key].append(value)
            if recorder is not None:
                recorder.record(t, **{key: v for key, v in row.items() if key != "t"})
            if status != STATUS_IN_BOX:
                events.append((t, "stop", "emptied" if status == STATUS_EMPTIED else "timeout"))
                break
            w.set_target(q_cmd)
        success = bool(status == STATUS_EMPTIED)
        if recorder is not None:
            for t_e, what, detail in events:
                recorder.event(what, t=t_e, detail=detail)
            recorder.end(success=success)
        specs = {**{name: self.specs[name] for name in ("t", *CHANNELS)}, "ball": BALL}
        channels = {key: np.asarray(v) for key, v in rec.items()}
        metadata = {"world": "sim.container", "fs_hz": FS, "status_codes": STATUS_CODES,
                    "conditioner": repr(cond)}
        return Demonstration(channels, specs=specs, events=events, labels={**all_labels, "success": success},
                             metadata=metadata, calibration=self.calibration)


_TELE: dict = {}


def _baseline_one(args: tuple) -> tuple[int, bool]:
    """One demonstration in-process, seeded as the deleted collect_demonstrations seeded it."""
    calibration, config, seed, pos_index, j, kind, uv, time_limit = args
    s_sensor, s_teacher, s_hand = np.random.SeedSequence([seed, pos_index, j]).spawn(3)
    key = calibration.to_dict()["content_sha256"]
    if key not in _TELE:
        _TELE.clear()
        _TELE[key] = InProcessTeleoperation(calibration, config)
    tele = _TELE[key]
    tele.world.sensor.rng = np.random.default_rng(s_sensor)
    teacher = make_teacher(kind, tele.config, np.random.default_rng(s_teacher))
    d = tele.run(teacher, uv, time_limit=time_limit, rng=np.random.default_rng(s_hand), kind=kind)
    return d.n_samples, bool(d.labels["success"])


def _jobs(n_positions: int, per_position: int, seed: int, time_limit: float, calibration, config) -> list:
    n_strategy = (per_position + 1) // 2
    return [(calibration, config, seed, p, j, KINDS[0] if j < n_strategy else KINDS[1], tuple(INITIAL_POSITIONS[p]),
             time_limit) for p in range(n_positions) for j in range(per_position)]


def baseline_collect(jobs: list, workers: int) -> list:
    """The deleted collection loop: a fork pool over the jobs (or this process)."""
    if workers == 1:
        return [_baseline_one(job) for job in jobs]
    with mp.get_context("fork").Pool(workers) as pool:
        return list(pool.imap(_baseline_one, jobs, chunksize=1))


# ------------------------------------------------------------------ wall clock: the in-process loop


class _DirectSensor:
    """The world's sensor read in-process: the node's source and the same quantisation, no bus."""

    def __init__(self, rt: ContainerTeleop) -> None:
        self.rt = rt
        self.cpu = np.asarray(rt.world.sensor.counts_per_unit)

    def read(self) -> WrenchReading:
        t = self.rt.clock.now()
        raw = self.rt.link.source(t)
        counts = np.rint(raw * self.cpu)
        saturated = bool(np.abs(counts).max() >= 32767)
        return WrenchReading(np.clip(counts, -32767, 32767) / self.cpu, timestamp=self.rt.clock.now(),
                             saturated=saturated)


class _DirectDevice:
    """A haptic device in-process: renders what it is sent at once, asks the hand for the pose."""

    def __init__(self, rt: ContainerTeleop, hand: _Hand) -> None:
        self.rt, self.hand = rt, hand
        self.force, self.torque = np.zeros(3), np.zeros(3)
        self.latency: list[float] = []

    def send_wrench(self, force: Any, torque: Any = None) -> None:
        self.force = np.minimum(1.0, 20.0 / max(1e-12, float(np.linalg.norm(force)))) * np.asarray(force, float)
        self.torque = np.zeros(3) if torque is None else np.asarray(torque, float)
        self.latency.append(time.perf_counter() - self.rt.link.last_source_time)

    def latest_pose(self) -> Any:
        p, q, buttons = self.hand(0.0, self.force, self.torque)
        w, x, y, z = q
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
        T[:3, 3] = p
        return SimpleNamespace(T_haptic_handle=T, buttons=int(buttons), timestamp=self.rt.clock.now())


def in_process_row(rt: ContainerTeleop, seconds: float) -> dict:
    """The loop on direct devices, the same world, arm, conditioner, mapping and hand, on the wall clock."""
    link = rt.link
    link.reset(HOME_Q, ball_uv=(0.0, 0.0), origin=rt.clock.now())
    rt.arm.enable()
    rt.conditioner.reset()
    hand = _Hand(link, LevelTeacher(), R_hb=rt.T_haptic_base[:3, :3], rng=np.random.default_rng(0), press_at=1.0,
                 device=None)
    device = _DirectDevice(rt, hand)
    mapping = HapticMapping(rt.T_haptic_base, force_scale=1.0, max_force=20.0, torque_scale=1.0, max_torque=2.0,
                            watchdog_s=0.05)
    loop = TeleopLoop(_DirectSensor(rt), device, rt.arm, robot=rt.robot, conditioner=rt.conditioner, mapping=mapping,
                      limits=rt.limits, clock=rt.clock, sensor_rate_hz=rt.sensor_rate_hz,
                      haptic_rate_hz=rt.haptic_rate_hz, estimator=False, timing_window=200_000)
    c0, w0 = time.process_time(), time.perf_counter()
    loop.run(duration=seconds)
    cpu, real_s = time.process_time() - c0, time.perf_counter() - w0
    loop.stop()
    lat = np.array(device.latency[int(rt.sensor_rate_hz):])  # after the first second
    n = loop.timing["force.total"].count
    return {"latency": lat, "timing": {k: loop.timing[k] for k in loop.timing}, "lost": loop.counts.get(
        "deadline.force_missed", 0), "cpu_per_cycle": cpu / max(n, 1), "cycles": n, "state": loop.state.name,
        "real_s": real_s, "loop_s": real_s, "timeouts": 0, "rate": rt.sensor_rate_hz}


def devices_row(rt: ContainerTeleop, seconds: float) -> dict:
    """One trial through the devices on the wall clock, the hand keeping the box level, probed."""
    started = time.perf_counter()

    def live(runtime: Any, loop: Any, trial: Any) -> None:  # the row lasts `seconds` of real time
        if time.perf_counter() - started > seconds:
            trial.done = True

    rt.run_trial(LevelTeacher(), (0.0, 0.0), time_limit=seconds + 60.0, probe=True, live=live)
    r = rt.last_report
    lat = r.latency[int(rt.sensor_rate_hz):]
    n = r.timing["force.total"].count
    return {"latency": lat[:, 2], "send_to_render": lat[:, 2] - lat[:, 0], "timing": r.timing,
            "lost": r.lost_samples, "cpu_per_cycle": r.cpu_s / max(n, 1), "cycles": n, "real_s": r.real_s,
            "loop_s": r.real_s, "timeouts": r.sensor["timeouts"], "rate": rt.sensor_rate_hz,
            "state": "emptied" if r.demonstration.labels["success"] else "ran", "stream_lost": r.stream["lost"],
            "device_lost": r.device["lost"], "rejected": sum(r.stream[k] for k in ("malformed", "unsigned",
                                                                                   "bad_signature", "foreign"))}


# ------------------------------------------------------------------ wall clock: the world node in its own process

#: The bench's multicast group (not the HIL tests'), and the node's base id on it.
MULTICAST = "udp_multicast:239.74.163.25"
NODE_READY_S = 120.0


class ChildProcess:
    """``python -m sim.container COMMAND ... --probe FILE`` in a process of its own, on the wall clock.

    It ends by itself after `lifetime` seconds (``--duration``) if nobody stops it; :meth:`stop` sends
    SIGTERM, waits, and returns its probe (:func:`ftkit.io.read_npz`).  :attr:`ready` is its READY line.
    """

    def __init__(self, args: list[str], probe_path: str, lifetime: float) -> None:
        import select

        self.probe_path = probe_path
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = dict(os.environ, PYTHONPATH=root + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen([sys.executable, "-m", "sim.container", *args, "--duration", f"{lifetime:g}",
                                      "--probe", probe_path], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, env=env, cwd=root)
        ready, _, _ = select.select([self.proc.stdout], [], [], NODE_READY_S)
        self.ready = self.proc.stdout.readline() if ready else ""
        if not self.ready.startswith("READY"):
            self.proc.kill()
            err = self.proc.communicate()[1]
            raise RuntimeError(f"{args[0]} printed no READY line within {NODE_READY_S:g} s: {self.ready!r} "
                               f"{err[-2000:]}")
        self.cpu0 = _cpu_of(self.proc.pid)

    def stop(self) -> dict:
        import signal

        from ftkit.io import read_npz

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        if self.proc.returncode != 0 or not os.path.exists(self.probe_path):
            raise RuntimeError(f"the child ended with {self.proc.returncode} and no probe: {err[-2000:]}")
        return read_npz(self.probe_path, f"probe {self.probe_path!r}")


def _cpu_of(pid: int) -> float:
    """A process's CPU seconds so far (Linux's /proc; NaN elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return math.nan


def match_node_samples(probed: np.ndarray, node_times: np.ndarray) -> tuple[np.ndarray, int]:
    """Each probed wrench's node sample: the first instant the node produced one after the host's read began.

    `probed` rows are ``(seq, read start, send start, send end, rendered)``; the sample must come
    before the send (else the read took none of the node's: the row is dropped and counted).  Returns
    the rows' node instants (NaN when unmatched) and the number unmatched.

    Examples
    --------
    >>> probed = np.array([[0, 1.0, 1.3, 1.4, 1.5], [1, 2.0, 2.3, 2.4, 2.5], [2, 3.0, 3.1, 3.2, 3.3]])
    >>> t, n = match_node_samples(probed, np.array([1.1, 2.2, 3.5]))
    >>> t.tolist()[:2], bool(np.isnan(t[2])), n
    ([1.1, 2.2], True, 1)
    """
    node_times = np.sort(np.asarray(node_times, dtype=np.float64))
    idx = np.searchsorted(node_times, probed[:, 1], side="left")
    ok = idx < len(node_times)
    t = np.full(len(probed), np.nan)
    t[ok] = node_times[idx[ok]]
    t[~(t <= probed[:, 2])] = np.nan
    return t, int(np.isnan(t).sum())


def remote_row(calibration: CalibrationFile, conditioner: Any, seconds: float, can: str, rate: float,
               folder: str, key: str, *, device_process: bool = False, motion_hz: float = 1000.0) -> dict:
    """The world node in its own process, the host in this one (run_remote), the device here or in a third.

    `motion_hz` is the loop's motion path's rate (poses taken, inverse kinematics, arm targets) when the
    device runs apart, at 1 kHz whatever it is.
    """
    import random
    import re

    from sim.container._remote import run_remote

    base_id = random.Random().randrange(0x10, 0x70)  # another run on the same group answers to another id
    node = ChildProcess(["node", "--can", can, "--key", key, "--base-id", hex(base_id)],
                        os.path.join(folder, f"node-{base_id:#x}.npz"), lifetime=seconds + 120.0)
    arm = re.search(r"arm=(\S+):(\d+)", node.ready)
    node_address = (arm.group(1), int(arm.group(2)))
    far: list[ChildProcess] = []

    def start_device(stream: tuple[str, int]) -> Any:
        far.append(ChildProcess(["device", "--stream", f"{stream[0]}:{stream[1]}", "--key", key, "--node",
                                 f"{node_address[0]}:{node_address[1]}", "--teacher", "level", "--rate", "1000"],
                                os.path.join(folder, f"device-{base_id:#x}.npz"), lifetime=seconds + 120.0))
        return lambda: None  # stopped below, once the run is over (its probe read then)

    dev_probe: dict = {}
    try:
        report = run_remote(calibration, node=node_address, key=key, can=can, base_id=base_id,
                            controller=LevelTeacher(), position=5, time_limit=seconds + 60.0, sensor_rate_hz=rate,
                            haptic_rate_hz=motion_hz if device_process else 1000.0, conditioner=conditioner,
                            probe=True, timing_window=200_000,
                            device=start_device if device_process else None, max_real_s=seconds)
        node_cpu = _cpu_of(node.proc.pid) - node.cpu0
        dev_cpu = _cpu_of(far[0].proc.pid) - far[0].cpu0 if far else math.nan
    finally:
        if far:
            dev_probe = far[0].stop()
        probe = node.stop()
    probed = report.extra["probe"]
    if far:  # the renderings, noted by the device in its process
        rendered = dict(zip(dev_probe["seq"].tolist(), dev_probe["rendered_perf_s"].tolist()))
        probed[:, 4] = [rendered.get(int(seq), math.nan) for seq in probed[:, 0]]
    loop_s = float(probed[-1, 1] - probed[0, 1]) if len(probed) > 1 else math.nan
    probed = probed[probed[:, 1] >= probed[0, 1] + 1.0] if len(probed) else probed  # after the first second
    t_node, unmatched = match_node_samples(probed, probe["source_perf_s"])
    ok = ~np.isnan(t_node) & np.isfinite(probed[:, 4])
    n = report.timing["force.total"].count
    x = report.extra
    cpu = {"host": report.cpu_s / max(n, 1), "node": node_cpu / max(n, 1)}
    if far:
        cpu["device"] = dev_cpu / max(n, 1)
    device_lost = int(dev_probe["device_lost"]) if "device_lost" in dev_probe else report.device.get("lost", 0)
    return {"latency": probed[ok, 4] - t_node[ok], "send_to_render": (probed[:, 4] - probed[:, 2])[
        np.isfinite(probed[:, 4])], "request": t_node[ok] - probed[ok, 1], "timing": report.timing,
        "lost": report.lost_samples + x["late"], "timeouts": report.lost_samples, "late": x["late"], "rate": rate,
        "cpu": cpu, "cpu_per_cycle": report.cpu_s / max(n, 1), "cycles": n, "unmatched": unmatched,
        "prefetched": x["arm_prefetched"], "real_s": report.real_s, "state": x["state"],
        "stream_lost": report.stream["lost"], "device_lost": device_lost,
        "unrendered": int(np.sum(~np.isfinite(probed[:, 4]))),
        "counts": dict(report.counts), "loop_s": loop_s,
        "worst_at_s": float(probed[ok, 1][np.argmax(probed[ok, 4] - t_node[ok])] - probed[0, 1] + 1.0) if ok.any()
        else math.nan,
        "device_notes": {k: int(dev_probe[k]) for k in ("device_overruns", "device_watchdog_trips", "view_misses")
                         if k in dev_probe},
        "faults": {k: v for k, v in report.counts.items() if k.startswith(("fault", "engage", "disengage"))}}


def _pct(x: np.ndarray) -> str:
    if len(x) == 0:
        return f"{'-':>7s} {'-':>7s} {'-':>7s}"
    p50, p99 = np.percentile(x, [50, 99]) * 1e3
    return f"{p50:7.3f} {p99:7.3f} {x.max() * 1e3:7.3f}"


def _stage(timing: dict, name: str) -> str:
    s = timing.get(name)
    if s is None or not s.count:
        return f"{'-':>7s} {'-':>7s}"
    return f"{s.p50 * 1e3:7.3f} {s.p99 * 1e3:7.3f}"


def _s2r(row: dict) -> str:
    s2r = row.get("send_to_render", np.zeros(0))
    if not len(s2r):
        return f"{'(direct)':>12s} {'-':>7s}"
    return f"{np.percentile(s2r, 50) * 1e3:12.3f} {np.percentile(s2r, 99) * 1e3:7.3f}"


def _line(name: str, row: dict) -> str:
    t = row["timing"]
    skipped = max(0, round(row["loop_s"] * row["rate"]) - row["cycles"])  # periods the loop never ran
    lost = f"{row['timeouts']}+{skipped}"
    cpu = row.get("cpu", {"host": row["cpu_per_cycle"]})
    cpu_txt = "/".join(f"{v * 1e3:.2f}" for v in cpu.values())
    rate = row["cycles"] / row["loop_s"]
    return (f"{name:34s} {_pct(row['latency']):>27s} | {_stage(t, 'force.read')} | {_stage(t, 'force.condition')} | "
            f"{_stage(t, 'force.map')} | {_stage(t, 'force.send')} | {_s2r(row)} | {lost:>9s} {rate:6.0f} "
            f"{cpu_txt}")


def wall_rows(calibration: CalibrationFile, seconds: float, can: str, label: str, *, split_can: str,
              split: bool = True) -> list[str]:
    """The wall-clock table: per sensor rate, in-process, devices in one process, node | host, node | host | device."""
    import tempfile

    from devices.haptic import create_key_file

    out = [f"wall clock, {seconds:g} s per row, haptic 1 kHz, {label} (load average {os.getloadavg()[0]:.1f}); "
           f"processes split by '|' on {split_can}",
           f"{'row':34s} {'latency p50':>11s} {'p99':>7s} {'max ms':>7s} | {'read':>7s} {'p99':>7s} | "
           f"{'cond':>7s} {'p99':>7s} | {'map':>7s} {'p99':>7s} | {'send':>7s} {'p99':>7s} | "
           f"{'send->render':>12s} {'p99':>7s} | {'lost':>9s} {'Hz':>6s} cpu/cycle ms (host/node/device)",
           "  (ms; lost: requests unanswered + sensor periods the loop skipped; Hz: force cycles per second of the "
           "loop; cpu per force cycle of each process)"]
    notes = []
    with tempfile.TemporaryDirectory(prefix="ftkit-bench-") as folder:
        key = os.path.join(folder, "link.key")
        create_key_file(key)
        for rate in (1000.0, 100.0):
            rows = []
            with ContainerTeleop(calibration, clock="wall", can=can, sensor_rate_hz=rate, haptic_rate_hz=1000.0,
                                 timing_window=200_000) as rt:
                rows.append((f"in-process, sensor {rate:g} Hz", in_process_row(rt, seconds)))
                rows.append((f"devices, sensor {rate:g} Hz", devices_row(rt, seconds)))
                conditioner = rt.conditioner
            if split:
                rows.append((f"node | host+device, {rate:g} Hz", remote_row(
                    calibration, conditioner, seconds, split_can, rate, folder, key)))
                rows.append((f"node | host | device, {rate:g} Hz", remote_row(
                    calibration, conditioner, seconds, split_can, rate, folder, key, device_process=True)))
                if rate == 1000.0:  # the arm's targets at 250 Hz (the device still at 1 kHz): the force path's share
                    rows.append(("  the same, motion path 250 Hz", remote_row(
                        calibration, conditioner, seconds, split_can, rate, folder, key, device_process=True,
                        motion_hz=250.0)))
            base = rows[0][1]
            p99_base = np.percentile(base["latency"], 99) if len(base["latency"]) else math.nan
            for name, row in rows:
                out.append(_line(name, row))
            for name, row in rows[1:]:
                p99 = np.percentile(row["latency"], 99) if len(row["latency"]) else math.nan
                extra = ""
                if "unmatched" in row:
                    extra = (f"; node request hop p50/p99 {np.percentile(row['request'], 50) * 1e3:.3f}/"
                             f"{np.percentile(row['request'], 99) * 1e3:.3f} ms, {row['late']} late cycles, "
                             f"{row['unmatched']} unmatched, {row['unrendered']} unrendered, faults {row['faults']}"
                             f", the max at {row['worst_at_s']:.1f} s" + (f", device {row['device_notes']}"
                                                                          if row["device_notes"] else ""))
                notes.append(f"  {name}: p99 {p99 / p99_base:4.1f}x in-process; {row['cycles']} force cycles "
                             f"({row['loop_s'] * rate:.0f} due); {row['stream_lost']} poses and "
                             f"{row['device_lost']} wrenches lost{extra}")
    return out + notes


def sim_rows(calibration: CalibrationFile, n_positions: int, per_position: int, workers: int,
             time_limit: float, repeat: int = 1) -> list[str]:
    config = BoxConfig()
    W = 52 if repeat > 1 else 44  # the path column
    jobs = _jobs(n_positions, per_position, 0, time_limit, calibration, config)
    out = [f"simulated clock, {len(jobs)} demonstrations ({n_positions} x {per_position}), {workers} worker(s) "
           f"(load average {os.getloadavg()[0]:.1f})",
           f"{'path':{W}s} {'real s':>8s} {'demos/min':>10s} {'sim s/real s':>12s} {'emptied':>8s}"]
    ratios = []
    for run in range(repeat):  # the two paths one after the other, `repeat` times: a shared machine's load moves
        w0 = time.perf_counter()
        base = baseline_collect(jobs, workers)
        t_base = time.perf_counter() - w0
        w0 = time.perf_counter()
        demos = collect_demonstrations(n_positions=n_positions, per_position=per_position, seed=0,
                                       time_limit=time_limit, calibration=calibration, workers=workers)
        t_dev = time.perf_counter() - w0
        sim_base = sum(n for n, _ in base) / FS + len(base) * 1.0
        sim_dev = sum(d.n_samples for d in demos) / FS + len(demos) * 1.0
        ok_base, ok_dev = sum(s for _, s in base), sum(bool(d.labels["success"]) for d in demos)
        tag = f" (run {run + 1})" if repeat > 1 else ""
        ratios.append(t_dev / t_base)
        out += [f"{'in-process (the deleted loop, baseline)' + tag:{W}s} {t_base:8.1f} {60 * len(base) / t_base:10.1f} "
                f"{sim_base / t_base:12.2f} {ok_base:8d}",
                f"{'through the devices (CAN, MAVLink, loop)' + tag:{W}s} {t_dev:8.1f} {60 * len(demos) / t_dev:10.1f} "
                f"{sim_dev / t_dev:12.2f} {ok_dev:8d}"]
    out.append(f"{'ratio devices / in-process (target <= 2)':{W}s} {ratios[0]:8.2f}" if repeat == 1 else
               f"{'ratio devices / in-process (target <= 2)':{W}s} {float(np.median(ratios)):8.2f} median of "
               f"{', '.join(f'{r:.2f}' for r in ratios)} (load average {os.getloadavg()[0]:.1f} at the end)")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="per wall-clock row (default: 60)")
    parser.add_argument("--load", action="store_true", help="also run the wall rows with one core kept busy")
    parser.add_argument("--can", default="virtual",
                        help="the bus (default: virtual, and udp_multicast for the rows split across processes, "
                             "which a virtual bus cannot join; e.g. socketcan:vcan0 for all)")
    parser.add_argument("--skip-split", action="store_true", help="no rows split across processes")
    parser.add_argument("--demos", type=int, nargs=2, default=(2, 4), metavar=("POSITIONS", "PER_POSITION"))
    parser.add_argument("--full", action="store_true", help="the paper's 11 x 20 demonstrations")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--time-limit", type=float, default=None, help="s (default: 20, or 40 with --full)")
    parser.add_argument("--skip-wall", action="store_true")
    parser.add_argument("--skip-sim", action="store_true")
    parser.add_argument("--repeat", type=int, default=1,
                        help="simulated clock: run both paths this many times, one after the other (default: 1)")
    args = parser.parse_args(argv)
    import logging

    logging.basicConfig(level=logging.ERROR)  # the faults of a loaded machine are counted in the table
    calibration = calibrate_world(seed=0)
    lines: list[str] = []
    if not args.skip_wall:
        split_can = MULTICAST if args.can.split(":")[0] == "virtual" else args.can
        kw = {"split_can": split_can, "split": not args.skip_split}
        lines += wall_rows(calibration, args.seconds, args.can, "idle" if not args.load else "no extra load", **kw)
        if args.load:
            hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            try:
                time.sleep(1.0)
                lines += [""] + wall_rows(calibration, args.seconds, args.can, "one core kept busy", **kw)
            finally:
                hog.kill()
                hog.wait()
    if not args.skip_sim:
        positions, per = (11, 20) if args.full else args.demos
        limit = args.time_limit if args.time_limit is not None else (40.0 if args.full else 20.0)
        lines += [""] + sim_rows(calibration, positions, per, args.workers, limit, max(1, args.repeat))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
