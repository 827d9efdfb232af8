"""The wrist F/T sensor on CAN: ATI's protocol (NETCANOEM, Schunk FTC), both ends.

- :class:`FTSensor`: the host driver, an :class:`ftkit.protocols.WrenchSource`
  (identity and calibration on open, gated on the firmware version;
  :meth:`~FTSensor.read` returning a :class:`Sample` stamped on the clock of
  :mod:`ftkit.clock`; a background poller with a ring buffer and listeners,
  software bias, reset and error handling);
- :class:`SensorEmulator`: an emulated node on any python-can bus, with the
  firmware versions the manual describes and fault injection
  (:class:`Faults`); ``python -m devices.ftcan.emulator`` runs one as its
  own process;
- :func:`open_wrench_source`: ``INTERFACE:CHANNEL`` -> bus + :class:`FTSensor` as one
  context-managed :class:`CanWrenchSource`, the plug-in that ftkit finds in its
  ``ftkit.wrench_sources`` entry-point group under the name ``can``
  (:mod:`ftkit.sources`, ``ftkit-calibrate --can``);
- :func:`echo_free`: python-can's ``udp_multicast`` bus (CAN between processes
  without a kernel module) as a CAN controller reads it, without the frames it
  sent (:class:`EchoFreeBus`), its frames kept on loopback;
- :func:`read_log`: wrench samples back from a ``can.Logger`` log;
- the frame codec (:func:`encode_request`, :func:`decode_reply`, ...), its
  enumerations and the byte-level table in ``PROTOCOL.md``;
- the errors: :class:`SensorError` and its subclasses, under
  :class:`DeviceError` and :class:`ftkit.errors.FtkitError`.
"""

from ftkit.lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        # driver
        "FTSensor": "devices.ftcan._driver",
        "Sample": "devices.ftcan._driver",
        "SensorStats": "devices.ftcan._driver",
        "FAULT_BITS": "devices.ftcan._driver",
        "is_fault": "devices.ftcan._driver",
        # emulated node
        "SensorEmulator": "devices.ftcan._emulator",
        "Faults": "devices.ftcan._emulator",
        "EmulatorStats": "devices.ftcan._emulator",
        "default_calibration": "devices.ftcan._emulator",
        "DEFAULT_FIRMWARE": "devices.ftcan._emulator",
        # live wrench source (the ftkit.wrench_sources plug-in "can")
        "open_wrench_source": "devices.ftcan._source",
        "parse_can_address": "devices.ftcan._source",
        "CanWrenchSource": "devices.ftcan._source",
        # a python-can bus as a CAN controller reads it (udp_multicast without its own frames)
        "EchoFreeBus": "devices.ftcan._bus",
        "echo_free": "devices.ftcan._bus",
        "send_on_loopback": "devices.ftcan._bus",
        # logs
        "read_log": "devices.ftcan._log",
        "LogSamples": "devices.ftcan._log",
        # codec
        "Opcode": "devices.ftcan._codec",
        "StatusFlags": "devices.ftcan._codec",
        "ForceUnit": "devices.ftcan._codec",
        "TorqueUnit": "devices.ftcan._codec",
        "FirmwareVersion": "devices.ftcan._codec",
        "Decoded": "devices.ftcan._codec",
        "REQUEST_LAYOUTS": "devices.ftcan._codec",
        "REPLY_LAYOUTS": "devices.ftcan._codec",
        "REPLY_OPCODES": "devices.ftcan._codec",
        "ACKNOWLEDGEMENTS": "devices.ftcan._codec",
        "COUNTS_AND_UNITS_FIRMWARE": "devices.ftcan._codec",
        "LEGACY_COUNTS_PER_UNIT": "devices.ftcan._codec",
        "make_id": "devices.ftcan._codec",
        "split_id": "devices.ftcan._codec",
        "encode_request": "devices.ftcan._codec",
        "decode_request": "devices.ftcan._codec",
        "encode_reply": "devices.ftcan._codec",
        "decode_reply": "devices.ftcan._codec",
        "encode_gauges": "devices.ftcan._codec",
        "decode_gauges": "devices.ftcan._codec",
        "encode_matrix_row": "devices.ftcan._codec",
        "decode_matrix_row": "devices.ftcan._codec",
        "si_calibration": "devices.ftcan._codec",
        "wire_matrix": "devices.ftcan._codec",
        # errors
        "DeviceError": "devices.errors",
        "SensorError": "devices.ftcan._errors",
        "SensorTimeout": "devices.ftcan._errors",
        "SensorIOError": "devices.ftcan._errors",
        "FrameError": "devices.ftcan._errors",
        "SensorSaturated": "devices.ftcan._errors",
    },
)
