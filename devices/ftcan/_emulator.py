"""An emulated F/T sensor node on any python-can bus.

The node answers every request of the protocol (``PROTOCOL.md``) the way an
ATI NETCANOEM board does: it samples the true wrench of a `source`, turns it
into six strain gauges through the inverse of a non-diagonal calibration
matrix, adds gauge noise, rounds to int16 and clips at ``±32767``.  Its
firmware version decides what it answers, as the manual describes (firmware
older than 3.7 has no READ_COUNTS and READ_UNITS).  Faults can be switched on
while it runs, to test a driver's error handling.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import can
import numpy as np
from can.interfaces.virtual import VirtualBus as _VirtualBus

from devices.ftcan._codec import (
    GAUGE_LIMIT,
    LEGACY_COUNTS_PER_UNIT,
    MAX_BASE_ID,
    FirmwareVersion,
    ForceUnit,
    Opcode,
    StatusFlags,
    TorqueUnit,
    decode_request,
    encode_gauges,
    encode_matrix_row,
    encode_reply,
    make_id,
    si_calibration,
    wire_matrix,
)
from devices.ftcan._errors import FrameError, SensorError, SensorIOError
from ftkit.validation import check_array, check_finite_scalar, check_integer, check_positive
from ftkit.clock import Clock, check_clock

__all__ = ["SensorEmulator", "Faults", "EmulatorStats", "default_calibration", "DEFAULT_FIRMWARE"]

#: The emulator's default firmware ``(major, minor, build)``: 3.7, the first
#: with READ_COUNTS and READ_UNITS (the build number is ftkit's invention).
DEFAULT_FIRMWARE = (3, 7, 0)

#: The longest reply delay and reset time an emulated node accepts (s).
MAX_DELAY = 60.0
#: The largest ``*_every`` period of a fault (frames or readings).
MAX_EVERY = 2**31 - 1
#: The largest gauge noise (counts): beyond the gauges' full scale it means nothing.
MAX_GAUGE_NOISE = float(GAUGE_LIMIT)

logger = logging.getLogger(__name__)

_OVERLOAD = int(StatusFlags.GAUGE_OVERLOAD | StatusFlags.ANY_ERROR)
_BUS_ERROR = int(StatusFlags.CAN_BUS_ERROR | StatusFlags.ANY_ERROR)
_BAD_CALIBRATION = int(StatusFlags.BAD_ACTIVE_CALIBRATION | StatusFlags.ANY_ERROR)
_HUGE = 1 << 30  # gauge counts beyond this (or not finite) are clipped without rounding

#: Raw values of the diagnostic ADC channels 0-5 (MID_VSG, unused, thermistor,
#: power, DAC, ground): fixed, plausible placeholders.
_DIAGNOSTIC_VALUES = (32768, 0, 21500, 45000, 30000, 12)


def default_calibration() -> np.ndarray:
    """Return the emulator's default calibration matrix, gauge counts to N and N·m.

    A wrist sensor the size of ATI's Mini45 (which Schunk sells as FTC-050):
    three spokes of radius 20 mm at 90°, 210° and 330°, each with one gauge
    for its tangential bending (gauges 0, 2, 4) and one for its vertical
    bending (gauges 1, 3, 5), with a fixed spread of gauge gains and up to
    4 % cross-talk between gauges.  A gauge saturates (32767 counts) under a
    single-axis load of about 350 N in x or y, 870 N in z, 9 N·m about x or
    y, or 13 N·m about z.

    Returns
    -------
    numpy.ndarray, shape (6, 6)
        ``C`` with ``wrench = C @ gauges``; rows Fx ... Tz, columns gauges
        0 ... 5.  Every entry is non-zero.

    Notes
    -----
    With the spoke angles :math:`\\theta_k`, tangents
    :math:`t_k = (-\\sin\\theta_k, \\cos\\theta_k)` and radius :math:`R`,
    statics shares the load as

    .. math::
        f^{t}_k = \\tfrac{2}{3} t_k \\cdot (F_x, F_y) + \\frac{T_z}{3R}, \\qquad
        f^{z}_k = \\tfrac{1}{3} F_z + \\frac{2}{3R}(\\sin\\theta_k T_x - \\cos\\theta_k T_y),

    and gauge :math:`2k` reads :math:`a_t f^t_k`, gauge :math:`2k+1` reads
    :math:`a_z f^z_k`.  The compliance :math:`A` (wrench to counts) gets gain
    errors and cross-talk, :math:`A' = (I + E) G A`, and the calibration is
    :math:`C = A'^{-1}`.

    Examples
    --------
    >>> C = default_calibration()
    >>> C.shape, bool(np.all(C != 0)), round(float(np.linalg.cond(C)), 1) < 100
    ((6, 6), True, True)
    """
    radius = 0.020
    theta = np.deg2rad([90.0, 210.0, 330.0])
    a_t = 140.0  # counts per newton of tangential spoke load
    a_z = 110.0  # counts per newton of vertical spoke load
    A = np.zeros((6, 6))
    for k, th in enumerate(theta):
        A[2 * k] = a_t * np.array([-2 / 3 * np.sin(th), 2 / 3 * np.cos(th), 0, 0, 0, 1 / (3 * radius)])
        A[2 * k + 1] = a_z * np.array(
            [0, 0, 1 / 3, 2 / (3 * radius) * np.sin(th), -2 / (3 * radius) * np.cos(th), 0]
        )
    rng = np.random.default_rng(45)  # fixed: the same "sensor" every time
    gains = np.diag(rng.uniform(0.92, 1.08, size=6))
    crosstalk = rng.uniform(-0.04, 0.04, size=(6, 6))
    np.fill_diagonal(crosstalk, 0.0)
    return np.linalg.inv((np.eye(6) + crosstalk) @ gains @ A)


@dataclass(frozen=True)
class Faults:
    """Faults an emulated node injects into its replies.

    Frame counters run over every reply frame the node sends, so
    ``drop_every=3`` drops the 3rd, 6th, 9th ... frame.  Every value is
    checked: periods are integers in ``[0, 2**31 - 1]``, the delay a finite
    number of seconds in ``[0, 60]``, the switches bools.

    Parameters
    ----------
    drop_every : int, default 0
        Drop every n-th reply frame (0: never).
    delay : float, default 0.0
        Seconds to wait before each reply (at most ``MAX_DELAY``, 60 s).
    wrong_dlc_every : int, default 0
        Send every n-th reply frame with a wrong DLC (one byte short; a
        zero byte longer when the payload is shorter than 8).
    duplicate_every : int, default 0
        Send every n-th reply frame twice.
    swap_gauges_every : int, default 0
        Send the two frames of every n-th gauge reading in reverse order
        (``base|0x1`` before ``base|0x0``), as some tools see them; the
        counter runs over gauge readings.
    unknown_ids : bool, default False
        Before each reply, send a frame with an unused opcode (``0xA``) of
        this node and one from another base identifier.
    silent : bool, default False
        Answer nothing.
    bus_error : bool, default False
        Latch the CAN-bus-error status bit; a reset clears the latch.

    Examples
    --------
    >>> Faults(drop_every=4).drop_every
    4
    >>> Faults(delay=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: delay must be non-negative, got -1.0
    >>> Faults(delay=1e308)
    Traceback (most recent call last):
    ...
    ValueError: delay must be at most 60 s, got 1e+308
    """

    drop_every: int = 0
    delay: float = 0.0
    wrong_dlc_every: int = 0
    duplicate_every: int = 0
    swap_gauges_every: int = 0
    unknown_ids: bool = False
    silent: bool = False
    bus_error: bool = False

    def __post_init__(self) -> None:
        for name in ("drop_every", "wrong_dlc_every", "duplicate_every", "swap_gauges_every"):
            value = check_integer(getattr(self, name), name, minimum=0)
            if value > MAX_EVERY:
                raise ValueError(f"{name} must be at most {MAX_EVERY}, got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "delay", _check_seconds(self.delay, "delay"))
        for name in ("unknown_ids", "silent", "bus_error"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(f"{name} must be a bool, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))


@dataclass(frozen=True)
class EmulatorStats:
    """What an emulated node received and sent (a snapshot).

    Attributes
    ----------
    requests : int
        Valid requests to this node received while it was up (answered
        unless a fault silenced or dropped the reply).
    ignored : int
        Frames addressed to this node that were not a valid request, requests
        its firmware does not know (READ_COUNTS, READ_UNITS before 3.7), or
        frames that came while it was restarting.
    frames_sent : int
        Reply frames sent, duplicates included, injected unknown frames not.
    dropped, malformed, duplicated : int
        Reply frames dropped, sent with a wrong DLC, sent twice.
    unknown_sent : int
        Injected frames with unknown identifiers.
    saturated : int
        Gauge readings with at least one gauge clipped.
    resets : int
        Reset commands obeyed.
    power_cycles : int
        Calls of :meth:`SensorEmulator.power_cycle`.
    swapped : int
        Gauge readings sent with their two frames in reverse order.
    source_errors : int
        Readings skipped because the source raised or returned a bad wrench.
    """

    requests: int = 0
    ignored: int = 0
    frames_sent: int = 0
    dropped: int = 0
    malformed: int = 0
    duplicated: int = 0
    unknown_sent: int = 0
    saturated: int = 0
    resets: int = 0
    power_cycles: int = 0
    swapped: int = 0
    source_errors: int = 0


class SensorEmulator:
    """An emulated ATI F/T CAN node answering requests on a python-can bus.

    Parameters
    ----------
    bus : can.BusABC
        The bus to listen and answer on (the caller keeps ownership and
        shuts it down).
    source : callable
        ``source(t)`` returns the true wrench, shape ``(6,)``, in N and N·m,
        at time ``t = clock.now() - time_origin`` (s): by default seconds
        since :meth:`start`.
    base_id : int, default 0x20
        The node's 7-bit base identifier.
    calibration : array_like, shape (6, 6), optional
        The matrix ``C`` that maps gauge counts to N and N·m; by default
        :func:`default_calibration`.  The node sends it as float32 in its
        units and counts, and makes its gauges with the inverse of exactly
        what it sends, so a driver reads back ``w + C (q + n)`` with ``q``
        the rounding and ``n`` the gauge noise.
    counts_per_force, counts_per_torque : int, default 1_000_000
        Counts per force and torque unit reported by the node.  Firmware
        older than 3.7 uses 1,000,000 for both and cannot report others.
    force_unit : ForceUnit, default ForceUnit.N
    torque_unit : TorqueUnit, default TorqueUnit.N_M
        The node's units; the matrix it sends is scaled to them.  Firmware
        older than 3.7 has them but cannot report them.
    gauge_noise : float, default 2.0
        Standard deviation of the white Gaussian noise added to each gauge,
        in counts (at most 32767).
    serial : str, default "FT21435"
        Serial number, at most 8 ASCII characters.
    firmware : tuple of int, default DEFAULT_FIRMWARE (3, 7, 0)
        ``(major, minor, build)``.  Before 3.7 the node ignores READ_COUNTS
        and READ_UNITS, as ATI's manual describes such firmware.
    reset_time : float, default 0.02
        Seconds the node stays silent after a reset or a power cycle (at
        most 60).
    faults : Faults, optional
        Faults to inject from the start (see :attr:`faults`).
    seed : int, optional
        Seed of the gauge noise.
    clock : ftkit.clock.Clock, optional
        The clock whose time the source is called with; by default
        :data:`ftkit.clock.WALL_CLOCK`.  A simulation passes its
        :class:`~ftkit.clock.SimulatedClock` (and the same clock to the
        driver, which stamps its samples with it).
    time_origin : float, optional
        The clock time that is ``t = 0`` for the source; by default the
        clock's time at :meth:`start`.  ``time_origin=0.0`` gives the source
        the clock's own time.  Reply delays, reset times and timeouts are
        real time whatever the clock: the bus is real.
    threaded : bool, default True
        Answer on a thread of its own (:meth:`start`), as a node on the bus
        does.  False: no thread; the caller answers every request waiting on
        the bus with :meth:`service`, or hands a host driver the bus view
        :meth:`lockstep` returns, which services the node after each frame
        it sends (a simulation in lockstep: no thread to wake per request).

    Attributes
    ----------
    calibration : numpy.ndarray, shape (6, 6)
        The SI calibration exactly as a driver reconstructs it from the
        float32 matrix on the wire.

    See Also
    --------
    FTSensor : The host-side driver.
    default_calibration : The default calibration matrix.

    Notes
    -----
    A reading at time :math:`t` is

    .. math:: g = \\operatorname{clip}(\\operatorname{round}(C^{-1} w(t) + n), -32767, 32767),
              \\quad n \\sim \\mathcal{N}(0, \\sigma^2 I),

    with the ``GAUGE_OVERLOAD`` and ``ANY_ERROR`` status bits set when a
    gauge was clipped.  The node answers requests in the order received,
    from one thread; a delay fault therefore delays later replies too.
    Without a thread (``threaded=False``), :meth:`service` answers in the
    caller's thread, and a delay fault blocks it for the delay.

    Like the manual's board, the node stores a new base identifier
    (SET_BASE_ID) and bit-rate divisor (SET_BAUD) and acknowledges with a
    frame without data; they take effect at the next power-up
    (:meth:`power_cycle`), not at a RESET.  Requests that carry no data are
    answered whatever bytes they come with.

    Examples
    --------
    >>> import can
    >>> from devices.ftcan import FTSensor
    >>> node_bus = can.Bus(interface="virtual", channel="doc-emulator")
    >>> host_bus = can.Bus(interface="virtual", channel="doc-emulator")
    >>> with SensorEmulator(node_bus, lambda t: [0, 0, 10.0, 0, 0, 0], seed=1):
    ...     with FTSensor(host_bus) as sensor:
    ...         print(sensor.serial_number, round(float(sensor.read().wrench[2]), 1))
    FT21435 10.0
    >>> node_bus.shutdown(); host_bus.shutdown()
    """

    def __init__(
        self,
        bus: can.BusABC,
        source: Callable[[float], Any],
        *,
        base_id: int = 0x20,
        calibration: Any = None,
        counts_per_force: int = 1_000_000,
        counts_per_torque: int = 1_000_000,
        force_unit: ForceUnit = ForceUnit.N,
        torque_unit: TorqueUnit = TorqueUnit.N_M,
        gauge_noise: float = 2.0,
        serial: str = "FT21435",
        firmware: tuple[int, int, int] = DEFAULT_FIRMWARE,
        reset_time: float = 0.02,
        faults: Faults | None = None,
        seed: int | None = None,
        clock: Clock | None = None,
        time_origin: float | None = None,
        threaded: bool = True,
    ) -> None:
        if not callable(source):
            raise TypeError(f"source must be a callable source(t) -> wrench (6,), got {source!r}")
        if not isinstance(threaded, bool):
            raise TypeError(f"threaded must be a bool, got {threaded!r}")
        self._threaded = threaded
        self._clock = check_clock(clock)
        self._time_origin = None if time_origin is None else check_finite_scalar(time_origin, "time_origin")
        t_check = 0.0 if time_origin is None else self._clock.now() - self._time_origin
        self._check_wrench(source(t_check), t_check, "g")
        self._bus = bus
        self._source = source
        self._base_id = check_integer(base_id, "base_id", minimum=0)
        if self._base_id > MAX_BASE_ID:
            raise ValueError(f"base_id must be in [0, {MAX_BASE_ID:#x}], got {self._base_id:#x}")
        C = default_calibration() if calibration is None else check_array(calibration, "calibration", shape=(6, 6))
        cond = np.linalg.cond(C)
        if not np.isfinite(cond) or cond > 1e8:
            raise ValueError(f"calibration must be well conditioned, got condition number {cond:.3g}")
        self._force_unit = ForceUnit(force_unit)
        self._torque_unit = TorqueUnit(torque_unit)
        self._counts = (
            check_integer(counts_per_force, "counts_per_force", minimum=1),
            check_integer(counts_per_torque, "counts_per_torque", minimum=1),
        )
        if max(self._counts) > 0x7FFFFFFF:
            raise ValueError(f"counts per unit must fit an int32, got {self._counts}")
        units = dict(force_unit=self._force_unit, torque_unit=self._torque_unit)
        self._matrix = wire_matrix(C, *self._counts, **units)
        self.calibration = si_calibration(self._matrix.astype(np.float64), *self._counts, **units)
        self.calibration.setflags(write=False)
        self._compliance = np.linalg.inv(self.calibration)
        self._noise = check_positive(gauge_noise, "gauge_noise", allow_zero=True)
        if self._noise > MAX_GAUGE_NOISE:
            raise ValueError(f"gauge_noise must be at most {MAX_GAUGE_NOISE:g} counts, got {self._noise:g}")
        encode_reply(0, Opcode.READ_SERIAL, serial)  # validates the serial number
        self._serial = serial
        self._firmware = self._check_firmware(firmware)
        if not self._firmware.reports_counts_and_units and self._counts != (LEGACY_COUNTS_PER_UNIT,) * 2:
            raise ValueError(
                f"firmware {self._firmware} (older than 3.7) uses {LEGACY_COUNTS_PER_UNIT} counts per force "
                f"and per torque unit; got counts_per_force={self._counts[0]}, counts_per_torque={self._counts[1]}"
            )
        self._reset_time = _check_seconds(reset_time, "reset_time")
        self._faults = Faults() if faults is None else self._check_faults(faults)
        self._rng = np.random.default_rng(seed)

        self._calibration_index = 0
        self._pending_base_id: int | None = None
        self._pending_divisor: int | None = None
        self._divisor: int | None = None
        self._bus_error_latched = False
        self._silent_until = 0.0
        self._frame_count = 0
        self._gauge_count = 0
        self._stats = {f.name: 0 for f in dataclasses.fields(EmulatorStats)}
        self._stats_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._serving = False  # started and not stopped (the only state of a node without a thread)
        self._t0 = self._clock.now() if self._time_origin is None else self._time_origin

    # ----------------------------------------------------------- public API
    @property
    def base_id(self) -> int:
        """The base identifier the node answers on now."""
        return self._base_id

    @property
    def pending_base_id(self) -> int | None:
        """The base identifier stored by SET_BASE_ID, in use after :meth:`power_cycle` (or None)."""
        return self._pending_base_id

    @property
    def bit_rate_divisor(self) -> int | None:
        """The bit-rate divisor in use (set by SET_BAUD and a power cycle; None: the factory setting)."""
        return self._divisor

    @property
    def firmware(self) -> FirmwareVersion:
        """The firmware version the node reports."""
        return self._firmware

    @property
    def clock(self) -> Clock:
        """The clock whose time the source is called with."""
        return self._clock

    @property
    def time_origin(self) -> float:
        """The clock time that is ``t = 0`` for the source."""
        return self._t0

    @property
    def matrix(self) -> np.ndarray:
        """The float32 calibration matrix the node sends (a copy)."""
        return self._matrix.copy()

    @property
    def counts_per_unit(self) -> tuple[int, int]:
        """``(counts_per_force, counts_per_torque)``."""
        return self._counts

    @property
    def gauge_noise(self) -> float:
        """The gauge noise's standard deviation, in counts."""
        return self._noise

    @property
    def faults(self) -> Faults:
        """The faults injected now; assign a new :class:`Faults` to change them."""
        return self._faults

    @faults.setter
    def faults(self, value: Faults) -> None:
        self._faults = self._check_faults(value)

    def inject_faults(self, **changes: Any) -> Faults:
        """Change some fault settings, keeping the others; return the new :class:`Faults`.

        Examples
        --------
        >>> import can
        >>> bus = can.Bus(interface="virtual", channel="doc-inject")
        >>> node = SensorEmulator(bus, lambda t: [0.0] * 6)
        >>> node.inject_faults(drop_every=2).drop_every
        2
        >>> node.clear_faults() == Faults()
        True
        >>> bus.shutdown()
        """
        self._faults = self._check_faults(dataclasses.replace(self._faults, **changes))
        return self._faults

    def clear_faults(self) -> Faults:
        """Switch every fault off; return the new (empty) :class:`Faults`."""
        self._faults = Faults()
        return self._faults

    @property
    def stats(self) -> EmulatorStats:
        """A snapshot of the node's counters."""
        with self._stats_lock:
            return EmulatorStats(**self._stats)

    @property
    def threaded(self) -> bool:
        """Whether the node answers on a thread of its own (else: :meth:`service`)."""
        return self._threaded

    @property
    def running(self) -> bool:
        """Whether the node answers: its thread runs, or (``threaded=False``) it was started and not stopped."""
        if not self._threaded:
            return self._serving
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> "SensorEmulator":
        """Start answering: in a background thread, or (``threaded=False``) whenever :meth:`service` is called.

        Unless `time_origin` was given, ``t = 0`` of the source is the
        clock's time now.

        Returns
        -------
        SensorEmulator
            self, so that ``node = SensorEmulator(...).start()`` works.
        """
        if self.running:
            return self
        self._stop.clear()
        if self._time_origin is None:
            self._t0 = self._clock.now()
        self._serving = True
        if self._threaded:
            self._thread = threading.Thread(target=self._run, name=f"ftcan-emulator-{self._base_id:#x}",
                                            daemon=True)
            self._thread.start()
        logger.info("emulated F/T node listening, base id %#x%s", self._base_id,
                    "" if self._threaded else " (serviced by its caller)")
        return self

    def service(self, timeout: float = 0.0) -> int:
        """Answer every frame waiting on the bus, in the caller's thread (a node made with ``threaded=False``).

        Parameters
        ----------
        timeout : float, default 0.0
            Real seconds to wait for a first frame when none is waiting; the
            frames that follow it without a wait are handled too.

        Returns
        -------
        int
            Frames taken from the bus (requests, other nodes' traffic and
            garbage alike; see :attr:`stats`).

        Raises
        ------
        SensorError
            The node has a thread of its own, or is not started.
        SensorIOError
            The bus failed.

        Examples
        --------
        One thread: the host's request, the node's answer, the host's read.

        >>> import can
        >>> from devices.ftcan import encode_request, Opcode, decode_reply
        >>> node_bus = can.Bus(interface="virtual", channel="doc-service")
        >>> host_bus = can.Bus(interface="virtual", channel="doc-service")
        >>> node = SensorEmulator(node_bus, lambda t: [0.0] * 6, threaded=False).start()
        >>> host_bus.send(encode_request(0x20, Opcode.READ_SERIAL))
        >>> node.service()
        1
        >>> decode_reply(host_bus.recv(timeout=1.0)).values
        ('FT21435',)
        >>> node.stop(); node_bus.shutdown(); host_bus.shutdown()
        """
        wait = check_positive(timeout, "timeout", allow_zero=True)
        if self._threaded:
            raise SensorError("service() answers for a node made with threaded=False; this one has its own thread")
        return self._service(wait)

    def _service(self, wait: float) -> int:
        if not self._serving:
            raise SensorError("the emulated node is not started: call start() first")
        n = 0
        while True:
            try:
                msg = self._bus.recv(timeout=wait)
            except (can.CanError, OSError, ValueError) as exc:
                raise SensorIOError(f"the emulated node's bus failed to receive: {exc}") from exc
            if msg is None:
                return n
            n += 1
            wait = 0.0
            try:
                self._handle(msg)
            except (can.CanError, OSError) as exc:
                raise SensorIOError(f"the emulated node failed to send: {exc}") from exc
            if _idle(self._bus):
                return n

    def lockstep(self, bus: can.BusABC, *, timeout: float = 1.0) -> can.BusABC:
        """A view of the host's `bus` that services this node after each frame it sends (``threaded=False``).

        A host driver given the view gets its replies in its own thread:
        its request crosses the bus, :meth:`service` answers it before
        ``send`` returns, and the reply crosses the bus back, waiting to be
        received.  Every frame still goes through the real bus.

        Parameters
        ----------
        bus : can.BusABC
            The host's bus (not this node's).  The view does not own it:
            shutting the view down leaves `bus` open.
        timeout : float, default 1.0
            Real seconds :meth:`service` waits for a sent frame to reach the
            node (immediate on the ``virtual`` interface; on a kernel bus,
            the time the frame takes to cross).

        Returns
        -------
        can.BusABC

        Examples
        --------
        >>> import can
        >>> from devices.ftcan import FTSensor
        >>> node_bus = can.Bus(interface="virtual", channel="doc-lockstep")
        >>> host_bus = can.Bus(interface="virtual", channel="doc-lockstep")
        >>> node = SensorEmulator(node_bus, lambda t: [0, 0, 10.0, 0, 0, 0], seed=1, threaded=False).start()
        >>> view = node.lockstep(host_bus)
        >>> with FTSensor(view) as sensor:
        ...     print(round(float(sensor.read().wrench[2]), 1), node.stats.requests > 8)
        10.0 True
        >>> view.shutdown(); node_bus.shutdown(); host_bus.shutdown()
        """
        if self._threaded:
            raise SensorError("lockstep() services a node made with threaded=False; this one has its own thread")
        if bus is self._bus:
            raise ValueError("bus must be the host's bus, not the node's own")
        return _ServicedBus(bus, self, check_positive(timeout, "timeout", allow_zero=True))

    def stop(self, timeout: float = 2.0) -> None:
        """Stop answering and wait up to `timeout` seconds for the thread to end.

        Safe to call twice and before :meth:`start`.
        """
        self._stop.set()
        self._serving = False
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():
                logger.warning("emulator thread did not stop within %.3g s", timeout)

    def power_cycle(self) -> None:
        """Switch the node off and on again, as a user does by hand.

        What SET_BASE_ID and SET_BAUD stored takes effect now (the manual's
        "at the next power-up"); the bus-error latch clears and the node is
        silent for `reset_time`, as after a reset.

        Examples
        --------
        >>> import can
        >>> from devices.ftcan import FTSensor
        >>> node_bus = can.Bus(interface="virtual", channel="doc-power")
        >>> host_bus = can.Bus(interface="virtual", channel="doc-power")
        >>> node = SensorEmulator(node_bus, lambda t: [0.0] * 6).start()
        >>> with FTSensor(host_bus, timeout=0.5) as sensor:
        ...     sensor.set_base_id(0x11)
        >>> node.base_id, node.pending_base_id
        (32, 17)
        >>> node.power_cycle(); node.base_id, node.pending_base_id
        (17, None)
        >>> node.stop(); node_bus.shutdown(); host_bus.shutdown()
        """
        self._count("power_cycles")
        if self._pending_base_id is not None:
            logger.info("emulated node: base id %#x -> %#x at power-up", self._base_id, self._pending_base_id)
            self._base_id, self._pending_base_id = self._pending_base_id, None
        if self._pending_divisor is not None:
            self._divisor, self._pending_divisor = self._pending_divisor, None
        self._restart()

    def __enter__(self) -> "SensorEmulator":
        return self.start()

    def __exit__(self, *exc_info: Any) -> None:
        self.stop()

    def __repr__(self) -> str:
        state = "running" if self.running else "stopped"
        return f"<SensorEmulator base_id={self._base_id:#x} serial={self._serial!r} {state}>"

    # ------------------------------------------------------------- the node
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self._bus.recv(timeout=0.05)
            except (can.CanError, OSError, ValueError) as exc:
                if not self._stop.is_set():
                    logger.error("emulator stops: the bus failed: %s", exc)
                break
            if msg is not None:
                try:
                    self._handle(msg)
                except (can.CanError, OSError) as exc:
                    if not self._stop.is_set():
                        logger.error("emulator stops: sending failed: %s", exc)
                    break

    def _count(self, key: str, n: int = 1) -> None:
        with self._stats_lock:
            self._stats[key] += n

    def _handle(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self._count("ignored")
            return
        if msg.arbitration_id >> 4 != self._base_id:
            return  # another node's traffic
        try:
            request = decode_request(msg)
        except FrameError as exc:
            logger.debug("ignoring %s", exc)
            self._count("ignored")
            return
        if time.monotonic() < self._silent_until:
            self._count("ignored")  # still resetting
            return
        self._count("requests")
        self._answer(request.opcode, request.values)

    def _answer(self, op: Opcode, values: tuple) -> None:
        base = self._base_id
        if op is Opcode.READ_GAUGES:
            frames = self._read_gauges()
        elif op is Opcode.READ_MATRIX:
            row = self._matrix[values[0]] if self._calibration_index == 0 else np.zeros(6)
            frames = encode_matrix_row(base, row)
        elif op is Opcode.READ_SERIAL:
            frames = (encode_reply(base, op, self._serial),)
        elif op is Opcode.SET_CALIBRATION:
            self._calibration_index = values[0]
            frames = (encode_reply(base, op, values[0]),)
        elif op in (Opcode.READ_COUNTS, Opcode.READ_UNITS) and not self._firmware.reports_counts_and_units:
            self._count("ignored")  # firmware older than 3.7 does not know these requests
            return
        elif op is Opcode.READ_COUNTS:
            frames = (encode_reply(base, op, *self._counts),)
        elif op is Opcode.READ_UNITS:
            frames = (encode_reply(base, op, self._force_unit, self._torque_unit),)
        elif op is Opcode.READ_DIAGNOSTIC:
            if values[0] >= len(_DIAGNOSTIC_VALUES):
                self._count("ignored")
                return
            frames = (encode_reply(base, op, _DIAGNOSTIC_VALUES[values[0]]),)
        elif op is Opcode.RESET:
            self._count("resets")
            self._restart()
            return
        elif op is Opcode.SET_BASE_ID:
            self._pending_base_id = values[0]  # stored; takes effect at the next power-up
            frames = (encode_reply(base, op),)
        elif op is Opcode.SET_BAUD:
            self._pending_divisor = values[0]  # likewise
            frames = (encode_reply(base, op),)
        else:  # READ_FIRMWARE
            frames = (encode_reply(base, op, *self._firmware),)
        if frames:
            self._reply(frames)

    def _read_gauges(self) -> tuple[can.Message, ...]:
        t = self._clock.now() - self._t0
        try:
            wrench = self._check_wrench(self._source(t), t)
        except Exception:
            logger.exception("the source failed at t = %.6f s; no reply", t)
            self._count("source_errors")
            return ()
        gauges = self._compliance @ wrench
        if self._noise > 0:
            gauges += self._rng.normal(scale=self._noise, size=6)
        # on Python floats: round() is np.rint's round-half-to-even; six values cost less than numpy's calls
        counts = [round(g) if -_HUGE < g < _HUGE else (_HUGE if g > 0 else -_HUGE) for g in gauges.tolist()]
        status = 0  # plain ints: IntFlag arithmetic is slow on this hot path
        if max(counts) > GAUGE_LIMIT or min(counts) < -GAUGE_LIMIT:
            counts = [min(max(c, -GAUGE_LIMIT), GAUGE_LIMIT) for c in counts]
            status |= _OVERLOAD
            self._count("saturated")
        if self._faults.bus_error:
            self._bus_error_latched = True
        if self._bus_error_latched:
            status |= _BUS_ERROR
        if self._calibration_index != 0:
            status |= _BAD_CALIBRATION
        frames = encode_gauges(self._base_id, status, counts)
        self._gauge_count += 1
        every = self._faults.swap_gauges_every
        if every and self._gauge_count % every == 0:
            self._count("swapped")
            frames = frames[::-1]
        return frames

    def _restart(self) -> None:
        """What a reset and a power-up share: the latch clears, the node is silent a while."""
        self._bus_error_latched = False
        self._silent_until = time.monotonic() + self._reset_time

    def _reply(self, frames: tuple[can.Message, ...]) -> None:
        faults = self._faults
        if faults.silent:
            return
        if faults.unknown_ids:
            self._send_unknown()
        if faults.delay > 0 and self._stop.wait(faults.delay):
            return
        for frame in frames:
            self._frame_count += 1
            n = self._frame_count
            if faults.drop_every and n % faults.drop_every == 0:
                self._count("dropped")
                continue
            if faults.wrong_dlc_every and n % faults.wrong_dlc_every == 0:
                frame = _wrong_dlc(frame)
                self._count("malformed")
            self._bus.send(frame)
            self._count("frames_sent")
            if faults.duplicate_every and n % faults.duplicate_every == 0:
                self._bus.send(frame)
                self._count("frames_sent")
                self._count("duplicated")

    def _send_unknown(self) -> None:
        unused = make_id(self._base_id, 0xA)
        foreign = make_id((self._base_id + 1) & MAX_BASE_ID, Opcode.READ_FIRMWARE)
        for arbitration_id in (unused, foreign):
            self._bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=bytes(4)))
            self._count("unknown_sent")

    @staticmethod
    def _check_wrench(value: Any, t: float, spec: str = ".6f") -> np.ndarray:
        """`value` as six finite float64s; the error names the source's call at time `t` (formatted with `spec`)."""
        if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == (6,):
            if all(map(math.isfinite, value.tolist())):  # the hot path: six finite float64s
                return value
        else:
            try:
                wrench = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                wrench = None
            if wrench is not None and wrench.shape == (6,) and np.isfinite(wrench).all():
                return wrench
        return check_array(value, f"source({t:{spec}})", shape=(6,))  # raises, naming the problem

    @staticmethod
    def _check_faults(value: Any) -> Faults:
        if not isinstance(value, Faults):
            raise TypeError(f"faults must be a Faults instance, got {value!r}")
        return value

    @staticmethod
    def _check_firmware(value: Any) -> FirmwareVersion:
        try:
            parts = tuple(value)
        except TypeError:
            raise TypeError(f"firmware must be (major, minor, build), got {value!r}") from None
        if len(parts) != 3:
            raise ValueError(f"firmware must be (major, minor, build), got {value!r}")
        firmware = FirmwareVersion(*(check_integer(v, name) for v, name in zip(parts, FirmwareVersion._fields)))
        encode_reply(0, Opcode.READ_FIRMWARE, *firmware)  # validates the ranges
        return firmware


