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
* ``nav_msgs/Path`` (the planned path, for RViz and Foxglove) and
  ``visualization_msgs/MarkerArray`` (the mission's obstacles and goal ball), both in
  ``world``.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PoseStamped, Quaternion, Transform, Twist, Vector3
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from quad_msgs_py import attitude, encode, topics, wire

# One implementation of every message -> record conversion, for live and bag-decoded
# messages alike (re-exported here as the conversion API).
from quad_msgs_py.decode import (
    command_from_msg,
    state_from_msg,
    time_from_msg,
    trajectory_from_msg,
)

__all__ = [
    "QOS_ACCEPTED",
    "QOS_EVENTS",
    "QOS_LATCHED",
    "QOS_STREAM",
    "TOPIC_QOS",
    "clock_from_msg",
    "clock_to_msg",
    "command_from_msg",
    "command_to_msg",
    "duration_to_msg",
    "markers_to_msg",
    "mission_to_msg",
    "path_to_msg",
    "quaternion_msg",
    "state_from_msg",
    "state_to_msg",
    "status_from_msg",
    "status_to_msg",
    "time_from_msg",
    "time_to_msg",
    "trajectory_from_msg",
    "trajectory_to_cdr",
    "trajectory_to_msg",
]
from quad_msgs_py.mission import Cylinder, MissionSpec, Obstacle, Sphere
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState

#: Commands, state and clock: reliable and volatile (every tick matters in lockstep, so
#: reliable rather than best effort). Reliable KEEP_LAST still drops a sample once the
#: writer's history overwrites it before a slow reader acknowledged it, and a lockstep flight
#: publishes in bursts as fast as the graph allows: 5000 samples (100 s of states at 50 Hz)
#: of history let a recorder or witness fall behind for a while without losing anything. 200
#: was enough at 5x real time; at 20x a loaded recorder lost 82 of 2101 states.
QOS_STREAM = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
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
#: Missions and status events: reliable, deep enough that a burst is not dropped. Mission
#: requests must stay VOLATILE: ``ros2 topic pub`` offers volatile (its ``default`` preset), and a
#: transient_local reader does not match a volatile writer at all (requested > offered).
QOS_EVENTS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: Accepted requests (planner -> sim, recorder): latched so a late reader gets the mission in
#: force (the newest of the last 10), and 10 deep so a burst of requests does not overwrite
#: one before the recorder acknowledged it (reliable KEEP_LAST drops unacknowledged samples).
QOS_ACCEPTED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
TOPIC_QOS = {
    topics.MISSION: QOS_EVENTS,
    topics.MISSION_ACCEPTED: QOS_ACCEPTED,
    topics.OBSTACLES: QOS_EVENTS,
    topics.OBSTACLES_ACCEPTED: QOS_ACCEPTED,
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
    sec, nanosec = encode.time_parts(stamp_s)
    return Time(sec=sec, nanosec=nanosec)


def duration_to_msg(duration_s: float) -> Duration:
    sec, nanosec = encode.duration_parts(duration_s)
    return Duration(sec=sec, nanosec=nanosec)


def clock_to_msg(stamp_s: float) -> Clock:
    return Clock(clock=time_to_msg(stamp_s))


def clock_from_msg(msg: Clock) -> float:
    return time_from_msg(msg.clock)


# --- geometry helpers -------------------------------------------------------------------


def _v(values: tuple[float, float, float]) -> Vector3:
    return Vector3(x=values[0], y=values[1], z=values[2])


def _vec3(values: np.ndarray) -> Vector3:
    return Vector3(x=float(values[0]), y=float(values[1]), z=float(values[2]))


def _quat(euler_rad: np.ndarray) -> Quaternion:
    q = attitude.quaternion_from_euler(euler_rad)
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def quaternion_msg(euler_rad: np.ndarray) -> Quaternion:
    """geometry_msgs/Quaternion of Euler angles (phi, theta, psi), our convention."""
    return _quat(np.asarray(euler_rad, dtype=float))


# --- state: nav_msgs/Odometry -------------------------------------------------------------


def state_to_msg(state: VehicleState, body_frame: str = topics.BODY_FRAME) -> Odometry:
    """VehicleState -> Odometry (pose in world, twist in base_link; REP 105/147).
    ``body_frame``: the child frame, ``NAME/base_link`` in a namespace (topics.body_frame)."""
    f = encode.state_fields(state)
    msg = Odometry()
    msg.header.stamp = Time(sec=f.stamp[0], nanosec=f.stamp[1])
    msg.header.frame_id = topics.WORLD_FRAME
    msg.child_frame_id = body_frame
    p = msg.pose.pose.position
    p.x, p.y, p.z = f.position
    x, y, z, w = f.orientation
    msg.pose.pose.orientation = Quaternion(x=x, y=y, z=z, w=w)
    msg.twist.twist.linear = _v(f.linear_b)
    msg.twist.twist.angular = _v(f.angular_b)
    return msg


# --- trajectory: trajectory_msgs/MultiDOFJointTrajectory ---------------------------------


def trajectory_to_msg(traj: ReferenceTrajectory) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = time_to_msg(traj.start_stamp_s)
    msg.header.frame_id = topics.WORLD_FRAME
    msg.joint_names = [topics.BODY_FRAME]
    points = []
    for i in range(traj.num_samples):
        f = encode.trajectory_point_fields(traj, i)
        qx, qy, qz, qw = f.rotation
        pose = Transform(translation=_v(f.translation), rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))
        vel = Twist(linear=_v(f.linear_vel), angular=_v(f.angular_vel_b))
        acc = Twist(linear=_v(f.linear_acc), angular=_v(f.angular_acc_b))
        sec, nanosec = f.time_from_start
        points.append(
            MultiDOFJointTrajectoryPoint(
                transforms=[pose],
                velocities=[vel],
                accelerations=[acc],
                time_from_start=Duration(sec=sec, nanosec=nanosec),
            )
        )
    msg.points = points
    return msg


def trajectory_to_cdr(traj: ReferenceTrajectory) -> bytes:
    """:func:`trajectory_to_msg`'s message, serialised: the same bytes, written with numpy
    (:mod:`quad_msgs_py.wire`; a publisher sends bytes as they are)."""
    return wire.trajectory_to_cdr(traj, topics.WORLD_FRAME, topics.BODY_FRAME)


# --- actuator command: sensor_msgs/JointState --------------------------------------------


def command_to_msg(cmd: ActuatorCommand) -> JointState:
    msg = JointState()
    msg.header.stamp = time_to_msg(cmd.stamp_s)
    msg.header.frame_id = topics.BODY_FRAME
    msg.name = list(topics.ROTOR_NAMES)
    msg.velocity = [float(w) for w in cmd.rotor_speed_cmd_rad_s]
    return msg


# --- status and mission: std_msgs/String ---------------------------------------------------


def status_to_msg(event: StatusEvent) -> String:
    return String(data=event.to_json())


def status_from_msg(msg: String) -> StatusEvent:
    return StatusEvent.from_json(msg.data)


def mission_to_msg(yaml_text: str) -> String:
    return String(data=yaml_text)


#: How tall a cylinder obstacle is drawn [m]: it is infinite to the planner and the sim.
CYLINDER_DRAWN_M = 20.0


def path_to_msg(traj: ReferenceTrajectory, dt_s: float) -> Path:
    """The plan's path sampled every ``dt_s`` (and its last point), for a viewer."""
    msg = Path()
    msg.header.frame_id = topics.WORLD_FRAME
    msg.header.stamp = time_to_msg(traj.start_stamp_s)
    step = max(1, round(dt_s / float(traj.t_s[1] - traj.t_s[0])))
    for i in [*range(0, traj.num_samples, step), traj.num_samples - 1]:
        pose = PoseStamped()
        pose.header.frame_id = topics.WORLD_FRAME
        pose.header.stamp = time_to_msg(traj.start_stamp_s + float(traj.t_s[i]))
        p = traj.pos_w_m[i]
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, p)
        pose.pose.orientation = quaternion_msg(traj.euler_rad[i])
        msg.poses.append(pose)
    return msg


