"""The planner node's decisions (quad_planner.protocol) without DDS: plan start, arrival."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import GRAVITY_MPS2
from quad_planner.planner import FlatPlan, predict_start
from quad_planner.protocol import (
    Arrival,
    ArrivalVerdict,
    PlanStart,
    StartFrom,
    choose_start,
    judge_arrival,
)
from tests.tiers import examples

DELAY_S = 0.1
NEAR_M = 0.3
EXAMPLES = examples(200)


def _start(state: VehicleState, plan: FlatPlan | None = None) -> PlanStart:
    return choose_start(
        state,
        plan,
        start_delay_s=DELAY_S,
        replan_from_reference_m=NEAR_M,
        gravity_mps2=GRAVITY_MPS2,
    )


def _climb(start_stamp_s: float = 1.0) -> FlatPlan:
    """A 5 s polynomial plan moving along x and accelerating up in z."""
    coefficients = np.zeros((6, 4))
    coefficients[1, 0] = 1.0
    coefficients[2, 2] = 0.2
    return FlatPlan("polynomial", 5, 5.0, coefficients, start_stamp_s)


def _state(
    stamp_s: float, pos: object, vel: object = (0, 0, 0), euler: object = (0, 0, 0)
) -> VehicleState:
    return VehicleState(stamp_s, pos, vel, euler, np.zeros(3))


def test_first_plan_from_hover_where_the_vehicle_holds() -> None:
    state = _state(2.0, [1.0, -2.0, 0.5], [0.1, 0.0, 0.0], [0.05, -0.05, 0.7])
    start = _start(state)
    assert start.start_from is StartFrom.HOVER and not start.from_reference
    assert start.stamp_s == 2.0 + DELAY_S
    np.testing.assert_array_equal(start.flat.pos_derivs[0], state.pos_w_m)
    np.testing.assert_array_equal(start.flat.pos_derivs[1:], 0.0)  # no invented motion
    np.testing.assert_array_equal(start.flat.yaw_derivs, [0.7, 0.0])


#: A measured state (CI, a realtime ``quad serve`` on the pad under load, no plan yet): the
#: LQR's hold wobbling after late commands. Predicted 1.5 s ahead open loop it lands 8.3 m
#: from the obstacle mission's goal, 6 m away, and the hop was refused as infeasible.
CI_WOBBLE = VehicleState(
    1.84,
    [-0.1073, -0.1781, -0.0121],
    [-0.0803, 0.3694, 0.0501],
    [-0.0999, 0.0975, 0.1174],
    [1.0673, -0.4493, -0.4926],
)


@pytest.mark.parametrize(
    "state",
    [
        _state(2.0, [1.0, 0.0, 0.5], [0.8, 0.0, 0.0]),
        _state(2.0, [1.0, 0.0, 0.5], euler=[0.3, -0.2, 0.1]),
        CI_WOBBLE,
    ],
    ids=["moving", "tilted", "ci-wobble"],
)
def test_first_plan_from_hover_even_when_the_hold_wobbles(state: VehicleState) -> None:
    """With no plan the LQR holds a fixed point: the open-loop prediction of a moving or
    tilted measured state invents motion the closed loop damps."""
    start = choose_start(
        state, None, start_delay_s=1.5, replan_from_reference_m=NEAR_M, gravity_mps2=GRAVITY_MPS2
    )
    assert start.start_from is StartFrom.HOVER and start.stamp_s == state.stamp_s + 1.5
    np.testing.assert_array_equal(start.flat.pos_derivs[0], state.pos_w_m)
    np.testing.assert_array_equal(start.flat.pos_derivs[1:], 0.0)
    predicted = predict_start(state, 1.5, None, gravity_mps2=GRAVITY_MPS2)
    assert np.linalg.norm(predicted.pos_derivs[0] - state.pos_w_m) > 0.1  # what it avoids


def test_replan_from_the_active_reference_when_tracked() -> None:
    plan = _climb()
    ref = plan.start_at(3.0)
    near = _state(3.0, ref.pos_derivs[0] + [0.0, NEAR_M * 0.99, 0.0], ref.pos_derivs[1])
    start = _start(near, plan)
    assert start.start_from is StartFrom.REFERENCE and start.from_reference
    exact = plan.start_at(3.0 + DELAY_S)  # the reference's full flat state at the start
    np.testing.assert_array_equal(start.flat.pos_derivs, exact.pos_derivs)
    np.testing.assert_array_equal(start.flat.yaw_derivs, exact.yaw_derivs)


def test_replan_off_the_reference_from_the_prediction_with_its_thrust() -> None:
    plan = _climb()
    ref = plan.start_at(3.0)
    # Holding still, but a plan is active: not from hover.
    off = _state(3.0, ref.pos_derivs[0] + [0.0, NEAR_M * 1.01, 0.0])
    start = _start(off, plan)
    assert start.start_from is StartFrom.PREDICTED
    thrust = float(np.linalg.norm(ref.pos_derivs[2] + [0.0, 0.0, GRAVITY_MPS2]))
    assert ref.pos_derivs[2, 2] > 0.0 and thrust > GRAVITY_MPS2  # accelerating up
    expected = predict_start(off, DELAY_S, thrust, gravity_mps2=GRAVITY_MPS2)
    np.testing.assert_array_equal(start.flat.pos_derivs, expected.pos_derivs)


def test_arrival_reached_failed_or_not_yet() -> None:
    goal, tol = (0.0, 0.0, 5.0), 0.25
    judge = {"reached_speed_mps": 0.1, "not_reached_after_s": 10.0}
    at_goal = _state(9.0, [0.0, 0.0, 4.9], [0.0, 0.0, 0.01])
    assert judge_arrival(at_goal, goal, tol, 9.5, **judge) is None  # the horizon runs
    arrival = judge_arrival(at_goal, goal, tol, 8.0, **judge)
    assert arrival is not None and arrival.verdict is ArrivalVerdict.REACHED
    assert arrival.error_m == pytest.approx(0.1) and arrival.speed_mps == pytest.approx(0.01)
    assert arrival.late_s == pytest.approx(1.0)
    on_rim = replace(at_goal, pos_w_m=np.array([0.0, 0.0, 4.75]))
    rim = judge_arrival(on_rim, goal, tol, 9.0, **judge)
    assert rim is not None and rim.verdict is ArrivalVerdict.REACHED  # the tolerance included
    # Inside but not settled: not yet, until 10 s after the horizon: failed, with the error.
    passing = replace(at_goal, vel_w_mps=np.array([0.0, 0.0, 0.1]))
    assert judge_arrival(passing, goal, tol, 0.0, **judge) is None
    failed = judge_arrival(replace(passing, stamp_s=10.01), goal, tol, 0.0, **judge)
    assert failed is not None and failed.verdict is ArrivalVerdict.NOT_REACHED
    assert ArrivalVerdict.NOT_REACHED.value == "failed" and failed.error_m == pytest.approx(0.1)
    far = _state(20.0, [3.0, 4.0, 5.0])
    late = judge_arrival(far, goal, tol, 5.0, **judge)
    assert late is not None and late.verdict is ArrivalVerdict.NOT_REACHED
    assert late.error_m == pytest.approx(5.0) and late.late_s == pytest.approx(15.0)


finite = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    st.tuples(finite, finite, finite),
    st.tuples(finite, finite, finite),
    st.floats(0.0, 20.0),
    st.floats(-5.0, 30.0),
    st.floats(0.05, 1.0),
)
def test_property_arrival_is_decided_once_the_horizon_is_over(
    pos: tuple[float, float, float],
    vel: tuple[float, float, float],
    end_s: float,
    elapsed_s: float,
    tol: float,
) -> None:
    state = _state(end_s + elapsed_s, pos, np.asarray(vel) / 50.0)
    goal = (0.0, 0.0, 1.0)
    arrival = judge_arrival(
        state, goal, tol, end_s, reached_speed_mps=0.1, not_reached_after_s=10.0
    )
    if state.stamp_s - end_s < 0.0:
        assert arrival is None
        return
    error = float(np.linalg.norm(state.pos_w_m - goal))
    settled = error <= tol and float(np.linalg.norm(state.vel_w_mps)) < 0.1
    if settled:
        assert arrival is not None and arrival.verdict is ArrivalVerdict.REACHED
    elif state.stamp_s - end_s > 10.0:
        assert arrival is not None and arrival.verdict is ArrivalVerdict.NOT_REACHED
        assert arrival.error_m == error
    else:
        assert arrival is None


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.floats(1.0, 8.0), st.tuples(finite, finite, finite), st.floats(0.0, 1.0))
def test_property_the_start_is_the_reference_only_near_it(
    stamp_s: float, offset: tuple[float, float, float], scale: float
) -> None:
    plan = _climb()
    ref = plan.start_at(stamp_s)
    state = _state(stamp_s, ref.pos_derivs[0] + np.asarray(offset) * scale / 50.0)
    start = _start(state, plan)
    assert start.stamp_s == stamp_s + DELAY_S
    near = float(np.linalg.norm(state.pos_w_m - ref.pos_derivs[0])) < NEAR_M
    assert start.start_from is (StartFrom.REFERENCE if near else StartFrom.PREDICTED)
    if near:  # continuous: exactly the active plan at the start time
        np.testing.assert_array_equal(
            start.flat.pos_derivs, plan.start_at(start.stamp_s).pos_derivs
        )


def test_a_plan_not_reached_says_how_far_and_how_late() -> None:
    """The tail of ``failed: not reached: ...``, the planner node's and the campaign's."""
    missed = Arrival(ArrivalVerdict.NOT_REACHED, 0.5634, 0.2, 10.06).missed()
    assert missed == "0.563 m from the goal 10.1 s after the horizon"
