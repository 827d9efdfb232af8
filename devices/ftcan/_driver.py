"""Host-side driver of an ATI F/T sensor on CAN (NETCANOEM, Schunk FTC).

:class:`FTSensor` polls the node for strain gauges and turns them into
wrenches with the calibration read from the node.  Every request, the
clearing of stale frames before it included, ends within `timeout`; frames
that do not answer it are ignored and counted, never mistaken for a reply of
another request.  Samples are stamped on the injectable clock of
:mod:`ftkit.clock`; deadlines and latencies are real time.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import can
import numpy as np

from devices.ftcan._codec import (
    ACKNOWLEDGEMENTS,
    GAUGE_LIMIT,
    LEGACY_COUNTS_PER_UNIT,
    MAX_BASE_ID,
    REPLY_LAYOUTS,
    REPLY_OPCODES,
    FirmwareVersion,
    ForceUnit,
    Opcode,
    StatusFlags,
    TorqueUnit,
    _enum,
    decode_gauges,
    decode_matrix_row,
    decode_reply,
    encode_matrix_row,
    encode_request,
    make_id,
    si_calibration,
)
from devices.ftcan._errors import SensorError, SensorIOError, SensorSaturated, SensorTimeout
from ftkit.validation import check_array, check_integer, check_positive
from ftkit.clock import Clock, WallClock, check_clock

__all__ = ["FTSensor", "Sample", "SensorStats", "FAULT_BITS", "is_fault"]

logger = logging.getLogger(__name__)
_tx_log = logger.getChild("tx")
_rx_log = logger.getChild("rx")

#: Status bits that report a fault of the node (not saturation, bus errors, the
#: watchdog's past reset or the summary bit).
FAULT_BITS = (
    StatusFlags.DAC_ADC_TOO_HIGH
    | StatusFlags.DAC_ADC_TOO_LOW
    | StatusFlags.ARTIFICIAL_GROUND
    | StatusFlags.SUPPLY_TOO_HIGH
    | StatusFlags.SUPPLY_TOO_LOW
    | StatusFlags.BAD_ACTIVE_CALIBRATION
    | StatusFlags.EEPROM_FAILURE
    | StatusFlags.CONFIGURATION_INVALID
    | StatusFlags.TEMPERATURE_TOO_HIGH
    | StatusFlags.TEMPERATURE_TOO_LOW
)
#: Status bits that explain the summary bit (15) without a fault of the node.
_EXPLAINED_BITS = FAULT_BITS | StatusFlags.WATCHDOG_RESET | StatusFlags.GAUGE_OVERLOAD | StatusFlags.CAN_BUS_ERROR

_FAULT_BITS, _ANY_ERROR, _EXPLAINED = int(FAULT_BITS), int(StatusFlags.ANY_ERROR), int(_EXPLAINED_BITS)

# Real time for deadlines and latencies (a module attribute, so that tests can step it).
_monotonic = time.monotonic
# python-can's clock for frame timestamps (Unix time on the virtual and socketcan
# interfaces): used only for frames given to the recorder, whose log must share it.
_bus_time = time.time


def is_fault(status: int) -> bool:
    """Whether a status word reports a fault of the node.

    A fault bit (:data:`FAULT_BITS`) is set, or the summary bit (15) is set
    with nothing that explains it (reserved bits only).

    Examples
    --------
    >>> is_fault(StatusFlags.EEPROM_FAILURE | StatusFlags.ANY_ERROR), is_fault(StatusFlags.ANY_ERROR)
    (True, True)
    >>> is_fault(StatusFlags.GAUGE_OVERLOAD | StatusFlags.ANY_ERROR), is_fault(0)
    (False, False)
    """
    status = int(status)  # on plain ints: IntFlag arithmetic is slow on the per-sample path
    if status & _FAULT_BITS:
        return True
    return bool(status & _ANY_ERROR) and not status & _EXPLAINED


@dataclass(frozen=True, eq=False)
class Sample:
    """One strain-gauge reading turned into a wrench (an :class:`ftkit.protocols.WrenchSample`).

    Attributes
    ----------
    wrench : numpy.ndarray, shape (6,)
        ``[Fx, Fy, Fz, Tx, Ty, Tz]`` in N and N·m, in the sensor frame, with
        the software bias removed (read-only).
    timestamp : float
        Seconds on the driver's clock (:mod:`ftkit.clock`; monotonic on the
        default wall clock), read when the reply's last frame was read.
    status : StatusFlags
        The node's status word.
    saturated : bool
        A gauge is at ``±32767`` (or -32768), or the overload bit is set: the
        wrench is not to be trusted.
    fault : bool
        The status word reports a fault of the node (:func:`is_fault`): the
        wrench is not to be trusted.
    gauges : numpy.ndarray of int16, shape (6,)
        The raw gauges 0 to 5 (read-only).
    latency : float
        Real seconds from sending the request to reading the reply's last
        frame (:func:`time.monotonic`, whatever the clock).
    bus_timestamp : float
        The bus's receive time of the reply's last frame, on python-can's
        clock (Unix time on the virtual and socketcan interfaces): the time
        a CAN log (:func:`read_log`) holds for this reading.
    """

    wrench: np.ndarray
    timestamp: float
    status: StatusFlags
    saturated: bool
    fault: bool
    gauges: np.ndarray
    latency: float
    bus_timestamp: float

    def __repr__(self) -> str:
        w = np.array2string(self.wrench, precision=4, separator=", ")
        flags = f" status={self.status!r}" if self.status else ""
        sat = " saturated" if self.saturated else ""
        fault = " fault" if self.fault else ""
        return f"Sample(t={self.timestamp:.6f}, wrench={w}{flags}{sat}{fault})"


@dataclass(frozen=True)
class SensorStats:
    """The driver's counters (a snapshot; see :attr:`FTSensor.stats`).

    Attributes
    ----------
    requests : int
        Request frames sent.
    samples : int
        Gauge readings decoded.
    timeouts : int
        Requests that got no complete reply within the timeout.
    saturated : int
        Samples flagged saturated.
    status_errors : int
        Samples whose status reports a fault of the node (``Sample.fault``).
    bus_errors : int
        Samples with the CAN-bus-error bit, each followed by a reset.
    resets : int
        Reset commands sent.
    unknown_ids : int
        Frames ignored because their identifier is not one of this node's
        replies (other nodes, unused opcodes, extended, remote or error frames).
    unmatched : int
        Frames of this node ignored because they answer no pending request
        (late replies, another host's requests).
    duplicates : int
        Reply frames received twice (the second ignored).
    malformed : int
        Reply frames ignored for a wrong DLC.
    drained : int
        Frames thrown away before a request because they arrived since the
        last one (each also counted under its kind above).
    flooded : int
        Requests not sent because the frames waiting could not be thrown
        away within the timeout (each also a timeout).
    lost : int
        Poller ticks that produced no sample (timeouts, errors, overruns).
    overruns : int
        Poller ticks skipped because a read ran past the next tick.
    listener_errors : int
        Exceptions raised by listener callbacks (logged and swallowed).
    recorder_errors : int
        Frames the recorder refused with an exception (the first is logged).
    resyncs : int
        Reads that first resynchronised with the node after a request left
        unanswered (see :meth:`FTSensor.read`).
    """

    requests: int = 0
    samples: int = 0
    timeouts: int = 0
    saturated: int = 0
    status_errors: int = 0
    bus_errors: int = 0
    resets: int = 0
    unknown_ids: int = 0
    unmatched: int = 0
    duplicates: int = 0
    malformed: int = 0
    drained: int = 0
    flooded: int = 0
    lost: int = 0
    overruns: int = 0
    listener_errors: int = 0
    recorder_errors: int = 0
    resyncs: int = 0


class FTSensor:
    """Host-side driver of an ATI F/T sensor node on a python-can bus.

    Opening reads the node's serial number and firmware version, then (from
    firmware 3.7 on, which has them) its counts per unit and unit codes, and
    the six rows of its active calibration matrix.  It is an
    :class:`ftkit.protocols.WrenchSource`: :meth:`read` returns one
    :class:`Sample`.

    Parameters
    ----------
    bus : can.BusABC
        An open bus (``can.Bus(interface="socketcan", channel="can0")``, or
        ``interface="virtual"`` in tests).  The driver does not own it:
        :meth:`close` leaves it open, shut it down yourself.
    base_id : int, default 0x20
        The node's 7-bit base identifier.
    timeout : float, default 0.1
        Seconds each request may take, from clearing the frames that arrived
        since the last one to its complete reply.
    calibration_index : int, optional
        Select this calibration (0-15) on open; by default keep the active one.
    reset_timeout : float, default 1.0
        Seconds a node may take to answer again after a reset.
    buffer_size : int, default 10000
        Capacity of the ring buffer the poller fills (see :meth:`latest`).
    recorder : callable, optional
        Called with every frame sent (``is_rx=False``) and received, e.g. a
        ``can.Logger("run.blf")``; see :func:`read_log`.  Called from the
        thread doing the I/O, one frame at a time; its exceptions are logged
        and counted, never raised.
    clock : ftkit.clock.Clock, optional
        The clock that stamps each :class:`Sample` (``Sample.timestamp``);
        by default :data:`ftkit.clock.WALL_CLOCK`.  A simulation passes its
        :class:`~ftkit.clock.SimulatedClock`.  Timeouts and latencies are
        real time whatever the clock: the bus is real.
    force_unit : ForceUnit, optional
    torque_unit : TorqueUnit, optional
        The node's units, for firmware older than 3.7, which cannot report
        them: by default N and N·m (with a warning in the log).  With newer
        firmware the node's own report is used, and a different unit given
        here is a :class:`SensorError`.

    Attributes
    ----------
    serial_number : str
    firmware : FirmwareVersion
    counts_per_force, counts_per_torque : int
        As reported, or 1,000,000 for firmware older than 3.7.
    force_unit : ForceUnit
    torque_unit : TorqueUnit
    units_reported : bool
        Whether the counts and units came from the node (firmware 3.7 and
        later) rather than from the manual's fixed values and the options.
    matrix : numpy.ndarray, shape (6, 6)
        The calibration matrix as the node sent it.
    calibration : numpy.ndarray, shape (6, 6)
        ``C`` with ``wrench = C @ gauges`` in N and N·m (read-only).

    Raises
    ------
    SensorTimeout
        The node does not answer within `timeout` while opening.
    SensorIOError
        The bus fails.
    SensorError
        The node reports unknown unit codes, units other than the ones
        given, or a non-finite matrix.

    See Also
    --------
    SensorEmulator : An emulated node for tests.
    read_log : Wrenches back from a recorded log.

    Notes
    -----
    A reading is two frames: the status word and gauges 0, 2, 4, then gauges
    1, 3, 5.  The wrench is

    .. math:: w = \\operatorname{diag}(s_f/c_f\\,I_3,\\; s_t/c_t\\,I_3)\\, M g - b

    with :math:`M` the node's matrix, :math:`c_f, c_t` its counts per force
    and torque unit, :math:`s_f, s_t` the SI value of those units and
    :math:`b` the software bias (:meth:`tare`).

    Behaviour on faults, as real drivers do it:

    - a gauge at ``±32767`` or the overload bit: the sample is returned with
      ``saturated=True`` and counted, no exception;
    - the CAN-bus-error bit: the sample is returned, counted, and the node is
      reset (reset command, wait until it answers again, configuration read
      anew);
    - no complete reply within `timeout`: :class:`SensorTimeout`;
    - frames that answer no pending request, unknown identifiers, duplicates
      and wrong DLCs: ignored and counted in :attr:`stats`;
    - more frames waiting than can be thrown away within `timeout` (a
      flooded bus): :class:`SensorTimeout` without sending the request,
      counted in ``stats.flooded``.

    The protocol has no sequence numbers.  The driver throws away what
    arrived before it sends a request (within the request's `timeout`), then
    takes a reply's frames in whatever order they come (``base|0x1`` before
    ``base|0x0`` too, as some open drivers accept); a second, different copy
    of a frame already taken replaces it (the first was a stale reply's).
    A reply that arrives late, after the next request was sent, cannot be
    told from that request's answer by its frames, so after a request left
    unanswered the next :meth:`read` resynchronises: just before the gauge
    request it asks for one row of the calibration matrix (another row each
    time, so that its reply, which the driver knows, tells itself apart from
    a late one's), and takes gauge frames only after that reply (the node
    answers in order, so every late reply came before it and was thrown
    away).  A node that keeps answering later than `timeout` is therefore
    silent to the driver, never a source of old readings stamped as new ones
    (unless six of those rows are late at once); the price is the first
    reading after a node that was merely silent, which cannot be told from a
    late one either (``stats.resyncs``).  A single straggling frame of a
    reply cut short cannot be told from the new reply's frame of the same
    kind.

    Examples
    --------
    >>> import can
    >>> from devices.ftcan import SensorEmulator
    >>> node_bus = can.Bus(interface="virtual", channel="doc-driver")
    >>> host_bus = can.Bus(interface="virtual", channel="doc-driver")
    >>> node = SensorEmulator(node_bus, lambda t: [1.0, 2.0, 3.0, 0.1, 0.2, 0.3], seed=0).start()
    >>> with FTSensor(host_bus, timeout=0.5) as sensor:
    ...     sample = sensor.read()
    ...     print(np.round(sample.wrench, 1), sample.saturated)
    [1.  2.  3.  0.1 0.2 0.3] False
    >>> node.stop(); node_bus.shutdown(); host_bus.shutdown()
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        base_id: int = 0x20,
        timeout: float = 0.1,
        calibration_index: int | None = None,
        reset_timeout: float = 1.0,
        buffer_size: int = 10_000,
        recorder: Callable[[can.Message], Any] | None = None,
        clock: Clock | None = None,
        force_unit: ForceUnit | None = None,
        torque_unit: TorqueUnit | None = None,
    ) -> None:
        if not isinstance(bus, can.BusABC):
            raise TypeError(f"bus must be a can.BusABC, got {bus!r}")
        self._bus = bus
        self._base_id = self._check_base_id(base_id)
        self._timeout = check_positive(timeout, "timeout")
        if calibration_index is not None:
            calibration_index = check_integer(calibration_index, "calibration_index", minimum=0)
            if calibration_index > 15:
                raise ValueError(f"calibration_index must be in [0, 15], got {calibration_index}")
        self._calibration_index = calibration_index
        self._reset_timeout = check_positive(reset_timeout, "reset_timeout")
        buffer_size = check_integer(buffer_size, "buffer_size", minimum=1)
        if recorder is not None and not callable(recorder):
            raise TypeError(f"recorder must be callable (e.g. a can.Logger), got {recorder!r}")
        self._recorder = recorder
        self._clock = check_clock(clock)
        # on the machine's clock a reply's bus timestamp (the kernel's, for SocketCAN) places the sample
        self._stamp_from_bus = isinstance(self._clock, WallClock)
        self._units_given = (
            None if force_unit is None else _enum(force_unit, ForceUnit, "force_unit"),
            None if torque_unit is None else _enum(torque_unit, TorqueUnit, "torque_unit"),
        )

        self._lock = threading.RLock()  # one request at a time
        self._counter_lock = threading.Lock()
        self._counters = {f.name: 0 for f in dataclasses.fields(SensorStats)}
        self._last_reply: set[tuple[int, bytes]] = set()
        self._last_status = StatusFlags(0)
        self._bias = np.zeros(6)
        self._buffer: collections.deque[Sample] = collections.deque(maxlen=buffer_size)
        self._listeners: list[Callable[[Sample], Any]] = []
        self._poll_thread: threading.Thread | None = None
        self._poll_stop = threading.Event()
        self._poll_rate = 0.0
        self._closed = False
        self._gauge_request = encode_request(self._base_id, Opcode.READ_GAUGES)
        self._expected: dict[tuple[int, Opcode], dict[int, tuple[int, int | None]]] = {}
        self._pending_base_id: int | None = None
        # A request was sent and its reply did not come whole: a late reply may still be on its way.
        self._unanswered = False
        self._resync_axis = -1

        with self._lock:
            self._configure()
        logger.info(
            "F/T sensor %s (firmware %s) at base id %#x: %d counts/%s, %d counts/%s",
            self.serial_number, self.firmware, self._base_id, self.counts_per_force,
            self.force_unit.name, self.counts_per_torque, self.torque_unit.name,
        )

    # ------------------------------------------------------------ properties
    @property
    def base_id(self) -> int:
        """The node's base identifier."""
        return self._base_id

    @property
    def timeout(self) -> float:
        """Seconds each request may take."""
        return self._timeout

    @property
    def clock(self) -> Clock:
        """The clock that stamps the samples."""
        return self._clock

    @property
    def pending_base_id(self) -> int | None:
        """The base identifier :meth:`set_base_id` stored in the node, in use after its next power-up."""
        return self._pending_base_id

    @property
    def calibration(self) -> np.ndarray:
        """``C`` with ``wrench = C @ gauges`` in N and N·m (read-only)."""
        return self._calibration

    @property
    def bias(self) -> np.ndarray:
        """The software bias subtracted from every wrench (a copy); settable."""
        return self._bias.copy()

    @bias.setter
    def bias(self, value: Any) -> None:
        self._bias = check_array(value, "bias", shape=(6,)).copy()

    @property
    def stats(self) -> SensorStats:
        """A snapshot of the driver's counters."""
        with self._counter_lock:
            return SensorStats(**self._counters)

    @property
    def polling(self) -> bool:
        """Whether the background poller runs."""
        return self._poll_thread is not None and self._poll_thread.is_alive()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    # ---------------------------------------------------------------- reading
    def read(self) -> Sample:
        """Poll the node once and return the sample.

        The call ends within :attr:`timeout` (plus the reset after a bus
        error): the frames queued since the last request are thrown away
        first, and if more keep coming until the deadline the request is
        not sent at all.

        After a request that was left unanswered (a timeout), the read
        resynchronises with the node (a matrix-row request sent just before
        the gauge request; see the class notes), so that a late reply is
        never taken for a new one.

        A reply is late when the bus received it after :attr:`timeout`, not
        when this thread got to read it: on a loaded host, frames that came
        in time and waited while the thread was not running are taken (their
        bus timestamps tell), and the sample's :attr:`~Sample.latency` says
        how late it was read.

        Returns
        -------
        Sample
            On the wall clock, stamped when the reply's last frame reached
            the bus (its receive timestamp: the kernel's for SocketCAN),
            which on a loaded host can be well before this thread read it:
            the node sent the reading then, and a recording placed on these
            stamps keeps its time base however late the frames were read.
            On any other clock (a simulated one), stamped when read.

        Raises
        ------
        SensorTimeout
            No complete reply within :attr:`timeout` (after an unanswered
            request: none after the matrix row's), or the queued frames
            could not be thrown away within it (``stats.flooded``).
        SensorIOError
            The bus failed.
        SensorError
            The sensor is closed, or the reset after a bus error failed.
        """
        with self._lock:
            self._check_open()
            # note (faults in the loop): after an unanswered request, a late reply must not pass for this one's
            frames, latency = self._transact(Opcode.READ_GAUGES, request=self._gauge_request,
                                             resync=self._unanswered)
            now = self._clock.now()
            received = max([f.timestamp for f in frames])
            if self._stamp_from_bus:
                # seconds the reply waited on the bus for this thread; only a wait inside the exchange counts
                # (a bus without timestamps, or another clock's, leaves the stamp at the read)
                waited = _bus_time() - received
                if 0.0 < waited < latency:
                    now -= waited
            status, gauges = decode_gauges(*frames)
            sample = self._make_sample(status, gauges, received, now, latency)
            if int(status) & _CAN_BUS_ERROR:
                self._count("bus_errors")
                logger.warning("node %#x reports a CAN bus error; resetting it", self._base_id)
                self._reset_node()
        return sample

    def _make_sample(
        self, status: StatusFlags, gauges: np.ndarray, received: float, now: float, latency: float
    ) -> Sample:
        wide = gauges.astype(np.float64)  # exact: int16 values
        code = int(status)  # plain ints on the per-sample path: IntFlag arithmetic is slow
        g = gauges.tolist()
        saturated = max(g) >= GAUGE_LIMIT or min(g) <= -GAUGE_LIMIT or bool(code & _GAUGE_OVERLOAD)
        fault = is_fault(code)
        wrench = self._calibration @ wide - self._bias
        wrench.setflags(write=False)
        gauges.setflags(write=False)
        with self._counter_lock:
            self._counters["samples"] += 1
            self._counters["saturated"] += saturated
            self._counters["status_errors"] += fault
        if code != self._last_status:
            level = logging.WARNING if status & ~(StatusFlags.GAUGE_OVERLOAD | StatusFlags.ANY_ERROR) else logging.INFO
            logger.log(level, "node %#x status %#06x: %r", self._base_id, int(status), status)
            self._last_status = status
        return Sample(wrench, now, status, saturated, fault, gauges, latency, received)

    def tare(self, n_samples: int = 100) -> np.ndarray:
        """Take the mean of `n_samples` fresh readings as the software bias.

        Everything the sensor feels while taring becomes bias: with a payload
        (tool, box) held, its weight is folded into the bias, so that the
        wrench reads zero at this pose only and a payload compensation that
        subtracts the payload's gravity again counts it twice.  Tare with
        nothing mounted, or use
        :meth:`ftkit.conditioning.WrenchConditioner.tare`, which estimates
        the bias given the payload model at the current pose.

        Parameters
        ----------
        n_samples : int, default 100
            Readings to average.

        Returns
        -------
        numpy.ndarray, shape (6,)
            The new bias, also in :attr:`bias`.

        Raises
        ------
        SensorSaturated
            A reading was saturated; the bias is left unchanged.
        SensorTimeout
            A reading timed out; the bias is left unchanged.
        """
        n_samples = check_integer(n_samples, "n_samples", minimum=1)
        raw = np.empty((n_samples, 6))
        for i in range(n_samples):
            sample = self.read()
            if sample.saturated:
                raise SensorSaturated(
                    f"cannot tare: sample {i} of {n_samples} is saturated (gauges {sample.gauges.tolist()})"
                )
            raw[i] = self._calibration @ sample.gauges.astype(np.int32)
        self._bias = raw.mean(axis=0)
        logger.info("tared over %d samples: bias %s", n_samples, np.array2string(self._bias, precision=4))
        return self._bias.copy()

    def clear_bias(self) -> None:
        """Set the software bias to zero."""
        self._bias = np.zeros(6)

    # ----------------------------------------------------------------- poller
    def start_polling(self, rate_hz: float) -> None:
        """Poll the node at `rate_hz` in a background thread.

        Each sample goes to the ring buffer (:meth:`latest`) and to every
        listener (:meth:`add_listener`), in the poller's thread.  Ticks are on
        an absolute schedule: after a hiccup the poller reads back to back to
        catch up, and ticks more than ``max(1 / rate_hz, 50 ms)`` behind are
        skipped.  A tick that produces no sample counts in ``stats.lost``; the
        skipped ones count in ``stats.overruns`` too.

        Parameters
        ----------
        rate_hz : float
            Polling rate in Hz.

        Raises
        ------
        SensorError
            Already polling, or closed.
        """
        rate_hz = check_positive(rate_hz, "rate_hz")
        self._check_open()
        if self.polling:
            raise SensorError(f"already polling at {self._poll_rate:g} Hz; call stop_polling() first")
        self._poll_rate = rate_hz
        self._poll_stop.clear()
        self._poll_thread = threading.Thread(
            target=self._poll_loop, args=(1.0 / rate_hz,), name=f"ftcan-poller-{self._base_id:#x}", daemon=True
        )
        self._poll_thread.start()
        logger.info("polling node %#x at %g Hz", self._base_id, rate_hz)

    def stop_polling(self, timeout: float | None = None) -> None:
        """Stop the poller and wait for its thread (safe when not polling).

        Called from a listener, it only asks the poller to stop.
        """
        self._poll_stop.set()
        thread = self._poll_thread
        if thread is None or thread is threading.current_thread():
            return
        thread.join(self._timeout * 2 + 1.0 if timeout is None else timeout)
        self._poll_thread = None

    def _poll_loop(self, period: float) -> None:
        max_lag = max(period, _MAX_CATCH_UP)
        next_tick = _monotonic()
        failures = 0
        while not self._poll_stop.is_set():
            try:
                sample = self.read()
            except SensorTimeout:
                self._count("lost")
            except SensorError as exc:
                self._count("lost")
                failures += 1
                if self._closed:
                    break
                if failures in (1, 10, 100) or failures % 1000 == 0:
                    logger.error("poller: read failed (%d so far): %s", failures, exc)
            else:
                self._buffer.append(sample)
                for listener in tuple(self._listeners):
                    try:
                        listener(sample)
                    except Exception:
                        self._count("listener_errors")
                        logger.exception("listener %r raised", listener)
            next_tick += period
            lag = _monotonic() - next_tick
            if lag >= max_lag:  # too far behind to catch up: skip the ticks that passed
                missed = int(lag // period)
                next_tick += missed * period
                with self._counter_lock:
                    self._counters["overruns"] += missed
                    self._counters["lost"] += missed
            delay = next_tick - _monotonic()  # negative while catching up: poll at once
            if delay > 0:
                self._poll_stop.wait(delay)

    def latest(self, n: int = 1) -> list[Sample]:
        """Return the `n` most recent polled samples, oldest first (fewer if fewer exist)."""
        n = check_integer(n, "n", minimum=0)
        samples = list(self._buffer)
        return samples[-n:] if n else []

    def add_listener(self, listener: Callable[[Sample], Any]) -> None:
        """Call ``listener(sample)`` for each polled sample, in the poller's thread.

        An exception in a listener is logged and counted; it does not stop
        the poller or the other listeners.
        """
        if not callable(listener):
            raise TypeError(f"listener must be callable, got {listener!r}")
        self._listeners.append(listener)

    def remove_listener(self, listener: Callable[[Sample], Any]) -> None:
        """Stop calling `listener` (a ValueError if it was never added)."""
        try:
            self._listeners.remove(listener)
        except ValueError:
            raise ValueError(f"listener {listener!r} was not added") from None

    # -------------------------------------------------------------- commands
    def reset(self) -> None:
        """Reset the node and wait until it answers again; then read its configuration anew.

        Raises
        ------
        SensorTimeout
            The node does not answer within `reset_timeout`.
        """
        with self._lock:
            self._check_open()
            self._reset_node()

    def set_active_calibration(self, index: int) -> None:
        """Select calibration `index` (0-15) and read its matrix and counts.

        Raises
        ------
        SensorError
            The node echoes another index.
        """
        index = check_integer(index, "index", minimum=0)
        if index > 15:
            raise ValueError(f"index must be in [0, 15], got {index}")
        with self._lock:
            self._check_open()
            self._calibration_index = index
            self._configure()

    def set_base_id(self, new_base_id: int) -> None:
        """Store a new base identifier in the node; it takes effect at its next power-up.

        The node acknowledges with a frame without data (any payload is
        accepted) under its current identifier, and goes on answering there:
        per ATI's manual the new identifier is used from the next power-up,
        and a RESET is not enough.  To finish the change, **switch the
        sensor's power off and on**, then open ``FTSensor(bus,
        base_id=new_base_id)``.  This driver keeps talking to the current
        identifier; :attr:`pending_base_id` holds the stored one.

        Raises
        ------
        SensorTimeout
            The node does not acknowledge within `timeout`.
        """
        new_base_id = self._check_base_id(new_base_id, "new_base_id")
        with self._lock:
            self._check_open()
            self._transact(Opcode.SET_BASE_ID, new_base_id)
            self._pending_base_id = new_base_id
        logger.warning(
            "node %#x stored base id %#x; it takes effect at the next power-up (a reset is not enough): "
            "switch the sensor off and on, then open FTSensor(bus, base_id=%#x)",
            self._base_id, new_base_id, new_base_id,
        )

    def set_baud_divisor(self, divisor: int) -> None:
        """Store a new CAN bit-rate divisor in the node; it takes effect at its next power-up.

        `divisor` (0-255) is sent as the manual's SET_BAUD byte; ftkit does
        not translate it to a bit rate (see the manual for the board's
        table).  As with :meth:`set_base_id`, the node acknowledges without
        data and keeps its present bit rate until it is **switched off and
        on**; then set the host's bus to the new bit rate (``ip link set can0
        type can bitrate ...``) before opening a driver.

        Raises
        ------
        SensorTimeout
            The node does not acknowledge within `timeout`.
        """
        divisor = check_integer(divisor, "divisor", minimum=0)
        if divisor > 0xFF:
            raise ValueError(f"divisor must be in [0, 255], got {divisor}")
        with self._lock:
            self._check_open()
            self._transact(Opcode.SET_BAUD, divisor)
        logger.warning(
            "node %#x stored bit-rate divisor %d; it takes effect at the next power-up: switch the sensor "
            "off and on, and set the host's bus to the new bit rate", self._base_id, divisor,
        )

    def read_diagnostic(self, channel: int) -> int:
        """Return the raw value of diagnostic ADC `channel` (0 MID_VSG, 2 thermistor, 3 power, 4 DAC, 5 ground)."""
        channel = check_integer(channel, "channel", minimum=0)
        if channel > 0xFF:
            raise ValueError(f"channel must be in [0, 255], got {channel}")
        with self._lock:
            self._check_open()
            (frame,), _ = self._transact(Opcode.READ_DIAGNOSTIC, channel)
        return int(decode_reply(frame).values[0])

    # ------------------------------------------------------------- lifecycle
    def close(self) -> None:
        """Stop the poller and close the driver; safe to call twice.  The bus stays open."""
        if self._closed:
            return
        self.stop_polling()
        self._closed = True
        self._listeners.clear()
        logger.debug("F/T sensor at base id %#x closed; %s", self._base_id, self.stats)

    def __enter__(self) -> "FTSensor":
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else (f"polling at {self._poll_rate:g} Hz" if self.polling else "open")
        return f"<FTSensor serial={self.serial_number!r} base_id={self._base_id:#x} {state}>"

    # ---------------------------------------------------------------- private
    def _check_open(self) -> None:
        if self._closed:
            raise SensorError("the F/T sensor is closed")

    @staticmethod
    def _check_base_id(value: Any, name: str = "base_id") -> int:
        value = check_integer(value, name, minimum=0)
        if value > MAX_BASE_ID:
            raise ValueError(f"{name} must be in [0, {MAX_BASE_ID:#x}], got {value:#x}")
        return value

    def _count(self, key: str) -> None:
        with self._counter_lock:
            self._counters[key] += 1

    def _configure(self) -> None:
        """Read the node's identity and calibration (holding the lock)."""
        if self._calibration_index is not None:
            (ack,), _ = self._transact(Opcode.SET_CALIBRATION, self._calibration_index)
            echoed = decode_reply(ack).values[0]
            if echoed != self._calibration_index:
                raise SensorError(f"node selected calibration {echoed}, not {self._calibration_index}")
        (frame,), _ = self._transact(Opcode.READ_SERIAL)
        self.serial_number: str = decode_reply(frame).values[0]
        (frame,), _ = self._transact(Opcode.READ_FIRMWARE)
        self.firmware = FirmwareVersion(*decode_reply(frame).values)
        cpf, cpt, force_unit, torque_unit = self._counts_and_units()
        matrix = np.empty((6, 6))
        for axis in range(6):
            frames, _ = self._transact(Opcode.READ_MATRIX, axis)
            matrix[axis] = decode_matrix_row(frames)
        if not np.all(np.isfinite(matrix)):
            raise SensorError("node sent a non-finite calibration matrix")
        self.counts_per_force, self.counts_per_torque = int(cpf), int(cpt)
        self.force_unit, self.torque_unit = force_unit, torque_unit
        self.matrix = matrix
        self._calibration = si_calibration(matrix, cpf, cpt, force_unit=force_unit, torque_unit=torque_unit)
        self._calibration.setflags(write=False)

    def _counts_and_units(self) -> tuple[int, int, ForceUnit, TorqueUnit]:
        """The node's counts per unit and units, asked for only where its firmware has them."""
        given_force, given_torque = self._units_given
        self.units_reported = self.firmware.reports_counts_and_units
        if not self.units_reported:
            if given_force is None or given_torque is None:
                logger.warning(
                    "node %#x has firmware %s (older than 3.7), which cannot report its units; assuming "
                    "%s and %s: pass force_unit=/torque_unit= if its calibration is in other units",
                    self._base_id, self.firmware, (given_force or ForceUnit.N).name,
                    (given_torque or TorqueUnit.N_M).name,
                )
            return (
                LEGACY_COUNTS_PER_UNIT, LEGACY_COUNTS_PER_UNIT,
                given_force or ForceUnit.N, given_torque or TorqueUnit.N_M,
            )
        (frame,), _ = self._transact(Opcode.READ_COUNTS)
        cpf, cpt = decode_reply(frame).values
        if cpf <= 0 or cpt <= 0:
            raise SensorError(f"node reports non-positive counts per unit ({cpf}, {cpt})")
        (frame,), _ = self._transact(Opcode.READ_UNITS)
        force_code, torque_code = decode_reply(frame).values
        try:
            force_unit, torque_unit = ForceUnit(force_code), TorqueUnit(torque_code)
        except ValueError:
            raise SensorError(f"node reports unknown unit codes (force {force_code}, torque {torque_code})") from None
        for given, reported, name in ((given_force, force_unit, "force_unit"), (given_torque, torque_unit, "torque_unit")):
            if given is not None and given is not reported:
                raise SensorError(f"node reports {name} {reported.name}, not the {given.name} given")
        return cpf, cpt, force_unit, torque_unit

    def _reset_node(self) -> None:
        """Send a reset, wait until the node answers, read its configuration (holding the lock)."""
        self._send(encode_request(self._base_id, Opcode.RESET))
        self._count("resets")
        deadline = _monotonic() + self._reset_timeout
        while True:
            remaining = deadline - _monotonic()
            if remaining <= 0:
                raise SensorTimeout(
                    f"node {self._base_id:#x} did not answer within reset_timeout={self._reset_timeout:g} s of a reset"
                )
            try:  # short probes: a late answer to one probe still answers a later one
                probe = min(self._timeout, _RESET_PROBE, remaining)
                self._transact(Opcode.READ_FIRMWARE, timeout=probe, count_timeout=False)
            except SensorTimeout:
                continue
            break
        self._configure()
        logger.info("node %#x answers again after a reset", self._base_id)

    def _transact(
        self,
        opcode: Opcode,
        *values: Any,
        request: can.Message | None = None,
        timeout: float | None = None,
        count_timeout: bool = True,
        resync: bool = False,
    ) -> tuple[list[can.Message], float]:
        """Send one request; return its reply frames in protocol order and the real latency.

        The whole exchange, throwing away what arrived since the last
        request included, ends within `timeout` (the driver's by default).
        With `resync`, a READ_FIRMWARE request goes first and nothing is
        taken before its reply (see the class notes).
        """
        wait = self._timeout if timeout is None else timeout
        deadline = _monotonic() + wait
        # the deadline on the bus's clock, for frames that arrived in time but were read after it
        deadline_bus = _bus_time() + wait
        if request is None:
            request = encode_request(self._base_id, opcode, *values)
        expected = self._expected.get((self._base_id, opcode))
        if expected is None:
            expected = {
                make_id(self._base_id, op): (i, None if op in ACKNOWLEDGEMENTS else REPLY_LAYOUTS[op].dlc)
                for i, op in enumerate(REPLY_OPCODES[opcode])
            }
            self._expected[(self._base_id, opcode)] = expected
        drained = self._drain(deadline)
        if drained is not None:
            if count_timeout:
                self._count("timeouts")
            self._count("flooded")
            raise SensorTimeout(
                f"{opcode.name} not sent to node {self._base_id:#x}: {drained} frames that arrived since the "
                f"last request were thrown away and more kept coming for the whole {wait:g} s (a flooded bus?)"
            )
        marker: set[tuple[int, bytes]] | None = None
        if resync:  # a row of the calibration matrix, a different one each time: its reply tells itself apart
            self._count("resyncs")
            axis = self._resync_axis = (self._resync_axis + 1) % 6
            marker = {(m.arbitration_id, bytes(m.data)) for m in encode_matrix_row(self._base_id, self.matrix[axis])}
            self._send(encode_request(self._base_id, Opcode.READ_MATRIX, axis))
        t_sent = _monotonic()
        self._send(request)
        got: list[can.Message | None] = [None] * len(expected)  # the reply's frames, in protocol order
        # frames put aside as late copies of the last reply's (see below), each slot's until its own comes
        held: list[can.Message | None] = [None] * len(expected)
        missing = len(expected)
        while missing or marker is not None:
            remaining = deadline - _monotonic()
            if remaining > 0:
                msg = self._recv(remaining)
                if msg is None:
                    continue
            else:
                # Past the deadline, the frames waiting that the bus received before it still count (a
                # loaded host read them late); the first received after it is late, and so are the rest.
                msg = self._recv(0.0)
                if msg is not None and msg.timestamp > deadline_bus:
                    self._classify(msg, {})  # counted, never taken
                    msg = None
                if msg is None and marker is None and all(m is not None or h is not None for m, h in zip(got, held)):
                    # Only frames put aside as late copies are missing, and no other copy came: they were this
                    # reply's own after all (a node that swaps its frames, a reading that did not change).
                    got = [h if m is None else m for m, h in zip(got, held)]
                    break
                if msg is None:
                    self._last_reply = {(m.arbitration_id, bytes(m.data)) for m in got if m is not None}
                    self._unanswered = True
                    if count_timeout:
                        self._count("timeouts")
                    synced = "" if marker is None else ", none after the resynchronising READ_MATRIX's reply"
                    raise SensorTimeout(
                        f"no complete reply to {opcode.name} from node {self._base_id:#x} within {wait:g} s "
                        f"(got {len(expected) - missing} of {len(expected)} frames{synced})"
                    )
            if marker is not None:  # until the marker's reply is whole, every frame is a late one
                key = (msg.arbitration_id, bytes(msg.data))
                if key in marker and not msg.is_extended_id:
                    marker.discard(key)
                    if not marker:
                        marker = None
                else:
                    self._classify(msg, {})
                continue
            index = self._classify(msg, expected)
            if index is None:
                continue
            taken = got[index]
            if taken is None:  # any order: base|0x1 before base|0x0 too
                got[index] = msg
                missing -= 1
                if held[index] is not None:  # the frame put aside was a late copy indeed
                    self._count("duplicates")
                    held[index] = None
                if not self._is_repeat(msg):
                    # The node sends a reply's frames in order, each reply after the last one's: a frame
                    # of this reply's that repeats none of the last one's proves that a later-slot frame
                    # taken before it, and repeating the last reply, was a late copy of that reply's
                    # (a duplicate sent after this request went out) and not this reply's own.
                    for later in range(index + 1, len(got)):
                        frame = got[later]
                        if frame is not None and self._is_repeat(frame):  # a duplicate once its own comes
                            held[later], got[later] = frame, None
                            missing += 1
            elif bytes(msg.data) == bytes(taken.data):
                self._count("duplicates")  # a repeat of a frame already taken
            else:
                # A newer copy of a frame already taken: the one taken was a stale reply's
                # (a frame late from an earlier request); this one replaces it.
                self._count("duplicates" if self._is_repeat(taken) else "unmatched")
                got[index] = msg
        latency = _monotonic() - t_sent
        self._last_reply = {(m.arbitration_id, bytes(m.data)) for m in got}
        self._unanswered = False  # the node answers in order: every earlier reply has come before this one
        return got, latency

    def _classify(self, msg: can.Message, expected: dict[int, tuple[int, int | None]]) -> int | None:
        """Return the frame's index in the expected reply, or count the frame as ignored and return None."""
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id or msg.arbitration_id > 0x7FF:
            self._count("unknown_ids")
            return None
        base, code = msg.arbitration_id >> 4, msg.arbitration_id & 0xF
        if base != self._base_id or code not in _REPLY_CODES:
            self._count("unknown_ids")
            return None
        slot = expected.get(msg.arbitration_id)
        if slot is None:
            self._count("duplicates" if self._is_repeat(msg) else "unmatched")
            return None
        index, dlc = slot
        if dlc is not None and (msg.dlc != dlc or len(msg.data) != dlc):
            self._count("malformed")
            return None
        return index

    def _is_repeat(self, msg: can.Message) -> bool:
        return (msg.arbitration_id, bytes(msg.data)) in self._last_reply

    def _drain(self, deadline: float) -> int | None:
        """Throw away frames that arrived since the last request, counting them.

        Returns None once nothing is waiting, or the number thrown away when
        `deadline` passed first (frames kept coming).
        """
        n = 0
        while True:
            msg = self._recv(0.0)
            if msg is None:
                return None
            n += 1
            self._count("drained")
            self._classify(msg, {})  # nothing is expected: counts it by kind
            if _monotonic() >= deadline:
                return n

    def _send(self, msg: can.Message) -> None:
        try:
            self._bus.send(msg)
        except (can.CanError, OSError) as exc:
            raise SensorIOError(f"sending {msg.arbitration_id:#05x} failed: {exc}") from exc
        self._count("requests")
        if self._recorder is not None:
            sent = can.Message(
                timestamp=_bus_time(), arbitration_id=msg.arbitration_id, is_extended_id=False,
                data=bytes(msg.data), dlc=msg.dlc, is_rx=False, channel=msg.channel,
            )
            self._record(sent)
        if _tx_log.isEnabledFor(logging.DEBUG):
            _tx_log.debug("%03x [%d] %s", msg.arbitration_id, msg.dlc, bytes(msg.data).hex())

    def _record(self, msg: can.Message) -> None:
        try:
            self._recorder(msg)
        except Exception:
            self._count("recorder_errors")
            if self._counters["recorder_errors"] == 1:
                logger.exception("the recorder %r failed; frames it refuses are not recorded", self._recorder)

    def _recv(self, timeout: float) -> can.Message | None:
        try:
            msg = self._bus.recv(timeout=timeout)
        except (can.CanError, OSError) as exc:
            raise SensorIOError(f"receiving failed: {exc}") from exc
        if msg is None:
            return None
        if not msg.timestamp:
            msg.timestamp = _bus_time()
        if self._recorder is not None:
            self._record(msg)
        if _rx_log.isEnabledFor(logging.DEBUG):
            _rx_log.debug("%03x [%d] %s", msg.arbitration_id, msg.dlc, bytes(msg.data).hex())
        return msg


_REPLY_CODES = frozenset(int(op) for op in REPLY_LAYOUTS)
_CAN_BUS_ERROR = int(StatusFlags.CAN_BUS_ERROR)
_GAUGE_OVERLOAD = int(StatusFlags.GAUGE_OVERLOAD)
_RESET_PROBE = 0.05  # seconds between firmware-version probes after a reset
_MAX_CATCH_UP = 0.05  # seconds a poller may fall behind before it skips ticks
