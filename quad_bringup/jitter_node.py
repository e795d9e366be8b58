"""Realtime tick jitter of the LQR node (``quad bench control --realtime-s``): an rclpy shell.

The node on the wall clock, a 100 Hz state source in another executor thread; the lateness
of each timer callback behind the tick grid and the spread of the command intervals.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from quad_lqr.node import LqrNode
from quad_msgs_py import convert, topics
from quad_msgs_py.node import default_executor as executor_for
from quad_msgs_py.types import VehicleState

__all__ = ["measure_tick_jitter"]


def measure_tick_jitter(profile_name: str, rate_hz: float, duration_s: float) -> dict[str, Any]:
    """Realtime tick jitter of the node over ``duration_s`` of wall time (``quad bench
    control``): the node on the wall clock, a 100 Hz state source in another executor
    thread; timer lateness behind the tick grid and the spread of command intervals."""

    context = rclpy.Context()
    rclpy.init(context=context)
    arrivals: list[float] = []
    try:
        node = LqrNode(
            context=context,
            parameter_overrides=[
                Parameter("use_sim_time", value=False),
                Parameter("rate_hz", value=float(rate_hz)),
                Parameter("profile", value=profile_name),
            ],
        )
        node.keep_log = True
        peer = Node("bench_state_source", context=context)
        qos = convert.TOPIC_QOS
        pub = peer.create_publisher(Odometry, topics.STATE, qos[topics.STATE])

        def publish_state() -> None:
            stamp = peer.get_clock().now().nanoseconds * 1e-9
            pub.publish(convert.state_to_msg(replace(VehicleState.hover(), stamp_s=stamp)))

        peer.create_timer(0.01, publish_state)
        peer.create_subscription(
            JointState,
            topics.ACTUATOR_CMD,
            lambda _m: arrivals.append(time.monotonic()),
            qos[topics.ACTUATOR_CMD],
        )
        peer_exec = SingleThreadedExecutor(context=context)
        peer_exec.add_node(peer)
        thread = threading.Thread(target=peer_exec.spin, daemon=True)
        thread.start()
        lqr_exec = executor_for(node)  # the one run_node gives the node in quad serve
        lqr_exec.add_node(node)
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            lqr_exec.spin_once(timeout_sec=0.05)
        lateness = np.array(node.tick_lateness_s[1:]) * 1e3
        failsafe = node.in_failsafe
        lqr_exec.shutdown()
        peer_exec.shutdown()
        thread.join(timeout=2.0)
        node.destroy_node()
        peer.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    period_ms = 1e3 / rate_hz
    intervals = np.diff(np.array(arrivals)) * 1e3 if len(arrivals) > 2 else np.zeros(1)
    dev = np.abs(intervals - period_ms)
    return {
        "duration_s": duration_s,
        "rate_hz": rate_hz,
        "ticks": int(lateness.size),
        "commands": len(arrivals),
        "timer_lateness_ms": {
            "p50": float(np.percentile(lateness, 50)) if lateness.size else math.nan,
            "p99": float(np.percentile(lateness, 99)) if lateness.size else math.nan,
        },
        "command_interval_jitter_ms": {
            "p50": float(np.percentile(dev, 50)),
            "p99": float(np.percentile(dev, 99)),
        },
        "ended_in_failsafe": failsafe,
    }
