"""``ros2 topic pub`` of ROS 2 Jazzy, reproduced with rclpy (no ros2cli wheel is available here).

``python -m tests.bringup.ros2_topic_pub --once /quad/mission std_msgs/msg/String
"{data: 'name: well'}"`` behaves as the same ``ros2 topic pub`` command line does. What it
mirrors, from ros2cli's jazzy branch (0.32.x):

* ``ros2cli/node/direct.py``, ``DirectNode.__init__``: ``rclpy.init()``, a node named
  ``_ros2cli_<pid>`` without parameter services, then spinning it for ``--spin-time``
  (0.5 s) before the verb runs (a discovery head start for the DDS participant).
* ``ros2topic/verb/pub.py``, ``main``: the QoS is the ``--qos-profile`` preset (``default``:
  reliable, **volatile**, keep-last 10) with only the ``--qos-*`` options applied on top
  (``ros2topic/api/__init__.py``, ``profile_configure_short_keys``). ``pub`` does not adapt
  its QoS to the running endpoints, whatever the option help says; only ``echo`` does that
  (``ros2topic/verb/echo.py``, ``EchoVerb.choose_qos``). ``-w`` defaults to 1 with ``--once``.
* ``ros2topic/verb/pub.py``, ``publisher``: create the publisher; while
  ``get_subscription_count() < w`` sleep 0.1 s (``DEFAULT_WAIT_TIME``), up to
  ``--max-wait-time-secs``; fill the message; publish once; sleep ``--keep-alive`` (0.1 s);
  then ``DirectNode.__exit__`` destroys the node and shuts rclpy down.

Message filling: ros2cli calls ``rosidl_runtime_py.set_message_fields``, which is not installed
here; this sets the top-level fields of the YAML dictionary (enough for ``std_msgs/msg/String``).
Exit code 0 after publishing, 1 on a timeout or a bad argument (ros2cli prints the reason).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time
from typing import Any

import rclpy
import rclpy.qos
import yaml

DEFAULT_WAIT_TIME = 0.1  # ros2topic/verb/pub.py
DEFAULT_SPIN_TIME = 0.5  # ros2cli/node/direct.py DEFAULT_TIMEOUT
NODE_NAME_PREFIX = "_ros2cli"  # ros2cli/node/__init__.py


def message_class(type_name: str) -> Any:
    """``pkg/msg/Type`` -> generated class (rosidl_runtime_py.utilities.get_message)."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def qos_profile(args: argparse.Namespace) -> rclpy.qos.QoSProfile:
    """``pub.main``: the preset, then ``profile_configure_short_keys`` overrides."""
    profile = rclpy.qos.QoSPresetProfiles.get_from_short_key(args.qos_profile)
    if args.qos_durability:
        profile.durability = rclpy.qos.QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
    if args.qos_reliability:
        profile.reliability = rclpy.qos.QoSReliabilityPolicy.get_from_short_key(
            args.qos_reliability
        )
    if args.qos_depth and args.qos_depth >= 0:
        profile.depth = args.qos_depth
    elif profile.durability == rclpy.qos.QoSDurabilityPolicy.TRANSIENT_LOCAL and not profile.depth:
        profile.depth = 1
    return profile


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="ros2 topic pub")
    p.add_argument("topic_name")
    p.add_argument("message_type")
    p.add_argument("values", nargs="?", default="{}")
    p.add_argument("-1", "--once", action="store_true")
    p.add_argument("-t", "--times", type=int, default=0)
    p.add_argument("-w", "--wait-matching-subscriptions", type=int, default=None)
    p.add_argument("--max-wait-time-secs", type=float, default=None)
    p.add_argument("--keep-alive", type=float, default=0.1)
    p.add_argument("--spin-time", type=float, default=DEFAULT_SPIN_TIME)
    p.add_argument("--qos-profile", default="default")
    p.add_argument("--qos-durability", default=None)
    p.add_argument("--qos-reliability", default=None)
    p.add_argument("--qos-depth", type=int, default=None)
    # not a ros2cli option: print what had matched, for measurements (stderr, one JSON line)
    p.add_argument("--diagnose", action="store_true")
    args = p.parse_args(argv)
    if args.times not in (0, 1) or not (args.once or args.times == 1):
        p.error("this mirror plays --once only")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    profile = qos_profile(args)
    wait = args.wait_matching_subscriptions
    wait = 1 if wait is None else wait  # int(times != 0) with --once
    values = yaml.safe_load(args.values)
    if not isinstance(values, dict):
        print("The passed value needs to be a dictionary in YAML format", file=sys.stderr)
        return 1
    # DirectNode.__init__
    rclpy.init()
    node = rclpy.create_node(f"{NODE_NAME_PREFIX}_{os.getpid()}", start_parameter_services=False)
    try:
        spun = [False]
        timer = node.create_timer(args.spin_time, lambda: spun.__setitem__(0, True))
        while not spun[0]:
            rclpy.spin_once(node)
        node.destroy_timer(timer)
        # pub.publisher
        msg_type = message_class(args.message_type)
        pub = node.create_publisher(msg_type, args.topic_name, profile)
        waited = 0.0
        while pub.get_subscription_count() < wait:
            if args.max_wait_time_secs is not None and args.max_wait_time_secs <= waited:
                print(
                    f"Timed out waiting for subscribers: Expected {wait} subcribers but only "
                    f"got {pub.get_subscription_count()} subscribers",
                    file=sys.stderr,
                )
                return 1
            time.sleep(DEFAULT_WAIT_TIME)
            waited += DEFAULT_WAIT_TIME
        msg = msg_type()
        for key, value in values.items():
            setattr(msg, key, value)
        matched_at_publish = pub.get_subscription_count()
        pub.publish(msg)
        time.sleep(args.keep_alive)
        if args.diagnose:
            known = node.get_subscriptions_info_by_topic(args.topic_name)
            report = {
                "waited_s": round(waited, 1),
                "matched_at_publish": matched_at_publish,
                "matched_after_keep_alive": pub.get_subscription_count(),
                "subscribers_in_graph": sorted(i.node_name for i in known),
            }
            print(json.dumps(report), file=sys.stderr)
    finally:
        # DirectNode.__exit__
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
