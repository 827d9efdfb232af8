"""The F/T sensor on CAN as a live wrench source that ftkit finds by name.

``pyproject.toml`` declares :func:`open_wrench_source` in ftkit's entry-point
group ``ftkit.wrench_sources`` under the name ``can``, so that
:func:`ftkit.sources.open_wrench_source` (and ``ftkit-calibrate --can
INTERFACE:CHANNEL``) opens a sensor without ftkit importing ``devices`` or
python-can.
"""

from __future__ import annotations

import logging
from typing import Any

import can

from devices.ftcan._bus import echo_free
from devices.ftcan._codec import MAX_BASE_ID
from devices.ftcan._driver import FTSensor, Sample, SensorStats
from devices.ftcan._errors import SensorIOError, SensorTimeout
from ftkit.clock import Clock
from ftkit.validation import check_integer, check_positive

__all__ = ["CanWrenchSource", "open_wrench_source", "parse_can_address", "DEFAULT_TIMEOUT"]

logger = logging.getLogger(__name__)

#: Seconds each request may take when `timeout` is not given (FTSensor's default).
DEFAULT_TIMEOUT = 0.1
#: The longest `timeout` accepted (s): a sensor slower than this is not there.
MAX_TIMEOUT = 60.0


def parse_can_address(address: str) -> tuple[str, str]:
    """Split ``"INTERFACE:CHANNEL"`` into python-can's interface and channel names.

    The channel is everything after the first colon, so channels that hold
    colons themselves (a serial port's ``/dev/ttyUSB0@115200``, an address)
    pass unchanged.

    Parameters
    ----------
    address : str
        E.g. ``"socketcan:vcan0"``, ``"socketcan:can0"``, ``"virtual:test"``.

    Returns
    -------
    interface, channel : str

    Raises
    ------
    ValueError
        No colon, an empty interface or channel, or an interface python-can
        does not know (its ``can.interfaces.VALID_INTERFACES``).
    TypeError
        `address` is not a string.

    Examples
    --------
    >>> parse_can_address("socketcan:vcan0")
    ('socketcan', 'vcan0')
    >>> parse_can_address("vcan0")
    Traceback (most recent call last):
    ...
    ValueError: address must be INTERFACE:CHANNEL (e.g. socketcan:can0, virtual:test), got 'vcan0'
    """
    if not isinstance(address, str):
        raise TypeError(f"address must be a string INTERFACE:CHANNEL, got {address!r}")
    interface, sep, channel = address.partition(":")
    interface, channel = interface.strip(), channel.strip()
    if not sep or not interface or not channel:
        raise ValueError(
            f"address must be INTERFACE:CHANNEL (e.g. socketcan:can0, virtual:test), got {address!r}"
        )
    valid = can.interfaces.VALID_INTERFACES
    if interface not in valid:
        raise ValueError(
            f"address {address!r}: python-can has no interface {interface!r}; it has {', '.join(sorted(valid))}"
        )
    return interface, channel


