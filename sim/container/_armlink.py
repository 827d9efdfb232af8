"""The simulated arm served to another process: a small authenticated UDP protocol on loopback.

When the container world runs in its own process (the sensor node's, :mod:`sim.container._node`), the
teleoperation host reaches the world's arm through :class:`RemoteArm`, an
:class:`ftkit.protocols.RobotArm` that talks to an :class:`ArmServer` beside the world.

Wire format: one UDP datagram per message, little-endian::

    magic b"FTAL" | version u8 | kind u8 | seq u64 | payload | tag (16 bytes)

``tag`` is the first 16 bytes of HMAC-SHA256 over everything before it, keyed with a key derived from
the signing key of a key file both ends load (:func:`devices.haptic.create_key_file`).  ``seq`` is the
sender's :func:`time.monotonic_ns`, which only grows on one machine: the server takes a command (every
request but ``state``) only when its ``seq`` is after every command it took before and after the
server's own start (a replayed or reordered datagram is dropped, and so is one recorded before a restart
of the server), and a ``state`` request only when its ``seq`` is after the server's start and after the
last ``state`` request it took from the same address: several clients may watch the arm (the operator's
device in a process of its own sees the world so), their requests crossing on the way, and a ``state``
request moves nothing (a replay of one from another address only has the state sent there).  The
client takes a reply only when it echoes its request's ``seq``.  Both ends bind loopback addresses only, and the
server drops a datagram from any other address.  A target is taken only when it is six finite joint
positions within the arm's joint limits.

============  =========  =====================================================  ===================
request       kind       payload                                                reply
============  =========  =====================================================  ===================
state         1          none                                                   state (129)
target        2          q: 6 f64 (rad)                                         none
hold, stop    3, 4       none                                                   ack (130)
enable        5          none                                                   ack
reset         6          ball (u, v): 2 f64                                     ack (value: origin)
clock         7          t: f64 (s)                                             ack (value: t)
============  =========  =====================================================  ===================

``state``: t (f64, clock seconds of the world's state), q and dq (6 f64 each), inside (u8: the ball is
in the box), the ball's centre in the sensor frame (3 f64), ``T_base_sensor``'s top three rows (12
f64), fault (u8 length and 63 bytes of UTF-8: the arm's error, or the refusal of the last target).
``ack``: status (u8: 0 done, 1 refused, e.g. a reset's ball outside ``[-1, 1]²``), value (f64), message (u8 length and 63 bytes).  Targets go
without a reply, as a real arm's stream of setpoints does; one the arm refuses shows as the state's
fault.

``clock``: lockstep across processes.  A node whose world runs on a clock the host sets (a server
given ``set_clock``) takes the host's time: ``t`` (not before the node's clock, finite) becomes the
node's clock time, and the next sensor request's reading and the arm's state are the world's at ``t``
(the world steps on them, as in one process).  The host sends it before each period's requests and
waits for its ack, so every target sent before it is taken first (one socket, one server thread, in
order).  A node on the wall clock refuses it.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import logging
import math
import select
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftkit.errors import FtkitError
from ftkit.protocols import JointState

__all__ = ["ArmServer", "RemoteArm", "ArmState", "ArmLinkError", "ArmLinkTimeout", "arm_link_key"]

logger = logging.getLogger(__name__)

MAGIC = b"FTAL"
VERSION = 1
STATE, TARGET, HOLD, STOP, ENABLE, RESET, CLOCK = 1, 2, 3, 4, 5, 6, 7
STATE_REPLY, ACK = 129, 130
_HEADER = struct.Struct("<4sBBQ")
_TAG = 16
_TEXT = 63
_STATE = struct.Struct(f"<d6d6dB3d12dB{_TEXT}s")
_ACK = struct.Struct(f"<BdB{_TEXT}s")
_Q = struct.Struct("<6d")
_UV = struct.Struct("<2d")
_T = struct.Struct("<d")
_PAYLOADS = {STATE: 0, TARGET: _Q.size, HOLD: 0, STOP: 0, ENABLE: 0, RESET: _UV.size, CLOCK: _T.size}
_MAX_DATAGRAM = 512
_WATCHERS = 16  # addresses whose last state request the server remembers


class ArmLinkError(FtkitError):
    """The arm across the link refused a command, or the link failed."""


class ArmLinkTimeout(ArmLinkError, TimeoutError):
    """The arm's server did not answer within the timeout (it is gone, or too slow)."""