def _obstacle_marker(i: int, obstacle: Obstacle, goal_z_m: float) -> Marker:
    m = Marker(ns="obstacles", id=i, action=Marker.ADD)
    m.header.frame_id = topics.WORLD_FRAME
    m.pose.orientation.w = 1.0
    m.color.r, m.color.g, m.color.b, m.color.a = 0.8, 0.3, 0.2, 0.6
    if isinstance(obstacle, Sphere):
        m.type = Marker.SPHERE
        (m.pose.position.x, m.pose.position.y, m.pose.position.z) = obstacle.center_w_m
        m.scale.x = m.scale.y = m.scale.z = 2.0 * obstacle.radius_m
    elif isinstance(obstacle, Cylinder):
        m.type = Marker.CYLINDER
        m.pose.position.x, m.pose.position.y = obstacle.center_xy_w_m
        m.scale.x = m.scale.y = 2.0 * obstacle.radius_m
        m.scale.z = CYLINDER_DRAWN_M
    else:  # a shaft: drawn from its rim to a metre below the goal, faint (one looks into it)
        depth = max(1.0, obstacle.top_z_m - goal_z_m + 1.0)
        m.type = Marker.CYLINDER
        m.pose.position.x, m.pose.position.y = obstacle.center_xy_w_m
        m.pose.position.z = obstacle.top_z_m - 0.5 * depth
        m.scale.x = m.scale.y = 2.0 * obstacle.radius_m
        m.scale.z = depth
        m.color.a = 0.25
    return m


def markers_to_msg(spec: MissionSpec) -> MarkerArray:
    """The mission's obstacles and its goal ball (the tolerance), after clearing the last
    mission's: what a viewer draws beside the path."""
    out = MarkerArray()
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = topics.WORLD_FRAME
    out.markers.append(clear)
    for i, obstacle in enumerate(spec.obstacles):
        out.markers.append(_obstacle_marker(i, obstacle, spec.goal_w_m[2]))
    goal = Marker(ns="goal", id=0, type=Marker.SPHERE, action=Marker.ADD)
    goal.header.frame_id = topics.WORLD_FRAME
    goal.pose.orientation.w = 1.0
    (goal.pose.position.x, goal.pose.position.y, goal.pose.position.z) = spec.goal_w_m
    goal.scale.x = goal.scale.y = goal.scale.z = 2.0 * spec.tolerance_m
    goal.color.g, goal.color.a = 0.8, 0.5
    out.markers.append(goal)
    return out
