"""The pass criteria of config/criteria.yaml (quad_analysis.metrics), shared by every judge."""

from __future__ import annotations

import math

import pytest

from quad_analysis.metrics import criteria_facts, load_criteria
from quad_msgs_py.mission import load_catalog, parse_mission


def test_who_is_judged_by_which_set() -> None:
    judge = load_criteria()
    assert judge.set_for("paper", "paper") == "paper"
    for profile, preset in (("tuned", "paper"), ("tuned", "realistic"), ("paper", "realistic")):
        assert judge.set_for(profile, preset) == "full"
    assert judge.required("full", "well") == ("no_collision", "within_tolerance", "reached")
    assert judge.required("paper", "vertical") == ("no_collision", "within_tolerance")
    assert judge.required("paper", "well") == ("no_collision", "down_the_shaft")


@pytest.mark.parametrize(
    ("end", "down"),
    [((10.5, 0.2, -5.0), True), ((10.0, 0.0, 0.5), False), ((13.0, 0.0, -5.0), False)],
)
def test_the_well_is_passed_down_the_shaft(end: tuple[float, float, float], down: bool) -> None:
    well = parse_mission("well", load_catalog())
    facts = criteria_facts(
        well,
        collided=False,
        min_clearance_m=0.5,
        terminal_error_m=0.6,
        reached=False,
        terminal_pos_w_m=end,
    )
    assert facts["down_the_shaft"] is down and facts["within_tolerance"] is False
    judge = load_criteria()
    assert judge.judge("paper", "well", facts)[1] is down
    assert judge.judge("full", "well", facts)[1] is False  # its terminal error counts there


def test_a_touch_fails_every_set() -> None:
    vertical = parse_mission("obstacle", load_catalog())
    facts = criteria_facts(
        vertical,
        collided=False,
        min_clearance_m=-0.001,
        terminal_error_m=0.1,
        reached=True,
        terminal_pos_w_m=(6.0, 0.0, 0.1),
    )
    assert facts["no_collision"] is False and facts["down_the_shaft"] is None
    judge = load_criteria()
    assert not judge.judge("paper", "obstacle", facts)[1]
    assert not judge.judge("full", "obstacle", facts)[1]
    assert (
        criteria_facts(
            vertical,
            collided=False,
            min_clearance_m=math.inf,
            terminal_error_m=math.nan,
            reached=False,
            terminal_pos_w_m=None,
        )["within_tolerance"]
        is False
    )
