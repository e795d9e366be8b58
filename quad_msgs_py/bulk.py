"""Recorded messages of one topic, converted all at once into arrays (pure; no rclpy).

A flight's bag holds some 1300 states and 270 rotor commands and wind samples each (the
well). Decoding each message by mcap-ros2-support and converting it by
:mod:`quad_msgs_py.decode` (a quaternion, a rotation and a 3x3 solve per state) took most of
the analysis after a run (0.6 s). Here the conventions of :mod:`quad_msgs_py.decode` are
evaluated on every row at once with the same floating-point operations in the same order (as
:mod:`quad_msgs_py.wire` does for a trajectory's points): the same bits as the message path
(``tests/analysis/test_bulk_read.py``).

Commands and wind are taken from the messages mcap-ros2-support decoded. States are read
from their CDR bytes, with one ``struct`` call a message: the one place a library could not
do it in the time. Decoding the well's 1292 ``nav_msgs/Odometry`` took mcap-ros2-support
69 ms (it unpacks the two 36-number covariances number by number), rosbags'
``deserialize_cdr`` 21 ms after 84 ms for its Jazzy type store and 21 ms to generate the
code (74 ms in all with the types parsed from the bag's own definitions), rclpy's
``deserialize_message`` 87 ms (and rclpy stays out of the cores); reading them here and
converting them all takes 5 ms. With mcap-ros2-support for the states (then the same bulk
conversion) the analysis phase of ``quad run well`` took 151 ms (139-255) on the 2-core
machine of docs/performance.md at load 5, at or over its 0.2 s aim; with this reader 96 ms.
Only the plain layout is read: the definition the recorder stores (:data:`ODOMETRY_FIELDS`),
XCDR1 little endian, UTF-8 frame ids, finite numbers and a non-zero quaternion.

Any other message is not guessed at: its row is marked not ``ok`` and the caller converts it
the general way (decoded by mcap-ros2-support, converted by :mod:`quad_msgs_py.decode`), which
accepts it, converts it or says what is wrong with it exactly as before.

**API**::

    odometry_layout(definition)   -> bool   # a stored Odometry definition of the plain layout
    odometry_numbers(payload)     -> tuple | None  # nav_msgs/Odometry CDR bytes
    joint_state_numbers(msg)      -> tuple | None  # decoded sensor_msgs/JointState
    stamped_vector_numbers(msg)   -> tuple | None  # decoded geometry_msgs/Vector3Stamped
    states_from_numbers(numbers)   -> Rows  # eq. 10 (N, 12)
    commands_from_numbers(numbers) -> Rows  # (N, 4) rad/s
    vectors_from_numbers(numbers)  -> Rows  # (N, 3)
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py import attitude, topics
from quad_msgs_py.wire import euler_from_quaternion_rows, matvec_rows, solve_rows

__all__ = [
    "ODOMETRY_FIELDS",
    "Numbers",
    "Rows",
    "commands_from_numbers",
    "joint_state_numbers",
    "odometry_layout",
    "odometry_numbers",
    "stamped_vector_numbers",
    "states_from_numbers",
    "vectors_from_numbers",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_ROTORS = list(topics.ROTOR_NAMES)
_LITTLE_ENDIAN_CDR = b"\x00\x01"
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_POSE = struct.Struct("<7d")
_TWIST = struct.Struct("<6d")

#: ``type name`` of every field of ``nav_msgs/Odometry`` and its nested types, in the order
#: rosbag2 (and the quad recorder) store the definition: the layout :func:`_odometry` reads
ODOMETRY_FIELDS = (
    "std_msgs/Header header",
    "string child_frame_id",
    "geometry_msgs/PoseWithCovariance pose",
    "geometry_msgs/TwistWithCovariance twist",
    "MSG: geometry_msgs/PoseWithCovariance",
    "Pose pose",
    "float64[36] covariance",
    "MSG: geometry_msgs/Pose",
    "Point position",
    "Quaternion orientation",
    "MSG: geometry_msgs/Point",
    "float64 x",
    "float64 y",
    "float64 z",
    "MSG: geometry_msgs/Quaternion",
    "float64 x",
    "float64 y",
    "float64 z",
    "float64 w",
    "MSG: geometry_msgs/TwistWithCovariance",
    "Twist twist",
    "float64[36] covariance",
    "MSG: geometry_msgs/Twist",
    "Vector3 linear",
    "Vector3 angular",
    "MSG: geometry_msgs/Vector3",
    "float64 x",
    "float64 y",
    "float64 z",
    "MSG: std_msgs/Header",
    "builtin_interfaces/Time stamp",
    "string frame_id",
    "MSG: builtin_interfaces/Time",
    "int32 sec",
    "uint32 nanosec",
)


class Rows(NamedTuple):
    """One row per message: the header stamp [s], the numbers, and whether the row was
    converted here (``ok``; a row that was not is NaN, to be converted the general way)."""

    stamp_s: FloatArray  # (N,)
    values: FloatArray  # (N, width)
    ok: BoolArray  # (N,)


@functools.lru_cache(maxsize=8)
def odometry_layout(definition: bytes) -> bool:
    """Whether a stored ``ros2msg`` definition of ``nav_msgs/Odometry`` has the fields of
    :data:`ODOMETRY_FIELDS` (comments, blank lines, defaults and separators aside)."""
    try:
        text = definition.decode("utf-8")
    except UnicodeDecodeError:
        return False
    fields = []
    for line in text.split("\n"):
        words = line.split("#", 1)[0].split()
        if words and not words[0].startswith("==="):
            fields.append(" ".join(words[:2]))
    return tuple(fields) == ODOMETRY_FIELDS


class _UnreadError(Exception):
    """A payload outside the plain layout (see the module's docstring)."""


def _string_end(data: bytes, at: int) -> int:
    """The offset after the CDR string at ``at`` (offsets from the start of ``data``, the
    body starting at 4), as mcap-ros2-support reads it: a uint32 length aligned to 4, then
    that many bytes; the characters must be UTF-8, as its strict decoding requires."""
    at += -(at - 4) % 4
    if at + 4 > len(data):
        raise _UnreadError
    (length,) = _U32.unpack_from(data, at)
    end = at + 4 + int(length)
    if end > len(data):
        raise _UnreadError
    if length > 1:
        try:
            data[at + 4 : end - 1].decode("utf-8")
        except UnicodeDecodeError:
            raise _UnreadError from None
    return end


def _odometry(data: bytes) -> tuple[float, ...]:
    """``(sec, nanosec, px, py, pz, qx, qy, qz, qw, vx, vy, vz, wx, wy, wz)`` of a
    ``nav_msgs/Odometry`` payload: header (stamp, frame_id), child_frame_id, pose (7 float64
    and 36 covariances), twist (6 float64 and 36 covariances), each float64 aligned to 8."""
    if len(data) < 16 or data[:2] != _LITTLE_ENDIAN_CDR:
        raise _UnreadError
    sec, nanosec = _STAMP.unpack_from(data, 4)
    at = _string_end(data, _string_end(data, 12))  # frame_id, child_frame_id
    at += -(at - 4) % 8
    twist = at + 7 * 8 + 36 * 8
    if twist + 6 * 8 + 36 * 8 > len(data):
        raise _UnreadError
    return (sec, nanosec, *_POSE.unpack_from(data, at), *_TWIST.unpack_from(data, twist))


def _joint_state(msg: Any) -> tuple[float, ...]:
    """``(sec, nanosec, w1, w2, w3, w4)`` of a command naming the contract's four rotors."""
    velocity = list(msg.velocity)
    if list(msg.name) != _ROTORS or len(velocity) != 4:
        raise _UnreadError  # the general path says what is wrong
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, *velocity)


