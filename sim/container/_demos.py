"""Teleoperated demonstrations of emptying the box, recorded through the device adapters at 100 Hz.

Every demonstration runs through :class:`~sim.container.ContainerTeleop`: the
world's sensor on a CAN bus, ftkit's teleoperation loop, the signed haptic
stream and the teacher's hand on the emulated device; the loop feeds an
:class:`ftkit.io.DemoRecorder`, and the recordings are read back with
:class:`ftkit.io.DemoSet`.
"""

from __future__ import annotations

import logging
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ftkit.validation import check_integer, check_positive
from ftkit.io import CalibrationFile, DemoRecorder, DemoSet, Demonstration
from sim.container._calibration import calibrate_world
from sim.container._teachers import make_teacher
from sim.container._teleop import (
    BALL,
    BOX,
    CHANNELS,
    STATUS_CODES,
    STATUS_EMPTIED,
    STATUS_IN_BOX,
    STATUS_TIMEOUT,
    LOCKSTEP_EPOCH_S,
    ContainerTeleop,
    duration,
)
from sim.container._world import BoxConfig

__all__ = [
    "INITIAL_POSITIONS",
    "KINDS",
    "run_trial",
    "collect_demonstrations",
    "duration",
    "CHANNELS",
    "BALL",
    "BOX",
    "STATUS_CODES",
    "STATUS_IN_BOX",
    "STATUS_EMPTIED",
    "STATUS_TIMEOUT",
]

logger = logging.getLogger(__name__)

#: The 11 initial ball positions, normalised floor coordinates (u, v) in
#: [-1, 1]² (see :meth:`BoxConfig.floor_point`); the hole is at (+1, +1).
INITIAL_POSITIONS = np.array([
    [-0.8, -0.8], [-0.8, 0.0], [-0.8, 0.8], [-0.35, -0.5], [-0.35, 0.5], [0.0, 0.0],
    [0.35, -0.5], [0.35, 0.5], [0.8, -0.8], [0.8, 0.0], [0.0, -0.85],
])
KINDS = ("strategy", "random")

_RUNTIME: dict = {}


def _runtime(calibration: CalibrationFile, config: BoxConfig) -> ContainerTeleop:
    """One runtime per process (buses, sockets, threads), rebuilt only when the calibration or the box change."""
    key = (calibration.to_dict()["content_sha256"], config, os.getpid())
    if key in _RUNTIME and _RUNTIME[key].clock.now() > 2 * LOCKSTEP_EPOCH_S - 86400.0:
        _RUNTIME.pop(key).close()  # a day of simulated time from the end of its exact range: a new one
    if key not in _RUNTIME:
        for (_, _, pid), old in _RUNTIME.items():
            if pid == os.getpid():
                old.close()
            else:  # a parent's, inherited by a forked worker: its buses and sockets are the parent's, left alone
                old._closers.clear()
        _RUNTIME.clear()
        _RUNTIME[key] = ContainerTeleop(calibration, config)
    return _RUNTIME[key]


def run_trial(
    calibration: CalibrationFile,
    controller: Any,
    ball_uv: Any,
    *,
    seed: Any = 0,
    time_limit: float = 40.0,
    config: BoxConfig | None = None,
    rng: np.random.Generator | None = None,
    kind: str | None = None,
    labels: dict | None = None,
    recorder: Any = None,
) -> Demonstration:
    """Run one teacher's demonstration (or one policy trial) through the devices; return it.

    The replacement of the in-process ``Teleoperation.run``: the same
    purpose, through the CAN sensor, the teleoperation loop and the signed
    haptic stream on the simulated clock (a runtime kept per process).

    Parameters
    ----------
    calibration : ftkit.io.CalibrationFile
        From :func:`calibrate_world`.
    controller : str, Teacher or policy
        ``"strategy"`` or ``"random"`` (a teacher made with `seed`), a
        teacher, or a policy with ``predict(X)`` (conditioned wrench ->
        joint targets).
    ball_uv : (float, float)
        Initial ball position, e.g. a row of :data:`INITIAL_POSITIONS`.
    seed : int or sequence of int, default 0
        Seeds the sensor noise, the teacher (when named) and the hand, as
        :func:`collect_demonstrations` does for each of its demonstrations.
    time_limit : float, default 40.0
    config : BoxConfig, optional
    rng : numpy.random.Generator, optional
        The hand's drift (instead of the one `seed` gives).
    kind, labels, recorder
        See :meth:`ContainerTeleop.run_trial`.

    Returns
    -------
    ftkit.io.Demonstration
        Labelled ``success``; ``box`` tells how it ended.

    Examples
    --------
    ::

        d = run_trial(calibrate_world(), "strategy", INITIAL_POSITIONS[5], seed=3, time_limit=20.0)
        d.labels["success"], duration(d)
    """
    config = BoxConfig() if config is None else config
    rt = _runtime(calibration, config)
    s_sensor, s_teacher, s_hand = np.random.SeedSequence(seed).spawn(3)
    rt.world.sensor.rng = np.random.default_rng(s_sensor)
    if isinstance(controller, str):
        controller = make_teacher(controller, config, np.random.default_rng(s_teacher))
    return rt.run_trial(controller, ball_uv, time_limit=time_limit,
                        rng=np.random.default_rng(s_hand) if rng is None else rng, kind=kind, labels=labels,
                        recorder=recorder)