def arm_link_key(signing: Any) -> bytes:
    """The arm link's HMAC key: derived from a signing key (a key file's path or a SigningKey).

    Derived, so that the same key file can serve the haptic stream's MAVLink signing and this link
    without one message ever being valid on the other.

    Examples
    --------
    >>> from devices.haptic import SigningKey
    >>> key = SigningKey(bytes(range(1, 33)))
    >>> len(arm_link_key(key)), arm_link_key(key) != key.secret
    (32, True)
    """
    from devices.haptic import SigningKey, load_key_file

    key = signing if isinstance(signing, SigningKey) else load_key_file(signing)
    return hmac.new(key.secret, b"ftkit sim.container arm link v1", hashlib.sha256).digest()


def _text(message: str) -> tuple[int, bytes]:
    raw = message.encode("utf-8", "replace")[:_TEXT]
    return len(raw), raw


def _untext(n: int, raw: bytes) -> str:
    return raw[:min(n, _TEXT)].decode("utf-8", "replace")


def _is_loopback(host: Any) -> bool:
    try:
        return isinstance(host, str) and ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_loopback(host: str, name: str) -> str:
    if not _is_loopback(host):
        raise ValueError(f"{name} must be a loopback address (the arm link is not meant for a network), got {host!r}")
    return host


def _check_port(port: Any, name: str, *, allow_zero: bool) -> int:
    if isinstance(port, bool) or not isinstance(port, (int, np.integer)) or not (0 if allow_zero else 1) <= port <= 65535:
        raise ValueError(f"{name} must be a UDP port, {0 if allow_zero else 1} to 65535, got {port!r}")
    return int(port)


class _Codec:
    """Frames and checks the link's datagrams with one key."""

    def __init__(self, key: bytes) -> None:
        if not isinstance(key, bytes) or len(key) < 16:
            raise ValueError("the arm link's key must be at least 16 bytes")
        self._key = key

    def pack(self, kind: int, seq: int, payload: bytes = b"") -> bytes:
        body = _HEADER.pack(MAGIC, VERSION, kind, seq) + payload
        return body + hmac.new(self._key, body, hashlib.sha256).digest()[:_TAG]

    def unpack(self, data: bytes) -> tuple[int, int, bytes] | None:
        """``(kind, seq, payload)``, or None for anything not well formed and well signed."""
        if len(data) < _HEADER.size + _TAG:
            return None
        body, tag = data[:-_TAG], data[-_TAG:]
        if not hmac.compare_digest(hmac.new(self._key, body, hashlib.sha256).digest()[:_TAG], tag):
            return None
        magic, version, kind, seq = _HEADER.unpack_from(body)
        if magic != MAGIC or version != VERSION:
            return None
        return kind, seq, body[_HEADER.size:]


@dataclass(frozen=True)
class ArmState:
    """One state reply: the arm's joints with their time, and what the operator sees of the world."""

    t: float
    q: np.ndarray
    dq: np.ndarray
    fault: str | None
    inside: bool
    ball: np.ndarray
    T_base_sensor: np.ndarray

    def joint_state(self) -> JointState:
        return JointState(self.q, timestamp=self.t, dq=self.dq, fault=self.fault)


