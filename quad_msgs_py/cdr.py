"""Peeks into serialised (CDR) messages without deserialising them.

Deserialising a message builds a Python object per field: for a trajectory that costs about
85 us per point here (a 150,000-point ``MultiDOFJointTrajectory`` took 12.8 s), time a node
would spend blind. Nodes that need only a header stamp read it from the bytes, and nodes
that need the whole message refuse oversized ones by their byte count first.
"""

from __future__ import annotations

import struct

__all__ = ["leading_stamp_ns", "odometry_stamp_position"]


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


def _skip_string(data: bytes, pos: int, order: str) -> int:
    """The body offset after the CDR string at body offset ``pos`` (4-aligned length)."""
    pos += -pos % 4
    (length,) = struct.unpack_from(order + "I", data, 4 + pos)
    return pos + 4 + int(length)


def odometry_stamp_position(data: bytes) -> tuple[int, float, float, float] | None:
    """``(stamp [ns], x, y, z)`` of a CDR ``nav_msgs/Odometry``: its header stamp and
    ``pose.pose.position``, read in place (None if the payload is too short for them).

    A witness that keeps only the track of a flight reads these four numbers; decoding the
    whole message and its attitude cost it several times more per state. Layout (offsets
    relative to the body after the 4-byte encapsulation header): the stamp, ``frame_id`` and
    ``child_frame_id`` (uint32 length, then the characters with their NUL), then the position
    as three float64 aligned to 8.
    """
    stamp_ns = leading_stamp_ns(data)
    if stamp_ns is None:
        return None
    order = "<" if data[1] & 1 else ">"
    try:
        pos = _skip_string(data, 8, order)  # header.frame_id
        pos = _skip_string(data, pos, order)  # child_frame_id
        pos += -pos % 8
        x, y, z = struct.unpack_from(order + "ddd", data, 4 + pos)
    except struct.error:
        return None
    return stamp_ns, x, y, z
