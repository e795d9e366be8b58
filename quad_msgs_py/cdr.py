"""Peeks into serialised (CDR) messages without deserialising them.

Deserialising a message builds a Python object per field: for a trajectory that costs about
85 us per point here (a 150,000-point ``MultiDOFJointTrajectory`` took 12.8 s), time a node
would spend blind. Nodes that need only a header stamp read it from the bytes, and nodes
that need the whole message refuse oversized ones by their byte count first.
"""

from __future__ import annotations

import struct

__all__ = ["leading_stamp_ns"]


def leading_stamp_ns(data: bytes) -> int | None:
    """Nanoseconds of the stamp at the start of a CDR payload, None if it is not plausible.

    Every stamped message starts with ``std_msgs/Header``, whose first field is
    ``builtin_interfaces/Time`` (int32 sec, uint32 nanosec), right after the 4-byte
    encapsulation header (byte 1: little-endian flag).
    """
    if len(data) < 12 or data[0] != 0:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return int(sec) * 1_000_000_000 + int(nanosec)
