"""Take-off from the pad (quad_lqr/takeoff.py): the landed detector, the integrator and the
plan's clock held on the pad, the thrust ramp, the bumpless hand-over at lift-off; and the
closed loop with the sim's pad and the stated mismatch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_campaign.plans import make_plan
from quad_campaign.runner import fly
from quad_lqr.controller import TrackingController
from quad_lqr.gains import load_profile
from quad_lqr.takeoff import GroundDetector, TakeoffSettings
from quad_msgs_py.mission import load_catalog, parse_mission
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.config import load_planner_config
from quad_planner.planner import Planner
from quad_planner.takeoff import takeoff_plan
from quad_sim.config import load_sim_config
from quad_sim.disturbances import load_presets

G = 9.81


def _at(stamp_s: float, z: float = 0.0, vz: float = 0.0) -> VehicleState:
    return VehicleState(
        stamp_s, np.array([0.0, 0.0, z]), np.array([0.0, 0.0, vz]), np.zeros(3), np.zeros(3)
    )


def test_lift_off_needs_a_rise_and_a_thrust_that_lifts_the_weight() -> None:
    ground = GroundDetector(TakeoffSettings(), G)
    ground.on_state(_at(0.0).as_vector())
    assert ground.landed and ground.rest_z_m == 0.0
    assert not ground.lifted_off(_at(0.1, z=0.019).as_vector(), G + 1.0)  # below 2 cm
    assert not ground.lifted_off(_at(0.1, z=0.05).as_vector(), G - 0.5)  # moved, not by thrust
    assert ground.lifted_off(_at(0.1, z=0.02).as_vector(), G)
    assert ground.lifted_off(_at(0.1, vz=0.05).as_vector(), G + 0.1)
    # the ramp: 5 m/s^3 per tick, clamped at 5 m/s^2
    assert [ground.ramp(0.1) for _ in range(3)] == pytest.approx([0.5, 1.0, 1.5])
    assert max(ground.ramp(0.1) for _ in range(20)) == 5.0


def test_the_hand_over_trim_is_the_thrust_per_command_measured_at_lift_off() -> None:
    """0.72x thrust per command: commanding g / 0.72 + 1 m/s^2 gives a = 0.72 m/s^2 up, and
    the trim that holds the weight is g / 0.72 - g."""
    ground = GroundDetector(TakeoffSettings(), G)
    ground.ramp_mps2 = 5.0
    u1 = G / 0.72 + 1.0
    trim = ground.lift_off(1.0, accel_up_mps2=0.72 * u1 - G, last_u1_mps2=u1)
    assert trim == pytest.approx(G / 0.72 - G)
    assert not ground.landed and ground.liftoff_stamp_s == 1.0 and ground.ramp_mps2 == 0.0
    matched = GroundDetector(TakeoffSettings(), G)
    matched.ramp_mps2 = 1.0
    assert matched.lift_off(0.3, accel_up_mps2=1.0, last_u1_mps2=G + 1.0) == pytest.approx(0.0)


def _armed(profile: str = "tuned") -> TrackingController:
    vehicle = load_vehicle()
    planner = Planner(vehicle, load_planner_config())
    ctl = TrackingController(vehicle, load_profile(profile), start_on_ground=True)
    ctl.step(_at(0.0))
    ctl.set_trajectory(planner.sample(takeoff_plan(np.zeros(3), 0.0, 0.5, 2.0, 0.1)))
    return ctl


def test_on_the_pad_the_integrator_and_the_plans_clock_are_held_and_the_thrust_ramps() -> None:
    ctl = _armed()
    thrusts = []
    for k in range(1, 11):  # 1 s on the pad: the vehicle does not move
        ctl.step(_at(0.1 * k))
        last = ctl.last_input
        assert last is not None
        thrusts.append(float(last[0]))
        assert ctl.landed
        np.testing.assert_array_equal(ctl.integrator.xi_w, np.zeros(3))
    # the reference waits at the plan's start: held for every tick after its first
    assert ctl.clock_hold_s == pytest.approx(0.9, abs=1e-9)
    active = ctl.active_feedforward
    assert active is not None and active.start_stamp_s == pytest.approx(1.0, abs=1e-9)
    steps = np.diff(thrusts)
    np.testing.assert_allclose(steps, 0.5, atol=1e-6)  # the ramp, 5 m/s^3, and nothing else


def test_lift_off_hands_the_ramp_over_without_a_jump() -> None:
    ctl = _armed()
    for k in range(1, 9):
        ctl.step(_at(0.1 * k))
    before = ctl.last_input
    assert before is not None
    ramp = ctl.ground.ramp_mps2 if ctl.ground is not None else math.nan
    # it rose 2 cm and climbs at 0.2 m/s, 1 m/s^2 up over the last tick
    ctl.step(_at(0.9, z=0.02, vz=0.1))
    after = ctl.last_input
    assert after is not None
    liftoff = ctl.take_liftoff()
    assert liftoff is not None and not ctl.landed
    assert liftoff["ramp_mps2"] == pytest.approx(ramp)
    trim = liftoff["trim_mps2"]
    assert 0.0 < trim <= ramp
    # the trim went to the integrator (then one tick integrated the 2 cm above the reference)
    assert ctl.integrator.thrust_term()[0] == pytest.approx(trim, rel=0.15)
    # the hand-over conserves the ramp's thrust: the trim goes to the integrator, the rest to
    # the transfer blend, which decays over switch_blend_s (nothing is dropped at once)
    blend = ctl._blend(0.9)
    assert trim + float(blend[0]) == pytest.approx(ramp)
    np.testing.assert_allclose(blend[1:], np.zeros(3), atol=1e-12)
    # so the thrust moves by the feedback on the rise (2 cm, 0.1 m/s above the held start)
    # only, not by the ramp's 4 m/s^2
    x_ref, _ = ctl.active_feedforward.at(0.9) if ctl.active_feedforward else (None, None)
    assert x_ref is not None and x_ref[2] == pytest.approx(0.0, abs=1e-3)
    k_z = float(ctl.K[0, 2]) * 0.02 + float(ctl.K[0, 5]) * 0.1
    assert float(after[0]) - float(before[0]) == pytest.approx(-k_z, abs=0.3)
    assert ctl.take_liftoff() is None  # reported once


def test_a_hover_start_has_no_landed_state() -> None:
    ctl = TrackingController(load_vehicle(), load_profile("tuned"))
    assert ctl.ground is None and not ctl.landed
    ctl.step(_at(0.0))
    assert ctl.clock_hold_s == 0.0


@pytest.mark.slow  # a whole closed-loop flight per mission: not in the fast tier
@pytest.mark.parametrize("name", ["vertical", "obstacle", "well"])
def test_each_paper_mission_lifts_off_the_pad_with_the_stated_mismatch(name: str) -> None:
    """The closed loop with the sim's pad (one seed; the campaign has 100): lifts off about
    0.9 s after the plan starts, no tilt kick at lift-off, reached within the tolerance."""
    vehicle = load_vehicle()
    mission = parse_mission(f"{{name: {name}, start_on_ground: true}}", load_catalog())
    cfg = load_presets().get("stated_mismatch").sim_config(load_sim_config())
    plan = make_plan(
        vehicle, load_planner_config(), cfg, mission, backend="ipopt", start_delay_s=0.1
    )
    assert plan.ok and plan.trajectory is not None and plan.received is not None
    flight = fly(
        vehicle,
        mission,
        trajectory=plan.trajectory,
        received=plan.received,
        profile=load_profile("tuned"),
        sim_config=cfg,
        seed=0,
    )
    assert flight.reached and flight.collisions == 0, flight.outcome
    assert flight.liftoff_s is not None and 0.5 < flight.liftoff_s < 1.6
    lifted = [e for e in flight.events if e.event == "lifted_off"]
    assert len(lifted) == 1 and lifted[0].source == "quad_lqr"
    assert lifted[0].metrics["clock_hold_s"] == pytest.approx(flight.clock_hold_s)
    assert lifted[0].stamp_s == flight.liftoff_s
    # no kick at lift-off (the independent sim: 20 deg, then a growing oscillation):
    # roll and pitch over the 2 s after it stay what the voltage noise gives a vehicle in
    # hover (`python -m tests.lqr.takeoff_tilt`: seeds 0-3, the same 2 s after a hover
    # start 4.8-8.9 deg, after lift-off 4.0-7.2 deg)
    tick = np.isfinite(flight.states[:, 6])
    early = tick & (flight.stamps_s >= flight.liftoff_s) & (flight.stamps_s < flight.liftoff_s + 2)
    assert np.max(np.abs(flight.states[early, 6:8])) < math.radians(10.0)
    assert flight.metrics.terminal_error_m < mission.tolerance_m
