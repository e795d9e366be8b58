"""The whole graph in one process: every node in one executor and a private rclpy Context.

These are the tests to copy when you write your own: build the nodes with
``parameter_overrides``, spin them together, talk to them over real DDS like a user would
(``/quad/mission`` in, ``/quad/status`` out), and check what the vehicle did.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String

from quad_lqr.node import LqrNode
from quad_msgs_py import convert, load_catalog, load_vehicle, parse_mission, topics
from quad_planner.node import PlannerNode
from quad_sim.node import SimNode


class User(Node):
    """Plays the user: sends a mission, collects status events and the flown states."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("test_user", **kwargs)
        self.events: list[dict[str, Any]] = []
        self.positions: list[np.ndarray] = []
        self.mission_pub = self.create_publisher(String, topics.MISSION, convert.QOS_EVENTS)
        self.create_subscription(
            String,
            topics.STATUS,
            lambda m: self.events.append(json.loads(m.data)),
            convert.QOS_EVENTS,
        )
        self.create_subscription(
            Odometry,
            topics.STATE,
            lambda m: self.positions.append(convert.state_from_msg(m).pos_w_m),
            convert.QOS_STREAM,
        )

    def kinds(self) -> list[str]:
        return [e["event"] for e in self.events]


def fly(context: Any, mission: str, profile: str, seed: int = 0) -> User:
    sim_time = [Parameter("use_sim_time", value=True)]
    nodes = [
        SimNode(
            context=context,
            parameter_overrides=[
                Parameter("clock_mode", value="lockstep"),
                Parameter("seed", value=seed),
                Parameter("mission", value=mission),
            ],
        ),
        LqrNode(
            context=context, parameter_overrides=[*sim_time, Parameter("profile", value=profile)]
        ),
        PlannerNode(context=context, parameter_overrides=sim_time),
    ]
    user = User(context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    for node in [*nodes, user]:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        # the planner alone subscribes to requests (the sim gets its latched accepted copy)
        while user.mission_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        user.mission_pub.publish(convert.mission_to_msg(mission))
        deadline = time.monotonic() + 240.0
        ends = {"reached", "failed", "rejected", "collision"}
        while not ends & set(user.kinds()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        for node in [*nodes, user]:
            node.destroy_node()
    return user


@pytest.mark.slow
@pytest.mark.parametrize("mission", ["vertical", "obstacle", "well"])
def test_graph_flies_the_papers_missions_in_one_process(ros_context: Any, mission: str) -> None:
    user = fly(ros_context, f"name: {mission}", profile="tuned")
    kinds = user.kinds()
    assert "accepted" in kinds and "planned" in kinds, user.events
    assert "reached" in kinds, user.events
    assert "collision" not in kinds
    spec = parse_mission(f"name: {mission}", load_catalog())
    final = user.positions[-1]
    assert np.linalg.norm(final - np.array(spec.goal_w_m)) <= spec.tolerance_m
    radius = load_vehicle().collision_radius_m
    for obstacle in spec.obstacles:
        clearances = [obstacle.clearance_m(tuple(p)) for p in user.positions]
        assert min(clearances) > radius - 0.08  # shaft rim skimming tolerance (config/sim.yaml)
