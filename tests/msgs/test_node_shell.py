"""The node shell's executor choice and drained subscriptions, on real rclpy."""

from __future__ import annotations

import time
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


@pytest.mark.parametrize("executor_kind", ["events", "single"])
def test_a_drained_subscription_takes_its_backlog_in_order(
    ros_context: Any, monkeypatch: pytest.MonkeyPatch, executor_kind: str
) -> None:
    monkeypatch.setenv("QUAD_EXECUTOR", executor_kind)
    node = GuardedNode("drained", source="test", context=ros_context, report_status=False)
    got: list[str] = []
    rounds: list[int] = []

    def on_message(msg: String) -> None:
        got.append(msg.data)

    sub = node.create_subscription(String, "/drain", on_message, 500, drain=True)
    inner = sub.callback

    def counted(msg: String) -> None:  # counts the executor's rounds
        rounds.append(1)
        inner(msg)

    sub.callback = counted
    pub = node.create_publisher(String, "/drain", 500)
    executor = default_executor(node)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        for i in range(300):
            pub.publish(String(data=str(i)))
        time.sleep(0.3)  # all queued before the first round
        deadline = time.monotonic() + 10.0
        while len(got) < 300 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert got == [str(i) for i in range(300)]
        assert len(rounds) < 30  # one executor round took many messages
    finally:
        executor.shutdown()
        node.destroy_node()
