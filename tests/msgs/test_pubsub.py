"""Real rclpy + Fast DDS across two processes: every message type of the contract arrives intact."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from quad_msgs_py import convert, topics
from tests.msgs.peer_publisher import TYPES, samples


def test_every_message_type_crosses_processes(ros_context: Any) -> None:
    node = Node("contract_listener", context=ros_context)
    received: dict[str, Any] = {}
    for name, msg_type in TYPES.items():
        node.create_subscription(
            msg_type, name, lambda m, n=name: received.setdefault(n, m), convert.TOPIC_QOS[name]
        )
    peer = subprocess.Popen(
        [sys.executable, "-m", "tests.msgs.peer_publisher"],
        stdin=subprocess.PIPE,
        cwd=Path(__file__).resolve().parents[2],
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while len(received) < len(TYPES) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            assert peer.poll() is None, f"peer exited early with {peer.returncode}"
    finally:
        assert peer.stdin is not None
        peer.stdin.close()
        peer.wait(timeout=10)
        executor.shutdown()
        node.destroy_node()
    assert set(received) == set(TYPES), f"missing {set(TYPES) - set(received)}"
    expected = samples()
    state = convert.state_from_msg(received[topics.STATE])
    np.testing.assert_allclose(
        state.as_vector(), convert.state_from_msg(expected[topics.STATE]).as_vector(), atol=1e-12
    )
    traj = convert.trajectory_from_msg(received[topics.TRAJECTORY])
    np.testing.assert_allclose(
        traj.states, convert.trajectory_from_msg(expected[topics.TRAJECTORY]).states, atol=1e-12
    )
    cmd = convert.command_from_msg(received[topics.ACTUATOR_CMD])
    np.testing.assert_array_equal(cmd.rotor_speed_cmd_rad_s, [1500.0, 1510.0, 1490.0, 1505.0])
    assert convert.clock_from_msg(received[topics.CLOCK]) == 3.5
    assert convert.status_from_msg(received[topics.STATUS]).metrics == {"cost": 0.7}
    assert received[topics.MISSION].data == "name: well"