class ArmServer:
    """Serves a :class:`~sim.container.SimArm` (and its world's ball) over the arm link, on its own thread.

    Parameters
    ----------
    arm : SimArm
        The arm; its ``link`` gives the world, the clock and the ball.
    key : bytes
        :func:`arm_link_key` of the key file both ends load.
    host : str, default "127.0.0.1"
        A loopback address to bind.
    port : int, default 0
        The UDP port (0: the system chooses; see :attr:`address`).
    set_clock : callable, optional
        ``set_clock(t)`` sets the world's clock to the host's time `t` (lockstep across processes; see
        the module's ``clock`` request); it raises ``ValueError`` for a time it refuses.  Without it the
        world keeps its own clock and ``clock`` requests are refused.

    Attributes
    ----------
    counts : dict
        Requests served by kind name, and ``rejected`` (not well formed, wrongly signed, or from an
        address that is not loopback), ``stale`` (a ``seq`` not after the last one taken, or from before
        the server started), ``refused`` (targets refused: not finite, outside the joint limits, or
        refused by the arm), ``errors`` (requests whose handling raised; nothing is answered).
    """

    def __init__(self, arm: Any, key: bytes, *, host: str = "127.0.0.1", port: int = 0,
                 set_clock: Any = None) -> None:
        if set_clock is not None and not callable(set_clock):
            raise TypeError(f"set_clock must be callable or None, got {type(set_clock).__name__}")
        self.arm = arm
        self._set_clock = set_clock
        self._codec = _Codec(key)
        _check_port(port, "port", allow_zero=True)
        self._sock = socket.socket(socket.AF_INET6 if ":" in _check_loopback(host, "host") else socket.AF_INET,
                                   socket.SOCK_DGRAM)
        self._sock.bind((host, int(port)))
        self._sock.settimeout(0.2)
        self._poller = select.poll()  # serve_waiting: whether anything waits
        self._poller.register(self._sock, select.POLLIN)
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        self.counts = {name: 0 for name in ("state", "target", "hold", "stop", "enable", "reset", "clock",
                                            "rejected", "stale", "refused", "errors")}
        # both ends read this machine's one monotonic clock: nothing signed before now is a live request
        self._start_seq = self._last_seq = time.monotonic_ns()
        self._last_state_seq: dict[tuple, int] = {}  # per watching address (a few: the oldest forgotten)
        self._refusal: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"ArmServer({self.address[1]})", daemon=True)

    def start(self) -> ArmServer:
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and close the socket (twice is safe)."""
        self._stop.set()
        self._sock.close()  # at once: a request sent from now on finds nobody (the thread sees it within 0.2 s)
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(2.0)

    def fileno(self) -> int:
        """The socket's descriptor, for a caller that waits on several (:meth:`serve_waiting`)."""
        return self._sock.fileno()

    def serve_waiting(self) -> int:
        """Serve every request waiting on the socket now, in the caller's thread (a server not started).

        For a node that serves its bus and its arm from one thread (no lock of the interpreter passed
        between two); returns the datagrams taken.
        """
        if self._thread.is_alive():
            raise ArmLinkError("serve_waiting() serves a server without its thread; this one was started")
        n = 0
        while not self._stop.is_set():
            if not self._poller.poll(0):
                return n
            try:
                data, sender = self._sock.recvfrom(_MAX_DATAGRAM)
            except OSError:  # socket.timeout included: nothing after all
                return n
            n += 1
            self._take(data, sender)
        return n

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, sender = self._sock.recvfrom(_MAX_DATAGRAM)
            except socket.timeout:
                continue
            except OSError:
                if not self._stop.is_set():
                    logger.exception("the arm server's socket failed")
                return
            if self._stop.is_set():
                return  # closed (or killed) while this one arrived: it is not obeyed
            self._take(data, sender)

    def _take(self, data: bytes, sender: tuple) -> None:
        """Handle one datagram and answer it."""
        try:
            reply = self._handle(data, sender)
        except Exception:  # noqa: BLE001 - a request the world cannot take never ends the server
            self.counts["errors"] += 1
            logger.exception("the arm server could not serve a request")
            return
        if reply is not None:
            try:
                self._sock.sendto(reply, sender)
            except OSError as exc:
                logger.debug("cannot answer %s: %s", sender, exc)

    def _handle(self, data: bytes, sender: tuple) -> bytes | None:
        msg = None if not _is_loopback(sender[0]) else self._codec.unpack(data)
        if msg is None or msg[0] not in _PAYLOADS or len(msg[2]) != _PAYLOADS[msg[0]]:
            self.counts["rejected"] += 1
            return None
        kind, seq, payload = msg
        if kind == STATE:
            watcher = tuple(sender[:2])
            if seq <= self._last_state_seq.get(watcher, self._start_seq):
                self.counts["stale"] += 1
                return None
            self._last_state_seq.pop(watcher, None)
            self._last_state_seq[watcher] = seq
            if len(self._last_state_seq) > _WATCHERS:
                del self._last_state_seq[next(iter(self._last_state_seq))]  # the one silent the longest
        elif seq <= self._last_seq:
            self.counts["stale"] += 1
            return None
        else:
            self._last_seq = seq
        arm = self.arm
        if kind == STATE:
            self.counts["state"] += 1
            return self._codec.pack(STATE_REPLY, seq, self._state())
        if kind == TARGET:
            self.counts["target"] += 1
            q = np.array(_Q.unpack(payload))
            try:
                if not np.all(np.isfinite(q)) or not arm.link.world.robot.within_limits(q):
                    raise ValueError(f"not finite or off the joint limits: {np.round(q, 3).tolist()}")
                arm.send_joint_target(q)
                self._refusal = None
            except (FtkitError, ValueError) as exc:
                self.counts["refused"] += 1
                self._refusal = f"target refused: {exc}"
            return None
        status, value, message = 0, math.nan, ""
        if kind == RESET:
            self.counts["reset"] += 1
            from sim.container._world import HOME_Q

            link = arm.link
            value = link.clock.now()
            try:
                link.reset(HOME_Q, ball_uv=_UV.unpack(payload), origin=value)
                arm.enable()
                self._refusal = None
            except (FtkitError, ValueError) as exc:  # the refusal goes back to the client
                status, value, message = 1, math.nan, f"reset refused: {exc}"
        elif kind == CLOCK:
            self.counts["clock"] += 1
            (value,) = _T.unpack(payload)
            if self._set_clock is None:
                status, message = 1, "this node keeps its own clock (the wall clock): no lockstep"
            else:
                try:
                    self._set_clock(value)
                except ValueError as exc:
                    status, message = 1, f"clock refused: {exc}"
        else:
            name = {HOLD: "hold", STOP: "stop", ENABLE: "enable"}[kind]
            self.counts[name] += 1
            try:
                getattr(arm, name)()
                if kind == ENABLE:
                    self._refusal = None
            except Exception as exc:  # noqa: BLE001 - the refusal goes back to the client
                status, message = 1, f"{name}() raised {exc!r}"
        return self._codec.pack(ACK, seq, _ACK.pack(status, value, *_text(message)))

    def _state(self) -> bytes:
        arm, link = self.arm, self.arm.link
        with link.lock:
            js = arm.joint_state()
            inside, ball = link.ball()
            T = link.sensor_pose()
        fault = js.fault or self._refusal or ""
        n, text = _text(str(fault))
        return _STATE.pack(float(js.timestamp), *np.asarray(js.q, float), *np.asarray(js.dq, float), int(bool(inside)),
                           *np.asarray(ball, float), *T[:3, :4].ravel(), n, text)


