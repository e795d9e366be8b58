"""quad_msgs_py.cdr: what is read in place from CDR equals what rclpy's deserializer gives."""

from __future__ import annotations

import math

from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from quad_msgs_py import convert
from quad_msgs_py.cdr import odometry_stamp_position


def _odometry(frame: str, child: str, sec: int, nanosec: int, pos: tuple[float, ...]) -> bytes:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = pos
    msg.pose.pose.orientation.w = 1.0
    return serialize_message(msg)


def test_odometry_stamp_position_equals_the_deserialised_message_bit_for_bit() -> None:
    # frame names of every length mod 4 move the position's alignment; odd floats must
    # come back to the bit
    names = ["", "w", "wo", "wor", "world", "base_link", "a/b/c/d"]
    values = (math.pi, -1e-300, 12345.678901234567)
    for frame in names:
        for child in names:
            data = _odometry(frame, child, 25, 100_000_001, values)
            stamp_ns, x, y, z = odometry_stamp_position(data) or (0, 0.0, 0.0, 0.0)
            state = convert.state_from_msg(deserialize_message(data, Odometry))
            sec, nanosec = divmod(stamp_ns, 1_000_000_000)
            assert float(sec) + float(nanosec) * 1e-9 == state.stamp_s
            assert (x, y, z) == tuple(state.pos_w_m) == values


def test_odometry_stamp_position_refuses_what_is_too_short() -> None:
    data = _odometry("world", "base_link", 1, 2, (1.0, 2.0, 3.0))
    assert odometry_stamp_position(data[:40]) is None
    assert odometry_stamp_position(b"\x00\x01") is None
