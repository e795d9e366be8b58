"""Child process of the serve test: plays ``ros2 topic pub --once /quad/mission ...``.

Usage: python -m tests.bringup.send_mission 'YAML' ; waits until the planner matched, publishes
once, and then prints every /quad/status event as a JSON line until the event named in
``--until`` (default reached) or failed/rejected arrives, or 60 s pass.
"""

from __future__ import annotations

import argparse
import json
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from quad_msgs_py import convert, topics


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("mission")
    parser.add_argument("--until", default="reached")
    parser.add_argument("--timeout", type=float, default=60.0)
    # the planner is the only subscriber of /quad/mission (as `ros2 topic pub --once` waits)
    parser.add_argument("--subscribers", type=int, default=1)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("mission_sender")
    events: list[dict[str, object]] = []
    node.create_subscription(
        String, topics.STATUS, lambda m: events.append(json.loads(m.data)), convert.QOS_EVENTS
    )
    pub = node.create_publisher(String, topics.MISSION, convert.QOS_EVENTS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    code = 1
    try:
        deadline = time.monotonic() + args.timeout
        while pub.get_subscription_count() < args.subscribers and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.2)  # let the status subscription match too
        pub.publish(String(data=args.mission))
        seen = 0
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            for event in events[seen:]:
                print(json.dumps(event), flush=True)
            seen = len(events)
            kinds = {e["event"] for e in events}
            if args.until in kinds:
                code = 0
                break
            if kinds & {"failed", "rejected", "collision"}:
                break
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
