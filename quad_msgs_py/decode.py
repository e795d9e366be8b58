"""Messages -> records, duck-typed: works on rclpy messages and on bag-decoded ones alike.

Pure (no rclpy import): anything with the standard messages' attribute names will do, so
:mod:`quad_msgs_py.convert` (live messages) and ``quad report`` (messages decoded from a bag by
mcap-ros2-support or rosbags) share one implementation of each convention.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py import attitude, topics
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, VehicleState

__all__ = [
    "command_from_msg",
    "state_from_msg",
    "time_from_msg",
    "trajectory_from_msg",
    "vector3",
]


FloatArray = NDArray[np.float64]


def time_from_msg(stamp: Any) -> float:
    """builtin_interfaces/Time or Duration -> seconds."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def vector3(vec: Any) -> FloatArray:
    """geometry_msgs/Vector3 or Point -> (3,) array."""
    return np.array([vec.x, vec.y, vec.z], dtype=float)


def _euler(quat: Any) -> FloatArray:
    return attitude.euler_from_quaternion([quat.x, quat.y, quat.z, quat.w])


def state_from_msg(msg: Any) -> VehicleState:
    """nav_msgs/Odometry -> VehicleState: pose in world, twist in base_link (REP 105/147).

    World velocity ``R v_b``; Euler rates ``W^-1 omega_b`` .
    """
    euler = _euler(msg.pose.pose.orientation)
    rot = attitude.rotation_matrix(euler)
    pos = msg.pose.pose.position
    return VehicleState(
        stamp_s=time_from_msg(msg.header.stamp),
        pos_w_m=np.array([pos.x, pos.y, pos.z]),
        vel_w_mps=rot @ vector3(msg.twist.twist.linear),
        euler_rad=euler,
        euler_rate_rad_s=attitude.euler_rates_from_body_rates(
            euler, vector3(msg.twist.twist.angular)
        ),
    )


def trajectory_from_msg(msg: Any, mission: str = "") -> ReferenceTrajectory:
    """trajectory_msgs/MultiDOFJointTrajectory -> ReferenceTrajectory."""
    points = list(msg.points)
    if len(points) < 2:
        raise ValueError(f"trajectory: expected at least 2 points, got {len(points)}")
    n = len(points)
    t = np.empty(n)
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    euler, rate, eacc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for i, point in enumerate(points):
        if not (point.transforms and point.velocities and point.accelerations):
            raise ValueError(f"trajectory point {i}: expected transform, velocity, acceleration")
        t[i] = time_from_msg(point.time_from_start)
        pos[i] = vector3(point.transforms[0].translation)
        euler[i] = _euler(point.transforms[0].rotation)
        vel[i] = vector3(point.velocities[0].linear)
        acc[i] = vector3(point.accelerations[0].linear)
    euler[:, 2] = np.unwrap(euler[:, 2])
    for i, point in enumerate(points):
        rate[i] = attitude.euler_rates_from_body_rates(
            euler[i], vector3(point.velocities[0].angular)
        )
        eacc[i] = attitude.euler_acc_from_body_acc(
            euler[i], rate[i], vector3(point.accelerations[0].angular)
        )
    return ReferenceTrajectory(
        start_stamp_s=time_from_msg(msg.header.stamp),
        t_s=t,
        pos_w_m=pos,
        vel_w_mps=vel,
        acc_w_mps2=acc,
        euler_rad=euler,
        euler_rate_rad_s=rate,
        euler_acc_rad_s2=eacc,
        mission=mission,
    )


def command_from_msg(msg: Any) -> ActuatorCommand:
    """sensor_msgs/JointState -> ActuatorCommand (velocity = rotor speed commands, rad/s)."""
    names, velocity = list(msg.name), list(msg.velocity)
    if names != list(topics.ROTOR_NAMES) or len(velocity) != 4:
        raise ValueError(
            f"actuator command: expected names {list(topics.ROTOR_NAMES)} with 4 velocities, "
            f"got {names} with {len(velocity)}"
        )
    return ActuatorCommand(time_from_msg(msg.header.stamp), np.array(velocity, dtype=float))
