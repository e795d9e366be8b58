"""The whole graph in one process, through the public testing API (quad_bringup.testing).

Every node in one executor and a private rclpy Context, talking over real DDS as a user
would (``/quad/mission`` in, ``/quad/status`` out); the ``quad_graph`` fixture comes from the
pytest plugin quad registers by entry point, as it does in any project that installs quad.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from quad_bag import bag_info
from quad_bringup.testing import GraphExpectationError, QuadGraph
from quad_msgs_py import topics
from quad_msgs_py.ending import End
from quad_msgs_py.errors import QuadError

pytestmark = pytest.mark.ros


# The well flies in-process in tests/bringup/test_system.py, state for state the flight of
# `quad run well` whose outcome, terminal error and clearance that file checks.
@pytest.mark.slow
@pytest.mark.parametrize("mission", ["vertical", "obstacle"])
def test_graph_flies_the_papers_missions_in_one_process(
    quad_graph: QuadGraph, mission: str
) -> None:
    flight = quad_graph.fly(f"name: {mission}")
    assert flight.kinds()[:2] == ["accepted", "planned"] and flight.reached, flight.events
    assert "collision" not in [e.event for e in quad_graph.events]
    assert flight.terminal_error_m <= flight.mission.tolerance_m
    # shaft rim skimming tolerance (config/sim.yaml) is in the clearance, as the sim counts it
    assert flight.min_clearance_m > 0.0 or not flight.mission.obstacles
    assert flight.states.shape == (flight.stamps_s.size, 12) and flight.stamps_s.size > 100
    assert np.all(np.diff(flight.stamps_s) > 0)
    tracking = np.linalg.norm(flight.positions - flight.reference_states[:, 0:3], axis=1)
    assert np.nanmax(tracking) == pytest.approx(flight.metrics.max_tracking_error_m)


@pytest.mark.quad_graph(
    seed=4, profile="paper", record=True, parameters={"sim": {"voltage_noise": False}}
)
def test_fixture_options_and_failures_that_say_what_happened(
    quad_graph: QuadGraph, tmp_path: Path
) -> None:
    sim, lqr = quad_graph.node("sim"), quad_graph.node("lqr")
    assert (sim.cfg.seed, sim.cfg.voltage_noise, lqr.profile.name) == (4, False, "paper")
    # A mission the planner refuses: the wait for `reached` ends at the refusal, with why.
    with pytest.raises(GraphExpectationError) as refused:
        quad_graph.fly("{goal: [0, 0, 500], horizon: 5}")
    text = str(refused.value)
    assert (
        "expected 'reached'" in text
        and "planner rejected '': goal: expected a point inside the geofence" in text
    )
    assert "sim time reached 0.00 s" in text and "last 1 of 1 status events" in text
    refusal = quad_graph.fly("{goal: [0, 0, 500], horizon: 5}", expect="rejected")
    assert refusal.mission is None and refusal.ending.kind is End.REJECTED
    assert refusal.events[-1].source == "planner"
    # A sim-time timeout names the sim time reached and the events so far.
    quad_graph.send_mission({"goal": [0.0, 0.0, 1.0], "horizon": 3.0})
    with pytest.raises(GraphExpectationError, match=r"within 0.5 s of sim time") as late:
        quad_graph.wait_for("reached", sim_timeout_s=0.5)
    assert "planned 'inline'" in str(late.value)
    assert 0.5 < quad_graph.sim_time_s < 1.5
    # The graph flies on: the mission then ends as planned.
    assert quad_graph.wait_for("reached", sim_timeout_s=20.0).mission == "inline"
    # The bag, in the test's tmp_path, has what the witness saw.
    assert quad_graph.finish_recording() == quad_graph.bag_path == tmp_path / "bag"
    info = bag_info(tmp_path / "bag")
    assert info.counts[topics.MISSION_ACCEPTED] == 1 and info.counts[topics.TRAJECTORY] == 1
    assert info.counts[topics.STATUS] >= len(quad_graph.events)


def test_a_parameter_no_node_declares_is_refused() -> None:
    with pytest.raises(QuadError, match=r"lqr parameters \['gain'\]: expected parameters of"):
        QuadGraph(parameters={"lqr": {"gain": 2.0}}).start()
    with pytest.raises(ValueError, match="expected roles among sim, lqr, planner, recorder"):
        QuadGraph(parameters={"controller": {}})
    with pytest.raises(ValueError, match="parameters for the recorder: expected record=True"):
        QuadGraph(parameters={"recorder": {"compression": "none"}})
