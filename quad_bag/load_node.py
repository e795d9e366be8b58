"""A load publisher for ``quad bench record``: N messages of one size at one rate on one topic.

``python -m quad_bag.load_node TOPIC --size BYTES --rate HZ --count N [--depth D]`` waits
until a subscriber has matched, publishes ``std_msgs/msg/String`` messages of ``size`` bytes
(reliable, volatile, KEEP_LAST ``depth``: the graph's stream QoS) paced to ``rate`` in
batches of at most 1 ms of messages, waits until every sample is acknowledged (at most 10 s),
and prints one JSON line: published count and the achieved rate.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

MATCH_TIMEOUT_S = 30.0
ACK_TIMEOUT_S = 10.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="quad_bag.load_node", description=__doc__)
    parser.add_argument("topic")
    parser.add_argument("--size", type=int, required=True, help="payload bytes")
    parser.add_argument("--rate", type=float, required=True, help="messages per second")
    parser.add_argument("--count", type=int, required=True)
    parser.add_argument("--depth", type=int, default=200, help="publisher history depth")
    args = parser.parse_args(argv)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("quad_bench_load")
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=args.depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )
    pub = node.create_publisher(String, args.topic, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    time.sleep(0.3)  # the recorder's reader and its history, set up
    msg = String(data="x" * args.size)
    t0 = time.perf_counter()
    sent = 0
    while sent < args.count:
        due = min(args.count, int((time.perf_counter() - t0) * args.rate) + 1)
        while sent < due:
            pub.publish(msg)
            sent += 1
        lead = sent / args.rate - (time.perf_counter() - t0)
        if lead > 0.0:
            time.sleep(min(lead, 0.001))
    elapsed = time.perf_counter() - t0
    acked = pub.wait_for_all_acked(rclpy.duration.Duration(seconds=ACK_TIMEOUT_S))
    print(json.dumps({"published": sent, "seconds": elapsed, "acked": bool(acked)}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
