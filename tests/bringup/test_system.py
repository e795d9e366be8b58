"""System tests: ``quad run`` / ``quad serve`` as real subprocesses, bags read back independently.

Every run starts five OS processes (orchestrator, recorder, sim, LQR, planner) on a private
ROS domain and flies in lockstep with the paper's disturbances.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quad_msgs_py import topics

REPO = Path(__file__).resolve().parents[2]
QUAD = [sys.executable, "-m", "quad_bringup.cli"]


def quad_run(*args: str, timeout: float = 240.0) -> tuple[int, dict[str, Any], str]:
    proc = subprocess.run(
        [*QUAD, "run", *args, "--json"],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
        check=False,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"no JSON summary; stdout={proc.stdout[-2000:]} stderr={proc.stderr[-2000:]}"
    return proc.returncode, json.loads(lines[-1]), proc.stderr


def raw_messages(bag: Path) -> list[tuple[str, bytes]]:
    """(topic, payload) in log order, read with mcap's own reader."""
    from mcap.reader import make_reader

    mcap_file = next(bag.glob("*.mcap"))
    with mcap_file.open("rb") as handle:
        return [
            (ch.topic, msg.data)
            for _, ch, msg in make_reader(handle).iter_messages(log_time_order=True)
        ]


@pytest.fixture(scope="module")
def runs(
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[tuple[str, str], tuple[int, dict[str, Any], Path]]:
    """The three paper missions x both profiles, each one `quad run`, recorded.

    The paper profile runs with drift and gusts but without voltage noise: with the paper's
    weights (eqs. 19-20) the attitude loop has almost no gain and any motor noise tips the
    vehicle over (test_paper_gains_do_not_survive_voltage_noise), and even without noise they
    do not hold the well mission against its 0.05 m/s tail wind
    (test_paper_gains_drift_downwind_on_the_well).
    """
    out = {}
    for profile, disturbances in (("tuned", "realistic"), ("paper", "wind")):
        for mission in ("vertical", "obstacle", "well"):
            bag = tmp_path_factory.mktemp("bags") / f"{mission}-{profile}"
            code, summary, _ = quad_run(
                mission,
                "--profile",
                profile,
                "--disturbances",
                disturbances,
                "--seed",
                "3",
                "--bag",
                str(bag),
            )
            out[(mission, profile)] = (code, summary, bag)
    return out


@pytest.mark.slow
@pytest.mark.parametrize(
    ("mission", "profile"),
    [
        ("vertical", "tuned"),
        ("obstacle", "tuned"),
        ("well", "tuned"),
        ("vertical", "paper"),
        ("obstacle", "paper"),
    ],
)
def test_quad_run_flies_the_papers_missions(runs: dict, mission: str, profile: str) -> None:  # type: ignore[type-arg]
    code, s, _ = runs[(mission, profile)]
    assert code == 0, s
    assert s["success"] and s["outcome"] == "reached"
    assert s["terminal_error_m"] <= s["tolerance_m"] == 0.25
    assert s["min_clearance_m"] > 0.0 if mission != "vertical" else s["min_clearance_m"] is None
    assert s["plan_iterations"] > 0 and s["plan_time_s"] > 0
    for topic, counts in s["message_counts"].items():
        assert counts["recorded"] >= counts["seen"], (topic, counts)
        assert not counts["seq_gaps"], (topic, counts)


@pytest.mark.slow
def test_bag_is_read_by_two_independent_readers(runs: dict) -> None:  # type: ignore[type-arg]
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    _, summary, bag = runs[("obstacle", "tuned")]
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = Counter(c.topic for c, _, _ in reader.messages())
        first_state = next(
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == topics.STATE
        )
    assert first_state.child_frame_id == "base_link" and first_state.header.frame_id == "world"
    # no collision, no message; no extra obstacles, none accepted; requests are the planner's
    # alone (their text is in the status)
    events_only = {topics.COLLISION, topics.OBSTACLES_ACCEPTED}
    expected = set(topics.TOPIC_TYPES) - events_only - topics.REQUEST_TOPICS
    assert expected <= set(counts), set(counts)
    for topic in expected:
        assert types[topic] == topics.TOPIC_TYPES[topic]
    mcap_counts = Counter(
        m.channel.topic for m in read_ros2_messages(str(next(bag.glob("*.mcap"))))
    )
    assert mcap_counts == counts
    for topic, c in summary["message_counts"].items():
        assert counts[topic] == c["recorded"]
    assert counts[topics.TRAJECTORY] == 1 and counts[topics.MISSION_ACCEPTED] == 1
    assert topics.MISSION not in counts
    assert counts[topics.ACTUATOR_CMD] >= 10 * 15  # 10 Hz over the 15 s horizon


def _distinct_messages(bag: Path) -> dict[str, list[Any]]:
    """Each topic's distinct consecutive messages in log order (/quad/status left out).

    /quad/status carries wall-clock solve times; the paused sim re-sends state(0) and
    /clock(0) at a wall-clock period, and the flight continues while the run stops.
    Decoded, not raw: a payload that crossed processes may end in alignment padding that
    one delivered within a process lacks (seen: 3 bytes on /quad/markers).
    """
    from rclpy.serialization import deserialize_message

    from quad_msgs_py.shell import message_class

    out: dict[str, list[Any]] = {}
    for topic, data in raw_messages(bag):
        if topic == topics.STATUS or topic not in topics.TOPIC_TYPES:
            continue  # /tf is derived by the recorder from the states (quad_bag.tf)
        msg = deserialize_message(data, message_class(topics.TOPIC_TYPES[topic]))
        seq = out.setdefault(topic, [])
        if not seq or seq[-1] != msg:
            seq.append(msg)
    return out


@pytest.mark.ros
@pytest.mark.slow
def test_in_process_graph_flies_the_same_flight_as_quad_run(runs: dict, tmp_path: Path) -> None:  # type: ignore[type-arg]
    """Same seed, same states: the in-process graph (quad_bringup.testing) and `quad run`."""
    from quad_analysis.analysis import load_run
    from quad_bringup.testing import QuadGraph

    _, summary, bag = runs[("well", "tuned")]
    with QuadGraph(seed=3, profile="tuned", bag_dir=tmp_path / "inprocess") as graph:
        flight = graph.fly("well")  # the text quad run sends for `quad run well`
        here = graph.finish_recording()
    recorded = load_run(bag)
    assert flight.reached and summary["outcome"] == "reached"
    assert recorded.end_stamp_s == flight.end_stamp_s
    np.testing.assert_array_equal(flight.stamps_s, recorded.state_stamp_s)
    # bit for bit: QuadGraph and `quad run` are the same nodes on one machine
    np.testing.assert_array_equal(flight.states, recorded.states)
    a, b = _distinct_messages(bag), _distinct_messages(here)
    for topic in (topics.TRAJECTORY, topics.PLANNED_PATH, topics.MARKERS, topics.MISSION_ACCEPTED):
        assert a[topic] == b[topic], topic
    for topic in (topics.STATE, topics.ACTUATOR_CMD, topics.WIND):
        n = min(len(a[topic]), len(b[topic]))
        assert n > 100
        cut = int(0.9 * n)  # each graph was stopped at its own sim time
        # quad run's sim has the mission from its parameter, so its wind(0) is the
        # mission's; a graph whose mission comes later reports wind(0) = 0 while it waits
        first = 1 if topic == topics.WIND else 0
        assert a[topic][first:cut] == b[topic][first:cut], topic


@pytest.mark.slow
def test_paper_gains_drift_downwind_on_the_well(runs: dict) -> None:  # type: ignore[type-arg]
    # A measured finding: with the paper's horizontal gain of 3e-7 nothing holds the vehicle
    # horizontally against the well's 0.05 m/s tail wind above ground, so it ends off the
    # shaft's axis, out of tolerance, even without voltage noise. On which side depends on the
    # plan: past the axis (x > 10) with the order-12 plan, x = 9.64 with order 14 (seed 3).
    code, s, bag = runs[("well", "paper")]
    assert code == 1 and not s["success"]
    assert s["terminal_error_m"] > s["tolerance_m"]
    from quad_analysis.analysis import analyse

    _, _, metrics = analyse(bag)
    assert metrics.terminal_pos_w_m is not None
    x, y = metrics.terminal_pos_w_m[0], metrics.terminal_pos_w_m[1]
    assert math.hypot(x - 10.0, y) > s["tolerance_m"]  # off the axis, horizontally


@pytest.mark.slow
def test_paper_gains_do_not_survive_voltage_noise() -> None:
    # a measured finding, not a wish: eqs. 19-20 give attitude gains of ~1e-3 and below, so
    # the paper's controller cannot hold attitude against motor noise on this airframe
    code, s, _ = quad_run(
        "vertical", "--profile", "paper", "--disturbances", "realistic", "--no-record"
    )
    assert code == 1 and not s["success"]
    assert s["terminal_error_m"] > 10.0


@pytest.mark.slow
@pytest.mark.parametrize("victim", ["recorder", "sim", "lqr", "planner"])
def test_a_killed_child_ends_the_run_cleanly(victim: str, tmp_path: Path) -> None:
    from quad_bag import bag_info

    bag = tmp_path / "bag"
    proc = subprocess.Popen(
        [*QUAD, "run", "well", "--profile", "tuned", "--bag", str(bag)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=REPO,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert proc.stdout is not None
    log_dir = None
    for line in proc.stdout:
        if "logs in" in line:
            log_dir = Path(line.split("logs in")[1].strip())
        if "mission sent" in line:
            break
    assert log_dir is not None
    # find the victim's pid: the child whose command line runs its module
    module = {
        "recorder": "quad_bag.recorder_node",
        "sim": "quad_sim.node",
        "lqr": "quad_lqr.node",
        "planner": "quad_planner.node",
    }[victim]
    pids = subprocess.run(
        ["pgrep", "-f", "--", f"-m {module} .*{log_dir.name}"],
        capture_output=True,
        text=True,
        check=False,
    )
    pid_list = [int(p) for p in pids.stdout.split()]
    assert len(pid_list) == 1, pids
    time.sleep(0.5)
    os.kill(pid_list[0], signal.SIGKILL)
    out, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1, out
    assert f"process '{victim}' died with signal 9" in out
    info = bag_info(bag)
    assert info.message_count > 0 and topics.STATE in info.counts
    if victim == "recorder":
        assert info.partial or (bag / "metadata.yaml").exists()


@pytest.mark.realtime  # judged against the wall clock: run alone (make test)
@pytest.mark.slow
def test_serve_takes_missions_from_another_process(tmp_path: Path, serve_domain: int) -> None:
    from tests.bringup.mission_delivery import start_serve, stop_serve

    out: list[str] = []
    serve, _ = start_serve(tmp_path / "bag", out.append, domain_id=serve_domain)
    domain = str(serve_domain)
    env = {**os.environ, "ROS_DOMAIN_ID": domain, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    try:
        finals = []
        for mission in (
            "{goal: [1.0, 0.0, 1.0], horizon: 6}",
            "{goal: [1.0, 1.5, 1.5, 0.5], horizon: 6}",
        ):
            sent = subprocess.run(
                [sys.executable, "-m", "tests.bringup.send_mission", mission],
                capture_output=True,
                text=True,
                timeout=90,
                cwd=REPO,
                env=env,
                check=False,
            )
            events = [json.loads(ln) for ln in sent.stdout.splitlines()]
            assert sent.returncode == 0, (sent.stdout, sent.stderr)
            kinds = [e["event"] for e in events if e["event"] != "info"]
            assert kinds[:2] == ["accepted", "planned"] and kinds[-1] == "reached", kinds
            finals.append(events[-1]["pos_w_m"])
            planned = next(e for e in events if e["event"] == "planned")
            assert planned["start_stamp_s"] > 0.0
        # the second mission started where the first one ended
        assert abs(finals[0][0] - 1.0) < 0.25 and abs(finals[1][1] - 1.5) < 0.25
    finally:
        code = stop_serve(serve)
    assert code == 0, "\n".join(out)
    from quad_bag import bag_info

    info = bag_info(tmp_path / "bag")
    assert info.counts[topics.MISSION_ACCEPTED] == 2 and info.counts[topics.TRAJECTORY] == 2