class _ServicedBus(can.BusABC):
    """A host's bus whose every send is followed by an emulated node's :meth:`SensorEmulator.service`."""

    def __init__(self, bus: can.BusABC, node: SensorEmulator, timeout: float) -> None:
        if not isinstance(bus, can.BusABC):
            raise TypeError(f"bus must be a can.BusABC, got {bus!r}")
        self._inner, self._node, self._timeout = bus, node, timeout
        self.channel_info = f"{getattr(bus, 'channel_info', bus)} serviced in lockstep"
        super().__init__(channel=getattr(bus, "channel", None))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        self._node._service(self._timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if timeout == 0 and _idle(self._inner):
            return None  # what the inner bus's read would return, without its failed wait
        return self._inner.recv(timeout)  # the inner bus applies its filters

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), True

    def shutdown(self) -> None:
        """Shut the view down; the inner bus stays open (its owner shuts it down)."""
        super().shutdown()


def _idle(bus: can.BusABC) -> bool:
    """Whether nothing waits on `bus`, known without a read: True only for python-can's virtual bus with an empty queue.

    Its read with no time to wait fails inside :mod:`queue` (a raised
    ``Empty``) after several calls; a look at the queue costs one.  Any other
    bus: False (read it).
    """
    return type(bus) is _VirtualBus and bus.queue.empty()


def _check_seconds(value: Any, name: str) -> float:
    """A finite number of seconds in ``[0, MAX_DELAY]``."""
    seconds = check_positive(value, name, allow_zero=True)
    if seconds > MAX_DELAY:
        raise ValueError(f"{name} must be at most {MAX_DELAY:g} s, got {seconds:g}")
    return seconds


def _wrong_dlc(frame: can.Message) -> can.Message:
    data = bytes(frame.data)
    data = data[:-1] if len(data) == 8 else data + b"\x00"
    return can.Message(arbitration_id=frame.arbitration_id, is_extended_id=False, data=data, dlc=len(data))

