"""What the hardware-in-the-loop tests need of a link, shared by their modules."""

from __future__ import annotations

import time

import can


def multicast_works(group: str) -> str | None:
    """Why python-can's ``udp_multicast`` interface cannot carry a test on `group` here, or None."""
    try:
        import msgpack  # noqa: F401
    except ImportError:
        return "python-can's udp_multicast interface needs msgpack (pip install -e '.[test]')"
    try:
        with can.Bus(interface="udp_multicast", channel=group) as a, \
                can.Bus(interface="udp_multicast", channel=group) as b:
            a.send(can.Message(arbitration_id=0x7F1, data=b"probe", is_extended_id=False))
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                msg = b.recv(0.2)
                if msg is not None and msg.arbitration_id == 0x7F1:
                    return None
    except (can.CanError, OSError) as exc:
        return f"udp_multicast on loopback fails here: {exc}"
    return "udp_multicast on loopback carries no frame here"
