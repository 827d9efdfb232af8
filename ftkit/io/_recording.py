"""Wrench recordings (time and wrench channels) read from CSV or ``.npz`` files."""

from __future__ import annotations

import codecs
import csv
import io
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ftkit.validation import check_array, check_finite_scalar, check_positive
from ftkit.errors import FileFormatError
from ftkit.io._atomic import open_regular
from ftkit.io._npy import read_npz

__all__ = ["Recording", "read_recording", "WRENCH_CHANNELS"]

#: The names of the six wrench channels, in the order of a wrench.
WRENCH_CHANNELS: tuple[str, ...] = ("fx", "fy", "fz", "tx", "ty", "tz")

_TIME_COLUMN = "t"


@dataclass(frozen=True)
class Recording:
    """A uniformly sampled wrench recording.

    Attributes
    ----------
    t : numpy.ndarray, shape (n,)
        Sample times in seconds, strictly increasing (read-only).
    fs : float
        The sampling rate in Hz.
    wrench : numpy.ndarray, shape (n, k)
        The recorded channels, one column per name in `channels`, in N and
        N·m (read-only).
    channels : tuple of str
        The channel names, a subset of ``("fx", "fy", "fz", "tx", "ty", "tz")``.
    source : str
        The file the recording was read from (empty when built in memory).

    Raises
    ------
    ValueError
        `t` not 1-D, finite and strictly increasing; `wrench` not 2-D and
        finite with one row per time and one column per channel; an unknown
        channel; `fs` not positive and finite.
    TypeError
        Non-numeric `t`, `wrench` or `fs`.

    See Also
    --------
    read_recording : Read a recording from a CSV or ``.npz`` file.

    Examples
    --------
    >>> import numpy as np
    >>> rec = Recording(t=np.arange(4) / 100.0, fs=100.0,
    ...                 wrench=np.zeros((4, 2)), channels=("fz", "ty"))
    >>> rec.n_samples, rec.duration
    (4, 0.03)
    >>> rec.column("TY").shape
    (4,)
    """

    t: np.ndarray
    fs: float
    wrench: np.ndarray
    channels: tuple[str, ...]
    source: str = field(default="")

    def __post_init__(self) -> None:
        t = check_array(self.t, "t", ndim=1).copy()
        wrench = check_array(self.wrench, "wrench", ndim=2).copy()
        channels = tuple(str(c).lower() for c in self.channels)
        if wrench.shape[0] != t.shape[0]:
            raise ValueError(
                f"wrench must have shape (n, k) with n = len(t) = {t.shape[0]}, got {wrench.shape}"
            )
        if len(channels) != wrench.shape[1]:
            raise ValueError(
                f"channels must name the {wrench.shape[1]} column(s) of wrench, got {channels!r}"
            )
        unknown = [c for c in channels if c not in WRENCH_CHANNELS]
        if unknown:
            raise ValueError(
                f"channels must be among {', '.join(WRENCH_CHANNELS)}, got {unknown[0]!r}"
            )
        fs = check_positive(self.fs, "fs")
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise ValueError(f"t must be strictly increasing, got t[{i + 1}] = {t[i + 1]:g} after {t[i]:g}")
        t.flags.writeable = False
        wrench.flags.writeable = False
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "wrench", wrench)
        object.__setattr__(self, "channels", channels)
        object.__setattr__(self, "fs", fs)
        object.__setattr__(self, "source", str(self.source))

    @property
    def n_samples(self) -> int:
        """The number of samples ``n``."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """The time spanned, ``t[-1] - t[0]``, in seconds."""
        return float(self.t[-1] - self.t[0]) if self.n_samples else 0.0

    def column(self, name: str) -> np.ndarray:
        """Return the samples of channel `name` (case-insensitive), in N or N·m.

        Raises
        ------
        KeyError
            The recording holds no such channel.
        """
        key = str(name).lower()
        if key not in self.channels:
            raise KeyError(f"channel {name!r} is not in the recording (it has {', '.join(self.channels)})")
        return self.wrench[:, self.channels.index(key)]


def parse_channels(channels: str | Iterable[str] | None) -> tuple[str, ...] | None:
    """Return channel names as a lower-case tuple, checked against the wrench channels.

    Parameters
    ----------
    channels : str or iterable of str or None
        Names among ``fx, fy, fz, tx, ty, tz`` in any case and order, as a
        sequence or a comma-separated string (``"fz,ty"``).  None passes through.

    Returns
    -------
    tuple of str or None

    Raises
    ------
    ValueError
        A name is unknown or repeated, or none is given.

    Examples
    --------
    >>> parse_channels("Fz, ty")
    ('fz', 'ty')
    """
    if channels is None:
        return None
    items = channels.split(",") if isinstance(channels, str) else list(channels)
    names = []
    for item in items:
        if not isinstance(item, str):
            raise TypeError(f"channels must hold strings, got {item!r}")
        name = item.strip().lower()
        if name not in WRENCH_CHANNELS:
            raise ValueError(
                f"channels: unknown channel {item.strip()!r}; choose among {', '.join(WRENCH_CHANNELS)}"
            )
        if name in names:
            raise ValueError(f"channels: channel {name!r} is given twice")
        names.append(name)
    if not names:
        raise ValueError("channels must name at least one channel, got none")
    return tuple(names)


def read_recording(
    path: str | os.PathLike,
    *,
    fs: float | None = None,
    channels: str | Sequence[str] | None = None,
    rtol: float = 0.05,
) -> Recording:
    """Read a wrench recording from a CSV or ``.npz`` file.

    Parameters
    ----------
    path : path-like
        The file.  A name ending in ``.npz`` is read as a NumPy archive,
        anything else as CSV.

        - CSV: a header line naming the columns, then one sample per line,
          comma-separated.  Channel columns are among ``fx, fy, fz, tx, ty,
          tz`` (any subset, any order, any case); an optional ``t`` column
          holds the time in seconds; other columns are ignored.  Blank lines
          and lines starting with ``#`` are skipped.
        - ``.npz``: an array ``wrench`` of shape ``(n, 6)`` (columns ``fx ...
          tz``) and an array ``t`` of shape ``(n,)`` or a scalar ``fs`` in Hz
          (or both, agreeing within `rtol`).  Loaded with ``allow_pickle=False``.

        Times are in seconds and need not start at 0; lines may end in LF,
        CR-LF or CR, and a UTF-8 byte-order mark is skipped.
    fs : float, optional
        The sampling rate in Hz.  Required when the file holds no time; the
        times are then ``arange(n) / fs``.  When the file holds times too, the
        two must agree within `rtol`, and `fs` is the rate reported (the
        nominal rate wins over the one estimated from rounded time stamps;
        the times are kept as read).
    channels : str or sequence of str, optional
        The channels to return, in this order (``"fz,ty"`` or ``["fz",
        "ty"]``, case-insensitive).  By default every wrench channel the file
        holds, in the order ``fx, fy, fz, tx, ty, tz``.
    rtol : float, default 0.05
        The relative tolerance on each time step: every ``t[i+1] - t[i]`` must
        lie within ``rtol / fs_est`` of the mean step ``1 / fs_est``.

    Returns
    -------
    Recording
        Times, rate, the selected channels and the source path.

    Raises
    ------
    FileFormatError
        The file is missing or unreadable, is not text (CSV) or not an
        archive (``.npz``), lacks a column or array, holds a non-numeric,
        empty or non-finite value, has fewer than two samples, or its times
        are not strictly increasing or not uniform within `rtol`, or an
        ``.npz`` holds both ``t`` and an ``fs`` that disagree.
    ValueError
        `channels` names an unknown channel, `fs` is not positive, or `fs`
        disagrees with the file's times or stored rate, or the file has
        neither and `fs` is not given.

    See Also
    --------
    Recording : The returned record.

    Notes
    -----
    The rate is estimated from the times as ``fs_est = (n - 1) / (t[n-1] -
    t[0])``, the least-squares slope's reciprocal for uniform steps, which is
    far less sensitive to the rounding of individual time stamps than any
    single step.  A dropped sample makes one step twice the mean and is
    caught by the uniformity check.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "hits.csv"
    >>> _ = p.write_text("t,Fz,Ty,temp\\n0.00,1.5,0.1,20\\n0.01,1.6,0.2,20\\n0.02,1.4,0.0,21\\n")
    >>> rec = read_recording(p)
    >>> rec.channels, rec.fs, rec.wrench.shape
    (('fz', 'ty'), 100.0, (3, 2))
    >>> read_recording(p, channels="ty").wrench[:, 0]
    array([0.1, 0.2, 0. ])
    """
    if fs is not None:
        fs = check_positive(fs, "fs")
    rtol = check_finite_scalar(rtol, "rtol")
    if not 0 < rtol < 1:
        raise ValueError(f"rtol must lie in (0, 1), got {rtol}")
    wanted = parse_channels(channels)
    path = Path(path)
    stored_fs = None
    if path.suffix.lower() == ".npz":
        t, wrench, names, stored_fs = _read_npz(path, wanted)
    else:
        t, wrench, names = _read_csv(path, wanted)
    source = str(path)
    if wrench.shape[0] < 2:
        raise FileFormatError(f"{source!r} holds {wrench.shape[0]} sample(s); a recording needs at least 2")
    if t is not None:
        fs_est = _check_times(t, source, rtol)
        if stored_fs is not None and abs(stored_fs - fs_est) > rtol * fs_est:
            raise FileFormatError(
                f"{source!r} is inconsistent: its 'fs' = {stored_fs:g} Hz disagrees with the rate "
                f"{fs_est:.6g} Hz of its times 't'"
            )
        file_fs, what = fs_est, "the times"
    elif stored_fs is not None:
        file_fs, what = stored_fs, "the stored 'fs'"
    else:
        if fs is None:
            raise ValueError(f"{source!r} has no time ('t' column or array); give the sampling rate fs")
        return Recording(t=np.arange(wrench.shape[0]) / fs, fs=fs, wrench=wrench, channels=names, source=source)
    if fs is not None and abs(fs - file_fs) > rtol * file_fs:
        raise ValueError(f"fs={fs:g} Hz disagrees with the rate {file_fs:.6g} Hz of {what} in {source!r}")
    if t is None:
        # the nominal rate wins (see `fs`), so the times follow it
        t = np.arange(wrench.shape[0]) / (file_fs if fs is None else fs)
    return Recording(t=t, fs=file_fs if fs is None else fs, wrench=wrench, channels=names, source=source)


def _check_times(t: np.ndarray, source: str, rtol: float) -> float:
    """Check that `t` is strictly increasing and uniform; return the estimated rate."""
    step = np.diff(t)
    bad = np.flatnonzero(step <= 0)
    if bad.size:
        i = int(bad[0])
        raise FileFormatError(
            f"times in {source!r} must be strictly increasing; sample {i + 1} (t={t[i + 1]:g}) "
            f"follows t={t[i]:g}"
        )
    mean_step = (t[-1] - t[0]) / (t.shape[0] - 1)
    deviation = np.abs(step - mean_step)
    worst = int(np.argmax(deviation))
    if deviation[worst] > rtol * mean_step:
        raise FileFormatError(
            f"times in {source!r} are not uniformly sampled: the step after t={t[worst]:g} is "
            f"{step[worst]:.6g} s, the mean step {mean_step:.6g} s (tolerance {rtol:g} relative)"
        )
    return float(1.0 / mean_step)


def _select(available: Sequence[str], wanted: tuple[str, ...] | None, source: str) -> tuple[str, ...]:
    """Return the channels to read: `wanted`, or every available wrench channel."""
    if wanted is None:
        names = tuple(c for c in WRENCH_CHANNELS if c in available)
        if not names:
            raise FileFormatError(
                f"{source!r} holds no wrench channel; expected columns among "
                f"{', '.join(WRENCH_CHANNELS)}, found {', '.join(available) or 'none'}"
            )
        return names
    missing = [c for c in wanted if c not in available]
    if missing:
        raise FileFormatError(
            f"{source!r} lacks channel(s) {', '.join(missing)}; it has "
            f"{', '.join(c for c in available if c in WRENCH_CHANNELS) or 'no wrench channel'}"
        )
    return wanted


def _read_bytes(path: Path) -> bytes:
    """The file's bytes, checked to be UTF-8 text, with LF line ends (CR-LF and CR too)."""
    try:
        with open_regular(path, f"recording {str(path)!r}") as handle:
            data = handle.read()
    except FileNotFoundError as exc:
        raise FileFormatError(f"recording {str(path)!r} does not exist") from exc
    except OSError as exc:
        raise FileFormatError(f"cannot read recording {str(path)!r}: {exc.strerror or exc}") from exc
    if b"\x00" in data:
        raise FileFormatError(f"{str(path)!r} is not a CSV text file (it holds binary data)")
    if not data.isascii():
        try:
            data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise FileFormatError(
                f"{str(path)!r} is not a CSV text file (not UTF-8 at byte {exc.start})"
            ) from exc
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    if b"\r" in data:
        # universal newlines: CR-LF (Windows) and lone CR line ends split lines too
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
    return data


