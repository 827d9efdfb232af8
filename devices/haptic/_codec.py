"""Packing and parsing the haptic dialect's messages, one MAVLink 2 frame per datagram.

The messages are those of the module that pymavlink's ``mavgen`` generates
from ``ftkit_haptic.xml`` (see :mod:`devices.haptic._dialect`): their
classes, layouts and CRC extras.  Their frames are packed and parsed here
directly, byte for byte as pymavlink packs and parses them (its
``MAVLink_message._pack``, ``sign_packet`` and ``MAVLink.decode``, against
which the tests check them), without pymavlink's per-frame objects and
generic loops; any frame that path does not take (another id, a failed CRC,
an overlong payload) goes to pymavlink's ``decode`` and its errors.  This
module adds the checks that a datagram transport needs (exactly one
whole frame per datagram, MAVLink 2 only, no unknown flags or ids) and the
range checks that turn pymavlink's ``struct`` errors into messages that name
the parameter.  A codec given a :class:`SigningKey` signs every frame it
packs with MAVLink 2 signing (the secret, link id and timestamp held in
pymavlink's ``MAVLink.signing``); checking the signatures of what
arrives is :class:`devices.haptic._auth.Gate`'s job.
"""

from __future__ import annotations

import hashlib
import struct
import threading
import time
from types import ModuleType
from typing import Any, Callable, NamedTuple

import numpy as np

from devices.haptic._errors import MalformedMessage
from devices.haptic._keyfile import SigningKey
from ftkit.validation import check_array, check_integer

__all__ = [
    "HapticCodec",
    "DEVICE_SYSTEM_ID",
    "DEVICE_COMPONENT_ID",
    "HOST_SYSTEM_ID",
    "HOST_COMPONENT_ID",
    "SIGNATURE_LEN",
    "signing_time_now",
]

#: MAVLink ids of the device end (system 1, component MAV_COMP_ID_USER1).
DEVICE_SYSTEM_ID = 1
DEVICE_COMPONENT_ID = 25
#: MAVLink ids of the host end (system 255, as ground stations, component MAV_COMP_ID_USER2).
HOST_SYSTEM_ID = 255
HOST_COMPONENT_ID = 26

_MARKER_V2 = 0xFD
_HEADER_LEN = 10
_CRC_LEN = 2
#: Bytes of a MAVLink 2 signature block: link id, 48-bit timestamp, 6-byte signature.
SIGNATURE_LEN = 13
_SIGNATURE_LEN = SIGNATURE_LEN
_IFLAG_SIGNED = 0x01
_UINT32 = 1 << 32
_UINT64 = 1 << 64
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_FLOAT32 = struct.Struct("<f")
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC16 = struct.Struct("<H")
_LINK_TIMESTAMP = struct.Struct("<BQ")


class _Layout(NamedTuple):
    """What packing and parsing one message of the dialect directly needs (taken from its mavgen class)."""

    cls: type
    msgid: int
    crc_extra: bytes
    unpacker: struct.Struct
    spans: tuple[tuple[int, int], ...]  # (first value, count) of each field, in the constructor's order


def _crc16(dialect: Any) -> Callable[[bytes], int]:
    """The dialect's CRC-16/MCRF4XX of a whole buffer: its fastcrc function when it has one, else its x25crc."""
    fast = getattr(dialect, "mcrf4xx", None)
    if callable(fast) and getattr(dialect, "x25crc", None) is getattr(dialect, "_x25crc_fast", object()):
        return lambda buf: fast(buf, 0xFFFF)
    x25crc = dialect.x25crc
    return lambda buf: x25crc(buf).crc


def _layout(cls: Any) -> _Layout | None:
    """The direct layout of mavgen class `cls`, or None when it needs pymavlink's generic path.

    That path stays for fields that mavgen reorders on the wire or strings
    (none in this dialect today); the direct one is checked against
    pymavlink's own packing and parsing in the tests.
    """
    try:
        orders, lengths, unpacker = list(cls.orders), list(cls.lengths), cls.unpacker
        msgid, crc_extra = int(cls.id), int(cls.crc_extra)
    except (AttributeError, TypeError, ValueError):
        return None
    if orders != list(range(len(lengths))) or "s" in unpacker.format or len(cls.fieldnames) != len(lengths):
        return None
    spans, first = [], 0
    for count in lengths:
        spans.append((first, count))
        first += count
    if first != len(unpacker.unpack(bytes(unpacker.size))):
        return None
    return _Layout(cls, msgid, bytes([crc_extra]), unpacker, tuple(spans))


