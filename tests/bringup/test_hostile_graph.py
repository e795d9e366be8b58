"""Hostile publishers against the whole graph while a mission flies (real DDS, one process).

The sim, LQR, planner and recorder run in one executor; a second node publishes what a
confused or malicious process in the domain could: every hostile case of a catalogue once,
then seeded random payloads on every input topic. What must hold: no callback exception
escapes the executor (every node alive), each refusal is answered on ``/quad/status`` by the
node that refused it, the mission's outcome is reported, and the bag reads back.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from quad_bag.recorder_node import RecorderNode
from quad_lqr.node import LqrNode
from quad_msgs_py import convert, load_vehicle, topics
from quad_planner.node import PlannerNode
from quad_sim.core import hover_command
from quad_sim.node import SimNode
from tests.bringup.hostile import TYPES, Fuzzer, catalogue

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ENDS = {"reached", "failed", "collision"}
#: Status sources of the graph's nodes (the fuzzer forges events from others).
GRAPH_SOURCES = {"planner", "quad_sim", "quad_lqr"}


class Watcher(Node):
    """Sends the mission and collects status events and the sim clock."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("hostile_watcher", **kwargs)
        self.events: list[dict[str, Any]] = []
        self.clock_s = 0.0
        self.mission_pub = self.create_publisher(String, topics.MISSION, convert.QOS_EVENTS)
        self.create_subscription(String, topics.STATUS, self._on_status, 50)
        self.create_subscription(Clock, topics.CLOCK, self._on_clock, convert.QOS_STREAM)

    def _on_status(self, msg: String) -> None:
        try:  # the hostile nodes publish junk, and fake events, on /quad/status too
            event = convert.status_from_msg(msg)
        except ValueError:
            return
        if event.source in GRAPH_SOURCES:
            self.events.append(json.loads(event.to_json()))

    def _on_clock(self, msg: Clock) -> None:
        self.clock_s = max(self.clock_s, convert.clock_from_msg(msg))

    def kinds(self) -> set[str]:
        return {e["event"] for e in self.events}


def _graph(context: Any, bag_dir: Path | None) -> list[Node]:
    sim_time = [Parameter("use_sim_time", value=True)]
    nodes: list[Node] = [
        SimNode(
            context=context,
            parameter_overrides=[
                Parameter("clock_mode", value="lockstep"),
                Parameter("seed", value=3),
            ],
        ),
        LqrNode(context=context, parameter_overrides=sim_time),
        PlannerNode(context=context, parameter_overrides=sim_time),
    ]
    if bag_dir is not None:
        nodes.append(
            RecorderNode(
                context=context,
                parameter_overrides=[*sim_time, Parameter("bag_dir", value=str(bag_dir))],
            )
        )
    return nodes


def _spin_until(executor: MultiThreadedExecutor, done: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)  # a callback exception would raise here
    return bool(done())


