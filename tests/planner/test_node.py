"""The planner node over real DDS in a private rclpy Context (no sim, no LQR: this test
plays both the vehicle, publishing its state, and the user)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from nav_msgs.msg import Odometry, Path
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from quad_msgs_py import convert, topics
from quad_msgs_py.types import VehicleState
from quad_planner.node import PlannerNode


class Harness(Node):
    """Publishes missions and states; records status events, trajectories, paths, markers."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("planner_test_harness", **kwargs)
        self.events: list[dict[str, Any]] = []
        self.trajectories: list[MultiDOFJointTrajectory] = []
        self.paths: list[Path] = []
        self.markers: list[MarkerArray] = []
        self.mission_pub = self.create_publisher(String, topics.MISSION, convert.QOS_EVENTS)
        self.state_pub = self.create_publisher(Odometry, topics.STATE, convert.QOS_STREAM)
        self.create_subscription(
            String,
            topics.STATUS,
            lambda m: self.events.append(json.loads(m.data)),
            convert.QOS_EVENTS,
        )
        self.create_subscription(
            MultiDOFJointTrajectory,
            topics.TRAJECTORY,
            self.trajectories.append,
            convert.QOS_LATCHED,
        )
        self.create_subscription(Path, topics.PLANNED_PATH, self.paths.append, convert.QOS_LATCHED)
        self.create_subscription(
            MarkerArray, topics.MARKERS, self.markers.append, convert.QOS_LATCHED
        )

    def kinds(self) -> list[str]:
        return [e["event"] for e in self.events]


def _spin_until(
    executor: MultiThreadedExecutor, done: Callable[[], bool], timeout_s: float
) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def test_mission_in_plan_out_then_a_bad_request_leaves_the_plan_latched(ros_context: Any) -> None:
    planner = PlannerNode(
        context=ros_context, parameter_overrides=[Parameter("use_sim_time", value=True)]
    )
    harness = Harness(context=ros_context)
    executor = MultiThreadedExecutor(num_threads=3, context=ros_context)
    executor.add_node(planner)
    executor.add_node(harness)
    late: Node | None = None
    try:
        assert _spin_until(executor, lambda: harness.mission_pub.get_subscription_count() > 0, 10)
        hover = VehicleState(2.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 3)
        harness.state_pub.publish(convert.state_to_msg(hover))
        harness.mission_pub.publish(convert.mission_to_msg("name: vertical"))
        assert _spin_until(executor, lambda: "planned" in harness.kinds(), 60), harness.events
        assert _spin_until(executor, lambda: bool(harness.trajectories and harness.paths), 10)
        assert harness.kinds()[:2] == ["accepted", "planned"]
        planned = harness.events[1]
        for key in ("solve_time_s", "iterations", "cost", "cost_bound", "cost_ratio"):
            assert isinstance(planned[key], int | float), planned
        assert planned["basis"] == "laguerre" and planned["order"] == 12
        assert 1.0 - 1e-3 <= planned["cost_ratio"] <= 1.05

        traj = convert.trajectory_from_msg(harness.trajectories[-1])
        assert traj.start_stamp_s == pytest.approx(2.1)  # state stamp + start_delay_s
        np.testing.assert_allclose(traj.pos_w_m[0], 0.0, atol=1e-9)
        assert np.linalg.norm(traj.pos_w_m[-1] - [0.0, 0.0, 5.0]) <= 0.25
        assert traj.duration_s == pytest.approx(7.0)
        assert len(harness.paths[-1].poses) > 100
        assert _spin_until(executor, lambda: bool(harness.markers), 5)
        namespaces = {m.ns for m in harness.markers[-1].markers}
        assert "goal" in namespaces

        # a malformed request: rejected with the validation message, nothing re-planned
        harness.mission_pub.publish(convert.mission_to_msg("{goal: [1, 2], horizon: 5}"))
        assert _spin_until(executor, lambda: "rejected" in harness.kinds(), 10)
        rejected = harness.events[-1]
        assert "goal" in rejected["reason"] and "3 or 4 numbers" in rejected["reason"]
        count = len(harness.trajectories)
        executor.spin_once(timeout_sec=0.3)
        assert len(harness.trajectories) == count

        # a late joiner still receives the plan in force (transient_local)
        late = Node("late_joiner", context=ros_context)
        got: list[MultiDOFJointTrajectory] = []
        late.create_subscription(
            MultiDOFJointTrajectory, topics.TRAJECTORY, got.append, convert.QOS_LATCHED
        )
        executor.add_node(late)
        assert _spin_until(executor, lambda: bool(got), 10)
        again = convert.trajectory_from_msg(got[-1])
        np.testing.assert_allclose(again.pos_w_m, traj.pos_w_m)

        # after the horizon, settled inside the tolerance: reached
        at_goal = VehicleState(9.5, [0.0, 0.0, 4.9], [0.0, 0.0, 0.01], [0.0] * 3, [0.0] * 3)
        harness.state_pub.publish(convert.state_to_msg(at_goal))
        assert _spin_until(executor, lambda: "reached" in harness.kinds(), 10), harness.events
    finally:
        executor.shutdown()
        for node in (planner, harness, late):
            if node is not None:
                node.destroy_node()


def test_infeasible_request_fails_with_a_reason(ros_context: Any) -> None:
    planner = PlannerNode(context=ros_context)
    harness = Harness(context=ros_context)
    executor = MultiThreadedExecutor(num_threads=3, context=ros_context)
    executor.add_node(planner)
    executor.add_node(harness)
    try:
        assert _spin_until(executor, lambda: harness.mission_pub.get_subscription_count() > 0, 10)
        harness.state_pub.publish(convert.state_to_msg(VehicleState.hover()))
        harness.mission_pub.publish(convert.mission_to_msg("{name: obstacle, horizon: 1.0}"))
        assert _spin_until(executor, lambda: "failed" in harness.kinds(), 30), harness.events
        failed = harness.events[-1]
        assert failed["reason"].startswith("horizon:") and "tilt limit" in failed["reason"]
        assert not harness.trajectories
    finally:
        executor.shutdown()
        planner.destroy_node()
        harness.destroy_node()
