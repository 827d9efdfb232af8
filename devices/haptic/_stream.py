"""The host end of the haptic device stream: poses in, wrenches out, over UDP.

:class:`HapticStream` binds a UDP socket and runs one background thread that
receives every datagram as soon as it arrives, so that a 1-4 kHz device is
drained even when the caller's loop is slower; the caller reads the latest
pose (:meth:`HapticStream.latest_pose`), waits for a new one
(:meth:`HapticStream.wait_for_pose`) or registers a listener that the thread
calls with each pose (the place to compute and send a wrench at the device's
rate).  Without the thread (``threaded=False``) the caller receives instead
(:meth:`HapticStream.poll`, and every read and wait polls), for a simulation
in lockstep.  Everything that is not a pose from the expected device is
dropped and counted (:class:`StreamStats`).

The stream is a control input that moves an arm, so it is authenticated:
both ends sign with a shared key (MAVLink 2 signing; :func:`load_key_file`),
unsigned, wrongly signed and replayed poses are dropped, and the device's
address is pinned by the first pose accepted: only a device silent for
longer than `repin_timeout_s` can be replaced by another address.
Timestamps come from the stream's clock (:mod:`ftkit.clock`).
"""

from __future__ import annotations

import logging
import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from devices.haptic._auth import Candidate, Gate
from devices.haptic._codec import (
    DEVICE_COMPONENT_ID,
    DEVICE_SYSTEM_ID,
    HOST_COMPONENT_ID,
    HOST_SYSTEM_ID,
    HapticCodec,
    SequenceTracker,
    check_ids,
)
from devices.haptic._errors import (
    HapticError,
    HapticIOError,
    HapticTimeout,
    MalformedMessage,
    NoDeviceError,
)
from devices.haptic._keyfile import SigningKey, check_signing
from devices.haptic._net import (
    bind_udp,
    check_port,
    check_timeout,
    is_loopback,
    readable,
    receive_waiting,
    require_loopback,
    wake,
)
from ftkit.validation import check_array, check_integer, check_positive
from ftkit.clock import Clock, check_clock

__all__ = ["HapticPose", "StreamStats", "HapticStream"]

logger = logging.getLogger(__name__)
_rx_logger = logger.getChild("rx")

_MAX_DATAGRAM = 512  # larger than any frame of the dialect (56 bytes, 69 signed)
_OWNER = "the haptic stream"
#: Default of `repin_timeout_s`: how long the pinned device must be silent before another address may take over.
REPIN_TIMEOUT_S = 1.0


@dataclass(frozen=True, eq=False)
class HapticPose:
    """One pose of the haptic device's handle, as received by the host.

    Attributes
    ----------
    time : float
        Device time of the sample (s), from the message's ``time_usec``.
    position : numpy.ndarray, shape (3,)
        Handle position in the device frame (m); read-only.
    quaternion : numpy.ndarray, shape (4,)
        Handle orientation in the device frame, ordered **w, x, y, z**, as
        received (unit to float32 rounding); read-only.
    buttons : int
        Button bits, bit i set while button i is pressed.
    seq : int
        The device's pose counter.
    received : float
        When the host read the datagram, on the stream's clock
        (:mod:`ftkit.clock`; :data:`~ftkit.clock.WALL_CLOCK` by default) (s).

    Notes
    -----
    It is an :class:`ftkit.protocols.HapticState`: :attr:`T_haptic_handle`,
    :attr:`buttons` and :attr:`timestamp` (= :attr:`received`).

    Examples
    --------
    >>> import numpy as np
    >>> pose = HapticPose(0.0, np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, 0.0, 1.0]), 0, 0, 0.0)
    >>> pose.T_haptic_handle.round(12)
    array([[-1. ,  0. ,  0. ,  0.1],
           [ 0. , -1. ,  0. ,  0. ],
           [ 0. ,  0. ,  1. ,  0. ],
           [ 0. ,  0. ,  0. ,  1. ]])
    """

    time: float
    position: np.ndarray
    quaternion: np.ndarray
    buttons: int
    seq: int
    received: float

    @property
    def timestamp(self) -> float:
        """When the host received it, on the stream's clock (s): :attr:`received`."""
        return self.received

    @property
    def T_haptic_handle(self) -> np.ndarray:
        r"""The handle's pose in the device (haptic) frame, a 4x4 homogeneous transform.

        Notes
        -----
        With :math:`q = (w, x, y, z)` normalised first,

        .. math::

            R = \begin{pmatrix}
            1 - 2(y^2 + z^2) & 2(xy - wz) & 2(xz + wy) \\
            2(xy + wz) & 1 - 2(x^2 + z^2) & 2(yz - wx) \\
            2(xz - wy) & 2(yz + wx) & 1 - 2(x^2 + y^2)
            \end{pmatrix},

        and the translation is :attr:`position`.
        """
        # on Python floats (the same IEEE arithmetic as numpy's scalars, at a fraction of their cost)
        w, x, y, z = self.quaternion.tolist()
        norm = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / norm, x / norm, y / norm, z / norm
        px, py, pz = self.position.tolist()
        return np.array([
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y), px],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x), py],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y), pz],
            [0.0, 0.0, 0.0, 1.0],
        ])


