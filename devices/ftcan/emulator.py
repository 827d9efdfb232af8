"""Run an emulated F/T sensor node as its own process.

Usage::

    python -m devices.ftcan.emulator --interface socketcan --channel vcan0 \\
        --constant 0,0,10,0,0,0.1
    python -m devices.ftcan.emulator --interface socketcan --channel vcan0 \\
        --replay push.csv --loop
    python -m devices.ftcan.emulator --interface socketcan --channel vcan0 \\
        --replay impact.csv --replay-start first-read --after 0,0,9.81,0,0,0
    python -m devices.ftcan.emulator --channel vcan0 --function mypkg.loads:sine
    python -m devices.ftcan.emulator --channel vcan0 --replay impact.csv --time-per-request 0.01
    python -m devices.ftcan.emulator --channel vcan0 --constant 0,0,10,0,0,0 --firmware 3.2.517

The source is a constant wrench, a recording played back (``--replay``,
also spelled ``--recording``: CSV with columns ``t, fx, fy, fz, tx, ty, tz``
or ``.npz`` with ``t`` and ``wrench``; see :func:`ftkit.io.read_recording`),
or a function ``module:callable`` called as ``f(t) -> (6,)``, ``t`` in
seconds since the node started.  A replay is time-aligned on the node's
clock: the reading at time ``t`` is the recording interpolated (a
Catmull-Rom cubic through its samples) at ``t`` from its first sample,
whatever the host's polling rate; ``t = 0`` is
when the node is up (``--replay-start ready``, the default) or its first
gauge request (``--replay-start first-read``: a host that starts later
still reads the recording from its beginning).  It plays once and then holds
its last value, or plays the constant ``--after FX,...,TZ``, or loops
(``--loop``).  ``--time-per-request S`` detaches the source from the
node's clock: its time is ``k * S`` at the node's k-th gauge request
(``t = 0`` at the first), which puts the node in lockstep with a host that
polls every ``S`` seconds on a :class:`ftkit.clock.SimulatedClock` (a live
calibration in a slow VM, where the node's own timing cannot be trusted).
``--firmware`` sets the version the node reports and so what it answers
(before 3.7: no READ_COUNTS, READ_UNITS).

Once the node listens, one line ``READY base_id=0x20 interface=... channel=...``
goes to stdout (flushed); scripts wait for it rather than sleeping.  SIGTERM
and SIGINT stop the node cleanly (exit status 0).  Exit status 1: the bus or
the source could not be opened; 2: usage error.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import signal
import sys
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["build_parser", "main", "make_source", "REPLAY_STARTS"]

#: When a replay's ``t = 0`` is: the node up, or its first gauge request.
REPLAY_STARTS = ("ready", "first-read")

logger = logging.getLogger(__name__)


def build_parser() -> argparse.ArgumentParser:
    """Return the command line's parser."""
    parser = argparse.ArgumentParser(
        prog="python -m devices.ftcan.emulator",
        description="Emulated ATI F/T sensor node (NETCANOEM protocol) on a python-can bus.",
    )
    bus = parser.add_argument_group("bus")
    bus.add_argument("-i", "--interface", default="socketcan", help="python-can interface (default: socketcan)")
    bus.add_argument("-c", "--channel", required=True, help="channel, e.g. vcan0 or can0")
    bus.add_argument("-b", "--bitrate", type=int, default=None, help="bitrate, for interfaces that set one")

    src = parser.add_argument_group("source of the true wrench (one of)").add_mutually_exclusive_group(required=True)
    src.add_argument("--constant", metavar="FX,FY,FZ,TX,TY,TZ", help="a constant wrench in N and N·m")
    src.add_argument(
        "--replay", "--recording", dest="recording", metavar="PATH",
        help="play a recording back: CSV (t,fx..tz) or .npz (t, wrench), interpolated in time",
    )
    src.add_argument("--function", metavar="MODULE:CALLABLE", help="a function f(t) -> wrench (6,)")
    replay = parser.add_argument_group("replay").add_mutually_exclusive_group()
    replay.add_argument("--loop", action="store_true", help="loop the recording instead of playing it once")
    replay.add_argument(
        "--after", metavar="FX,FY,FZ,TX,TY,TZ",
        help="after playing the recording once, this constant wrench (default: hold its last value)",
    )
    parser.add_argument(
        "--replay-start", choices=REPLAY_STARTS, default="ready",
        help="t = 0 of the recording: when the node is up (ready, the default) or at its first gauge "
             "request (first-read)",
    )
    parser.add_argument(
        "--time-per-request", type=_step, default=None, metavar="S",
        help="the source's time moves S seconds per gauge request (t = 0 at the first) instead of with the "
             "node's clock: the node in lockstep with a host that polls every S seconds on a simulated clock",
    )

    node = parser.add_argument_group("node")
    node.add_argument("--base-id", type=_base_id, default=0x20, help="7-bit base identifier (default: 0x20)")
    node.add_argument("--noise", type=float, default=2.0, help="gauge noise std in counts (default: 2)")
    node.add_argument("--seed", type=int, default=None, help="seed of the gauge noise")
    node.add_argument("--counts-per-force", type=int, default=1_000_000)
    node.add_argument("--counts-per-torque", type=int, default=1_000_000)
    node.add_argument("--serial", default="FT21435", help="serial number, at most 8 ASCII characters")
    node.add_argument(
        "--firmware", type=_firmware, default=None, metavar="MAJOR.MINOR.BUILD",
        help="firmware version the node reports (default 3.7.0; before 3.7: no counts or units requests)",
    )
    node.add_argument("--duration", type=float, default=None, help="stop after this many seconds")

    faults = parser.add_argument_group("faults")
    faults.add_argument("--drop-every", type=int, default=0, metavar="N", help="drop every N-th reply frame")
    faults.add_argument("--delay", type=float, default=0.0, metavar="S", help="delay every reply by S seconds")
    faults.add_argument("--wrong-dlc-every", type=int, default=0, metavar="N", help="every N-th frame a wrong DLC")
    faults.add_argument("--duplicate-every", type=int, default=0, metavar="N", help="send every N-th frame twice")
    faults.add_argument(
        "--swap-gauges-every", type=int, default=0, metavar="N",
        help="send every N-th gauge reading's two frames in reverse order",
    )
    faults.add_argument("--unknown-ids", action="store_true", help="send frames with unknown identifiers")
    faults.add_argument("--silent", action="store_true", help="answer nothing")
    faults.add_argument("--bus-error", action="store_true", help="latch the CAN-bus-error status bit")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")
    return parser


