"""A demonstration recorder that writes incrementally and survives a crash."""

from __future__ import annotations

import io
import json
import logging
import math
import os
import queue
import stat
import threading
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from ftkit.errors import FtkitError, OutputPathError
from ftkit.io._atomic import atomic_writer, check_output_path
from ftkit.io._calibration import CalibrationFile
from ftkit.io._demo import (
    Channel,
    _json_member,
    check_event,
    check_jsonable,
    format_header,
    standard_channels,
)
from ftkit.io._zipwalk import AppendOnlyZip, MemberRef

__all__ = ["DemoRecorder", "RecorderError", "DEFAULT_CHANNELS"]

logger = logging.getLogger(__name__)

#: The channels a recorder records unless told otherwise (``t`` always).
DEFAULT_CHANNELS = ("q", "raw", "conditioned", "flags", "haptic_pose", "buttons", "target_q", "commander",
                    "status")

_DETAIL_CHARS = 200


@dataclass
class _Job:
    """One flush: what the writer appends, as copies taken when the flush was asked for."""

    demo: int
    prefix: str
    seq: int
    n: int
    meta: tuple[str, bytes] | None
    events: list
    channels: dict
    end: dict | None


class RecorderError(FtkitError, OSError):
    """Writing a recording failed (a full disk, a file size limit, an I/O error).

    It is an :class:`OSError` too, with the ``errno`` of the failure.  What
    was flushed before is intact on disk; what was not is still buffered,
    and the next :meth:`DemoRecorder.flush` tries again.
    """


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.require(arr, requirements="C"), allow_pickle=False)
    return buf.getvalue()