@dataclass(frozen=True)
class StreamStats:
    """Counters of a :class:`HapticStream` since it was opened.

    Attributes
    ----------
    received : int
        Poses accepted (each became the latest pose).
    lost : int
        Poses missing from the device's sequence (gaps in ``seq``).
    reordered : int
        Poses that came late or twice (``seq`` not ahead of the latest); dropped.
    malformed : int
        Datagrams dropped because they are not one valid frame of the
        dialect: garbage, bad length, bad CRC, MAVLink 1, unknown message id,
        or a pose with non-finite values or a zero quaternion.
    foreign : int
        Valid frames dropped because they come from another system or
        component id than the device's, or are not poses, or come from
        another address than the pinned device's while it is alive (well
        signed or not).
    unsigned : int
        Frames dropped because they carry no signature (a signed stream only).
    bad_signature : int
        Frames dropped because their signature is not the key's.
    replayed : int
        Well-signed frames dropped by MAVLink 2's timestamp rule: a signing
        timestamp not after the last one accepted from the same stream, or a
        new stream more than a minute behind this end's clock.
    repins : int
        Times the pinned address moved to a new one, the old device having
        been silent for longer than `repin_timeout_s`.
    sent : int
        Wrenches sent.
    """

    received: int = 0
    lost: int = 0
    reordered: int = 0
    malformed: int = 0
    foreign: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    repins: int = 0
    sent: int = 0


_STAT_NAMES = tuple(f.name for f in fields(StreamStats))


def _vector3(value: Any, name: str) -> list[float]:
    """`value` as three finite floats (a float64 array of three passes on the fast path), or raise naming `name`."""
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        out = value.tolist()
        if all(map(math.isfinite, out)):
            return out
    return check_array(value, name, shape=(3,)).tolist()