def _chunk(args: tuple) -> int:
    """Record one worker's share of the demonstrations into its own file; return how many."""
    calibration, config, jobs, path, queue = args
    rt = _runtime(calibration, config)
    with DemoRecorder(path, channels=rt.recorder_channels(), calibration=calibration,
                      metadata=rt.metadata(), flush_interval_s=1.0) as rec:
        for seed, pos_index, j, kind, uv, time_limit in jobs:
            labels = {"initial_position": int(pos_index), "seed": int(seed), "index_at_position": int(j)}
            run_trial(calibration, kind, uv, seed=[seed, pos_index, j], time_limit=time_limit, config=config,
                      kind=kind, labels=labels, recorder=rec)
            if queue is not None:
                queue.put(1)
    return len(jobs)


def collect_demonstrations(
    *,
    n_positions: int = 11,
    per_position: int = 20,
    seed: int = 0,
    time_limit: float = 40.0,
    config: BoxConfig | None = None,
    calibration: CalibrationFile | None = None,
    workers: int = 1,
    progress: Callable[[int, int], None] | None = None,
    scratch: str | os.PathLike | None = None,
) -> DemoSet:
    """Record the paper's demonstrations through the devices: per initial position, half strategy, half random.

    Parameters
    ----------
    n_positions : int, default 11
        How many of :data:`INITIAL_POSITIONS` to use (1 to 11).
    per_position : int, default 20
        Demonstrations per position (at least 2): the first
        ``ceil(per_position / 2)`` by the strategy teacher, the rest random.
    seed : int, default 0
        Seed of everything (calibration, noise, teachers); the result is a
        function of the seed only, whatever `workers`.
    time_limit : float, default 40.0
        Longest demonstration (s).
    config : BoxConfig, optional
    calibration : ftkit.io.CalibrationFile, optional
        Reuse a calibration; otherwise :func:`calibrate_world` with `seed`.
    workers : int, default 1
        Processes to use, each with its own runtime (buses, sockets) and
        its own recording.
    progress : callable, optional
        ``progress(done, total)`` after each demonstration.
    scratch : path-like, optional
        The folder for the workers' recordings (crash-safe
        :class:`ftkit.io.DemoRecorder` files ``part-N.npz``, deleted once
        read back); a temporary folder by default.

    Returns
    -------
    ftkit.io.DemoSet
        The demonstrations in order (per position, strategy first), labelled
        ``kind``, ``initial_position`` (index into :data:`INITIAL_POSITIONS`),
        ``initial_uv``, ``success``; save it with ``DemoSet.save``.

    Raises
    ------
    ValueError
        If `n_positions` is not in 1..11, `per_position` < 2, `workers` < 1
        or `time_limit` not positive.
    """
    n_positions = check_integer(n_positions, "n_positions", minimum=1)
    if n_positions > len(INITIAL_POSITIONS):
        raise ValueError(f"n_positions must be at most {len(INITIAL_POSITIONS)}, got {n_positions}")
    per_position = check_integer(per_position, "per_position", minimum=2)
    seed = check_integer(seed, "seed", minimum=0)
    workers = check_integer(workers, "workers", minimum=1)
    time_limit = check_positive(time_limit, "time_limit")
    config = BoxConfig() if config is None else config
    if calibration is None:
        calibration = calibrate_world(config, seed=seed)
    n_strategy = (per_position + 1) // 2
    jobs = []
    for p in range(n_positions):
        for j in range(per_position):
            kind = KINDS[0] if j < n_strategy else KINDS[1]
            jobs.append((seed, p, j, kind, tuple(INITIAL_POSITIONS[p]), time_limit))
    workers = min(workers, len(jobs))
    with tempfile.TemporaryDirectory(prefix="demos-", dir=scratch) as tmp:
        parts = [Path(tmp) / f"part-{w}.npz" for w in range(workers)]
        shares = [jobs[w::workers] for w in range(workers)]
        if workers == 1:
            _chunk((calibration, config, shares[0], parts[0], _Progress(progress, len(jobs))))
        else:
            _parallel(calibration, config, shares, parts, progress, len(jobs))
        demos = [d for part in parts for d in DemoSet.load(part)]
    demos.sort(key=lambda d: (d.labels["initial_position"], d.labels["index_at_position"]))
    return DemoSet(demos)


class _Progress:
    """A queue-like progress counter for the single-process path."""

    def __init__(self, progress: Callable[[int, int], None] | None, total: int) -> None:
        self.progress, self.total, self.done = progress, total, 0

    def put(self, n: int) -> None:
        self.done += n
        if self.progress is not None:
            self.progress(self.done, self.total)


def _context() -> Any:
    """The workers' start method: ``fork`` when this process runs no other thread, else ``forkserver``.

    A forked worker starts at once with the simulator imported (the
    in-process path it replaced forked too); a process with threads (a
    wall-clock runtime's, a recorder's) is never forked: a fresh server
    process, which imports the simulator once, forks the workers instead.
    """
    import multiprocessing as mp
    import threading

    if "fork" in mp.get_all_start_methods() and threading.active_count() == 1:
        return mp.get_context("fork")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["sim.container._demos"])
    return ctx


def _parallel(calibration: CalibrationFile, config: BoxConfig, shares: list, parts: list,
              progress: Callable[[int, int], None] | None, total: int) -> None:
    import queue as queue_module

    ctx = _context()
    with ctx.Manager() as manager:
        q = manager.Queue()
        with ctx.Pool(len(shares)) as pool:
            result = pool.map_async(_chunk, [(calibration, config, s, p, q) for s, p in zip(shares, parts)],
                                    chunksize=1)
            done = 0
            while done < total and not result.ready():
                try:
                    done += q.get(timeout=0.2)
                except queue_module.Empty:
                    continue
                if progress is not None:
                    progress(done, total)
            result.get()  # raises a worker's exception
            while done < total:
                done += q.get()
                if progress is not None:
                    progress(done, total)