class DemoRecorder:
    """Record demonstrations to an ``.npz`` file as they happen, safely against crashes.

    Samples are buffered and appended to the file every `flush_interval_s`
    (at most 1 s) as one chunk per channel, each flush made durable by
    :func:`os.fsync`.  A process killed at any moment (``SIGKILL``, a power
    cut after the last fsync) leaves a file that
    :func:`~ftkit.io.load_demonstrations` and :class:`~ftkit.io.DemoSet`
    open, holding everything up to the last flush.  :meth:`close` compacts
    the file into one member per channel (atomically: until it succeeds the
    chunked file stays as it was), readable by ``numpy.load``.

    Parameters
    ----------
    path : path-like
        The file to create.  An existing regular file is refused unless
        `overwrite`; a device, FIFO or directory always.
    channels : iterable of str, or mapping of str to Channel
        The channels to record besides ``t``: names of the standard channels
        (:func:`~ftkit.io.standard_channels`), and/or custom
        :class:`~ftkit.io.Channel` declarations.
    joint_names : sequence of str, optional
        The joints, for the joint channels' columns; by default those of
        the calibration's robot, or ``j0, j1...``.
    nq : int, optional
        The number of joints when no names are known (default 6).
    calibration : ftkit.io.CalibrationFile, optional
        The calibration the session runs with (stored in the file).
    metadata : dict, optional
        Free-form, JSON-ready, stored with every demonstration.
    flush_interval_s : float, default 0.5
        Longest time between flushes, on `clock` (0 < value <= 1).
    clock : ftkit.clock.Clock, optional
        Times the flushes and undated events; the wall clock by default.
    overwrite : bool, default False
        Replace an existing regular file.
    background : bool, default True
        Write and fsync the flushes in a thread of the recorder's own, so that
        :meth:`record` never waits for the disk (an fsync takes milliseconds,
        longer than a control period).  A failure of that thread is raised by
        the next call (:meth:`record`, :meth:`flush`, :meth:`end`,
        :meth:`close`).  False writes in the calling thread.

    Raises
    ------
    OutputPathError
        The path is not a regular file or a new name in a writable
        directory, or exists and `overwrite` is False.
    ValueError, TypeError
        Bad channels or options.

    See Also
    --------
    ftkit.io.load_demonstrations, ftkit.io.DemoSet

    Notes
    -----
    **While recording**, the file is a ZIP archive without its central
    directory: a ``format`` member (state ``"recording"``), the calibration,
    and per demonstration ``dNNNN/meta`` (the channel declarations, the
    labels given to :meth:`begin`), then per flush one stored member
    ``dNNNN/<channel>.cSSSSSS`` per channel and the events, and at
    :meth:`end` ``dNNNN/end`` (the final labels).  Every member is a NumPy
    ``.npy`` array.  The loader walks the entries, checks each CRC, stops at
    the first broken one, and cuts each demonstration to the samples all its
    channels hold.

    **A full disk** (or any failed write) raises :class:`RecorderError`:
    the file is cut back to the last complete flush (nothing flushed is
    lost), the unflushed samples stay in memory, and recording may go on;
    the next flush tries again, in order.

    One lock guards each call; record from one loop.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from ftkit.clock import SimulatedClock
    >>> from ftkit.io import DemoRecorder, DemoSet
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "session.npz"
    >>> clock = SimulatedClock()
    >>> with DemoRecorder(path, channels=["q", "raw"], nq=2, clock=clock) as rec:
    ...     _ = rec.begin(kind="strategy", initial_position=0)
    ...     for k in range(250):
    ...         _ = clock.advance(0.01)
    ...         rec.record(clock.now(), q=[0.0, 0.1 * k], raw=np.zeros(6))
    ...     rec.event("tare", detail="before contact")
    ...     rec.end(success=True)
    >>> demo = DemoSet.load(path)[0]
    >>> demo.n_samples, demo.labels, demo.events.kind.tolist()
    (250, {'kind': 'strategy', 'initial_position': 0, 'success': True}, ['tare'])
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        channels: Iterable[str] | Mapping[str, Channel] = DEFAULT_CHANNELS,
        joint_names: Iterable[str] | None = None,
        nq: int | None = None,
        calibration: CalibrationFile | None = None,
        metadata: Mapping[str, Any] | None = None,
        flush_interval_s: float = 0.5,
        clock: Any = None,
        overwrite: bool = False,
        background: bool = True,
    ) -> None:
        from ftkit.validation import check_positive
        from ftkit.clock import check_clock

        self._clock = check_clock(clock)
        self.flush_interval_s = check_positive(flush_interval_s, "flush_interval_s")
        if self.flush_interval_s > 1.0:
            raise ValueError(f"flush_interval_s must be at most 1 s (a crash loses at most that), "
                             f"got {self.flush_interval_s}")
        if calibration is not None and not isinstance(calibration, CalibrationFile):
            raise TypeError(f"calibration must be a CalibrationFile or None, got {type(calibration).__name__}")
        self.calibration = calibration
        if joint_names is None and calibration is not None and calibration.robot is not None:
            joint_names = calibration.robot.joint_names
        joints = None if joint_names is None else tuple(str(j) for j in joint_names)
        if nq is None:
            nq = len(joints) if joints is not None else 6
        standard = standard_channels(int(nq), joints)
        specs: dict[str, Channel] = {"t": standard["t"]}
        items = channels.items() if isinstance(channels, Mapping) else ((c, None) for c in channels)
        for name, spec in items:
            if not isinstance(name, str):
                raise TypeError(f"channel names must be strings, got {name!r}")
            if name == "t":
                continue
            if spec is None:
                if name not in standard:
                    raise ValueError(f"channel {name!r} is not a standard channel ({', '.join(standard)}); "
                                     "declare it with a Channel")
                spec = standard[name]
            elif not isinstance(spec, Channel):
                raise TypeError(f"channels[{name!r}] must be a Channel, got {type(spec).__name__}")
            if name in specs:
                raise ValueError(f"channel {name!r} is given twice")
            specs[name] = spec
        self.specs = specs
        self.metadata = check_jsonable(metadata or {}, "metadata")
        self._fill = {name: (0 if np.dtype(s.dtype).kind in "iub" else np.nan) for name, s in specs.items()}
        self._lock = threading.RLock()
        text = os.fsdecode(path)
        if not text:  # Path("") is the current folder
            raise OutputPathError("output path must not be empty")
        self.path = Path(text)
        self._fd = self._create(self.path, overwrite)
        self._zip = AppendOnlyZip(self._fd)
        self._closed = False
        self._demo = -1
        self._in_demo = False
        self._index: list[dict[str, list[tuple[MemberRef, int]]]] = []
        self._labels: list[dict] = []
        self._events_index: list[list[MemberRef]] = []
        self._ends: list[dict | None] = []
        self._last_flush = self._clock.now()
        self.n_flushes = 0
        try:
            self._zip.add("format.npy", _npy_bytes(_json_member(format_header("recording"))))
            if calibration is not None:
                self._zip.add("calibration/0.npy", _npy_bytes(np.array(
                    json.dumps(calibration.to_dict(), sort_keys=True, allow_nan=False))))
            self._zip.commit()
        except OSError as exc:
            os.close(self._fd)
            raise RecorderError(exc.errno, f"cannot start the recording {str(self.path)!r}: {exc.strerror}") from exc
        # flushes waiting to be written, in order (a failed one stays first until it succeeds)
        self._backlog: list[_Job] = []
        self._io_lock = threading.Lock()
        self._error: OSError | None = None
        self._jobs: queue.Queue | None = None
        self._writer: threading.Thread | None = None
        if background:
            self._jobs = queue.Queue()
            self._writer = threading.Thread(target=self._write_loop, name=f"DemoRecorder({self.path.name})",
                                            daemon=True)
            self._writer.start()

    @staticmethod
    def _create(path: Path, overwrite: bool) -> int:
        target = check_output_path(path)
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
        if overwrite:
            flags |= os.O_TRUNC
        else:
            flags |= os.O_EXCL
        try:
            fd = os.open(target, flags, 0o666)
        except FileExistsError:
            raise OutputPathError(f"output {str(path)!r} exists: pass overwrite=True to replace it") from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # pragma: no cover - check_output_path refused it already
            os.close(fd)
            raise OutputPathError(f"output {str(path)!r} is not a regular file")
        return fd

    # ------------------------------------------------------------ demonstrations
    @property
    def n_demonstrations(self) -> int:
        """Demonstrations begun so far."""
        return self._demo + 1

    @property
    def n_samples(self) -> int:
        """Samples of the current demonstration (flushed and buffered)."""
        return self._total if self._in_demo else 0

    def begin(self, **labels: Any) -> int:
        """Start a demonstration with its labels (kind, initial position...); return its index.

        A demonstration in progress is ended first.
        """
        with self._lock:
            self._check_open()
            if self._in_demo:
                self._end_locked({})
            labels = check_jsonable(labels, "labels")
            self._demo += 1
            prefix = self._prefix
            meta = {
                "channels": {name: spec.to_dict() for name, spec in self.specs.items()},
                "labels": labels,
                "metadata": self.metadata,
                "calibration": 0 if self.calibration is not None else None,
                "complete": False,
            }
            self._index.append({name: [] for name in self.specs})
            self._events_index.append([])
            self._labels.append(labels)
            self._ends.append(None)
            self._buffers = {name: np.empty((256, *s.shape), dtype=s.dtype) for name, s in self.specs.items()}
            self._n = 0
            self._total = 0
            self._seq = 0
            self._last_t = -math.inf
            self._events: list[tuple[float, str, str]] = []
            self._in_demo = True
            self._pending_meta = (prefix + "meta.npy", _npy_bytes(_json_member(meta)))
            self._flush_locked()
            return self._demo

    @property
    def _prefix(self) -> str:
        return f"d{self._demo:04d}/"

    def record(self, t: float, **values: Any) -> None:
        """Record one sample.

        Parameters
        ----------
        t : float
            Its time (s, the one clock), later than the previous sample's.
        **values
            One value per channel (``q=..., raw=...``); a channel left out
            is filled with NaN (integers: 0).

        Raises
        ------
        ValueError
            An unknown channel, a value of the wrong shape, `t` not finite or
            not increasing.
        RecorderError
            An earlier flush failed (this sample is kept in memory all the
            same, and the failed flushes are tried again with the next one).
        """
        with self._lock:
            self._check_open()
            if not self._in_demo:
                self.begin()
            t = float(t)
            if not t > self._last_t or not math.isfinite(t):
                raise ValueError(f"t must be finite and later than the previous sample's ({self._last_t!r}), got {t!r}")
            specs = self.specs
            for name in values:
                if name not in specs or name == "t":
                    raise ValueError(f"unknown channel {name!r}: this recorder records {', '.join(specs)}")
            if self._n == self._buffers["t"].shape[0]:
                self._grow()
            row = self._n
            buffers = self._buffers
            # check every value before the row is written
            checked = {}
            for name, value in values.items():
                spec = specs[name]
                arr = value if type(value) is np.ndarray else np.asarray(value)
                if arr.shape != spec.shape:
                    raise ValueError(f"{name} must have shape {spec.shape}, got {arr.shape}")
                checked[name] = arr
            buffers["t"][row] = t
            for name in specs:
                if name == "t":
                    continue
                buffers[name][row] = checked[name] if name in checked else self._fill[name]
            self._n += 1
            self._total += 1
            self._last_t = t
            if self._clock.now() - self._last_flush >= self.flush_interval_s:
                self._flush_locked()

    def _grow(self) -> None:
        self._buffers = {name: np.concatenate([b, np.empty_like(b)]) for name, b in self._buffers.items()}

    def event(self, kind: str, *, t: float | None = None, detail: str = "") -> None:
        """Record an event of the current demonstration (a fault, the clutch, a tare...).

        Parameters
        ----------
        kind : str
            A short identifier (see :data:`ftkit.io.EVENT_KINDS`).
        t : float, optional
            When (s); now on the recorder's clock by default.
        detail : str, optional
            Free text (cut at 200 characters).
        """
        with self._lock:
            self._check_open()
            if not self._in_demo:
                raise RuntimeError("begin() a demonstration before recording its events")
            t = self._clock.now() if t is None else t
            check_event(kind, t)
            self._events.append((float(t), kind, str(detail)[:_DETAIL_CHARS]))

    def end(self, **labels: Any) -> None:
        """End the current demonstration, adding final labels (``success=True``...).

        Raises
        ------
        RecorderError
            A write failed; the demonstration is ended all the same and what
            was not written waits in memory for the next :meth:`flush` or
            :meth:`close`.
        """
        with self._lock:
            self._check_open()
            if not self._in_demo:
                raise RuntimeError("no demonstration in progress")
            self._end_locked(check_jsonable(labels, "labels"))

    def _end_locked(self, labels: dict) -> None:
        try:
            self._flush_locked(end={"labels": labels, "n_samples": self._total})
        finally:  # ended even when a write failed: its last flush waits in memory for the next try
            self._ends[self._demo] = labels
            self._in_demo = False

    def flush(self) -> None:
        """Append the buffered samples and events to the file, durably.

        Raises
        ------
        RecorderError
            The write failed; the file is as it was after the previous flush
            and the samples stay buffered.
        """
        with self._lock:
            self._check_open()
            self._flush_locked(wait=True)
            if self._backlog:  # the writer gave up on this flush: try once more, here
                self._write(None)
                self._raise_error()

    def _flush_locked(self, end: dict | None = None, *, wait: bool = False) -> None:
        """Hand the buffered samples to the writer (or write them now); raise an earlier failure."""
        self._last_flush = self._clock.now()
        if self._in_demo:
            n = self._n
            if n or self._events or end is not None or self._pending_meta is not None:
                job = _Job(self._demo, self._prefix, self._seq, n, self._pending_meta,
                           list(self._events), {name: buf[:n].copy() for name, buf in self._buffers.items()},
                           end)
                self._pending_meta = None
                self._events = []
                self._n = 0
                self._seq += 1
                if self._jobs is not None:
                    self._jobs.put(job)
                else:
                    self._write(job)
        if wait and self._jobs is not None:
            self._jobs.join()
        self._raise_error()

    def _raise_error(self) -> None:
        error, self._error = self._error, None
        if error is not None:
            n = sum(job.n for job in self._backlog)
            raise RecorderError(error.errno, f"cannot write the recording {str(self.path)!r}: "
                                             f"{error.strerror or error}; everything flushed before is intact, "
                                             f"{n} sample(s) wait in memory for the next flush") from error

    def _write_loop(self) -> None:
        assert self._jobs is not None
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                self._write(job)
            finally:
                self._jobs.task_done()

    def _write(self, job: _Job | None) -> None:
        """Write the backlog and `job`, in order; on a failure keep them all for the next try."""
        with self._io_lock:
            if job is not None:
                self._backlog.append(job)
            while self._backlog:
                first = self._backlog[0]
                try:
                    self._write_job(first)
                except OSError as exc:
                    logger.error("recording %s: flush failed (%s); %d flush(es) wait in memory", self.path, exc,
                                 len(self._backlog))
                    self._error = exc
                    return
                self._backlog.pop(0)
                self.n_flushes += 1

    def _write_job(self, job: _Job) -> None:
        prefix, seq = job.prefix, job.seq
        roles: dict[str, tuple[str, str]] = {}
        if job.meta is not None:
            self._zip.add(*job.meta)
        if job.events:
            ev = job.events
            for key, arr in (("t", np.array([e[0] for e in ev], dtype=np.float64)),
                             ("kind", np.array([e[1] for e in ev], dtype="<U32")),
                             ("detail", np.array([e[2] for e in ev], dtype=f"<U{_DETAIL_CHARS}"))):
                member = f"{prefix}events/{key}.c{seq:06d}.npy"
                self._zip.add(member, _npy_bytes(arr))
                roles[member] = ("event", key)
        if job.n:
            for name, rows in job.channels.items():
                member = f"{prefix}{name}.c{seq:06d}.npy"
                self._zip.add(member, _npy_bytes(rows))
                roles[member] = ("channel", name)
        if job.end is not None:
            self._zip.add(prefix + "end.npy", _npy_bytes(_json_member(job.end)))
        new = self._zip.commit()
        for ref in new:
            role = roles.get(ref.name)
            if role is None:
                continue
            if role[0] == "event":
                self._events_index[job.demo].append(ref)
            else:
                self._index[job.demo][role[1]].append((ref, job.n))

    # ------------------------------------------------------------ closing
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"the recorder of {str(self.path)!r} is closed")

    def close(self, *, finalize: bool = True) -> Path:
        """End the demonstration in progress and finish the file.

        Parameters
        ----------
        finalize : bool, default True
            Compact the file into one member per channel (atomically; a
            failure leaves the chunked file, which loads all the same).
            False leaves it chunked.

        Returns
        -------
        pathlib.Path

        Raises
        ------
        RecorderError
            The last flush or the compaction failed (the recorder is closed
            all the same; the file holds everything flushed).
        """
        with self._lock:
            if self._closed:
                return self.path
            try:
                try:
                    if self._in_demo:
                        self._end_locked({})
                finally:
                    self._stop_writer()
                if self._backlog:
                    self._write(None)  # a last try
                self._raise_error()
                if finalize:
                    try:
                        self._compact()
                    except OSError as exc:
                        raise RecorderError(exc.errno, f"cannot finish the recording {str(self.path)!r}: "
                                                       f"{exc.strerror or exc}; it stays as recorded (it loads "
                                                       "all the same)") from exc
            finally:
                self._closed = True
                os.close(self._fd)
        return self.path

    def _stop_writer(self) -> None:
        if self._writer is not None:
            assert self._jobs is not None
            self._jobs.put(None)
            self._writer.join()
            self._writer = None

    def _compact(self) -> None:
        from ftkit.io._demo import demo_meta  # noqa: F401  (layout documented there)

        with atomic_writer(self.path) as handle, \
                zipfile.ZipFile(handle, "w", zipfile.ZIP_STORED, allowZip64=True) as zf:
            with zf.open("format.npy", "w", force_zip64=True) as out:
                np.lib.format.write_array(out, _json_member(format_header("finished")), allow_pickle=False)
            if self.calibration is not None:
                with zf.open("calibration/0.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array(out, np.array(json.dumps(
                        self.calibration.to_dict(), sort_keys=True, allow_nan=False)), allow_pickle=False)
            for i in range(self._demo + 1):
                prefix = f"d{i:04d}/"
                labels = {**self._labels[i], **(self._ends[i] or {})}
                meta = {"channels": {name: spec.to_dict() for name, spec in self.specs.items()},
                        "labels": labels, "metadata": self.metadata,
                        "calibration": 0 if self.calibration is not None else None, "complete": True}
                with zf.open(prefix + "meta.npy", "w", force_zip64=True) as out:
                    np.lib.format.write_array(out, _json_member(meta), allow_pickle=False)
                for name, spec in self.specs.items():
                    chunks = self._index[i][name]
                    rows = sum(n for _, n in chunks)
                    with zf.open(f"{prefix}{name}.npy", "w", force_zip64=True) as out:
                        header = {"descr": np.lib.format.dtype_to_descr(np.dtype(spec.dtype)),
                                  "fortran_order": False, "shape": (rows, *spec.shape)}
                        np.lib.format.write_array_header_2_0(out, header)
                        for ref, _ in chunks:
                            arr = np.lib.format.read_array(io.BytesIO(self._zip.read(ref)), allow_pickle=False)
                            out.write(np.ascontiguousarray(arr).tobytes())
                ev_refs = self._events_index[i]
                parts: dict[str, list[np.ndarray]] = {"t": [], "kind": [], "detail": []}
                for j in range(0, len(ev_refs), 3):
                    for key, ref in zip(("t", "kind", "detail"), ev_refs[j:j + 3]):
                        parts[key].append(np.lib.format.read_array(io.BytesIO(self._zip.read(ref)),
                                                                   allow_pickle=False))
                empty = {"t": np.zeros(0), "kind": np.zeros(0, "<U32"), "detail": np.zeros(0, f"<U{_DETAIL_CHARS}")}
                for key in ("t", "kind", "detail"):
                    arr = np.concatenate(parts[key]) if parts[key] else empty[key]
                    with zf.open(f"{prefix}events/{key}.npy", "w", force_zip64=True) as out:
                        np.lib.format.write_array(out, arr, allow_pickle=False)

    def __enter__(self) -> DemoRecorder:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            if getattr(self, "_writer", None) is not None:
                self._stop_writer()
            warnings.warn(f"DemoRecorder of {str(self.path)!r} was never closed: the file stays chunked "
                          "(it loads all the same)", ResourceWarning, stacklevel=2)
            try:
                os.close(self._fd)
            except OSError:
                pass
            self._closed = True

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return (f"DemoRecorder({str(self.path)!r}, {state}, demonstrations={self.n_demonstrations}, "
                f"channels={list(self.specs)})")