#: MAVLink 2 signing timestamps count 10 µs units since 2015-01-01 00:00 UTC.
SIGNING_EPOCH_S = 1420070400
SIGNING_UNITS_PER_S = 100_000


def signing_time_now() -> int:
    """The MAVLink 2 signing timestamp for now: 10 µs units since 2015-01-01 UTC.

    The one place where the haptic stream reads the real-time clock
    (:func:`time.time_ns`): MAVLink 2 defines the signing timestamp so, and
    replay protection across restarts needs a time that survives them.  It
    never enters a ftkit timestamp (those come from :mod:`ftkit.clock`).
    """
    return max(0, time.time_ns() // (1_000_000_000 // SIGNING_UNITS_PER_S) - SIGNING_EPOCH_S * SIGNING_UNITS_PER_S)


def _uint(value: Any, name: str, bound: int) -> int:
    if type(value) is int and 0 <= value < bound:  # the hot path: a plain int in range
        return value
    out = check_integer(value, name, minimum=0)
    if out >= bound:
        raise ValueError(f"{name} must be below 2**{bound.bit_length() - 1}, got {out}")
    return out


def _float32s(value: Any, name: str, size: int) -> list[float]:
    """Return `value` as `size` Python floats that float32 can hold (NaN and inf pass)."""
    floats = None
    if isinstance(value, np.ndarray) and value.shape == (size,) and value.dtype.kind in "fiu":
        floats = value.astype(np.float64).tolist()  # the fast paths: a 1-D array, a flat sequence
    elif not isinstance(value, (str, bytes, np.ndarray)):
        try:
            floats = [float(x) for x in value]
        except (TypeError, ValueError):
            pass
    if floats is None or len(floats) != size:
        floats = check_array(value, name, shape=(size,), finite=False).tolist()
    for index, x in enumerate(floats):
        if (x > _FLOAT32_MAX or x < -_FLOAT32_MAX) and x - x == 0.0:  # finite and large
            try:
                _FLOAT32.pack(x)  # within half an ulp of the largest float32 it rounds down
            except OverflowError:
                raise ValueError(
                    f"{name} must be representable as float32 (|x| <= {_FLOAT32_MAX:.7g}), "
                    f"got {x!r} at index {index}"
                ) from None
    return floats


def check_ids(system_id: Any, component_id: Any, *, prefix: str = "") -> tuple[int, int]:
    """Return a MAVLink (system id 1-255, component id 0-255) pair, or raise naming `prefix` + the id."""
    system_id = check_integer(system_id, f"{prefix}system_id", minimum=1)
    if system_id > 255:
        raise ValueError(f"{prefix}system_id must be at most 255, got {system_id}")
    component_id = check_integer(component_id, f"{prefix}component_id", minimum=0)
    if component_id > 255:
        raise ValueError(f"{prefix}component_id must be at most 255, got {component_id}")
    return system_id, component_id


class SequenceTracker:
    """Count the gaps and late arrivals of a 32-bit wrapping sequence number.

    A number ahead of the last one (modulo ``2**32``, by less than ``2**31``)
    is accepted and the numbers skipped are counted lost; any other number
    (a duplicate, or one behind) is late and is not accepted.
    """

    __slots__ = ("last",)

    def __init__(self) -> None:
        self.last: int | None = None

    def reset(self) -> None:
        """Forget the last number: the next one starts a new sequence."""
        self.last = None

    def update(self, seq: int) -> int | None:
        """Return how many numbers were skipped before `seq`, or None when it is late."""
        if self.last is None:
            self.last = seq
            return 0
        ahead = (seq - self.last) % _UINT32
        if ahead == 0 or ahead >= _UINT32 // 2:
            return None
        self.last = seq
        return ahead - 1


class HapticCodec:
    """Pack and parse the messages of the ftkit haptic dialect (MAVLink 2).

    Parameters
    ----------
    system_id : int
        The MAVLink system id written into every frame this codec packs, 1-255.
    component_id : int
        The MAVLink component id written into every frame, 0-255.
    dialect : module, optional
        The module generated from the dialect; default :func:`load_dialect`'s.
    signing : SigningKey, optional
        Sign every frame packed (MAVLink 2 signing: pymavlink's
        ``MAVLink.signing`` with this secret); default unsigned frames.
    link_id : int, default 0
        The signature's link id, 0-255 (with the ids, it names the stream
        whose timestamps a receiver checks).

    Attributes
    ----------
    dialect : module
        The generated module (message classes, ids, CRC extras).
    pose_id, wrench_id : int
        The message ids of ``HAPTIC_POSE`` (50600) and ``HAPTIC_WRENCH`` (50601).

    See Also
    --------
    HapticStream, HapticEmulator : The two ends, which own a codec each.

    Notes
    -----
    A frame is ``0xFD, len, incompat_flags, compat_flags, seq8, sysid,
    compid, msgid (24 bits, little-endian), payload[len], CRC-16/MCRF4XX``;
    the CRC covers everything after the marker followed by the message's
    CRC_EXTRA byte.  MAVLink 2 strips the payload's trailing zero bytes, so a
    frame is at most 12 + 44 bytes (``HAPTIC_POSE``) or 12 + 40 bytes
    (``HAPTIC_WRENCH``).  The 8-bit header ``seq8`` counts this codec's frames;
    the messages' own 32-bit ``seq`` fields are what the ends track.

    Quaternions are ordered w, x, y, z on the wire.

    A signed frame has the incompatibility flag 0x01 and 13 more bytes: the
    link id, a 48-bit timestamp (10 µs units since 2015-01-01 UTC; each frame
    at least one more than the previous and never behind
    :func:`signing_time_now`) and the first 6 bytes of SHA-256 over the
    secret followed by the frame up to the signature.

    Examples
    --------
    >>> codec = HapticCodec(system_id=1, component_id=25)
    >>> frame = codec.encode_pose(10, [0.1, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], 0b1, 7)
    >>> message = codec.decode(frame)
    >>> message.get_type(), message.seq, message.quaternion
    ('HAPTIC_POSE', 7, [1.0, 0.0, 0.0, 0.0])
    """

    def __init__(
        self,
        *,
        system_id: int,
        component_id: int,
        dialect: ModuleType | None = None,
        signing: SigningKey | None = None,
        link_id: int = 0,
    ) -> None:
        system_id, component_id = check_ids(system_id, component_id)
        if signing is not None and not isinstance(signing, SigningKey):
            raise TypeError(f"signing must be a SigningKey or None, got {type(signing).__name__}")
        link_id = check_integer(link_id, "link_id", minimum=0)
        if link_id > 255:
            raise ValueError(f"link_id must be at most 255, got {link_id}")
        if dialect is None:
            from devices.haptic._dialect import load_dialect

            dialect = load_dialect()
        self.dialect = dialect
        self.pose_id = int(dialect.MAVLINK_MSG_ID_HAPTIC_POSE)
        self.wrench_id = int(dialect.MAVLINK_MSG_ID_HAPTIC_WRENCH)
        self._mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        # Decoding on an object of its own that holds no key: pymavlink checks no
        # signature there (the ends' Gate does), and packing and parsing share no state.
        self._rx = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._signing = signing
        # Frames of the dialect's messages are packed and parsed here directly, as pymavlink's
        # MAVLink_message._pack / sign_packet and MAVLink.decode do (the tests compare the bytes and
        # the fields with pymavlink's), without its per-frame header objects and generic field loops;
        # anything irregular goes through pymavlink.
        direct = str(getattr(dialect, "WIRE_PROTOCOL_VERSION", "")) == "2.0" and hasattr(dialect, "x25crc")
        layouts = [_layout(cls) for cls in getattr(dialect, "mavlink_map", {}).values()] if direct else []
        self._layouts = {layout.msgid: layout for layout in layouts if layout is not None}
        self._pose_layout = self._layouts.get(self.pose_id)
        self._wrench_layout = self._layouts.get(self.wrench_id)
        self._crc = _crc16(dialect)
        self._keyed = None if signing is None else hashlib.sha256(signing.secret)
        if signing is not None:
            self._mav.signing.secret_key = signing.secret
            self._mav.signing.link_id = link_id
            self._mav.signing.sign_outgoing = True
            self._mav.signing.timestamp = signing_time_now()
        self._lock = threading.Lock()

    @property
    def signed(self) -> bool:
        """Whether this codec signs the frames it packs."""
        return self._signing is not None

    @property
    def signing_timestamp(self) -> int:
        """The signing timestamp the next frame will carry at least (0 when unsigned)."""
        return int(self._mav.signing.timestamp) if self._signing is not None else 0

    def observe_timestamp(self, timestamp: int) -> None:
        """Move this end's signing timestamp up to an accepted frame's, as MAVLink 2 asks."""
        if self._signing is not None:
            with self._lock:
                if timestamp > self._mav.signing.timestamp:
                    self._mav.signing.timestamp = timestamp

    @property
    def system_id(self) -> int:
        """The system id written into packed frames."""
        return int(self._mav.srcSystem)

    @property
    def component_id(self) -> int:
        """The component id written into packed frames."""
        return int(self._mav.srcComponent)

    def _pack(self, message: Any) -> bytes:
        with self._lock:
            self._catch_up()
            frame = message.pack(self._mav)
            self._mav.seq = (self._mav.seq + 1) % 256
        return frame

    def _catch_up(self) -> None:
        if self._signing is not None:
            # Never behind the real-time clock, so that a receiver that restarted
            # (whose own timestamp starts there) takes this stream as current.
            now = signing_time_now()
            if now > self._mav.signing.timestamp:
                self._mav.signing.timestamp = now

    def _frame(self, layout: _Layout, payload: bytes) -> bytes:
        """One frame of `payload` (packed by `layout`), as pymavlink's ``MAVLink_message.pack`` makes it."""
        body = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 strips trailing zeros, keeping one byte
        mav = self._mav
        signed = self._signing is not None
        msgid = layout.msgid
        with self._lock:
            frame = bytearray(_HEADER_V2.pack(_MARKER_V2, len(body), _IFLAG_SIGNED if signed else 0, 0, mav.seq,
                                              mav.srcSystem, mav.srcComponent, msgid & 0xFFFF, msgid >> 16))
            frame += body
            frame += _CRC16.pack(self._crc(bytes(frame[1:]) + layout.crc_extra))
            if signed:
                signing = mav.signing
                now = signing_time_now()  # _catch_up: never behind the real-time clock
                if now > signing.timestamp:
                    signing.timestamp = now
                frame += _LINK_TIMESTAMP.pack(signing.link_id, signing.timestamp)[:7]
                digest = self._keyed.copy()
                digest.update(frame)
                frame += digest.digest()[:6]
                signing.timestamp += 1
            mav.seq = (mav.seq + 1) % 256
        return bytes(frame)

    def encode_pose(
        self,
        time_usec: int,
        position: Any,
        quaternion: Any,
        buttons: int,
        seq: int,
    ) -> bytes:
        """Return one ``HAPTIC_POSE`` frame.

        Parameters
        ----------
        time_usec : int
            Device time, microseconds, ``0 <= time_usec < 2**64``.
        position : array_like, shape (3,)
            Handle position in the device frame (m), float32 range.
        quaternion : array_like, shape (4,)
            Handle orientation, ordered w, x, y, z, float32 range.
        buttons : int
            Button bits, ``0 <= buttons < 2**32``.
        seq : int
            Pose counter, ``0 <= seq < 2**32``.

        Returns
        -------
        bytes
            The frame, ready to be sent as one datagram.

        Raises
        ------
        ValueError, TypeError
            A field out of its range or of the wrong shape or type.
        """
        fields = (
            _uint(time_usec, "time_usec", _UINT64),
            _float32s(position, "position", 3),
            _float32s(quaternion, "quaternion", 4),
            _uint(buttons, "buttons", _UINT32),
            _uint(seq, "seq", _UINT32),
        )
        layout = self._pose_layout
        if layout is not None:
            return self._frame(layout, layout.unpacker.pack(fields[0], *fields[1], *fields[2], fields[3], fields[4]))
        return self._pack(self.dialect.MAVLink_haptic_pose_message(*fields))

    def encode_wrench(
        self,
        time_usec: int,
        force: Any,
        torque: Any,
        seq: int,
        pose_seq: int,
    ) -> bytes:
        """Return one ``HAPTIC_WRENCH`` frame.

        Parameters
        ----------
        time_usec : int
            Host time, microseconds, ``0 <= time_usec < 2**64``.
        force : array_like, shape (3,)
            Force to render (N), float32 range (NaN and inf are packed as they are).
        torque : array_like, shape (3,)
            Torque to render (N·m), float32 range.
        seq : int
            Wrench counter, ``0 <= seq < 2**32``.
        pose_seq : int
            The seq of the pose this wrench answers, ``0 <= pose_seq < 2**32``.

        Returns
        -------
        bytes
            The frame, ready to be sent as one datagram.

        Raises
        ------
        ValueError, TypeError
            A field out of its range or of the wrong shape or type.
        """
        fields = (
            _uint(time_usec, "time_usec", _UINT64),
            _float32s(force, "force", 3),
            _float32s(torque, "torque", 3),
            _uint(seq, "seq", _UINT32),
            _uint(pose_seq, "pose_seq", _UINT32),
        )
        layout = self._wrench_layout
        if layout is not None:
            return self._frame(layout, layout.unpacker.pack(fields[0], *fields[1], *fields[2], fields[3], fields[4]))
        return self._pack(self.dialect.MAVLink_haptic_wrench_message(*fields))

    def decode(self, datagram: bytes | bytearray | memoryview) -> Any:
        """Parse one datagram that must hold exactly one frame of this dialect.

        Parameters
        ----------
        datagram : bytes-like
            The datagram as received.

        Returns
        -------
        MAVLink_message
            pymavlink's message object: the fields as attributes
            (``position``, ``quaternion`` as lists; w, x, y, z), the sender
            from ``get_srcSystem()`` / ``get_srcComponent()``, the type from
            ``get_type()``.

        Raises
        ------
        MalformedMessage
            The datagram is not one whole MAVLink 2 frame (too short, another
            marker or MAVLink 1, unknown incompatibility flags, trailing or
            missing bytes), fails its CRC, or has an id this dialect lacks.
        """
        data = bytearray(datagram)
        size = len(data)
        if size < _HEADER_LEN + _CRC_LEN:
            raise MalformedMessage(f"a datagram of {size} bytes is shorter than any MAVLink 2 frame")
        if data[0] != _MARKER_V2:
            raise MalformedMessage(
                f"the datagram starts with 0x{data[0]:02x}, not the MAVLink 2 marker 0xfd"
            )
        flags = data[2]
        if flags & ~_IFLAG_SIGNED:
            raise MalformedMessage(f"the frame has unknown incompatibility flags 0x{flags:02x}")
        expected = _HEADER_LEN + data[1] + _CRC_LEN + (_SIGNATURE_LEN if flags & _IFLAG_SIGNED else 0)
        if size != expected:
            raise MalformedMessage(
                f"the datagram holds {size} bytes but its frame header announces {expected}"
            )
        message = self._parse(data, flags)
        if message is not None:
            return message
        try:
            message = self._rx.decode(data)
        except self.dialect.MAVError as exc:
            raise MalformedMessage(exc.message) from exc
        if isinstance(message, self.dialect.MAVLink_unknown):
            raise MalformedMessage(f"message id {message.get_msgId()} is not in the ftkit haptic dialect")
        return message

    def _parse(self, data: bytearray, flags: int) -> Any:
        """A whole frame (length checked) of one of the dialect's messages, parsed as pymavlink's
        ``MAVLink.decode`` parses it on a MAVLink object without a key; None for pymavlink to parse
        (another id, a CRC that fails, a payload longer than the message: its errors name them)."""
        msgid = data[7] | data[8] << 8 | data[9] << 16
        layout = self._layouts.get(msgid)
        if layout is None:
            return None
        n = data[1]
        end = _HEADER_LEN + n
        size = layout.unpacker.size
        crc = data[end] | data[end + 1] << 8
        if n > size or crc != self._crc(bytes(data[1:end]) + layout.crc_extra):
            return None
        values = layout.unpacker.unpack(bytes(data[_HEADER_LEN:end]) + bytes(size - n))
        message = layout.cls(*[values[i] if count == 1 else list(values[i : i + count]) for i, count in layout.spans])
        message._signed = False  # pymavlink's verdict without a key; the ends' Gate checks signatures
        message._msgbuf = data
        message._payload = data[6:end]
        message._crc = crc
        message._header = self.dialect.MAVLink_header(msgid, flags, data[3], n, data[4], data[5], data[6])
        return message