def _base_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"base id must be an integer, got {text!r}") from None
    if not 0 <= value <= 0x7F:
        raise argparse.ArgumentTypeError(f"base id must be in [0, 0x7f], got {text!r}")
    return value


def _step(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"time per request must be a number of seconds, got {text!r}") from None
    if not 0.0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"time per request must be positive and finite, got {text!r}")
    return value


def _firmware(text: str) -> tuple[int, int, int]:
    parts = text.split(".")
    try:
        values = tuple(int(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not (0 <= values[0] <= 255 and 0 <= values[1] <= 255 and 0 <= values[2] <= 0xFFFF):
        raise argparse.ArgumentTypeError(f"firmware must be MAJOR.MINOR.BUILD (0-255.0-255.0-65535), got {text!r}")
    return values


def make_source(
    *,
    constant: str | None = None,
    recording: str | None = None,
    function: str | None = None,
    loop: bool = False,
    after: str | None = None,
) -> Callable[[float], np.ndarray]:
    """Build the emulator's source from exactly one command-line description.

    Parameters
    ----------
    constant : str, optional
        ``"fx,fy,fz,tx,ty,tz"``.
    recording : str, optional
        A recording's path, played back interpolated in time (a Catmull-Rom
        cubic through its samples) from its first sample.
    function : str, optional
        ``"module:callable"``.
    loop : bool, default False
        Loop the recording.
    after : str, optional
        ``"fx,fy,fz,tx,ty,tz"``: once the recording has played (not
        looped), this constant instead of its last value.

    Returns
    -------
    callable
        ``source(t) -> ndarray (6,)``.

    Raises
    ------
    ValueError
        Not exactly one description, a malformed constant or function name.
    FileFormatError
        The recording cannot be read.
    ImportError, AttributeError
        The function cannot be found.

    Examples
    --------
    >>> make_source(constant="0,0,10,0,0,0.5")(3.0).tolist()
    [0.0, 0.0, 10.0, 0.0, 0.0, 0.5]
    """
    given = [x for x in (constant, recording, function) if x is not None]
    if len(given) != 1:
        raise ValueError("give exactly one of constant, recording, function")
    if (loop or after is not None) and recording is None:
        raise ValueError("loop and after apply to a recording only")
    if loop and after is not None:
        raise ValueError("give loop or after, not both")
    if constant is not None:
        wrench = _constant(constant, "constant")
        return lambda t: wrench
    if recording is not None:
        return _recording_source(recording, loop, None if after is None else _constant(after, "after"))
    module_name, sep, attribute = function.partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"function must be 'module:callable', got {function!r}")
    target: Any = importlib.import_module(module_name)
    for part in attribute.split("."):
        target = getattr(target, part)
    if not callable(target):
        raise ValueError(f"function {function!r} is not callable")
    return target


def _constant(text: str, name: str) -> np.ndarray:
    try:
        wrench = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise ValueError(f"{name} must be six comma-separated numbers, got {text!r}") from None
    if wrench.shape != (6,) or not np.all(np.isfinite(wrench)):
        raise ValueError(f"{name} must be six finite comma-separated numbers, got {text!r}")
    wrench.setflags(write=False)
    return wrench


def _recording_source(path: str, loop: bool, after: np.ndarray | None = None) -> Callable[[float], np.ndarray]:
    from ftkit.io import read_recording

    rec = read_recording(path, channels="fx,fy,fz,tx,ty,tz")
    t = rec.t - rec.t[0]
    span = float(t[-1])
    index = np.arange(t.size, dtype=np.float64)
    # the samples with one more at each end, extrapolated linearly (so a ramp stays a ramp)
    w = rec.wrench
    padded = np.vstack([2 * w[0] - w[min(1, len(w) - 1)], w, 2 * w[-1] - w[max(len(w) - 2, 0)]])

    def source(time_s: float) -> np.ndarray:
        if loop and span > 0:
            x = time_s % span
        elif after is not None and time_s > span:
            return after
        else:
            x = time_s
        return _catmull_rom(padded, float(np.interp(x, t, index)))

    return source


def _catmull_rom(padded: np.ndarray, x: float) -> np.ndarray:
    """The uniform Catmull-Rom cubic through ``padded[1:-1]`` at the fractional index `x`.

    Exact for polynomials up to degree 2 inside, and for straight lines at the ends; its error
    on a sampled sinusoid of f Hz at fs Hz falls as (f / fs)**3 where linear interpolation's
    falls as (f / fs)**2 (a 7.5 Hz mode at 100 Hz: about 0.2 % against 2.8 % of its amplitude).

    Examples
    --------
    >>> p = np.array([[-1.0], [0.0], [1.0], [4.0], [9.0], [14.0]])  # 0, 1, 4, 9: squares
    >>> float(_catmull_rom(p, 1.5)[0])
    2.25
    """
    n = padded.shape[0] - 2
    i = min(max(int(np.floor(x)), 0), max(n - 2, 0))
    u = min(max(x - i, 0.0), 1.0) if n > 1 else 0.0
    p0, p1, p2, p3 = padded[i], padded[i + 1], padded[min(i + 2, n + 1)], padded[min(i + 3, n + 1)]
    return 0.5 * (2 * p1 + (p2 - p0) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2 + (3 * (p1 - p2) + p3 - p0) * u**3)


class _FromFirstRead:
    """A source whose ``t = 0`` is the first call after :meth:`arm` (the node's first gauge request)."""

    def __init__(self, source: Callable[[float], np.ndarray]) -> None:
        self._source = source
        self._armed = False
        self._origin: float | None = None

    def arm(self) -> None:
        self._armed = True

    def __call__(self, t: float) -> np.ndarray:
        if not self._armed:  # the emulator's check of the source, before it runs
            return self._source(0.0)
        if self._origin is None:
            self._origin = t
            logger.info("first gauge request at t = %.6f s: the replay starts", t)
        return self._source(t - self._origin)


class _PerRequest:
    """A source whose time is ``k * step`` at the k-th gauge request after :meth:`arm` (k = 0 first).

    The node's clock is then ignored: a host that polls every `step` seconds of its own simulated clock
    reads the source at its ticks' times however late each request reaches the node (a slow VM).
    """

    def __init__(self, source: Callable[[float], np.ndarray], step: float) -> None:
        self._source, self._step = source, float(step)
        self._armed = False
        self._k = 0

    def arm(self) -> None:
        self._armed = True

    def __call__(self, t: float) -> np.ndarray:
        if not self._armed:  # the emulator's check of the source, before it runs
            return self._source(0.0)
        t_request = self._k * self._step
        if self._k == 0:
            logger.info("first gauge request: the source runs %g s per request from here", self._step)
        self._k += 1
        return self._source(t_request)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the emulated node until SIGTERM, SIGINT or ``--duration``; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=(logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)],
        format="%(asctime)s %(name)s %(levelname)s: %(message)s",
        stream=sys.stderr,
    )
    import can

    from devices.ftcan._bus import echo_free
    from devices.ftcan._emulator import Faults, SensorEmulator
    from ftkit.errors import FtkitError

    try:
        faults = Faults(
            drop_every=args.drop_every, delay=args.delay, wrong_dlc_every=args.wrong_dlc_every,
            duplicate_every=args.duplicate_every, swap_gauges_every=args.swap_gauges_every,
            unknown_ids=args.unknown_ids,
            silent=args.silent, bus_error=args.bus_error,
        )
    except (TypeError, ValueError) as exc:
        parser.error(str(exc))
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be positive, got {args.duration}")
    if args.recording is None and (args.loop or args.after is not None or args.replay_start != "ready"):
        parser.error("--loop, --after and --replay-start need --replay")
    try:
        source = make_source(
            constant=args.constant, recording=args.recording, function=args.function, loop=args.loop,
            after=args.after,
        )
    except ValueError as exc:
        if (
            args.constant is not None
            or args.after is not None and str(exc).startswith("after")
            or (args.function is not None and ":" not in args.function)
        ):
            parser.error(str(exc))
        print(f"error: cannot use the source: {exc}", file=sys.stderr)
        return 1
    except (FtkitError, ImportError, AttributeError, OSError) as exc:
        print(f"error: cannot use the source: {exc}", file=sys.stderr)
        return 1

    if args.time_per_request is not None:
        source = _PerRequest(source, args.time_per_request)
    elif args.replay_start == "first-read":
        source = _FromFirstRead(source)
    kwargs = {} if args.bitrate is None else {"bitrate": args.bitrate}
    try:  # udp_multicast: a view that does not read the node's own replies back, owning the bus
        bus = echo_free(can.Bus(interface=args.interface, channel=args.channel, **kwargs), args.interface, own=True)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        print(f"error: cannot open {args.interface} channel {args.channel!r}: {exc}", file=sys.stderr)
        return 1

    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        try:
            node = SensorEmulator(
                bus, source, base_id=args.base_id, gauge_noise=args.noise, seed=args.seed,
                counts_per_force=args.counts_per_force, counts_per_torque=args.counts_per_torque,
                serial=args.serial, faults=faults,
                **({} if args.firmware is None else {"firmware": args.firmware}),
            )
        except (TypeError, ValueError, FtkitError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        if isinstance(source, (_FromFirstRead, _PerRequest)):
            source.arm()  # the node's check of its source saw t = 0; from now on its first read is t = 0
        with node:
            print(
                f"READY base_id={args.base_id:#04x} interface={args.interface} channel={args.channel}",
                flush=True,
            )
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while not stop.wait(0.2):  # short waits, so that signals are seen promptly
                if deadline is not None and time.monotonic() >= deadline:
                    break
        stats = node.stats
        print(
            f"STOPPED requests={stats.requests} frames_sent={stats.frames_sent} "
            f"dropped={stats.dropped} resets={stats.resets}",
            flush=True,
        )
        return 0
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        bus.shutdown()


if __name__ == "__main__":
    sys.exit(main())