def _read_csv(
    path: Path, wanted: tuple[str, ...] | None
) -> tuple[np.ndarray | None, np.ndarray, tuple[str, ...]]:
    source = str(path)
    data = _read_bytes(path)
    # The header: the first line that is neither blank nor a comment.
    pos, number = 0, 0
    while True:
        if pos >= len(data):
            raise FileFormatError(f"{source!r} is empty; expected a header line naming the columns")
        end = data.find(b"\n", pos)
        end = len(data) if end < 0 else end
        number += 1
        header_text = data[pos:end].decode("utf-8")
        pos = end + 1
        if header_text.strip() and not header_text.lstrip().startswith("#"):
            break
    header = _header(header_text, source, number)
    names = _select(header, wanted, source)
    columns = ([_TIME_COLUMN] if _TIME_COLUMN in header else []) + list(names)
    index = [header.index(c) for c in columns]
    values = _parse_fast(data, pos, len(header), index)
    if values is None:
        # Something the fast parser does not take (comments, quotes, blank cells in
        # ignored columns, a bad value): the line-by-line reader takes it or says
        # which line and column is wrong.
        values = _parse_lines(data[pos:].decode("utf-8"), number, source, header, columns, index)
    if _TIME_COLUMN in header:
        return values[:, 0], values[:, 1:], names
    return None, values, names