class HapticStream:
    """The host end of the haptic stream: receives poses, sends wrenches (MAVLink 2 on UDP).

    Parameters
    ----------
    signing : SigningKey or path-like
        The key both ends sign with: a :class:`SigningKey` or a key file's
        path (:func:`load_key_file`).  Required: ``None`` is an error unless
        `insecure_unsigned_loopback` is True.
    insecure_unsigned_loopback : bool, default False
        Run unsigned (nothing authenticated; signatures neither made nor
        checked).  Only on a loopback `host`; refused with a key.
    host : str, default "127.0.0.1"
        The address to bind.
    port : int, default 0
        The UDP port to bind; 0 lets the system choose (see :attr:`address`).
    repin_timeout_s : float, default 1.0
        How long the pinned device must have been silent (no pose passing
        the checks, on `clock`) before a pose from another address may pin
        that address instead: a device that comes back on a new port is
        followed, a second one talking while the first is alive is not.
    clock : ftkit.clock.Clock, optional
        The clock that stamps poses (:attr:`HapticPose.received`) and
        wrenches and measures the silence; default
        :data:`ftkit.clock.WALL_CLOCK`.
    link_id : int, default 0
        The link id in this end's signatures (0-255).
    device_system_id, device_component_id : int, default 1, 25
        The MAVLink ids that poses must carry; other senders are foreign.
    system_id, component_id : int, default 255, 26
        The MAVLink ids this end writes into its wrenches.
    dialect : module, optional
        The generated dialect module; default :func:`load_dialect`'s.
    threaded : bool, default True
        Receive on a background thread.  False: no thread; datagrams are
        received in the caller's thread, by :meth:`poll`, by
        :meth:`latest_pose` and by the ``wait_*`` methods (listeners then run
        in the caller's thread too): a loop in lockstep with a stepped
        device pays no thread wake-up per datagram.

    Attributes
    ----------
    address : tuple of (str, int)
        The address actually bound (while open).
    device_address : tuple or None
        The pinned device's address; wrenches go there and nowhere else.
    repin_timeout_s : float
        See the parameter.

    See Also
    --------
    HapticEmulator : The device end, for tests and benchmarks.

    Notes
    -----
    One background thread reads the socket (a blocking read, so a pose is
    handled as soon as it arrives).  A pose is accepted when it is a valid
    ``HAPTIC_POSE`` from the device's ids, signed with the key and not
    replayed (MAVLink 2's timestamp rule), from the pinned address, whose
    ``seq`` is ahead of the latest (modulo ``2**32``); skipped numbers count
    as lost.  The first such pose pins its address; a pose from another
    address is foreign unless the pinned device has been silent for longer
    than `repin_timeout_s`, in which case it pins the new address and starts
    a new sequence (the device came back on a new port).  Listeners run on
    that thread, one after the other, and should return quickly; their
    exceptions are logged, never raised.

    Poses are stamped on `clock`; the timeouts of the ``wait_*`` methods
    are real time (a datagram crosses a real socket whatever the clock).

    It is an :class:`ftkit.protocols.HapticDevice`.

    The stream is a context manager that binds on entry and, on exit, stops
    and joins the thread and closes the socket; :meth:`open` and
    :meth:`close` do the same by hand (:meth:`close` may be called twice).

    Examples
    --------
    >>> from devices.haptic import HapticEmulator, SigningKey
    >>> key = SigningKey.generate()          # in practice: a key file both ends load
    >>> with HapticStream(signing=key) as stream, HapticEmulator(stream.address, signing=key) as device:
    ...     pose = stream.wait_for_pose(timeout=5.0)
    ...     _ = stream.send_wrench([0.0, 0.0, 1.0])
    ...     bool(abs(pose.position).max() <= 0.15), stream.device_address == device.address
    (True, True)
    >>> HapticStream()
    Traceback (most recent call last):
    ...
    ValueError: signing must be a SigningKey or a key file's path (create_key_file writes one); unsigned operation needs insecure_unsigned_loopback=True, on loopback only
    """

    def __init__(
        self,
        *,
        signing: SigningKey | str | os.PathLike | None = None,
        insecure_unsigned_loopback: bool = False,
        host: str = "127.0.0.1",
        port: int = 0,
        repin_timeout_s: float = REPIN_TIMEOUT_S,
        clock: Clock | None = None,
        link_id: int = 0,
        device_system_id: int = DEVICE_SYSTEM_ID,
        device_component_id: int = DEVICE_COMPONENT_ID,
        system_id: int = HOST_SYSTEM_ID,
        component_id: int = HOST_COMPONENT_ID,
        dialect: Any = None,
        threaded: bool = True,
    ) -> None:
        if not isinstance(host, str):
            raise TypeError(f"host must be a str, got {host!r}")
        if not isinstance(threaded, bool):
            raise TypeError(f"threaded must be a bool, got {threaded!r}")
        self._threaded = threaded
        self._key = check_signing(signing, insecure_unsigned_loopback)
        if self._key is None:
            require_loopback(host, "host")
        self._host = host
        self._port = check_port(port)
        self.repin_timeout_s = check_positive(repin_timeout_s, "repin_timeout_s")
        self._clock = check_clock(clock)
        self._codec = HapticCodec(
            system_id=system_id, component_id=component_id, dialect=dialect, signing=self._key, link_id=link_id
        )
        self._device_ids = check_ids(device_system_id, device_component_id, prefix="device_")
        self._cond = threading.Condition()
        self._send_lock = threading.Lock()
        self._socket: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._poller: Any = None  # select.poll of the socket without a receive thread
        self._stop = threading.Event()
        self._listeners: list[Callable[[HapticPose], Any]] = []
        self._reset()

    def _reset(self) -> None:
        self._counts = dict.fromkeys(_STAT_NAMES, 0)
        self._latest: HapticPose | None = None
        self._device_address: tuple | None = None
        self._last_heard = -math.inf
        self._gate = Gate(self._codec, self._key, peer_ids=self._device_ids, message_id=self._codec.pose_id)
        self._tracker = SequenceTracker()
        self._wrench_seq = 0
        self._address: tuple | None = None
        self._failure: BaseException | None = None

    # -- life cycle -----------------------------------------------------------

    def open(self) -> HapticStream:
        """Bind the socket and start the receive thread; return self.

        Raises
        ------
        HapticError
            The stream is already open.
        HapticIOError
            The address cannot be bound.
        """
        if self._socket is not None:
            raise HapticError("the HapticStream is already open")
        self._reset()
        self._stop.clear()
        self._socket = bind_udp(self._host, self._port)
        self._address = self._socket.getsockname()[:2]
        if self._threaded:
            self._thread = threading.Thread(target=self._receive_loop, name="HapticStream-rx", daemon=True)
            self._thread.start()
        else:
            self._socket.setblocking(False)  # polled: every read returns at once
            self._poller = select.poll()  # tells whether anything waits
            self._poller.register(self._socket, select.POLLIN)
        logger.debug("haptic stream listening on %s:%d", *self._address)
        return self

    def close(self) -> None:
        """Stop and join the receive thread and close the socket (safe to call twice)."""
        sock, thread = self._socket, self._thread
        if sock is None:
            return
        self._stop.set()
        if thread is not None:
            wake(sock)
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=5.0)
            if thread.is_alive():  # pragma: no cover - the read times out in 0.2 s
                logger.error("the haptic stream's receive thread did not stop")
        sock.close()
        with self._cond:
            self._socket = None
            self._thread = None
            self._cond.notify_all()
        logger.debug("haptic stream closed: %s", self.stats)

    def __enter__(self) -> HapticStream:
        return self.open()

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True unless the stream is open."""
        return self._socket is None

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) actually bound."""
        if self._address is None:
            raise HapticError("the HapticStream has not been opened: no address is bound")
        return self._address

    @property
    def device_address(self) -> tuple[str, int] | None:
        """The pinned device's address: the first accepted pose's, or the latest re-pin's (None before one)."""
        with self._cond:
            return self._device_address

    @property
    def signed(self) -> bool:
        """Whether this stream signs and checks signatures (False only in the insecure unsigned mode)."""
        return self._key is not None

    @property
    def clock(self) -> Clock:
        """The clock that stamps poses and wrenches."""
        return self._clock

    @property
    def threaded(self) -> bool:
        """Whether a background thread receives (else the caller does: :meth:`poll`)."""
        return self._threaded

    # -- reading --------------------------------------------------------------

    @property
    def stats(self) -> StreamStats:
        """A snapshot of the counters."""
        with self._cond:
            return StreamStats(**self._counts)

    def latest_pose(self) -> HapticPose | None:
        """Return the latest pose received, or None before the first one (``threaded=False``: after a :meth:`poll`)."""
        if not self._threaded:
            self._poll()
        with self._cond:
            return self._latest

    def poll(self, timeout: float = 0.0) -> int:
        """Receive and handle every datagram waiting, in the caller's thread (a stream with ``threaded=False``).

        Parameters
        ----------
        timeout : float, default 0.0
            Real seconds to wait for a first datagram when none is waiting.

        Returns
        -------
        int
            Datagrams handled (accepted or dropped and counted).

        Raises
        ------
        HapticError
            The stream has a receive thread, or is closed.
        HapticIOError
            The socket failed.

        Examples
        --------
        >>> from devices.haptic import HapticEmulator, SigningKey
        >>> from ftkit.clock import SimulatedClock
        >>> key, clock = SigningKey.generate(), SimulatedClock()
        >>> with HapticStream(signing=key, clock=clock, threaded=False) as stream, \\
        ...         HapticEmulator(stream.address, signing=key, stepped=True, clock=clock, threaded=False) as device:
        ...     seq = device.tick()
        ...     stream.poll(timeout=5.0), stream.latest_pose().seq == seq
        (1, True)
        """
        timeout = check_timeout(timeout)
        if self._threaded:
            raise HapticError("poll() receives for a stream made with threaded=False; this one has a receive thread")
        if self._socket is None:
            raise HapticError("the HapticStream is closed: nothing to poll")
        return self._poll(timeout)

    def _poll(self, timeout: float = 0.0) -> int:
        sock = self._socket
        return 0 if sock is None else receive_waiting(sock, self._take, timeout, _OWNER, self._poller)

    def _take(self, data: bytes, sender: tuple) -> None:
        self._handle(data, sender, self._clock.now())

    def wait_for_pose(self, *, timeout: float = 1.0, newer_than: int | None = None) -> HapticPose:
        """Return the latest pose once there is one (newer than `newer_than`, if given).

        Parameters
        ----------
        timeout : float, default 1.0
            Longest wait (s).
        newer_than : int, optional
            A pose counter: wait for a pose whose ``seq`` is ahead of it
            (modulo ``2**32``, so ``newer_than=seq - 1`` waits for pose
            `seq`, 0 included).

        Returns
        -------
        HapticPose

        Raises
        ------
        HapticTimeout
            No such pose arrived within `timeout`.
        HapticError
            The stream is closed, or its socket failed.
        """
        if newer_than is not None:
            newer_than = (newer_than if type(newer_than) is int else check_integer(newer_than, "newer_than")) % (1 << 32)

        def ready() -> HapticPose | None:
            pose = self._latest
            if pose is None or newer_than is None:
                return pose
            return pose if 0 < (pose.seq - newer_than) % (1 << 32) < (1 << 31) else None

        what = "a pose" if newer_than is None else f"a pose after seq {newer_than}"
        return self._wait(ready, timeout, what)

    def wait_for(self, predicate: Callable[[StreamStats], bool], *, timeout: float = 1.0) -> StreamStats:
        """Wait until `predicate(stats)` holds; return those stats.

        Parameters
        ----------
        predicate : callable
            Called with a :class:`StreamStats` snapshot after each datagram.
        timeout : float, default 1.0
            Longest wait (s).

        Raises
        ------
        HapticTimeout
            The predicate did not hold within `timeout`.

        Examples
        --------
        >>> with HapticStream(insecure_unsigned_loopback=True) as stream:
        ...     stream.wait_for(lambda stats: stats.received == 0).malformed
        0
        """
        if not callable(predicate):
            raise TypeError(f"predicate must be callable, got {predicate!r}")
        def ready() -> StreamStats | None:
            stats = StreamStats(**self._counts)
            return stats if predicate(stats) else None

        return self._wait(ready, timeout, "the condition")

    def _wait(self, ready: Callable[[], Any], timeout: float, what: str) -> Any:
        """Wait until `ready()` (called under the lock) returns something; return it."""
        timeout = check_timeout(timeout)
        deadline = time.monotonic() + timeout
        if not self._threaded:
            return self._poll_until(ready, deadline, timeout, what)
        with self._cond:
            while True:
                if self._socket is None:
                    raise HapticError(f"the HapticStream is closed: no waiting for {what}")
                result = ready()
                if result is not None:
                    return result
                if self._failure is not None:
                    failure = self._failure
                    raise HapticIOError(f"the haptic stream's socket failed: {failure}") from failure
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    stats = StreamStats(**self._counts)
                    raise HapticTimeout(f"waited {timeout} s for {what} in vain ({stats})")
                self._cond.wait(remaining)

    def _poll_until(self, ready: Callable[[], Any], deadline: float, timeout: float, what: str) -> Any:
        """:meth:`_wait` without a receive thread: poll the socket until `ready()` returns something."""
        while True:
            sock = self._socket
            if sock is None:
                raise HapticError(f"the HapticStream is closed: no waiting for {what}")
            self._poll()
            with self._cond:
                result = ready()
                if result is not None:
                    return result
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    stats = StreamStats(**self._counts)
                    raise HapticTimeout(f"waited {timeout} s for {what} in vain ({stats})")
            readable(sock, remaining, _OWNER)

    def add_listener(self, callback: Callable[[HapticPose], Any]) -> None:
        """Call `callback(pose)` on the receive thread for every accepted pose."""
        if not callable(callback):
            raise TypeError(f"callback must be callable, got {callback!r}")
        with self._cond:
            self._listeners = [*self._listeners, callback]

    def remove_listener(self, callback: Callable[[HapticPose], Any]) -> None:
        """Stop calling `callback` (ValueError when it is not a listener)."""
        with self._cond:
            if callback not in self._listeners:
                raise ValueError(f"callback {callback!r} is not a listener")
            self._listeners = [c for c in self._listeners if c != callback]

    # -- writing --------------------------------------------------------------

    def send_wrench(self, force: Any, torque: Any = None) -> int:
        """Send a wrench for the device to render, to the pinned device's address.

        Parameters
        ----------
        force : array_like, shape (3,)
            Force at the handle, device frame (N); finite, float32 range.
        torque : array_like, shape (3,), optional
            Torque at the handle, device frame (N·m); default zero.

        Returns
        -------
        int
            The wrench's ``seq`` (for :meth:`HapticEmulator.wait_for_wrench`).

        Raises
        ------
        ValueError, TypeError
            A wrong shape, a non-finite value, or one beyond float32.
        NoDeviceError
            No pose has arrived yet, so the device's address is unknown.
        HapticError
            The stream is closed.
        HapticIOError
            The socket failed to send.

        Notes
        -----
        The message carries the stream's clock in microseconds (0 for a
        negative time), this stream's wrench counter and the ``seq`` of the
        latest pose, from which the device measures the round trip; it is
        signed unless the stream is unsigned.  The device saturates what it
        renders; this end does not.
        """
        force = _vector3(force, "force")
        torque = [0.0, 0.0, 0.0] if torque is None else _vector3(torque, "torque")
        with self._cond:
            sock, address, latest = self._socket, self._device_address, self._latest
        if sock is None:
            raise HapticError("the HapticStream is closed: cannot send a wrench")
        if address is None or latest is None:
            raise NoDeviceError(
                "no pose has arrived yet, so the device's address is unknown: cannot send a wrench"
            )
        with self._send_lock:
            now_usec = max(0, int(self._clock.now() * 1e6))
            seq = self._wrench_seq
            frame = self._codec.encode_wrench(now_usec, force, torque, seq, latest.seq)
            try:
                sock.sendto(frame, address)
            except OSError as exc:
                raise HapticIOError(f"cannot send a wrench to {address}: {exc}") from exc
            self._wrench_seq = (seq + 1) % (1 << 32)
        with self._cond:
            self._counts["sent"] += 1
        return seq

    # -- the receive thread ---------------------------------------------------

    def _receive_loop(self) -> None:
        sock = self._socket
        assert sock is not None
        while not self._stop.is_set():
            try:
                data, sender = sock.recvfrom(_MAX_DATAGRAM)
            except socket.timeout:
                continue
            except (ConnectionRefusedError, ConnectionResetError):
                continue  # an ICMP error for an earlier send; the socket is fine
            except OSError as exc:
                if not self._stop.is_set():
                    logger.error("the haptic stream's socket failed: %s", exc)
                    with self._cond:
                        self._failure = exc
                        self._cond.notify_all()
                return
            if self._stop.is_set():
                return
            self._handle(data, sender[:2], self._clock.now())

    def _handle(self, data: bytes, sender: tuple, received: float) -> None:
        verdict = self._gate.check(data)
        pose = None
        if isinstance(verdict, Candidate):
            try:
                pose = self._to_pose(verdict.message, received)
                kind = None
            except MalformedMessage as exc:
                kind, detail = "malformed", exc
        else:
            kind, detail = verdict
        if kind is not None:
            _rx_logger.debug("dropped a datagram from %s (%s): %s", sender, kind, detail)
        with self._cond:
            if kind is None:
                kind = self._admit(pose, sender, received)
                if kind == "foreign":
                    pose = None
                else:
                    self._gate.commit(verdict)
                    if kind == "reordered":
                        pose = None
            self._counts[kind] += 1
            listeners = self._listeners if pose is not None else ()
            if self._threaded:  # without a receive thread nobody waits on the condition: they poll
                self._cond.notify_all()
        for callback in listeners:
            try:
                callback(pose)
            except Exception:
                logger.exception("a haptic stream listener raised")

    def _admit(self, pose: HapticPose, sender: tuple, received: float) -> str:
        """Pin, follow or refuse `sender`; sequence the pose (the lock is held)."""
        pinned = self._device_address
        if sender != pinned:
            silent = received - self._last_heard
            if pinned is not None and not silent > self.repin_timeout_s:
                _rx_logger.debug("dropped a pose from %s: the device at %s is alive", sender, pinned)
                return "foreign"
            if self._key is None and not is_loopback(sender[0]):
                return "foreign"  # pragma: no cover - a loopback socket hears loopback only
            if pinned is not None:
                logger.warning(
                    "the device at %s was silent for %.3g s: pinned %s instead", pinned, silent, sender
                )
                self._counts["repins"] += 1
            self._device_address = sender
            self._tracker.reset()
        self._last_heard = received
        skipped = self._tracker.update(pose.seq)
        if skipped is None:
            return "reordered"
        self._counts["lost"] += skipped
        self._latest = pose
        return "received"

    @staticmethod
    def _to_pose(message: Any, received: float) -> HapticPose:
        p, q = message.position, message.quaternion  # lists of Python floats (pymavlink's float32 unpacked)
        if not (all(map(math.isfinite, p)) and all(map(math.isfinite, q))):
            raise MalformedMessage(f"pose {message.seq} holds non-finite values")
        if not math.hypot(*q) > 1e-6:
            raise MalformedMessage(f"pose {message.seq} holds a zero quaternion")
        position = np.array(p, dtype=np.float64)
        quaternion = np.array(q, dtype=np.float64)
        position.setflags(write=False)
        quaternion.setflags(write=False)
        return HapticPose(
            time=message.time_usec * 1e-6,
            position=position,
            quaternion=quaternion,
            buttons=int(message.buttons),
            seq=int(message.seq),
            received=received,
        )

