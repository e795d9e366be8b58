"""Hostile publishers for the graph tests: a fixed catalogue and a seeded random fuzzer.

Everything here is what a confused or malicious process in the same ROS domain can send on
the graph's input topics with standard message types.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Transform, Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from quad_msgs_py import convert, topics
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, VehicleState

TYPES: dict[str, Any] = {
    topics.MISSION: String,
    topics.STATE: Odometry,
    topics.TRAJECTORY: MultiDOFJointTrajectory,
    topics.ACTUATOR_CMD: JointState,
    topics.CLOCK: Clock,
    topics.STATUS: String,
}

WILD = np.array([0.0, -0.0, 1.0, -1.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf])


def _stamp(t_s: float) -> Time:
    sec = math.floor(t_s)
    return Time(sec=int(sec), nanosec=round((t_s - sec) * 1e9) % 1_000_000_000)


def _trajectory(start_s: float, t: np.ndarray, pos: np.ndarray) -> MultiDOFJointTrajectory:
    zeros = np.zeros_like(pos)
    return convert.trajectory_to_msg(
        ReferenceTrajectory(start_s, t, pos, zeros, zeros, zeros, zeros, zeros)
    )


def _raw_trajectory(points: int) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.joint_names = [topics.BODY_FRAME]
    point = MultiDOFJointTrajectoryPoint()
    point.transforms = [Transform()]
    point.velocities = [Twist()]
    point.accelerations = [Twist()]
    msg.points = [point] * points  # the same point object: cheap to build, not to send
    return msg


def catalogue(now_s: float, tick_s: float, hover: np.ndarray) -> list[tuple[str, Any, str]]:
    """``(topic, message, what it is)`` for every hostile case, stamped around ``now_s``."""
    cases: list[tuple[str, Any, str]] = []
    zero = np.zeros(3)

    def state(stamp: float, pos: Any = zero, quat: Any = None) -> Odometry:
        msg = convert.state_to_msg(VehicleState(stamp, np.asarray(pos, float), zero, zero, zero))
        if quat is not None:
            q = msg.pose.pose.orientation
            q.x, q.y, q.z, q.w = quat
        return msg

    cases += [
        (topics.STATE, state(now_s, [math.nan, 0.0, 0.0]), "NaN position"),
        (topics.STATE, state(now_s, [math.inf, 0.0, 1e308]), "inf position"),
        (topics.STATE, state(now_s, quat=(0.0, 0.0, 0.0, 0.0)), "zero quaternion"),
        (topics.STATE, state(0.0), "stamp in the past"),
        (topics.STATE, state(now_s + 1e6), "stamp far in the future"),
    ]
    t = np.linspace(0.0, 1.0, 5)
    pos = np.zeros((5, 3))
    nan_pos = pos.copy()
    nan_pos[2, 0] = math.nan
    empty = MultiDOFJointTrajectory()
    one = _raw_trajectory(1)
    backwards = _trajectory(now_s, t, pos)
    backwards.points[3].time_from_start = Duration(sec=0, nanosec=1)
    cases += [
        (topics.TRAJECTORY, empty, "empty trajectory"),
        (topics.TRAJECTORY, one, "one point"),
        (topics.TRAJECTORY, backwards, "non-monotonic times"),
        (topics.TRAJECTORY, _trajectory(now_s, t, nan_pos), "NaN position"),
        (topics.TRAJECTORY, _trajectory(now_s, t * 700.0, pos), "700 s long"),
        (topics.TRAJECTORY, _trajectory(now_s + 1e6, t, pos), "starts 1e6 s ahead"),
        (topics.TRAJECTORY, _raw_trajectory(150_000), "150,000 points"),
    ]
    k_next = round(now_s / tick_s) + 1

    def command(stamp: float, speeds: Any, names: Any = None) -> JointState:
        msg = convert.command_to_msg(ActuatorCommand(max(stamp, 0.0), hover))
        if names is not None:
            msg.name = names
        msg.velocity = [float(v) for v in speeds]
        return msg

    cases += [
        (topics.ACTUATOR_CMD, command(k_next * tick_s, hover, ["a", "b", "c", "d"]), "names"),
        (topics.ACTUATOR_CMD, command(k_next * tick_s, hover[:3]), "three rotors"),
        (topics.ACTUATOR_CMD, command(k_next * tick_s, [math.nan, *hover[1:]]), "NaN speed"),
        (topics.ACTUATOR_CMD, command(k_next * tick_s, [-1.0, *hover[1:]]), "negative speed"),
        (topics.ACTUATOR_CMD, command(k_next * tick_s, hover * 100.0), "beyond max speed"),
        (topics.ACTUATOR_CMD, command(k_next * tick_s + 0.0123, hover), "off the tick grid"),
        (topics.ACTUATOR_CMD, command((k_next + 10_000) * tick_s, hover), "far-future tick"),
    ]
    cases += [
        (topics.STATUS, String(data="[" * 100_000), "nesting bomb"),
        (topics.STATUS, String(data='{"event": "rejected", "mission": []}'), "wrong types"),
        (topics.STATUS, String(data="\x00\xff" * 100), "binary junk"),
    ]
    return cases


class Fuzzer(Node):
    """Publishes seeded random payloads on every input topic of the graph."""

    def __init__(self, seed: int, **kwargs: Any) -> None:
        super().__init__("hostile_fuzzer", **kwargs)
        self.rng = np.random.default_rng(seed)
        self.pubs = {
            name: self.create_publisher(msg_type, name, convert.TOPIC_QOS[name])
            for name, msg_type in TYPES.items()
        }
        self.sent: dict[str, int] = dict.fromkeys(TYPES, 0)
        self.makers: dict[str, Callable[[], Any]] = {
            topics.MISSION: self._make_text,
            topics.STATUS: self._make_text,
            topics.STATE: self._make_state,
            topics.TRAJECTORY: self._make_trajectory,
            topics.ACTUATOR_CMD: self._make_command,
            topics.CLOCK: self._make_clock,
        }

    def _make_float(self) -> float:
        if self.rng.random() < 0.5:
            return float(self.rng.choice(WILD))
        return float(self.rng.normal(0.0, 10.0 ** self.rng.integers(-3, 4)))

    def _make_time(self) -> Time:
        return Time(
            sec=int(self.rng.integers(0, 2**31 - 1)) if self.rng.random() < 0.3 else 0,
            nanosec=int(self.rng.integers(0, 1_000_000_000)),
        )

    def _make_text(self) -> String:
        choice = self.rng.integers(0, 6)
        if choice == 0:
            depth = int(self.rng.integers(1, 20_000))
            return String(data="[" * depth + "]" * depth)
        if choice == 1:
            return String(data="a: &a [" + "*a, " * int(self.rng.integers(1, 50)) + "]")
        if choice == 2:
            return String(
                data=f"{{goal: [{self._make_float()}, 1, 2], horizon: {self._make_float()}}}"
            )
        if choice == 3:
            raw = self.rng.integers(32, 127, size=int(self.rng.integers(0, 400)), dtype=np.uint8)
            return String(data=raw.tobytes().decode("ascii"))
        if choice == 4:
            return String(data='{"event": "failed", "mission": "vertical", "source": "x"}')
        return String(data="name: " + "x" * int(self.rng.integers(0, 5000)))

    def _make_state(self) -> Odometry:
        msg = Odometry()
        msg.header.stamp = self._make_time()
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        p.x, p.y, p.z = self._make_float(), self._make_float(), self._make_float()
        q.x, q.y, q.z, q.w = (
            self._make_float(),
            self._make_float(),
            self._make_float(),
            self._make_float(),
        )
        v, w = msg.twist.twist.linear, msg.twist.twist.angular
        v.x, v.y, v.z, w.x, w.y, w.z = (self._make_float() for _ in range(6))
        return msg

    def _make_trajectory(self) -> MultiDOFJointTrajectory:
        msg = MultiDOFJointTrajectory()
        msg.header.stamp = self._make_time()
        for _ in range(int(self.rng.integers(0, 8))):
            point = MultiDOFJointTrajectoryPoint()
            point.time_from_start = Duration(
                sec=int(self.rng.integers(-5, 5)), nanosec=int(self.rng.integers(0, 10**9))
            )
            tf, tw, ta = Transform(), Twist(), Twist()
            tf.translation.x, tf.translation.y, tf.translation.z = (
                self._make_float() for _ in range(3)
            )
            tf.rotation.w = self._make_float()
            tw.linear.x, ta.angular.z = self._make_float(), self._make_float()
            point.transforms, point.velocities, point.accelerations = [tf], [tw], [ta]
            msg.points.append(point)
        return msg

    def _make_command(self) -> JointState:
        msg = JointState()
        msg.header.stamp = self._make_time()
        msg.name = list(topics.ROTOR_NAMES) if self.rng.random() < 0.7 else ["rotor"]
        msg.velocity = [self._make_float() for _ in range(int(self.rng.integers(0, 6)))]
        return msg

    def _make_clock(self) -> Clock:
        return Clock(clock=self._make_time())

    def publish_random(self, topic_names: list[str]) -> None:
        name = topic_names[int(self.rng.integers(0, len(topic_names)))]
        self.pubs[name].publish(self.makers[name]())
        self.sent[name] += 1
