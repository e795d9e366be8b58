"""quad replay: a recorded bag played into a running subscriber arrives as recorded.

The bag is recorded here by the RecorderNode (sim time, from a talker that steps a /clock),
then ``quad replay`` runs as a real subprocess and a raw listener compares what arrives with
the bag: topics, counts, bytes, the offered QoS, and the spacing in time.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

import quad_bag
from quad_bag import replay, replay_cli
from quad_bag.recorder_node import RecorderNode
from quad_msgs_py import convert, topics
from quad_msgs_py.shell import message_class

# judged against the wall clock: `make test` runs these alone, after the rest (Makefile)
pytestmark = pytest.mark.realtime

REPO = Path(__file__).resolve().parents[2]
STEPS = 40
SIM_STEP_S = 0.05
RATE = 2.0


def _spin_until(executor: SingleThreadedExecutor, done: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
        executor.spin_once(timeout_sec=0.01)


def _record_bag(context: Any, bag_dir: Path) -> None:
    """A small sim-time run: latched trajectory, /clock + state every 20 ms wall, status."""
    talker = Node("replay_talker", context=context)
    clock_pub = talker.create_publisher(Clock, topics.CLOCK, convert.QOS_STREAM)
    state_pub = talker.create_publisher(Odometry, topics.STATE, convert.QOS_STREAM)
    status_pub = talker.create_publisher(String, topics.STATUS, convert.QOS_EVENTS)
    traj_pub = talker.create_publisher(
        MultiDOFJointTrajectory, topics.TRAJECTORY, convert.QOS_LATCHED
    )
    traj = MultiDOFJointTrajectory(joint_names=["base_link"])
    traj_pub.publish(traj)
    recorder = RecorderNode(
        context=context,
        parameter_overrides=[
            Parameter("bag_dir", value=str(bag_dir)),
            Parameter("use_sim_time", value=True),
            # the graph's topics only: a listener here cannot subscribe to /tf (no tf2_msgs
            # in the wheels); the replay of a bag with /tf is in test_foxglove
            Parameter("tf_from_state", value=False),
        ],
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(talker)
    executor.add_node(recorder)
    try:
        _spin_until(
            executor,
            lambda: state_pub.get_subscription_count() and clock_pub.get_subscription_count() >= 2,
            10.0,
            "the recorder",
        )
        for k in range(STEPS):
            t_s = k * SIM_STEP_S
            clock_pub.publish(convert.clock_to_msg(t_s))
            state = Odometry()
            state.header.stamp = convert.time_to_msg(t_s)
            state.pose.pose.position.z = 0.1 * k
            state_pub.publish(state)
            if k % 10 == 0:
                status_pub.publish(String(data=f'{{"event": "tick", "k": {k}}}'))
            end = time.monotonic() + 0.02
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.005)
        expected = {
            topics.CLOCK: STEPS,
            topics.STATE: STEPS,
            topics.STATUS: 4,
            topics.TRAJECTORY: 1,
        }
        _spin_until(
            executor,
            lambda: {n: c for n, c in recorder.summary().written.items() if c} == expected,
            10.0,
            "the recording",
        )
        recorder.finalize("test")
    finally:
        executor.shutdown()
        recorder.destroy_node()
        talker.destroy_node()


def test_replay_into_a_running_subscriber_matches_the_bag(ros_context: Any, tmp_path: Path) -> None:
    bag_dir = tmp_path / "run"
    _record_bag(ros_context, bag_dir)
    info = quad_bag.bag_info(bag_dir)
    recorded = list(quad_bag.read_bag_raw(bag_dir))
    assert not info.partial and len(recorded) == 2 * STEPS + 4 + 1
    # Sim-time log times: a state published right after /clock(t) is logged at t.
    states = [m for m in recorded if m.topic == topics.STATE]
    assert [m.log_time_ns for m in states] == [m.publish_time_ns for m in states]
    assert states[-1].log_time_ns == round((STEPS - 1) * SIM_STEP_S * 1e9)

    listener = Node("replay_listener", context=ros_context)
    arrivals: list[tuple[float, str, bytes]] = []
    for t in info.topics:
        listener.create_subscription(
            message_class(t.msgtype),
            t.name,
            lambda data, n=t.name: arrivals.append((time.monotonic(), n, data)),
            convert.TOPIC_QOS[t.name],
            raw=True,
        )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "quad_bringup.cli",
            "replay",
            str(bag_dir),
            "--rate",
            str(RATE),
            "--wait-for-subscribers",
            "30",
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    latched_durability = None
    try:
        deadline = time.monotonic() + 60.0
        exited_at = None
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            if latched_durability is None and listener.count_publishers(topics.TRAJECTORY):
                (pub_info,) = listener.get_publishers_info_by_topic(topics.TRAJECTORY)
                latched_durability = pub_info.qos_profile.durability
            if proc.poll() is not None:
                exited_at = exited_at or time.monotonic()
                if len(arrivals) >= len(recorded) or time.monotonic() - exited_at > 3.0:
                    break
    finally:
        if proc.poll() is None:
            proc.kill()
        out = proc.communicate(timeout=10)[0].decode()
        executor.shutdown()
        listener.destroy_node()
    assert proc.returncode == 0, out
    assert f"published {len(recorded)} messages" in out, out

    # Same topics, counts and bytes, per topic in the recorded order. Between processes Fast
    # DDS pads a payload with zeros to a multiple of 4 bytes; this bag was recorded in one
    # process (unpadded), so the replayed copies may carry that padding and nothing else.
    for name in info.counts:
        got = [data for _, n, data in arrivals if n == name]
        want = [m.data for m in recorded if m.topic == name]
        assert [_wire_padded(d) for d in want] == [_wire_padded(d) for d in got], name
        assert all(g[: len(w)] == w for g, w in zip(got, want, strict=True)), name
    assert latched_durability == DurabilityPolicy.TRANSIENT_LOCAL

    # Timing: the /clock and state stream arrive spaced as the log times / RATE.
    stream = [m for m in recorded if m.topic in (topics.CLOCK, topics.STATE)]
    arrived = [a for a in arrivals if a[1] in (topics.CLOCK, topics.STATE)]
    want_s = np.array([(m.log_time_ns - stream[0].log_time_ns) * 1e-9 / RATE for m in stream])
    got_s = np.array([a[0] - arrived[0][0] for a in arrived])
    error_s = np.abs(np.sort(got_s) - want_s)
    assert want_s[-1] == pytest.approx((STEPS - 1) * SIM_STEP_S / RATE, abs=SIM_STEP_S)
    # Wall-clock scheduling on a loaded 2-core machine: a median within 10 ms, no message
    # more than 80 ms off.
    assert np.median(error_s) < 0.010, error_s
    assert error_s.max() < 0.080, error_s


def _wire_padded(data: bytes) -> bytes:
    return data + b"\0" * (-len(data) % 4)


def _synthetic_bag(bag_dir: Path, n: int = 10, spacing_ns: int = 30_000_000) -> None:
    with quad_bag.BagWriter(bag_dir) as bag:
        bag.add_topic(topics.STATE, "nav_msgs/msg/Odometry")
        for i in range(n):
            msg = Odometry()
            msg.pose.pose.position.x = float(i)
            bag.write(topics.STATE, serialize_message(msg), 5_000_000_000 + i * spacing_ns)


def test_generated_clock_and_loop_in_process(ros_context: Any, tmp_path: Path) -> None:
    """A bag without /clock gets one generated from its log times; --loop repeats it."""
    from quad_bag.replay_node import ReplayNode

    bag_dir = tmp_path / "noclock"
    _synthetic_bag(bag_dir)
    info = quad_bag.bag_info(bag_dir)
    options = replay.ReplayOptions(bag=bag_dir, loop=True, clock_hz=200.0)
    node = ReplayNode(options, info, replay.selected_topics(info, options), context=ros_context)
    listener = Node("clock_listener", context=ros_context)
    clocks: list[int] = []
    states: list[float] = []
    listener.create_subscription(
        Clock,
        topics.CLOCK,
        lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
        convert.QOS_STREAM,
    )
    listener.create_subscription(
        Odometry, topics.STATE, lambda m: states.append(m.pose.pose.position.x), 10
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(listener)
    assert node.wait_for_subscribers(10.0)
    player = threading.Thread(target=node.play)
    player.start()
    try:
        _spin_until(executor, lambda: len(states) >= 25, 10.0, "two and a half passes")
    finally:
        ros_context.try_shutdown()  # ends the loop, as Ctrl-C does
        player.join(timeout=10)
        # leave the domain as found: a `quad_replay` node still alive in this process is a
        # quad graph to the next test's `quad serve` (which refuses a second graph)
        executor.shutdown()
        listener.destroy_node()
        node.destroy_node()
    assert not player.is_alive() and node.passes >= 2
    assert states[:20] == [float(i % 10) for i in range(20)]
    first_pass = clocks[: clocks.index(max(clocks)) + 1]
    assert first_pass[0] == 5_000_000_000 and first_pass[-1] == 5_270_000_000
    assert all(b >= a for a, b in itertools.pairwise(first_pass))
    assert len(first_pass) >= 10  # 200 Hz over 0.27 s, thinned by a loaded machine


def test_options_schedule_and_topic_selection(tmp_path: Path) -> None:
    bag_dir = tmp_path / "bag"
    with quad_bag.BagWriter(bag_dir) as bag:
        bag.add_topic(topics.CLOCK, "rosgraph_msgs/msg/Clock")
        bag.add_topic(topics.STATUS, "std_msgs/msg/String")
        for i in range(3):
            bag.write(topics.CLOCK, serialize_message(convert.clock_to_msg(i)), i * 10**9)
            bag.write(topics.STATUS, serialize_message(String(data="x")), i * 10**9 + 1)
    info = quad_bag.bag_info(bag_dir)
    names = lambda opts: [t.name for t in replay.selected_topics(info, opts)]  # noqa: E731
    assert names(replay.ReplayOptions(bag_dir)) == [topics.CLOCK, topics.STATUS]
    # /clock rides along with --topics so that use_sim_time nodes follow; --no-clock drops it.
    assert names(replay.ReplayOptions(bag_dir, topics=(topics.STATUS,))) == [
        topics.CLOCK,
        topics.STATUS,
    ]
    assert names(replay.ReplayOptions(bag_dir, clock=False)) == [topics.STATUS]
    with pytest.raises(quad_bag.BagError, match="expected topics of the bag"):
        replay.selected_topics(info, replay.ReplayOptions(bag_dir, topics=("/nope",)))
    msgs = list(quad_bag.read_bag_raw(bag_dir))
    items = replay.schedule(msgs, rate=4.0)
    assert [round(i.offset_s, 9) for i in items] == [0.0, 0.0, 0.25, 0.25, 0.5, 0.5]
    assert replay.clock_at(items, 0.3, rate=4.0) == 1_200_000_000
    assert replay.clock_at(items, 99.0, rate=4.0) == msgs[-1].log_time_ns
    options = replay.parse_options([str(bag_dir), "--rate", "0.5", "--loop", "--no-clock"])
    assert (options.rate, options.loop, options.clock) == (0.5, True, False)
    assert replay_cli.main([str(bag_dir), "--rate", "0"]) == 2
    assert replay_cli.main([str(tmp_path / "missing")]) == 2