def _header(text: str, source: str, number: int) -> list[str]:
    """The column names of the header line (lower case), checked."""
    header = [name.strip().lower() for name in _cells(text, source, number)]
    if all(_is_number(name) for name in header):
        raise FileFormatError(
            f"{source!r} has no header: line {number} should name the columns "
            f"(t, {', '.join(WRENCH_CHANNELS)}), got {text.strip()[:60]!r}"
        )
    repeated = sorted({name for name in header if name and header.count(name) > 1})
    if repeated:
        raise FileFormatError(f"{source!r} names column(s) {', '.join(repeated)} more than once")
    return header


def _parse_fast(data: bytes, start: int, n_columns: int, index: list[int]) -> np.ndarray | None:
    """The selected columns of the body by numpy's C parser, or None to use the line-by-line reader.

    Taken only when the result is certain to equal the line-by-line reader's:
    no quote character after the header, ``#`` only where a comment line
    starts, every row with the header's number of cells, every selected
    value finite.
    """
    if data.find(b'"', start) >= 0 or not _whole_line_comments(data, start):
        return None
    body = io.BytesIO(data)
    body.seek(start)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": the reader says it better
            values = np.loadtxt(body, delimiter=",", comments="#", dtype=np.float64, ndmin=2, encoding="utf-8")
    except ValueError:
        return None
    if values.shape[0] == 0 or values.shape[1] != n_columns:
        return None
    if index != list(range(n_columns)):  # a copy of the selected columns only when some are left out
        values = values[:, index]
    if not np.all(np.isfinite(values)):
        return None
    return values


