"""Conversions between the quad records and standard ROS 2 messages, plus QoS profiles.

The only module of quad_msgs_py that imports rclpy and message packages. Conventions
(REP 103/105/147, see the README table):

* ``nav_msgs/Odometry``: ``header.frame_id = world`` (ENU), ``child_frame_id = base_link``
  (FLU); pose in the world frame; twist in ``base_link`` (body-frame linear velocity and
  body angular velocity), so world <-> body velocity and Euler-rate <-> body-rate
  conversions happen here.
* ``trajectory_msgs/MultiDOFJointTrajectory``: one joint ``base_link``; ``header.stamp`` is
  the sim time of the first point; per point ``transforms[0]`` is the pose in the world
  frame, ``velocities[0]`` has the **world-frame** linear velocity and the **body** angular
  velocity, ``accelerations[0]`` the world-frame linear acceleration and the body angular
  acceleration (what a body-rate controller or RViz consumer expects).
* ``sensor_msgs/JointState`` for actuator commands: names ``rotor_1_front .. rotor_4_right``,
  ``velocity`` = commanded rotor speeds [rad/s], ``header.stamp`` = the control tick.
* ``std_msgs/String`` carries mission YAML (in) and status JSON (out).
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Quaternion, Transform, Twist, Vector3
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from quad_msgs_py import attitude, topics
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState

#: Commands, state and clock: reliable and volatile (every tick matters in lockstep, so
#: reliable rather than best effort). Reliable KEEP_LAST still drops a sample once the
#: writer's history overwrites it before a slow reader acknowledged it, and a lockstep flight
#: publishes in bursts as fast as the graph allows: 200 samples (2 s of states at 100 Hz) of
#: history let a recorder or witness fall behind for a while without losing anything.
QOS_STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=200,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: The trajectory and the planner's visualisation: late joiners get the current plan.
QOS_LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: Missions and status events: reliable, deep enough that a burst is not dropped.
QOS_EVENTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
TOPIC_QOS = {
    topics.MISSION: QOS_EVENTS,
    topics.TRAJECTORY: QOS_LATCHED,
    topics.STATE: QOS_STREAM,
    topics.ACTUATOR_CMD: QOS_STREAM,
    topics.STATUS: QOS_EVENTS,
    topics.PLANNED_PATH: QOS_LATCHED,
    topics.MARKERS: QOS_LATCHED,
    topics.WIND: QOS_STREAM,
    topics.COLLISION: QOS_EVENTS,
    topics.CLOCK: QOS_STREAM,
}


# --- time -----------------------------------------------------------------------------


def time_to_msg(stamp_s: float) -> Time:
    """Seconds -> builtin_interfaces/Time (nanosecond rounding, non-negative)."""
    if not math.isfinite(stamp_s) or stamp_s < 0.0:
        raise ValueError(f"stamp: expected a finite non-negative time in s, got {stamp_s}")
    total_ns = round(stamp_s * 1e9)
    return Time(sec=total_ns // 1_000_000_000, nanosec=total_ns % 1_000_000_000)


def time_from_msg(msg: Time | Duration) -> float:
    return float(msg.sec) + float(msg.nanosec) * 1e-9


def duration_to_msg(duration_s: float) -> Duration:
    total_ns = round(duration_s * 1e9)
    return Duration(sec=total_ns // 1_000_000_000, nanosec=total_ns % 1_000_000_000)


def clock_to_msg(stamp_s: float) -> Clock:
    return Clock(clock=time_to_msg(stamp_s))


def clock_from_msg(msg: Clock) -> float:
    return time_from_msg(msg.clock)


# --- geometry helpers -------------------------------------------------------------------


def _vec3(values: np.ndarray) -> Vector3:
    return Vector3(x=float(values[0]), y=float(values[1]), z=float(values[2]))


def _arr3(msg: Vector3) -> np.ndarray:
    return np.array([msg.x, msg.y, msg.z], dtype=float)


def _quat(euler_rad: np.ndarray) -> Quaternion:
    q = attitude.quaternion_from_euler(euler_rad)
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def quaternion_msg(euler_rad: np.ndarray) -> Quaternion:
    """geometry_msgs/Quaternion of Euler angles (phi, theta, psi), our convention."""
    return _quat(np.asarray(euler_rad, dtype=float))


def _euler(msg: Quaternion) -> np.ndarray:
    return attitude.euler_from_quaternion([msg.x, msg.y, msg.z, msg.w])


# --- state: nav_msgs/Odometry -------------------------------------------------------------


def state_to_msg(state: VehicleState) -> Odometry:
    """VehicleState -> Odometry (pose in world, twist in base_link; REP 105/147)."""
    rot = attitude.rotation_matrix(state.euler_rad)
    msg = Odometry()
    msg.header.stamp = time_to_msg(state.stamp_s)
    msg.header.frame_id = topics.WORLD_FRAME
    msg.child_frame_id = topics.BODY_FRAME
    p = state.pos_w_m
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = map(float, p)
    msg.pose.pose.orientation = _quat(state.euler_rad)
    msg.twist.twist.linear = _vec3(rot.T @ state.vel_w_mps)
    msg.twist.twist.angular = _vec3(
        attitude.body_rates_from_euler_rates(state.euler_rad, state.euler_rate_rad_s)
    )
    return msg


def state_from_msg(msg: Odometry) -> VehicleState:
    """Odometry -> VehicleState; Euler angles from the quaternion, rates via W^-1."""
    euler = _euler(msg.pose.pose.orientation)
    rot = attitude.rotation_matrix(euler)
    pos = msg.pose.pose.position
    return VehicleState(
        stamp_s=time_from_msg(msg.header.stamp),
        pos_w_m=np.array([pos.x, pos.y, pos.z]),
        vel_w_mps=rot @ _arr3(msg.twist.twist.linear),
        euler_rad=euler,
        euler_rate_rad_s=attitude.euler_rates_from_body_rates(
            euler, _arr3(msg.twist.twist.angular)
        ),
    )


# --- trajectory: trajectory_msgs/MultiDOFJointTrajectory ---------------------------------


def trajectory_to_msg(traj: ReferenceTrajectory) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_to_msg(traj.start_stamp_s)
    msg.header.frame_id = topics.WORLD_FRAME
    msg.joint_names = [topics.BODY_FRAME]
    points = []
    for i in range(traj.num_samples):
        euler, rate = traj.euler_rad[i], traj.euler_rate_rad_s[i]
        pose = Transform(translation=_vec3(traj.pos_w_m[i]), rotation=_quat(euler))
        vel = Twist(
            linear=_vec3(traj.vel_w_mps[i]),
            angular=_vec3(attitude.body_rates_from_euler_rates(euler, rate)),
        )
        acc = Twist(
            linear=_vec3(traj.acc_w_mps2[i]),
            angular=_vec3(attitude.body_acc_from_euler_acc(euler, rate, traj.euler_acc_rad_s2[i])),
        )
        points.append(
            MultiDOFJointTrajectoryPoint(
                transforms=[pose],
                velocities=[vel],
                accelerations=[acc],
                time_from_start=duration_to_msg(float(traj.t_s[i])),
            )
        )
    msg.points = points
    return msg


def trajectory_from_msg(msg: MultiDOFJointTrajectory, mission: str = "") -> ReferenceTrajectory:
    """Inverse of :func:`trajectory_to_msg`; yaw is unwrapped along the trajectory."""
    if len(msg.points) < 2:
        raise ValueError(f"trajectory: expected at least 2 points, got {len(msg.points)}")
    n = len(msg.points)
    t = np.empty(n)
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    euler, rate, eacc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for i, point in enumerate(msg.points):
        if not (point.transforms and point.velocities and point.accelerations):
            raise ValueError(f"trajectory point {i}: expected transform, velocity, acceleration")
        t[i] = time_from_msg(point.time_from_start)
        pos[i] = _arr3(point.transforms[0].translation)
        euler[i] = _euler(point.transforms[0].rotation)
        vel[i] = _arr3(point.velocities[0].linear)
        acc[i] = _arr3(point.accelerations[0].linear)
    euler[:, 2] = np.unwrap(euler[:, 2])
    for i, point in enumerate(msg.points):
        rate[i] = attitude.euler_rates_from_body_rates(euler[i], _arr3(point.velocities[0].angular))
        eacc[i] = attitude.euler_acc_from_body_acc(
            euler[i], rate[i], _arr3(point.accelerations[0].angular)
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


# --- actuator command: sensor_msgs/JointState --------------------------------------------


def command_to_msg(cmd: ActuatorCommand) -> JointState:
    msg = JointState()
    msg.header.stamp = time_to_msg(cmd.stamp_s)
    msg.header.frame_id = topics.BODY_FRAME
    msg.name = list(topics.ROTOR_NAMES)
    msg.velocity = [float(w) for w in cmd.rotor_speed_cmd_rad_s]
    return msg


def command_from_msg(msg: JointState) -> ActuatorCommand:
    if list(msg.name) != list(topics.ROTOR_NAMES) or len(msg.velocity) != 4:
        raise ValueError(
            f"actuator command: expected names {list(topics.ROTOR_NAMES)} with 4 velocities, "
            f"got {list(msg.name)} with {len(msg.velocity)}"
        )
    return ActuatorCommand(time_from_msg(msg.header.stamp), np.array(msg.velocity, dtype=float))


# --- status and mission: std_msgs/String ---------------------------------------------------


def status_to_msg(event: StatusEvent) -> String:
    return String(data=event.to_json())


def status_from_msg(msg: String) -> StatusEvent:
    return StatusEvent.from_json(msg.data)


def mission_to_msg(yaml_text: str) -> String:
    return String(data=yaml_text)
