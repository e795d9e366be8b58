"""Hostile publishers against the whole graph while a mission flies (real DDS, one process).

The sim, LQR, planner and recorder run in one executor; a second node publishes what a
confused or malicious process in the domain could: every hostile case of a catalogue once,
then seeded random payloads on every input topic. What must hold: no callback exception
escapes the executor (every node alive), each refusal is answered on ``/quad/status`` by the
node that refused it, the mission's outcome is reported, and the bag reads back.
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from rclpy.node import Node

from quad_bringup.testing import QuadGraph
from quad_msgs_py import convert, load_vehicle, topics
from quad_sim.core import hover_command
from tests.bringup.hostile import TYPES, Fuzzer, catalogue

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ENDS = {"reached", "failed", "collision"}
#: Status sources of the graph's nodes (the fuzzer forges events from others).
GRAPH_SOURCES = {"planner", "quad_sim", "quad_lqr"}


def _events(graph: QuadGraph) -> list[dict[str, Any]]:
    """The graph's own status events (the hostile nodes forge others), as JSON objects."""
    import json

    return [json.loads(e.to_json()) for e in graph.events if e.source in GRAPH_SOURCES]


def _kinds(graph: QuadGraph) -> set[str]:
    return {e.event for e in graph.events if e.source in GRAPH_SOURCES}


def test_every_hostile_case_is_refused_and_the_mission_still_flies() -> None:
    with QuadGraph(seed=3) as graph:
        hostile = Node("hostile_catalogue", context=graph.context)
        pubs = {
            name: hostile.create_publisher(t, name, convert.TOPIC_QOS[name])
            for name, t in TYPES.items()
        }
        graph.add_node(hostile)
        hover = hover_command(load_vehicle())
        assert graph.spin_until(lambda: pubs[topics.STATE].get_subscription_count() >= 2, 20)
        graph.send_mission("name: vertical")
        assert graph.spin_until(lambda: "planned" in _kinds(graph), 60), _events(graph)
        assert graph.spin_until(lambda: graph.sim_time_s >= 1.0, 60)
        cases = catalogue(graph.sim_time_s, 0.1, hover)
        sim, lqr, planner = graph.node("sim"), graph.node("lqr"), graph.node("planner")
        # One case at a time, until the node that must refuse it has (the trajectory topic
        # keeps one sample, latched depth 1: a burst would replace unread cases by the next).
        judge = {topics.TRAJECTORY: lqr, topics.ACTUATOR_CMD: sim}
        for name, msg, _what in cases:
            node = judge.get(name)
            before = node.guard.total(name) if node is not None else 0
            pubs[name].publish(msg)
            graph.spin_until(
                lambda n=node, t=name, b=before: n is not None and n.guard.total(t) > b,
                10.0 if node is not None else 0.05,
            )
        assert graph.spin_until(lambda: bool(ENDS & _kinds(graph)), 120), _events(graph)
        graph.spin_for(1.0)  # the last refusals' status events
        events = _events(graph)
        nodes = [sim, lqr, planner]
        guards = {
            "sim": sim.guard.total(topics.ACTUATOR_CMD),
            "lqr_trajectory": lqr.guard.total(topics.TRAJECTORY),
            "lqr_state": lqr.guard.total(topics.STATE),
            "planner_state": planner.guard.total(topics.STATE),
            "status": [n.guard.total(topics.STATUS) for n in nodes],
            "trajectories_accepted": lqr.trajectories_accepted,
        }
    kinds = [e["event"] for e in events]
    assert "reached" in kinds, events
    assert "collision" not in kinds and "error" not in kinds, events
    refused = Counter((e["source"], e.get("topic")) for e in events if e["event"] == "rejected")
    # Each node refused on each of its input topics (throttled: at least one report each).
    assert refused[("quad_lqr", topics.STATE)] >= 1, refused
    assert refused[("quad_lqr", topics.TRAJECTORY)] >= 1, refused
    assert refused[("planner", topics.STATE)] >= 1, refused
    assert refused[("quad_sim", topics.ACTUATOR_CMD)] >= 1, refused
    # The second publisher on the single-publisher topics is named.
    warnings = [e for e in events if e["event"] == "warning"]
    assert {e["topic"] for e in warnings} >= {topics.STATE, topics.ACTUATOR_CMD}, warnings
    assert all("hostile_catalogue" in " ".join(e["publishers"]) for e in warnings)
    if "failsafe" in kinds:  # a broken pose stamped as the newest: failsafe, then back
        assert "recovered" in kinds
    # Every case was refused, not just reported once: the guards' own counts, per node/topic.
    per_topic = Counter(name for name, _m, _w in cases)
    assert guards["sim"] == per_topic[topics.ACTUATOR_CMD]
    assert guards["lqr_trajectory"] == per_topic[topics.TRAJECTORY]
    assert guards["trajectories_accepted"] == 1  # the planner's plan only
    # States: past and far-future stamps always; NaN poses are refused when stamped before
    # the newest state, otherwise they are a broken estimate and go to the failsafe.
    assert guards["lqr_state"] >= 2
    assert guards["planner_state"] >= 3
    # Junk on /quad/status (the nodes' output, read only to coordinate) is ignored, never
    # answered there (that would echo a flood) and never an error: no incident at all.
    assert guards["status"] == [0, 0, 0]


def test_random_payloads_on_every_input_topic(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    bag_dir = tmp_path / "bag"
    # /clock is fuzzed too, at a tenth of the other topics' rate.
    fuzzed = [n for n in TYPES if n != topics.CLOCK] * 10 + [topics.CLOCK]
    with QuadGraph(seed=3, bag_dir=bag_dir) as graph:
        fuzzer = Fuzzer(seed=7, context=graph.context)
        graph.add_node(fuzzer)
        graph.send_mission("name: vertical")
        assert graph.spin_until(lambda: "planned" in _kinds(graph), 60), _events(graph)
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline:
            fuzzer.publish_random(fuzzed)
            graph.spin_once(0.005)
        assert graph.spin_until(lambda: bool(ENDS & _kinds(graph)), 120), _events(graph)
        # Every node still answers: a new mission is accepted and planned, or fails with a
        # reason (the fuzzed states may have flung the vehicle out of the geofence).
        before = len(graph.events)

        def answered() -> set[str]:
            new = graph.events[before:]
            return {"planned", "failed"} & {e.event for e in new if e.source in GRAPH_SOURCES}

        graph.send_mission("{goal: [0, 0, 1], horizon: 4}")
        assert graph.spin_until(answered, 60), graph.events[before:]
        graph.finish_recording()
        summary = graph.node("recorder").summary()
        events = _events(graph)
    assert sum(fuzzer.sent.values()) > 300, fuzzer.sent
    assert all(fuzzer.sent[n] > 0 for n in TYPES), fuzzer.sent
    kinds = Counter(e["event"] for e in events)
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