def _whole_line_comments(data: bytes, start: int) -> bool:
    """Whether every ``#`` after `start` begins a comment line (only blanks before it on its line)."""
    at = data.find(b"#", start)
    while at >= 0:
        line_start = max(data.rfind(b"\n", start, at) + 1, start)
        if data[line_start:at].strip():
            return False
        newline = data.find(b"\n", at)
        if newline < 0:
            return True
        at = data.find(b"#", newline)
    return True


def _parse_lines(
    body: str, header_line: int, source: str, header: list[str], columns: list[str], index: list[int]
) -> np.ndarray:
    """The selected columns, line by line: every bad line and cell named."""
    rows = (
        (number, line)
        for number, line in enumerate(body.split("\n"), start=header_line + 1)
        if line.strip() and not line.lstrip().startswith("#")
    )
    values: list[list[float]] = []
    for number, line in rows:
        cells = _cells(line, source, number)
        if len(cells) != len(header):
            raise FileFormatError(
                f"{source!r} line {number}: {len(cells)} cell(s), the header names {len(header)}"
            )
        row = []
        for col, i in zip(columns, index):
            text = cells[i].strip()
            try:
                value = float(text)
            except ValueError:
                what = "an empty cell" if not text else f"non-numeric value {text[:30]!r}"
                raise FileFormatError(
                    f"{source!r} line {number}, column {col!r}: {what}"
                ) from None
            if not np.isfinite(value):
                raise FileFormatError(
                    f"{source!r} line {number}, column {col!r}: non-finite value {text!r}"
                )
            row.append(value)
        values.append(row)
    return np.array(values, dtype=np.float64).reshape(len(values), len(columns))