def _stamped_xyz(msg: Any) -> tuple[float, ...]:
    """``(sec, nanosec, x, y, z)`` of a ``Vector3Stamped``."""
    v = msg.vector
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, v.x, v.y, v.z)


#: what a stream's rows are made of: ``(sec, nanosec, numbers...)`` of one payload or
#: decoded message, None for one that is not plain (the general path takes it)
Numbers = Callable[[Any], tuple[float, ...] | None]


def _plain(read: Callable[[Any], tuple[float, ...]], width: int) -> Numbers:
    def numbers(item: Any) -> tuple[float, ...] | None:
        try:
            values = read(item)
        except (_UnreadError, struct.error, AttributeError, TypeError, ValueError):
            return None
        if len(values) != 2 + width or not all(type(v) in (int, float) for v in values):
            return None  # not a plain message of the type (the general path reports)
        return values

    return numbers


odometry_numbers: Numbers = _plain(_odometry, 13)  # of a payload (bytes)
joint_state_numbers: Numbers = _plain(_joint_state, 4)  # of a decoded message
stamped_vector_numbers: Numbers = _plain(_stamped_xyz, 3)  # of a decoded message


def _rows(
    numbers: Sequence[tuple[float, ...]], width: int
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """(stamps as :func:`decode.time_from_msg` makes them, (N, width) numbers, ok: finite)."""
    raw = np.asarray(numbers, dtype=float).reshape(-1, 2 + width)
    ok = np.all(np.isfinite(raw), axis=1)
    raw[~ok] = np.nan
    stamp = raw[:, 0] + raw[:, 1] * 1e-9  # float(sec) + float(nanosec) * 1e-9
    return stamp, raw[:, 2:], ok


def _rotation_matrices(euler: FloatArray) -> FloatArray:
    """:func:`attitude.rotation_matrix` of every row, entry by entry the same expressions."""
    phi, theta, psi = euler[:, 0], euler[:, 1], euler[:, 2]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    r = np.empty((euler.shape[0], 3, 3))
    r[:, 0, 0] = cp * ct
    r[:, 0, 1] = cp * st * sf - sp * cf
    r[:, 0, 2] = cp * st * cf + sp * sf
    r[:, 1, 0] = sp * ct
    r[:, 1, 1] = sp * st * sf + cp * cf
    r[:, 1, 2] = sp * st * cf - cp * sf
    r[:, 2, 0] = -st
    r[:, 2, 1] = ct * sf
    r[:, 2, 2] = ct * cf
    return r


def states_from_numbers(numbers: Sequence[tuple[float, ...]]) -> Rows:
    """The eq. 10 state of each ``nav_msgs/Odometry`` (:data:`odometry_numbers` of its
    payload, of the layout :func:`odometry_layout` checks), as
    ``decode.state_from_msg(msg).as_vector()`` gives it from the decoded message: pose in
    world, twist in body; world velocity ``R v_b``, Euler rates ``W^-1 omega_b``."""
    stamp, raw, ok = _rows(numbers, 13)
    ok &= attitude.quaternion_norm(raw[:, 3:7]) >= 1e-12  # the message path refuses the rest
    rows = np.full((len(numbers), 12), np.nan)
    stamp[~ok] = np.nan
    if not np.any(ok):
        return Rows(stamp, rows, ok)
    good = raw[ok]
    euler = euler_from_quaternion_rows(good[:, 3:7])
    try:
        rates = solve_rows(attitude.euler_rate_matrix(euler), good[:, 10:13])
    except np.linalg.LinAlgError:  # a singular W somewhere: every row the general way
        return Rows(np.full_like(stamp, np.nan), rows, np.zeros_like(ok))
    rows[ok, 0:3] = good[:, 0:3]
    rows[ok, 3:6] = matvec_rows(_rotation_matrices(euler), good[:, 7:10])
    rows[ok, 6:9] = euler
    rows[ok, 9:12] = rates
    return Rows(stamp, rows, ok)


def commands_from_numbers(numbers: Sequence[tuple[float, ...]]) -> Rows:
    """The rotor speed commands [rad/s] of each ``sensor_msgs/JointState``
    (:data:`joint_state_numbers`), as ``decode.command_from_msg`` reads them."""
    return Rows(*_rows(numbers, 4))


def vectors_from_numbers(numbers: Sequence[tuple[float, ...]]) -> Rows:
    """``(x, y, z)`` of each ``geometry_msgs/Vector3Stamped`` (:data:`stamped_vector_numbers`;
    ``decode.vector3`` of its vector) and its header stamp."""
    return Rows(*_rows(numbers, 3))
