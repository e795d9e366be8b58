"""The node shell's executor choice, on real rclpy."""

from __future__ import annotations

from typing import Any

import pytest
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from quad_msgs_py.node import default_executor
from quad_msgs_py.shell import GuardedNode

pytestmark = pytest.mark.ros


def test_events_executor_unless_a_callback_takes_the_message_info(
    ros_context: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    plain = GuardedNode("plain", source="test", context=ros_context, report_status=False)
    plain.create_subscription(String, "/t", lambda _m: None, 10)
    with_info = GuardedNode("info", source="test", context=ros_context, report_status=False)
    with_info.create_subscription(String, "/t", lambda _m, _i: None, 10)
    try:
        assert not isinstance(default_executor(plain), SingleThreadedExecutor)
        assert isinstance(default_executor(with_info), SingleThreadedExecutor)
        monkeypatch.setenv("QUAD_EXECUTOR", "single")
        assert isinstance(default_executor(plain), SingleThreadedExecutor)
    finally:
        plain.destroy_node()
        with_info.destroy_node()
