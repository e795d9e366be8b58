"""``/quad/trajectory`` to and from its CDR bytes with numpy (pure; no rclpy).

A plan is a ``trajectory_msgs/MultiDOFJointTrajectory`` of 1000-2500 points. Filling the rclpy
message point by point and letting rclpy serialise it cost the planner 0.25 s a plan, and
deserialising plus decoding it point by point cost the LQR 0.43 s (the well's 2501 points,
medians of 7 on the loaded 2-core machine): most of the time a replan in realtime took to
come into force. Here the same bytes are written and read as numpy arrays: the point layout
of XCDR1 (little endian, each number aligned to its size from the end of the 4-byte
encapsulation header) is fixed, so every point is one row of a structured array.

The content is the message's, unchanged: :func:`trajectory_to_cdr` gives the bytes
``rclpy.serialization.serialize_message(convert.trajectory_to_msg(traj))`` gives (but for
the alignment padding, which rclpy leaves uninitialised and this writes as zeros), and
:func:`trajectory_from_cdr` the record :func:`quad_msgs_py.decode.trajectory_from_msg`
makes of it, bit for bit (``tests/msgs/test_wire.py``): the conventions (world linear and
body angular terms, Euler angles through a quaternion) are those of
:mod:`quad_msgs_py.encode` and :mod:`quad_msgs_py.decode`, evaluated on whole arrays with the
same floating-point operations in the same order. Bags and other readers (rosbags,
mcap-ros2-support, ``ros2 topic echo``) see the same message.

**API**::

    trajectory_to_cdr(traj, frame_id, joint_name) -> bytes     # publish(bytes) sends it
    trajectory_from_cdr(data, mission="")         -> ReferenceTrajectory  # ValueError: not one
    trajectory_wire_arrays(traj)                  -> WireArrays  # the numbers a point carries
    trajectory_from_wire(start_stamp_s, arrays, mission) -> ReferenceTrajectory
    padding_mask(n, frame_id, joint_name)         -> bool array  # the bytes that carry nothing
    matvec_rows(m, v), solve_rows(m, v)           -> rows        # m[i] @ v[i], solve(m[i], v[i])
    euler_from_quaternion_rows(q)                 -> (N, 3)      # attitude's, every row at once
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py.attitude import (
    euler_rate_matrix,
    euler_rate_matrix_dot,
    quaternion_from_euler,
    quaternion_norm,
)
from quad_msgs_py.encode import time_parts
from quad_msgs_py.types import ReferenceTrajectory

__all__ = [
    "WireArrays",
    "euler_from_quaternion_rows",
    "matvec_rows",
    "padding_mask",
    "solve_rows",
    "trajectory_from_cdr",
    "trajectory_from_wire",
    "trajectory_to_cdr",
    "trajectory_wire_arrays",
]

FloatArray = NDArray[np.float64]
#: CDR little endian, XCDR1 (what rmw_fastrtps writes for a ROS 2 message)
ENCAPSULATION = b"\x00\x01\x00\x00"


class WireArrays(NamedTuple):
    """The numbers of each point (N rows), as the message carries them."""

    sec: NDArray[np.int64]  # time_from_start
    nanosec: NDArray[np.int64]
    translation: FloatArray  # (N, 3) world
    rotation: FloatArray  # (N, 4) quaternion x, y, z, w
    linear_vel: FloatArray  # (N, 3) world
    angular_vel_b: FloatArray  # (N, 3) body
    linear_acc: FloatArray  # (N, 3) world
    angular_acc_b: FloatArray  # (N, 3) body


# --- attitude on arrays (quad_msgs_py.attitude takes every row at once; these are the rest) -


def matvec_rows(m: FloatArray, v: FloatArray) -> FloatArray:
    """``m[i] @ v[i]`` for every row: numpy's stacked matmul, which computes each row as the
    3x3 ``@`` of one point does (BLAS, fused multiply-adds: an explicit sum of products
    differed in the last bit in 13,253 of 20,000 random rows)."""
    return np.asarray((m @ v[:, :, None])[:, :, 0], dtype=float)


def solve_rows(m: FloatArray, v: FloatArray) -> FloatArray:
    """``np.linalg.solve(m[i], v[i])`` for every row (the same LAPACK call per matrix)."""
    return np.asarray(np.linalg.solve(m, v[:, :, None])[:, :, 0], dtype=float)


def euler_from_quaternion_rows(q: FloatArray) -> FloatArray:
    """attitude.euler_from_quaternion per row: the same :func:`attitude.quaternion_norm` (the
    rows here are unaligned views of the CDR bytes; BLAS ``ddot`` on them summed in another
    order than on rclpy's aligned copy under SSE kernels: up to 3 ulp in the angles)."""
    norm = quaternion_norm(q)
    if not (np.all(np.isfinite(norm)) and np.all(norm >= 1e-12)):
        i = int(np.flatnonzero(~(np.isfinite(norm) & (norm >= 1e-12)))[0])
        raise ValueError(f"quaternion: expected a finite non-zero 4-vector, got {q[i].tolist()}")
    u = q / norm[:, None]
    x, y, z, w = u[:, 0], u[:, 1], u[:, 2], u[:, 3]
    r20 = 2 * (x * z - y * w)
    r21 = 2 * (y * z + x * w)
    r22 = 1 - 2 * (x * x + y * y)
    r10 = 2 * (x * y + z * w)
    r00 = 1 - 2 * (y * y + z * z)
    theta = -np.arcsin(np.clip(r20, -1.0, 1.0))
    return np.stack([np.arctan2(r21, r22), theta, np.arctan2(r10, r00)], axis=1)


# --- record <-> the numbers of the message ---------------------------------------------------


def trajectory_wire_arrays(traj: ReferenceTrajectory) -> WireArrays:
    """What each point of ``traj``'s message carries (encode.trajectory_point_fields, every
    point at once)."""
    euler, rate = traj.euler_rad, traj.euler_rate_rad_s
    total_ns = np.rint(np.asarray(traj.t_s, dtype=float) * 1e9).astype(np.int64)
    body_acc = matvec_rows(euler_rate_matrix(euler), traj.euler_acc_rad_s2) + matvec_rows(
        euler_rate_matrix_dot(euler, rate), rate
    )
    return WireArrays(
        total_ns // 1_000_000_000,
        total_ns % 1_000_000_000,
        np.asarray(traj.pos_w_m, dtype=float),
        quaternion_from_euler(euler),
        np.asarray(traj.vel_w_mps, dtype=float),
        matvec_rows(euler_rate_matrix(euler), rate),
        np.asarray(traj.acc_w_mps2, dtype=float),
        body_acc,
    )


def trajectory_from_wire(
    start_stamp_s: float, arrays: WireArrays, mission: str = ""
) -> ReferenceTrajectory:
    """The record of a message's numbers (decode.trajectory_from_msg, every point at once)."""
    n = len(arrays.sec)
    if n < 2:
        raise ValueError(f"trajectory: expected at least 2 points, got {n}")
    t = arrays.sec.astype(float) + arrays.nanosec.astype(float) * 1e-9
    euler = euler_from_quaternion_rows(arrays.rotation)
    euler[:, 2] = np.unwrap(euler[:, 2])
    w = euler_rate_matrix(euler)
    rate = solve_rows(w, arrays.angular_vel_b)
    eacc = solve_rows(
        w, arrays.angular_acc_b - matvec_rows(euler_rate_matrix_dot(euler, rate), rate)
    )
    return ReferenceTrajectory(
        start_stamp_s=start_stamp_s,
        t_s=t,
        pos_w_m=np.array(arrays.translation, dtype=float),
        vel_w_mps=np.array(arrays.linear_vel, dtype=float),
        acc_w_mps2=np.array(arrays.linear_acc, dtype=float),
        euler_rad=euler,
        euler_rate_rad_s=rate,
        euler_acc_rad_s2=eacc,
        mission=mission,
    )


# --- CDR ------------------------------------------------------------------------------------


def _align(offset: int, size: int) -> int:
    return offset + (-offset) % size


class _Layout(NamedTuple):
    """Byte offsets within one point that starts at an offset of residue ``start % 8``."""

    counts: tuple[int, int, int]  # the three one-element sequence lengths (uint32)
    transform: int  # 7 float64: translation, rotation
    velocity: int  # 6 float64: linear, angular
    acceleration: int  # 6 float64
    duration: int  # int32 sec, uint32 nanosec
    size: int


def _point_layout(start: int) -> _Layout:
    o = start
    counts = []
    fields = []
    for doubles in (7, 6, 6):
        o = _align(o, 4)
        counts.append(o - start)
        o = _align(o + 4, 8)
        fields.append(o - start)
        o += 8 * doubles
    o = _align(o, 4)
    duration = o - start
    o += 8
    return _Layout(
        (counts[0], counts[1], counts[2]), fields[0], fields[1], fields[2], duration, o - start
    )


def _point_dtype(layout: _Layout) -> np.dtype[np.void]:
    c0, c1, c2 = layout.counts
    return np.dtype(
        {
            "names": ["n0", "transform", "n1", "velocity", "n2", "acceleration", "sec", "nsec"],
            "formats": ["<u4", ("<f8", 7), "<u4", ("<f8", 6), "<u4", ("<f8", 6), "<i4", "<u4"],
            "offsets": [
                c0,
                layout.transform,
                c1,
                layout.velocity,
                c2,
                layout.acceleration,
                layout.duration,
                layout.duration + 4,
            ],
            "itemsize": layout.size,
        }
    )


def _string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at ``offset`` (4-aligned): its bytes and the offset after it."""
    raw = text.encode() + b"\x00"
    return struct.pack("<I", len(raw)) + raw, offset + 4 + len(raw)


def _points_start(frame_id: str, joint_name: str) -> tuple[bytes, int]:
    """The bytes before the points (less the encapsulation and the point count) and the
    offset of the point count."""
    head = bytearray()
    o = 8  # header.stamp
    frame, o = _string(frame_id, o)
    head += frame
    pad = _align(o, 4) - o
    head += b"\x00" * pad
    o += pad
    head += struct.pack("<I", 1)  # joint_names: one
    o += 4
    joint, o = _string(joint_name, o)
    head += joint
    pad = _align(o, 4) - o
    head += b"\x00" * pad
    return bytes(head), o + pad


def _blocks(first: int, n: int) -> list[tuple[int, int, _Layout]]:
    """(offset, count, layout) runs of points from offset ``first``: a point's layout
    depends on its offset modulo 8, and after at most one point every offset has the same."""
    runs: list[tuple[int, int, _Layout]] = []
    o, k = first, 0
    while k < n:
        layout = _point_layout(o)
        if (o + layout.size) % 8 == o % 8:
            runs.append((o, n - k, layout))
            break
        runs.append((o, 1, layout))
        o += layout.size
        k += 1
    return runs


def trajectory_to_cdr(traj: ReferenceTrajectory, frame_id: str, joint_name: str) -> bytes:
    """The serialised ``MultiDOFJointTrajectory`` of ``traj`` (one joint ``joint_name``,
    header ``frame_id``), as rclpy serialises :func:`quad_msgs_py.convert.trajectory_to_msg`'s
    message."""
    arrays = trajectory_wire_arrays(traj)
    sec, nanosec = time_parts(traj.start_stamp_s)
    head, count_at = _points_start(frame_id, joint_name)
    n = len(arrays.sec)
    first = count_at + 4
    runs = _blocks(first, n)
    end = runs[-1][0] + runs[-1][1] * runs[-1][2].size
    out = bytearray(len(ENCAPSULATION) + end)
    out[:4] = ENCAPSULATION
    out[4:12] = struct.pack("<iI", sec, nanosec)
    out[12 : 12 + len(head)] = head
    out[4 + count_at : 4 + first] = struct.pack("<I", n)
    k = 0
    for offset, count, layout in runs:
        rows = np.zeros(count, dtype=_point_dtype(layout))
        sl = slice(k, k + count)
        rows["n0"] = rows["n1"] = rows["n2"] = 1
        rows["transform"][:, :3] = arrays.translation[sl]
        rows["transform"][:, 3:] = arrays.rotation[sl]
        rows["velocity"][:, :3] = arrays.linear_vel[sl]
        rows["velocity"][:, 3:] = arrays.angular_vel_b[sl]
        rows["acceleration"][:, :3] = arrays.linear_acc[sl]
        rows["acceleration"][:, 3:] = arrays.angular_acc_b[sl]
        rows["sec"] = arrays.sec[sl]
        rows["nsec"] = arrays.nanosec[sl]
        out[4 + offset : 4 + offset + rows.nbytes] = rows.tobytes()
        k += count
    return bytes(out)


def padding_mask(n: int, frame_id: str, joint_name: str) -> NDArray[np.bool_]:
    """True at each byte of a serialised ``n``-point trajectory that is alignment padding.

    Padding carries nothing: rclpy (Fast CDR) leaves whatever the buffer held there, this
    codec writes zeros, and every reader skips it. Compare two serialisations outside it."""
    _, count_at = _points_start(frame_id, joint_name)
    runs = _blocks(count_at + 4, n)
    end = runs[-1][0] + runs[-1][1] * runs[-1][2].size if runs else count_at + 4
    pad = np.zeros(4 + end, dtype=bool)
    o = 8
    for text in (frame_id, None, joint_name):
        if text is None:
            o += 4  # the joint count
            continue
        o += 4 + len(text.encode()) + 1
        pad[4 + o : 4 + _align(o, 4)] = True
        o = _align(o, 4)
    for offset, count, layout in runs:
        used = np.zeros(layout.size, dtype=bool)
        for start, size in zip(
            (
                *layout.counts,
                layout.transform,
                layout.velocity,
                layout.acceleration,
                layout.duration,
            ),
            (4, 4, 4, 56, 48, 48, 8),
            strict=True,
        ):
            used[start : start + size] = True
        pad[4 + offset : 4 + offset + count * layout.size] = np.tile(~used, count)
    return pad


def _read_string(data: bytes, offset: int) -> tuple[str, int]:
    (length,) = struct.unpack_from("<I", data, 4 + offset)
    start = 4 + offset + 4
    if length < 1 or start + length > len(data):
        raise ValueError("trajectory: a string runs past the end of the message")
    # strict UTF-8 (UnicodeDecodeError is a ValueError), as every deserialiser reads a string
    return data[start : start + length - 1].decode("utf-8"), offset + 4 + length


def trajectory_from_cdr(data: bytes, mission: str = "") -> ReferenceTrajectory:
    """The record of a serialised ``MultiDOFJointTrajectory`` (what
    :func:`quad_msgs_py.decode.trajectory_from_msg` makes of the deserialised message);
    ``ValueError`` if the bytes are not one with one transform, velocity and acceleration
    per point."""
    if len(data) < 16 or data[:2] != ENCAPSULATION[:2]:
        raise ValueError("trajectory: expected a little-endian CDR message")
    sec, nanosec = struct.unpack_from("<iI", data, 4)
    _, o = _read_string(data, 8)  # frame_id
    o = _align(o, 4)
    (joints,) = struct.unpack_from("<I", data, 4 + o)
    o += 4
    for _ in range(joints):
        o = _align(o, 4)
        _, o = _read_string(data, o)
    o = _align(o, 4)
    if 4 + o + 4 > len(data):
        raise ValueError("trajectory: the message ends before its points")
    (n,) = struct.unpack_from("<I", data, 4 + o)
    if n < 2:  # as the message path (quad_msgs_py.decode) says it
        raise ValueError(f"trajectory: expected at least 2 points, got {n}")
    runs = _blocks(o + 4, n)
    end = runs[-1][0] + runs[-1][1] * runs[-1][2].size if runs else o + 4
    if 4 + end > len(data):
        raise ValueError(
            f"trajectory: expected {n} points of one transform, velocity and acceleration "
            f"each ({4 + end} bytes), got {len(data)} bytes"
        )
    parts = [
        np.frombuffer(data, dtype=_point_dtype(layout), count=count, offset=4 + offset)
        for offset, count, layout in runs
    ]
    rows = np.concatenate(parts) if len(parts) > 1 else parts[0]
    if n and not (np.all(rows["n0"] == 1) and np.all(rows["n1"] == 1) and np.all(rows["n2"] == 1)):
        i = int(np.flatnonzero((rows["n0"] != 1) | (rows["n1"] != 1) | (rows["n2"] != 1))[0])
        raise ValueError(f"trajectory point {i}: expected transform, velocity, acceleration")
    arrays = WireArrays(
        rows["sec"].astype(np.int64),
        rows["nsec"].astype(np.int64),
        rows["transform"][:, :3],
        rows["transform"][:, 3:],
        rows["velocity"][:, :3],
        rows["velocity"][:, 3:],
        rows["acceleration"][:, :3],
        rows["acceleration"][:, 3:],
    )
    return trajectory_from_wire(float(sec) + float(nanosec) * 1e-9, arrays, mission)
