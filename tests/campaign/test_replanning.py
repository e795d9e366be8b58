"""A campaign run with replanning against the in-process graph flying it (lockstep)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from quad_campaign.parameters import lqr_settings, planner_parameters
from quad_campaign.plans import SharedPlan
from quad_campaign.runner import fly
from quad_lqr.gains import load_profile
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.config import load_sim_config
from quad_sim.disturbances import load_presets


@pytest.mark.ros
@pytest.mark.slow
def test_a_replanning_run_flies_what_the_graph_flies(
    vehicle: VehicleParams, well: tuple[MissionSpec, SharedPlan]
) -> None:
    """The paper well under the paper preset, seed 0, replanning: the same requests at the
    same stamps, the same plans, bit-identical states and terminal error; both reach."""
    from quad_bringup.testing import QuadGraph

    with QuadGraph(
        seed=0, profile="paper", disturbances="paper", parameters={"planner": {"replan": True}}
    ) as graph:
        flown = graph.fly("name: well", wall_timeout_s=600.0)
    mission, plan = well
    cfg = load_presets().get("paper").sim_config(load_sim_config())
    ours = fly(
        vehicle,
        mission,
        trajectory=plan.trajectory,
        received=plan.received,
        profile=load_profile("paper"),
        sim_config=cfg,
        seed=0,
        planner=planner_parameters(replan=True),
        flat_plan=plan.flat,
        stop_at_s=float(flown.stamps_s[-1]),
    )
    requests = [e.metrics["request_stamp_s"] for e in flown.events if e.event == "replanning"]
    assert len(requests) == ours.replans >= 20 and ours.replans_kept == 0
    # one flight record: the graph's counters (from its events) and the campaign's agree
    assert (flown.replans, flown.replans_kept) == (ours.replans, ours.replans_kept)
    mine = [e.metrics["request_stamp_s"] for e in ours.events if e.event == "replanning"]
    assert mine == requests
    starts = [r.start_stamp_s for r in flown.references]
    assert starts == [r.start_stamp_s for r in ours.references]
    # exact: the graph's replanning and the campaign's are the same cores on one machine
    for theirs, mine in zip(flown.references, ours.references, strict=True):
        np.testing.assert_array_equal(mine.pos_w_m, theirs.pos_w_m)
        np.testing.assert_array_equal(mine.vel_w_mps, theirs.vel_w_mps)
    # every state decoded (the planner reads each one: no shortcut between ticks)
    np.testing.assert_array_equal(ours.stamps_s, flown.stamps_s)
    np.testing.assert_array_equal(ours.states, flown.states)
    assert flown.reached
    assert ours.metrics.terminal_error_m == flown.metrics.terminal_error_m < 0.25


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [10.0, 50.0, 100.0])
def test_the_graph_and_the_campaign_replan_alike_at_any_control_rate(
    vehicle: VehicleParams, vertical: tuple[MissionSpec, SharedPlan], rate_hz: float
) -> None:
    """One planner session in both: the vertical climb with periodic replans, the LQR at
    ``rate_hz``: the same requests at the same stamps, the same plans, bit-identical states.
    (The late rule is half a control period in both; a fixed margin agreed only at 10 Hz.)"""
    from quad_bringup.testing import QuadGraph

    state_rate_hz = max(50.0, rate_hz)  # a multiple of the control rate, at least 50 Hz
    parameters = {
        "sim": {"control_rate_hz": rate_hz},
        "lqr": {"rate_hz": rate_hz},
        "planner": {"replan": True, "control_rate_hz": rate_hz},
    }
    with QuadGraph(seed=2, state_rate_hz=state_rate_hz, parameters=parameters) as graph:
        flown = graph.fly("name: vertical", wall_timeout_s=300.0)
    mission, plan = vertical
    sim_config = replace(
        load_presets().get("realistic").sim_config(load_sim_config()),
        control_rate_hz=rate_hz,
        state_rate_hz=state_rate_hz,
    )
    ours = fly(
        vehicle,
        mission,
        trajectory=plan.trajectory,
        received=plan.received,
        profile=load_profile("tuned"),
        sim_config=sim_config,
        seed=2,
        lqr=replace(lqr_settings(), rate_hz=rate_hz),
        planner=replace(planner_parameters(replan=True), control_rate_hz=rate_hz),
        flat_plan=plan.flat,
        stop_at_s=float(flown.stamps_s[-1]),
    )
    requests = [e.metrics["request_stamp_s"] for e in flown.events if e.event == "replanning"]
    assert len(requests) == ours.replans >= 3 and ours.replans_kept == 0
    assert [r.start_stamp_s for r in flown.references] == [r.start_stamp_s for r in ours.references]
    for theirs, mine in zip(flown.references, ours.references, strict=True):
        np.testing.assert_array_equal(mine.pos_w_m, theirs.pos_w_m)
    np.testing.assert_array_equal(ours.stamps_s, flown.stamps_s)
    np.testing.assert_array_equal(ours.states, flown.states)
    assert flown.reached
