"""The pure parts of the testing API (quad_bringup.flights): mission text, state rows, flight
numbers, and the README example's shape."""

from __future__ import annotations

import ast
import math

import numpy as np
import pytest

from quad_analysis.flight import Flight, NoMissionError
from quad_analysis.metrics import unique_stamps
from quad_bringup.flights import mission_yaml
from quad_msgs_py.ending import event_outcome
from quad_msgs_py.mission import (
    Cylinder,
    MissionSpec,
    Shaft,
    Sphere,
    WindSpec,
    load_catalog,
    parse_mission,
)
from quad_msgs_py.types import StatusEvent
from tests.bringup.readme_example import readme_example


def test_a_mission_record_is_sent_as_text_that_parses_back_to_it() -> None:
    catalog = load_catalog()
    records = [parse_mission(f"name: {name}", catalog) for name in catalog.missions]
    records.append(
        MissionSpec(
            name="inline",
            goal_w_m=(1.0, -2.0, 3.0),
            goal_yaw_rad=0.5,
            horizon_s=9.0,
            tolerance_m=0.1,
            obstacles=(Cylinder((4.0, 4.0), 0.5), Sphere((0.5, 0.0, 1.0), 0.2)),
            basis="chebyshev",
            order=14,
            wind=WindSpec((0.1, 0.0, 0.0), 0.02, 4.0, above_z_m=1.0),
        )
    )
    records.append(MissionSpec("pit", (0.0, 0.0, -3.0), 0.0, 8.0, obstacles=(Shaft((0, 0), 1, 0),)))
    for record in records:
        assert parse_mission(mission_yaml(record), catalog) == record
    text = mission_yaml({"goal": [1, 0, 1], "horizon": 4})
    assert parse_mission(text, catalog).goal_w_m == (1.0, 0.0, 1.0)
    assert mission_yaml("name: well") == "name: well"


def test_states_are_sorted_one_row_per_stamp_the_last_kept() -> None:
    rows = [np.full(12, v) for v in (1.0, 2.0, 3.0, 4.0)]
    stamps, states = unique_stamps([0.0, 0.0, 0.04, 0.02], rows)
    assert stamps.tolist() == [0.0, 0.02, 0.04]
    assert states[:, 0].tolist() == [2.0, 4.0, 3.0]
    empty_stamps, empty = unique_stamps([], [])
    assert empty_stamps.shape == (0,) and empty.shape == (0, 12)


def test_flight_numbers_from_its_arrays() -> None:
    # straight along x past a sphere of radius 1 at (3, 2, 0): nearest at (3, 0, 0), 1 m off
    stamps = np.linspace(0.0, 6.0, 61)
    states = np.zeros((61, 12))
    states[:, 0] = stamps
    mission = MissionSpec("m", (6.0, 0.0, 0.0), 0.0, 6.0, obstacles=(Sphere((3.0, 2.0, 0.0), 1.0),))
    end = StatusEvent("reached", "m", 6.0, "planner")
    flight = Flight(mission, event_outcome(end), stamps, states, (), 0.1, events=(end,))
    assert flight.reached and flight.kinds() == ["reached"] and flight.outcome == "reached"
    assert flight.end_stamp_s == 6.0 and flight.terminal_pos_w_m == [6.0, 0.0, 0.0]
    assert flight.min_clearance_m == pytest.approx(2.0 - 1.0 - 0.1)
    assert flight.terminal_error_m == 0.0 and flight.positions.shape == (61, 3)
    assert np.isnan(flight.reference_states).all()  # no plan, no reference
    assert math.isnan(flight.metrics.max_tracking_error_m)
    refused = StatusEvent("rejected", "", 0.0, "planner", "goal: expected ...")
    nothing = Flight(None, event_outcome(refused), stamps[:0], states[:0], (), 0.1)
    assert nothing.outcome == "rejected: goal: expected ..." and not nothing.reached
    with pytest.raises(NoMissionError, match="expected a valid mission to measure"):
        _ = nothing.metrics
    assert nothing.terminal_pos_w_m is None and nothing.first("rejected") is None


def test_the_readme_example_is_a_whole_short_test_of_the_fixture() -> None:
    code = readme_example()
    tree = ast.parse(code)
    tests = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert [t.args.args[0].arg for t in tests] == ["quad_graph"]
    assert tests[0].name.startswith("test_") and "clearance" in code
    assert len([line for line in code.splitlines() if line.strip()]) <= 15


def test_a_refused_stream_message_ends_no_mission() -> None:
    from quad_msgs_py.ending import ends_a_flight

    refused_state = StatusEvent("rejected", "", 1.0, "quad_lqr", "NaN", {"topic": "/quad/state"})
    assert not ends_a_flight(refused_state)
    assert ends_a_flight(StatusEvent("rejected", "", 0.0, "planner", "goal: ...", {}))
    assert ends_a_flight(StatusEvent("collision", "m", 2.0, "quad_sim"))