class RemoteArm:
    """The world's arm across the arm link: an :class:`ftkit.protocols.RobotArm` for :class:`ftkit.teleop.TeleopLoop`.

    Every request but a target waits for its reply for at most `timeout` (real seconds) and raises
    :class:`ArmLinkTimeout` without one: an arm that cannot be reached stops the loop (its ``ARM_ERROR``).
    Each state is kept (:attr:`latest`), for what the operator sees of the world between reads.

    Parameters
    ----------
    address : tuple of (str, int)
        The server's address (loopback).
    key : bytes
        :func:`arm_link_key` of the key file both ends load.
    timeout : float, default 0.05
        Seconds a request may wait for its reply.
    prefetch : float, optional
        Ask for the next state as each one is taken (see Notes), and take it when it is at most this
        many seconds old (else ask afresh); None (the default) asks at each read and waits.

    Attributes
    ----------
    latest : ArmState or None
        The last state taken.
    timeouts : int
        Requests left unanswered.
    prefetched : int
        States taken from a request sent ahead (`prefetch`).

    Notes
    -----
    **Prefetch.** A loop that reads the joints once per sensor period pays the link's round trip, two
    wake-ups of a process on a loaded machine, on its force path between the sample and the rendering.
    With `prefetch` the request for the next read goes as this one's state is taken, the reply waits in
    the socket, and the next read takes it at once: the joints then come from up to `prefetch`
    seconds before the read, stamped with their own time (the state's ``t``), which the conditioner
    checks against the sample's.  An unanswered request times out as any other (the node is gone).

    Examples
    --------
    >>> from devices.haptic import SigningKey
    >>> from ftkit.clock import SimulatedClock
    >>> from sim.container import ContainerWorld, SimArm, WorldLink
    >>> key = arm_link_key(SigningKey.generate())
    >>> server = ArmServer(SimArm(WorldLink(ContainerWorld(), SimulatedClock())), key).start()
    >>> arm = RemoteArm(server.address, key, timeout=2.0)
    >>> origin = arm.reset((0.0, 0.0))
    >>> arm.joint_state().q.round(3).tolist() == server.arm.link.world.q.round(3).tolist()
    True
    >>> arm.close(); server.close()
    """

    def __init__(self, address: tuple[str, int], key: bytes, *, timeout: float = 0.05,
                 prefetch: float | None = None) -> None:
        from ftkit.validation import check_positive

        self.prefetch = None if prefetch is None else check_positive(prefetch, "prefetch")
        host, port = address
        _check_loopback(host, "address")
        _check_port(port, "address's port", allow_zero=False)
        self.address = (host, int(port))
        self.timeout = check_positive(timeout, "timeout")
        self._codec = _Codec(key)
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, 0))
        self._lock = threading.Lock()
        self._last_seq = 0
        self.latest: ArmState | None = None
        self.timeouts = 0
        self.prefetched = 0
        self._ahead: tuple[int, float] | None = None  # (seq, monotonic time sent) of the state request sent ahead
        self._early: bytes | None = None  # its reply's payload, when it came during another request

    def _seq(self) -> int:
        seq = max(time.monotonic_ns(), self._last_seq + 1)
        self._last_seq = seq
        return seq

    def _send(self, kind: int, payload: bytes = b"") -> int:
        seq = self._seq()
        try:
            self._sock.sendto(self._codec.pack(kind, seq, payload), self.address)
        except OSError as exc:
            raise ArmLinkError(f"cannot reach the arm at {self.address[0]}:{self.address[1]}: {exc}") from exc
        return seq

    def _request(self, kind: int, payload: bytes = b"", *, expect: int) -> bytes:
        with self._lock:
            return self._await(self._send(kind, payload), expect)

    def _await(self, seq: int, expect: int) -> bytes:
        """The payload of the reply to request `seq` (of kind `expect`), within :attr:`timeout` from now."""
        if self._early is not None and self._ahead is not None and seq == self._ahead[0]:
            payload, self._early = self._early, None
            return payload
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.timeouts += 1
                raise ArmLinkTimeout(f"the arm at {self.address[0]}:{self.address[1]} did not answer within "
                                     f"{self.timeout:g} s")
            self._sock.settimeout(remaining)
            try:
                data, sender = self._sock.recvfrom(_MAX_DATAGRAM)
            except socket.timeout:
                continue
            except (ConnectionRefusedError, ConnectionResetError):
                continue  # an ICMP error: the server is not (or no longer) there; the deadline decides
            except OSError as exc:
                raise ArmLinkError(f"the arm link failed: {exc}") from exc
            msg = self._codec.unpack(data) if sender[:2] == self.address else None
            if msg is not None and msg[1] == seq and msg[0] == expect:
                return msg[2]  # anything else: a late reply to an earlier request, or not the server's
            if msg is not None and self._ahead is not None and msg[1] == self._ahead[0] and msg[0] == STATE_REPLY:
                self._early = msg[2]  # the state asked for ahead: the next read's

    def state(self) -> ArmState:
        """The arm's state now (and :attr:`latest`); with `prefetch`, the one asked for ahead if it is fresh."""
        if self.prefetch is None:
            payload = self._request(STATE, expect=STATE_REPLY)
        else:
            with self._lock:
                ahead = self._ahead
                if ahead is None or time.monotonic() - ahead[1] > self.prefetch:
                    self._ahead, self._early = None, None  # none asked for, or too old: ask now
                    payload = self._await(self._send(STATE), STATE_REPLY)
                else:
                    try:
                        payload = self._await(ahead[0], STATE_REPLY)
                    finally:
                        self._ahead = None
                    self.prefetched += 1
                self._ahead = (self._send(STATE), time.monotonic())  # the next read's
        if len(payload) != _STATE.size:
            raise ArmLinkError(f"a state reply of {len(payload)} bytes, not {_STATE.size}")
        v = _STATE.unpack(payload)
        T = np.eye(4)
        T[:3, :4] = np.array(v[17:29]).reshape(3, 4)
        fault = _untext(v[29], v[30]) or None
        state = ArmState(v[0], np.array(v[1:7]), np.array(v[7:13]), fault, bool(v[13]), np.array(v[14:17]), T)
        self.latest = state
        return state

    def _ack(self, kind: int, payload: bytes = b"") -> float:
        status, value, n, text = _ACK.unpack(self._request(kind, payload, expect=ACK))
        if status:
            raise ArmLinkError(_untext(n, text))
        return value

    # ftkit.protocols.RobotArm
    def joint_state(self) -> JointState:
        return self.state().joint_state()

    def send_joint_target(self, q: Any) -> None:
        target = np.asarray(q, dtype=np.float64)
        if target.shape != (6,) or not np.all(np.isfinite(target)):
            raise ValueError(f"q must be six finite joint positions, got {np.asarray(q).tolist()!r:.80}")
        with self._lock:
            self._send(TARGET, _Q.pack(*target))

    def hold(self) -> None:
        self._ack(HOLD)

    def stop(self) -> None:
        self._ack(STOP)

    def enable(self) -> None:
        self._ack(ENABLE)

    def reset(self, ball_uv: Any) -> float:
        """Reset the world (the arm at home, the ball at `ball_uv`); return the clock time of its zero."""
        u, v = (float(x) for x in ball_uv)
        return self._ack(RESET, _UV.pack(u, v))

    def set_clock(self, t: float) -> None:
        """Set the node's clock to the host's time `t` and wait for the ack (lockstep; see the module notes).

        Raises
        ------
        ValueError
            `t` is not finite.
        ArmLinkError
            The node refused it (it keeps the wall clock, or `t` is before its clock).
        ArmLinkTimeout
            The node did not answer within :attr:`timeout`.
        """
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        self._ack(CLOCK, _T.pack(t))

    def close(self) -> None:
        self._sock.close()
