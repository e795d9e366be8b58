"""Child process of test_pubsub.py: publishes one sample of every message type of the contract.

Keeps publishing (latched topics once, streams every 50 ms) until stdin closes or 20 s pass.
"""

from __future__ import annotations

import sys
import threading
import time

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_msgs_py import convert, topics
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState


def samples() -> dict[str, object]:
    t = np.linspace(0.0, 1.0, 5)
    traj = ReferenceTrajectory(
        start_stamp_s=2.0,
        t_s=t,
        pos_w_m=np.column_stack([t, 2 * t, 3 * t]),
        vel_w_mps=np.ones((5, 3)),
        acc_w_mps2=np.zeros((5, 3)),
        euler_rad=np.column_stack([0.1 * t, -0.2 * t, 0.3 + t]),
        euler_rate_rad_s=np.full((5, 3), 0.1),
        euler_acc_rad_s2=np.zeros((5, 3)),
    )
    state = VehicleState(
        1.25,
        np.array([1.0, 2.0, 3.0]),
        np.array([0.5, -0.5, 0.1]),
        np.array([0.1, -0.2, 1.0]),
        np.array([0.01, 0.02, 0.03]),
    )
    return {
        topics.STATE: convert.state_to_msg(state),
        topics.TRAJECTORY: convert.trajectory_to_msg(traj),
        topics.ACTUATOR_CMD: convert.command_to_msg(
            ActuatorCommand(1.2, np.array([1500.0, 1510.0, 1490.0, 1505.0]))
        ),
        topics.CLOCK: convert.clock_to_msg(3.5),
        topics.STATUS: convert.status_to_msg(
            StatusEvent("planned", "well", 1.0, "planner", None, {"cost": 0.7})
        ),
        topics.MISSION: convert.mission_to_msg("name: well"),
    }


TYPES = {
    topics.STATE: Odometry,
    topics.TRAJECTORY: MultiDOFJointTrajectory,
    topics.ACTUATOR_CMD: JointState,
    topics.CLOCK: Clock,
    topics.STATUS: String,
    topics.MISSION: String,
}


def main() -> None:
    rclpy.init()
    node = rclpy.create_node("contract_peer")
    msgs = samples()
    pubs = {
        name: node.create_publisher(TYPES[name], name, convert.TOPIC_QOS[name]) for name in msgs
    }
    pubs[topics.TRAJECTORY].publish(msgs[topics.TRAJECTORY])

    def tick() -> None:
        for name, pub in pubs.items():
            if name != topics.TRAJECTORY:
                pub.publish(msgs[name])

    node.create_timer(0.05, tick)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
    deadline = time.monotonic() + 20.0
    try:
        while not stop.is_set() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
