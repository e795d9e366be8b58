"""Records -> the numbers a ROS message carries, pure (the inverse of :mod:`quad_msgs_py.decode`).

:mod:`quad_msgs_py.convert` fills rclpy messages from these; :func:`state_as_received` and
:func:`trajectory_as_received` put a record through the same numbers and back without rclpy,
so an in-process closed loop (``quad campaign``) sees bit for bit what a node sees after the
conversions of the graph (stamps rounded to nanoseconds, Euler angles through a quaternion,
velocities through the body frame).
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from quad_msgs_py import attitude, decode
from quad_msgs_py.types import ReferenceTrajectory, VehicleState

__all__ = [
    "StateFields",
    "TrajectoryPointFields",
    "state_as_received",
    "state_fields",
    "time_parts",
    "trajectory_as_received",
    "trajectory_point_fields",
]

Vec3 = tuple[float, float, float]


def time_parts(stamp_s: float) -> tuple[int, int]:
    """Seconds -> (sec, nanosec) of builtin_interfaces/Time (nanosecond rounding)."""
    if not math.isfinite(stamp_s) or stamp_s < 0.0:
        raise ValueError(f"stamp: expected a finite non-negative time in s, got {stamp_s}")
    total_ns = round(stamp_s * 1e9)
    return total_ns // 1_000_000_000, total_ns % 1_000_000_000


def duration_parts(duration_s: float) -> tuple[int, int]:
    total_ns = round(duration_s * 1e9)
    return total_ns // 1_000_000_000, total_ns % 1_000_000_000


def _vec3(values: np.ndarray) -> Vec3:
    return float(values[0]), float(values[1]), float(values[2])


def quaternion_parts(euler_rad: np.ndarray) -> tuple[float, float, float, float]:
    q = attitude.quaternion_from_euler(euler_rad)
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


class StateFields(NamedTuple):
    """nav_msgs/Odometry: stamp, pose in world, twist in base_link (REP 105/147)."""

    stamp: tuple[int, int]
    position: Vec3
    orientation: tuple[float, float, float, float]
    linear_b: Vec3
    angular_b: Vec3


def state_fields(state: VehicleState) -> StateFields:
    rot = attitude.rotation_matrix(state.euler_rad)
    return StateFields(
        time_parts(state.stamp_s),
        _vec3(state.pos_w_m),
        quaternion_parts(state.euler_rad),
        _vec3(rot.T @ state.vel_w_mps),
        _vec3(attitude.body_rates_from_euler_rates(state.euler_rad, state.euler_rate_rad_s)),
    )


class TrajectoryPointFields(NamedTuple):
    """One MultiDOFJointTrajectoryPoint: pose in world, world linear / body angular terms."""

    time_from_start: tuple[int, int]
    translation: Vec3
    rotation: tuple[float, float, float, float]
    linear_vel: Vec3
    angular_vel_b: Vec3
    linear_acc: Vec3
    angular_acc_b: Vec3


def trajectory_point_fields(traj: ReferenceTrajectory, i: int) -> TrajectoryPointFields:
    euler, rate = traj.euler_rad[i], traj.euler_rate_rad_s[i]
    return TrajectoryPointFields(
        duration_parts(float(traj.t_s[i])),
        _vec3(traj.pos_w_m[i]),
        quaternion_parts(euler),
        _vec3(traj.vel_w_mps[i]),
        _vec3(attitude.body_rates_from_euler_rates(euler, rate)),
        _vec3(traj.acc_w_mps2[i]),
        _vec3(attitude.body_acc_from_euler_acc(euler, rate, traj.euler_acc_rad_s2[i])),
    )


# --- through the wire without rclpy: duck-typed messages for quad_msgs_py.decode -----------


def _time(parts: tuple[int, int]) -> SimpleNamespace:
    return SimpleNamespace(sec=parts[0], nanosec=parts[1])


def _v(values: Vec3) -> SimpleNamespace:
    return SimpleNamespace(x=values[0], y=values[1], z=values[2])


def _q(values: tuple[float, float, float, float]) -> SimpleNamespace:
    return SimpleNamespace(x=values[0], y=values[1], z=values[2], w=values[3])


def state_as_received(state: VehicleState) -> VehicleState:
    """``state`` as a subscriber of ``/quad/state`` decodes it (convert's numbers, exactly)."""
    f = state_fields(state)
    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=_time(f.stamp)),
        pose=SimpleNamespace(
            pose=SimpleNamespace(position=_v(f.position), orientation=_q(f.orientation))
        ),
        twist=SimpleNamespace(
            twist=SimpleNamespace(linear=_v(f.linear_b), angular=_v(f.angular_b))
        ),
    )
    return decode.state_from_msg(msg)


def trajectory_as_received(traj: ReferenceTrajectory, mission: str = "") -> ReferenceTrajectory:
    """``traj`` as a subscriber of ``/quad/trajectory`` decodes it."""
    points = []
    for i in range(traj.num_samples):
        f = trajectory_point_fields(traj, i)
        points.append(
            SimpleNamespace(
                time_from_start=_time(f.time_from_start),
                transforms=[
                    SimpleNamespace(translation=_v(f.translation), rotation=_q(f.rotation))
                ],
                velocities=[SimpleNamespace(linear=_v(f.linear_vel), angular=_v(f.angular_vel_b))],
                accelerations=[
                    SimpleNamespace(linear=_v(f.linear_acc), angular=_v(f.angular_acc_b))
                ],
            )
        )
    msg = SimpleNamespace(
        header=SimpleNamespace(stamp=_time(time_parts(traj.start_stamp_s))), points=points
    )
    return decode.trajectory_from_msg(msg, mission=mission)


def stamp_as_received(stamp_s: float) -> float:
    """A stamp after the nanosecond rounding of builtin_interfaces/Time."""
    return decode.time_from_msg(_time(time_parts(stamp_s)))