def test_every_hostile_case_is_refused_and_the_mission_still_flies(ros_context: Any) -> None:
    nodes = _graph(ros_context, None)
    watcher = Watcher(context=ros_context)
    hostile = Node("hostile_catalogue", context=ros_context)
    pubs = {
        name: hostile.create_publisher(t, name, convert.TOPIC_QOS[name])
        for name, t in TYPES.items()
    }
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    for node in [*nodes, watcher, hostile]:
        executor.add_node(node)
    hover = hover_command(load_vehicle())
    try:
        assert _spin_until(executor, lambda: watcher.mission_pub.get_subscription_count() >= 1, 20)
        assert _spin_until(executor, lambda: pubs[topics.STATE].get_subscription_count() >= 2, 20)
        watcher.mission_pub.publish(convert.mission_to_msg("name: vertical"))
        assert _spin_until(executor, lambda: "planned" in watcher.kinds(), 60), watcher.events
        assert _spin_until(executor, lambda: watcher.clock_s >= 1.0, 60)
        cases = catalogue(watcher.clock_s, 0.1, hover)
        sim, lqr, _planner = nodes
        # One case at a time, until the node that must refuse it has (the trajectory topic
        # keeps one sample, latched depth 1: a burst would replace unread cases by the next).
        judge = {topics.TRAJECTORY: lqr, topics.ACTUATOR_CMD: sim}
        for name, msg, _what in cases:
            node = judge.get(name)
            before = node.guard.total(name) if node is not None else 0  # type: ignore[attr-defined]
            pubs[name].publish(msg)
            _spin_until(
                executor,
                lambda n=node, t=name, b=before: n is not None and n.guard.total(t) > b,
                10.0 if node is not None else 0.05,
            )
        assert _spin_until(executor, lambda: bool(ENDS & watcher.kinds()), 120), watcher.events
        _spin_until(executor, lambda: False, 1.0)  # the last refusals' status events
    finally:
        executor.shutdown()
        for node in [*nodes, watcher, hostile]:
            node.destroy_node()
    kinds = [e["event"] for e in watcher.events]
    assert "reached" in kinds, watcher.events
    assert "collision" not in kinds and "error" not in kinds, watcher.events
    refused = Counter(
        (e["source"], e.get("topic")) for e in watcher.events if e["event"] == "rejected"
    )
    # Each node refused on each of its input topics (throttled: at least one report each).
    assert refused[("quad_lqr", topics.STATE)] >= 1, refused
    assert refused[("quad_lqr", topics.TRAJECTORY)] >= 1, refused
    assert refused[("planner", topics.STATE)] >= 1, refused
    assert refused[("quad_sim", topics.ACTUATOR_CMD)] >= 1, refused
    # The second publisher on the single-publisher topics is named.
    warnings = [e for e in watcher.events if e["event"] == "warning"]
    assert {e["topic"] for e in warnings} >= {topics.STATE, topics.ACTUATOR_CMD}, warnings
    assert all("hostile_catalogue" in " ".join(e["publishers"]) for e in warnings)
    if "failsafe" in kinds:  # a broken pose stamped as the newest: failsafe, then back
        assert "recovered" in kinds
    # Every case was refused, not just reported once: the guards' own counts, per node/topic.
    sim, lqr, planner = nodes
    per_topic = Counter(name for name, _m, _w in cases)
    assert sim.guard.total(topics.ACTUATOR_CMD) == per_topic[topics.ACTUATOR_CMD]  # type: ignore[attr-defined]
    assert lqr.guard.total(topics.TRAJECTORY) == per_topic[topics.TRAJECTORY]  # type: ignore[attr-defined]
    assert lqr.trajectories_accepted == 1  # type: ignore[attr-defined]  # the planner's plan only
    # States: past and far-future stamps always; NaN poses are refused when stamped before
    # the newest state, otherwise they are a broken estimate and go to the failsafe.
    assert lqr.guard.total(topics.STATE) >= 2  # type: ignore[attr-defined]
    assert planner.guard.total(topics.STATE) >= 3  # type: ignore[attr-defined]
    # Junk on /quad/status (the nodes' output, read only to coordinate) is ignored, never
    # answered there (that would echo a flood) and never an error: no incident at all.
    for node in nodes:
        assert node.guard.total(topics.STATUS) == 0  # type: ignore[attr-defined]


def test_random_payloads_on_every_input_topic(ros_context: Any, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    bag_dir = tmp_path / "bag"
    nodes = _graph(ros_context, bag_dir)
    watcher = Watcher(context=ros_context)
    fuzzer = Fuzzer(seed=7, context=ros_context)
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    for node in [*nodes, watcher, fuzzer]:
        executor.add_node(node)
    # /clock is fuzzed too, at a tenth of the other topics' rate.
    fuzzed = [n for n in TYPES if n != topics.CLOCK] * 10 + [topics.CLOCK]
    recorder = nodes[-1]
    try:
        assert _spin_until(executor, lambda: watcher.mission_pub.get_subscription_count() >= 1, 20)
        watcher.mission_pub.publish(convert.mission_to_msg("name: vertical"))
        assert _spin_until(executor, lambda: "planned" in watcher.kinds(), 60), watcher.events
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline:
            fuzzer.publish_random(fuzzed)
            executor.spin_once(timeout_sec=0.005)
        assert _spin_until(executor, lambda: bool(ENDS & watcher.kinds()), 120), watcher.events
        # Every node still answers: a new mission is accepted and planned, or fails with a
        # reason (the fuzzed states may have flung the vehicle out of the geofence).
        before = len(watcher.events)
        watcher.mission_pub.publish(convert.mission_to_msg("{goal: [0, 0, 1], horizon: 4}"))
        assert _spin_until(
            executor,
            lambda: {"planned", "failed"} & {e["event"] for e in watcher.events[before:]},
            60,
        ), watcher.events[before:]
        summary = recorder.finalize("test")  # type: ignore[attr-defined]
    finally:
        executor.shutdown()
        for node in [*nodes, watcher, fuzzer]:
            node.destroy_node()
    assert sum(fuzzer.sent.values()) > 300, fuzzer.sent
    assert all(fuzzer.sent[n] > 0 for n in TYPES), fuzzer.sent
    kinds = Counter(e["event"] for e in watcher.events)
    assert kinds["rejected"] > 0, kinds
    assert summary.write_errors == 0
    with AnyReader([bag_dir]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        outcomes = []
        for connection, _t, raw in reader.messages():
            if connection.topic == topics.STATUS:
                text = reader.deserialize(raw, connection.msgtype).data
                if text.startswith('{"'):
                    outcomes.append(text)
    assert counts[topics.STATE] > 100 and counts[topics.ACTUATOR_CMD] > 10, counts
    # The flight's outcome is in the bag too.
    assert any(f'"event": "{end}"' in text for text in outcomes for end in ENDS)
