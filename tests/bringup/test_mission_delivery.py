"""Missions sent as the README says, each from a new ``ros2 topic pub --once`` process.

The sender is the real ``ros2`` CLI where it is on PATH, else
:mod:`tests.bringup.ros2_topic_pub`, which mirrors Jazzy's ros2cli (QoS, ``-w``, keep-alive).
Before the planner became the only subscriber of ``/quad/mission``, 25 of 50 such requests were
answered (``python -m tests.bringup.mission_delivery --count 50``; every one from then on).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from quad_msgs_py import requests, topics
from tests.bringup.mission_delivery import REPO, deliver, start_serve, stop_serve

SENDER = "ros2" if shutil.which("ros2") else "mirror"


@pytest.mark.ros
@pytest.mark.slow
def test_fifty_requests_from_new_processes_are_each_answered_once(
    tmp_path: Path, serve_domain: int
) -> None:
    """50 requests (every third malformed), back to back, each from a new process in the
    README's form: each request gets exactly one answer naming it by digest, of the right
    kind, and the bag has the accepted copies but no subscription to the raw request topic.

    Two senders at a time (about 60 s). DDS does not promise the one sample of a process
    that exits: a sender that already knows the planner publishes the moment its writer
    matches, and if the planner's reader has not matched that writer before the sender is
    gone, the sample is lost. Measured with five senders at a time at load average 8-14
    (``python -m tests.bringup.mission_delivery --count 50 --parallel 5 [-- --keep-alive
    0.1]``): ros2cli's default 0.1 s keep-alive lost 4 of 400, ``--keep-alive 1`` (the
    README's form) 1 of 350; one at a time with 0.1 s, 1 of 50 in one CI run. So, as the
    README tells a user, a request with no answer is sent once more; at most one of the 50
    may need it, and every request ends answered exactly once."""
    count = 50
    bag = tmp_path / "bag"
    serve, domain = start_serve(bag, domain_id=serve_domain)
    try:
        result = deliver(domain, count, sender=SENDER, parallel=2, resend=True)
    finally:
        code = stop_serve(serve)
    assert code == 0
    assert result.sender_codes == [0] * (count + len(result.resent))
    assert len(result.resent) <= 1, f"{SENDER}: unanswered at the first send {result.resent}"
    missed = [i for i in range(count) if i not in result.answers]
    assert result.answered == count, f"{SENDER}: unanswered requests {missed}"
    assert result.duplicated == 0, result.answers
    by_digest = {
        e["request_sha256"]: e for e in result.events if e["event"] in ("accepted", "rejected")
    }
    for i, text in enumerate(result.texts):
        answer = by_digest[requests.request_digest(text)]
        assert answer["request"] == text
        assert answer["event"] == ("rejected" if i % 3 == 2 else "accepted"), answer
        if answer["event"] == "rejected":
            assert "horizon" in answer["reason"], answer

    from quad_bag import bag_info, read_bag

    info = bag_info(bag)
    assert topics.MISSION not in info.counts
    accepted = [m.msg.data for m in read_bag(bag, [topics.MISSION_ACCEPTED])]
    assert sorted(accepted) == sorted(t for i, t in enumerate(result.texts) if i % 3 != 2)
    recorded = [json.loads(m.msg.data) for m in read_bag(bag, [topics.STATUS])]
    answers = [e for e in recorded if e["event"] in ("accepted", "rejected")]
    assert sorted(e["request_sha256"] for e in answers) == sorted(
        requests.request_digest(t) for t in result.texts
    )


@pytest.mark.ros
def test_ros2_topic_pub_default_qos_does_not_match_a_transient_local_reader(
    ros_context: Any,
) -> None:
    """Why the request subscription stays volatile: ``ros2 topic pub`` offers volatile, which a
    transient_local reader does not accept (no match at all, so ``--once`` waits forever);
    a volatile reader matches and receives the request."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    node = rclpy.create_node("qos_probe", context=ros_context)
    got: dict[str, list[str]] = {"transient_local": [], "volatile": []}
    for name, durability in (
        ("transient_local", DurabilityPolicy.TRANSIENT_LOCAL),
        ("volatile", DurabilityPolicy.VOLATILE),
    ):
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=durability)
        node.create_subscription(
            String, f"/qos_probe/{name}", lambda m, n=name: got[n].append(m.data), qos
        )
    executor = rclpy.executors.SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)

    def send(topic: str, wait_s: float) -> subprocess.Popen[bytes]:
        argv = [sys.executable, "-m", "tests.bringup.ros2_topic_pub", "--once", topic]
        argv += ["std_msgs/msg/String", "{data: 'name: well'}", "--max-wait-time-secs", str(wait_s)]
        return subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    try:
        procs = {
            "transient_local": send("/qos_probe/transient_local", 3.0),
            "volatile": send("/qos_probe/volatile", 10.0),
        }
        deadline = time.monotonic() + 30.0
        while any(p.poll() is None for p in procs.values()) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(10):
            executor.spin_once(timeout_sec=0.05)
        codes = {name: p.wait(timeout=5) for name, p in procs.items()}
        errors = {name: p.communicate()[1].decode() for name, p in procs.items()}
    finally:
        executor.shutdown()
        node.destroy_node()
    assert codes["volatile"] == 0 and got["volatile"] == ["name: well"], errors["volatile"]
    assert codes["transient_local"] == 1 and got["transient_local"] == []
    assert "only got 0 subscribers" in errors["transient_local"]