def _cells(line: str, source: str, number: int) -> list[str]:
    """The comma-separated cells of one line (csv's own errors become FileFormatError)."""
    try:
        return next(csv.reader([line]))
    except csv.Error as exc:
        raise FileFormatError(f"{source!r} line {number}: not a CSV line ({exc})") from None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _read_npz(
    path: Path, wanted: tuple[str, ...] | None
) -> tuple[np.ndarray | None, np.ndarray, tuple[str, ...], float | None]:
    """Times (or None), the selected wrench columns, their names, and the stored rate (or None)."""
    source = str(path)
    try:
        arrays = read_npz(path, f"recording {source!r}")
    except FileNotFoundError as exc:
        raise FileFormatError(f"recording {source!r} does not exist") from exc
    except OSError as exc:
        raise FileFormatError(f"cannot read recording {source!r}: {exc.strerror or exc}") from exc
    if "wrench" not in arrays:
        raise FileFormatError(
            f"{source!r} lacks the array 'wrench' (it holds {', '.join(sorted(arrays)) or 'nothing'})"
        )
    wrench = arrays["wrench"]
    if wrench.ndim != 2 or wrench.shape[1] != len(WRENCH_CHANNELS):
        raise FileFormatError(f"'wrench' in {source!r} must have shape (n, 6), got {wrench.shape}")
    if not np.issubdtype(wrench.dtype, np.number) or np.iscomplexobj(wrench):
        raise FileFormatError(f"'wrench' in {source!r} must be real numbers, got dtype {wrench.dtype}")
    wrench = wrench.astype(np.float64)
    bad = np.argwhere(~np.isfinite(wrench))
    if bad.size:
        row, col = (int(i) for i in bad[0])
        raise FileFormatError(
            f"'wrench' in {source!r} holds a non-finite value at sample {row}, "
            f"channel {WRENCH_CHANNELS[col]!r}"
        )
    names = _select(WRENCH_CHANNELS, wanted, source)
    wrench = wrench[:, [WRENCH_CHANNELS.index(c) for c in names]]
    t = stored_fs = None
    if "t" in arrays:
        t = arrays["t"]
        if t.shape != (wrench.shape[0],) or not np.issubdtype(t.dtype, np.number):
            raise FileFormatError(
                f"'t' in {source!r} must be numbers of shape ({wrench.shape[0]},), "
                f"got {t.dtype} of shape {t.shape}"
            )
        t = t.astype(np.float64)
        if not np.all(np.isfinite(t)):
            raise FileFormatError(f"'t' in {source!r} holds a non-finite value")
    if "fs" in arrays:
        # A stored rate is used when the caller gives none; read_recording checks agreement.
        stored = arrays["fs"]
        if stored.size != 1 or not np.issubdtype(stored.dtype, np.number):
            raise FileFormatError(f"'fs' in {source!r} must be one number, got {stored!r}")
        stored_fs = float(stored.reshape(()))
        if not (np.isfinite(stored_fs) and stored_fs > 0):
            raise FileFormatError(f"'fs' in {source!r} must be positive, got {stored_fs}")
    return t, wrench, names, stored_fs