class CanWrenchSource:
    """An :class:`FTSensor` with the bus it was opened on: a context-managed wrench source.

    Made by :func:`open_wrench_source`; unlike a bare :class:`FTSensor` it
    owns its bus, and :meth:`close` shuts both down.

    Attributes
    ----------
    address : str
        ``INTERFACE:CHANNEL`` as given.
    sensor : FTSensor
        The driver (its statistics, calibration, serial number).
    bus : can.BusABC
        The bus it owns.
    """

    def __init__(self, address: str, bus: can.BusABC, sensor: FTSensor) -> None:
        self.address = address
        self.bus = bus
        self.sensor = sensor
        self._closed = False

    @property
    def description(self) -> str:
        """One line naming the sensor: serial number, firmware, base identifier, bus."""
        s = self.sensor
        return f"F/T sensor {s.serial_number} (firmware {s.firmware}) at base id {s.base_id:#04x} on {self.address}"

    @property
    def stats(self) -> SensorStats:
        """The driver's counters (:attr:`FTSensor.stats`)."""
        return self.sensor.stats

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def read(self) -> Sample:
        """Poll the sensor once (:meth:`FTSensor.read`): a :class:`SensorTimeout` when it is silent."""
        return self.sensor.read()

    def close(self) -> None:
        """Close the driver and shut the bus down; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.sensor.close()
        finally:
            self.bus.shutdown()

    def __enter__(self) -> "CanWrenchSource":
        return self

    def __exit__(self, *exc_info: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<CanWrenchSource {self.address!r} {'closed' if self._closed else repr(self.sensor)}>"


def open_wrench_source(
    address: str,
    *,
    base_id: int = 0x20,
    timeout: float | None = None,
    clock: Clock | None = None,
    bitrate: int | None = None,
) -> CanWrenchSource:
    """Open the F/T sensor at `address` (``INTERFACE:CHANNEL``) as a wrench source.

    The plug-in behind ``ftkit.sources.open_wrench_source("can", address)``
    and ``ftkit-calibrate --can``: it parses the address, opens the
    python-can bus and an :class:`FTSensor` on it (which reads the node's
    identity and calibration), and returns both as one
    :class:`CanWrenchSource`.  Whatever fails, nothing stays open.

    Parameters
    ----------
    address : str
        ``INTERFACE:CHANNEL``, e.g. ``"socketcan:can0"`` (see
        :func:`parse_can_address`).
    base_id : int, default 0x20
        The node's 7-bit base identifier, 0 to 0x7F.
    timeout : float, optional
        Seconds each request may take (default 0.1, at most 60).
    clock : ftkit.clock.Clock, optional
        Stamps the samples (:mod:`ftkit.clock`; the wall clock by default).
    bitrate : int, optional
        For interfaces that set one (not virtual or socketcan, where the
        system sets it).

    Returns
    -------
    CanWrenchSource
        Open; a context manager that closes the driver and the bus.

    Raises
    ------
    ValueError, TypeError
        A malformed address, an unknown interface, `base_id` outside 0 to
        0x7F, a non-positive or too long `timeout`, a bad `bitrate`.
    SensorIOError
        The bus cannot be opened (no such device, no driver for the
        interface).
    SensorTimeout
        No node answers at `base_id` within `timeout`.
    SensorError
        The node answers with a configuration the driver refuses.

    Examples
    --------
    >>> import can
    >>> from devices.ftcan import SensorEmulator
    >>> node_bus = can.Bus(interface="virtual", channel="doc-source")
    >>> node = SensorEmulator(node_bus, lambda t: [0, 0, 5.0, 0, 0, 0], seed=0).start()
    >>> with open_wrench_source("virtual:doc-source", timeout=0.5) as source:
    ...     print(source.description, round(float(source.read().wrench[2]), 1))
    F/T sensor FT21435 (firmware 3.7.0) at base id 0x20 on virtual:doc-source 5.0
    >>> node.stop(); node_bus.shutdown()
    """
    interface, channel = parse_can_address(address)
    base_id = check_integer(base_id, "base_id", minimum=0)
    if base_id > MAX_BASE_ID:
        raise ValueError(f"base_id must be in [0, {MAX_BASE_ID:#x}], got {base_id:#x}")
    timeout = DEFAULT_TIMEOUT if timeout is None else check_positive(timeout, "timeout")
    if timeout > MAX_TIMEOUT:
        raise ValueError(f"timeout must be at most {MAX_TIMEOUT:g} s, got {timeout:g}")
    kwargs: dict[str, Any] = {}
    if bitrate is not None:
        kwargs["bitrate"] = check_integer(bitrate, "bitrate", minimum=1)
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ImportError, NotImplementedError) as exc:
        raise SensorIOError(f"cannot open {interface} channel {channel!r}: {exc}") from exc
    bus = echo_free(bus, interface, own=True)  # udp_multicast hands a sender its own frames back
    try:
        sensor = FTSensor(bus, base_id=base_id, timeout=timeout, clock=clock)
    except SensorTimeout as exc:
        bus.shutdown()
        raise SensorTimeout(f"no F/T sensor answers at base id {base_id:#04x} on {address}: {exc}") from exc
    except BaseException:
        bus.shutdown()
        raise
    logger.info("opened the F/T sensor %s at base id %#x on %s", sensor.serial_number, base_id, address)
    return CanWrenchSource(address, bus, sensor)
