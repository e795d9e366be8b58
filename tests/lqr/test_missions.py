"""The paper's missions, planned by the real planner and flown by the controller in the real
sim core (no ROS) with the paper's disturbances (docs/design.md#the-papers-missions;
config/missions.yaml wind drift and gusts, config/sim.yaml voltage noise).

Pass (docs/design.md#the-papers-missions): no contact with an obstacle (vehicle radius
counted) and the end within the mission's tolerance of the goal. The paper's weights
(eqs. 19-20) leave the attitude loop nearly open (rate gain ~0.1 s^-1) and the horizontal
loop open in practice (position gain ~3e-7), so they cannot reject the voltage noise of the
sim, nor the well's steady tail wind: both are asserted as measured, together with what they
do achieve without them.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from quad_lqr.controller import TrackingController
from quad_lqr.gains import load_profile
from quad_msgs_py.mission import MissionSpec, load_catalog, parse_mission, with_overrides
from quad_msgs_py.types import ReferenceTrajectory, VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.planner import Planner
from quad_sim.core import Simulation, load_sim_config
from tests.lqr.flight import TickFlight, fly

pytestmark = pytest.mark.slow
VEHICLE = load_vehicle()
MISSIONS = ("vertical", "obstacle", "well")
SETTLE_S = 2.0  # flown past the horizon before the terminal error is taken
#: Planning margin for the tracking error (mission field safety_margin). The catalogue has
#: 0: the planner then grazes the inflated sphere at ~1 cm, less than the ~2 cm RMS
#: noise-driven tracking error of any 10 Hz loop here (see the zero-margin test below).
TRACKING_MARGIN_M = 0.05
_PLANS: dict[tuple[str, float], tuple[MissionSpec, ReferenceTrajectory]] = {}


def planned(
    name: str, margin_m: float = TRACKING_MARGIN_M
) -> tuple[MissionSpec, ReferenceTrajectory]:
    """The planner's reference for a catalogue mission from hover at the origin (cached);
    the returned mission is the catalogue's own (what the sim flies against)."""
    if (name, margin_m) not in _PLANS:
        mission = parse_mission(name, load_catalog(), clearance_m=VEHICLE.collision_radius_m)
        request = with_overrides(mission, safety_margin_m=max(mission.safety_margin_m, margin_m))
        result = Planner(VEHICLE).plan(request, VehicleState.hover(), 0.1)
        assert result.ok and result.trajectory is not None, f"planner: {result.reason}"
        _PLANS[(name, margin_m)] = (mission, result.trajectory)
    return _PLANS[(name, margin_m)]


def flight(
    name: str, profile: str, seed: int, margin_m: float = TRACKING_MARGIN_M, **changes: object
) -> tuple[MissionSpec, TickFlight]:
    mission, traj = planned(name, margin_m)
    sim_cfg = load_sim_config()
    if "voltage_noise" in changes:
        sim_cfg = replace(sim_cfg, voltage_noise=bool(changes.pop("voltage_noise")))
    if "drift" in changes:
        sim_cfg = replace(sim_cfg, wind_drift=bool(changes.pop("drift")))
    ctrl = TrackingController(VEHICLE, replace(load_profile(profile), **changes))  # type: ignore[arg-type]
    sim = Simulation(VEHICLE, sim_cfg, mission=mission, seed=seed)
    duration = traj.end_stamp_s + SETTLE_S
    return mission, fly(ctrl, sim, duration, traj, np.asarray(mission.goal_w_m, dtype=float))


@pytest.mark.parametrize("name", MISSIONS)
def test_tuned_profile_flies_every_mission_with_all_disturbances(name: str) -> None:
    assert load_sim_config().voltage_noise and load_sim_config().gusts
    for seed in range(3):
        mission, f = flight(name, "tuned", seed)
        print(
            f"{name} tuned seed {seed}: max {f.max_error_m:.3f} m, rms {f.rms_error_m:.3f} m, "
            f"terminal {f.terminal_error_m:.3f} m, min clearance {f.min_clearance_m:.3f} m"
        )
        assert f.collisions == 0
        assert f.terminal_error_m <= mission.tolerance_m
        # settled as the planner judges `reached`: a state after the plan's end inside the
        # tolerance and slower than 0.1 m/s (the speed at one fixed instant under Dryden gusts
        # is a sample of the gusts: 0.1003 m/s at the last tick of one seed with the LQI)
        _, traj = planned(name)
        after = f.stamps_s >= traj.end_stamp_s
        inside = np.linalg.norm(f.states[:, 0:3] - np.asarray(mission.goal_w_m[:3]), axis=1)
        slow = np.linalg.norm(f.states[:, 3:6], axis=1) < 0.1
        assert np.any(after & slow & (inside <= mission.tolerance_m))
        assert np.mean(np.linalg.norm(f.states[-10:, 3:6], axis=1)) < 0.1  # the last second
        assert f.max_error_m < 0.1


@pytest.mark.parametrize("name", MISSIONS)
def test_paper_weights_cannot_reject_the_voltage_noise(name: str) -> None:
    """Measured, not wished: with eqs. 19-20 the rate gain is ~0.1 s^-1, so the noise's
    ~2 rad/s^2 per tick random-walks the attitude until the vehicle tumbles."""
    _, traj = planned(name)
    _, f = flight(name, "paper", 0)
    tilt = np.degrees(np.hypot(f.states[:, 6], f.states[:, 7]))
    lost = f.stamps_s[np.argmax(tilt > 45.0)] if np.any(tilt > 45.0) else math.inf
    print(f"{name} paper with voltage noise: tilt > 45 deg at t = {lost:.1f} s")
    assert lost < traj.end_stamp_s
    # lost: over a metre off, or tumbled until its state overflowed (NaN)
    assert not f.terminal_error_m <= 1.0


@pytest.mark.parametrize("name", ["vertical", "obstacle"])
def test_paper_weights_fly_vertical_and_obstacle_with_wind_and_gusts(name: str) -> None:
    """Wind drift and gusts on, voltage noise off: the paper's gains with the
    hold-consistent feedforward end within tolerance without touching an obstacle."""
    mission, f = flight(name, "paper", 0, voltage_noise=False)
    print(
        f"{name} paper (no voltage noise): max {f.max_error_m:.3f} m, rms {f.rms_error_m:.3f} m,"
        f" terminal {f.terminal_error_m:.3f} m, min clearance {f.min_clearance_m:.3f} m"
    )
    assert f.collisions == 0
    assert f.terminal_error_m <= mission.tolerance_m


def test_paper_weights_are_blown_off_the_well_by_its_tail_wind() -> None:
    """The well's 0.05 m/s tail wind (above ground) is a steady rotor-drag force of
    ~0.01 m/s^2 that a horizontal gain of 3e-7 does not oppose: ~0.8 m off at the end.
    Gusts alone stay within tolerance; the tuned gains hold the same wind to centimetres."""
    mission, f = flight("well", "paper", 0, voltage_noise=False)
    print(
        f"well paper (drift + gusts): max {f.max_error_m:.3f} m, "
        f"terminal {f.terminal_error_m:.3f} m"
    )
    assert f.collisions == 0
    assert f.terminal_error_m > 2.0 * mission.tolerance_m
    _, gusts_only = flight("well", "paper", 0, voltage_noise=False, drift=False)
    assert gusts_only.terminal_error_m <= mission.tolerance_m
    _, tuned = flight("well", "tuned", 0, voltage_noise=False)
    assert tuned.terminal_error_m <= mission.tolerance_m and tuned.max_error_m < 0.05


def test_hold_consistent_feedforward_beats_naive_sampling_on_the_obstacle_mission() -> None:
    """docs/design.md#lqr-and-the-10-hz-hold: with the paper's tiny gains, tracking is the
    feedforward's; the naive hold of u_ref(t_k) drifts far off the plan (metres), the
    hold-consistent one does not."""
    _, hold = flight("obstacle", "paper", 0, voltage_noise=False, feedforward="hold")
    _, naive = flight("obstacle", "paper", 0, voltage_noise=False, feedforward="naive")
    print(
        f"obstacle paper: hold max {hold.max_error_m:.3f} rms {hold.rms_error_m:.3f} "
        f"collisions {hold.collisions}; naive max {naive.max_error_m:.3f} "
        f"rms {naive.rms_error_m:.3f} collisions {naive.collisions}"
    )
    assert hold.collisions == 0
    assert naive.max_error_m > 1.0  # metres off the plan (which side depends on the plan)
    assert naive.max_error_m > 2.0 * hold.max_error_m
    assert naive.rms_error_m > 2.0 * hold.rms_error_m
    # With proportional tuned gains, feedback hides most of it, but the hold still tracks
    # better. (With the tuned profile's integral action the naive hold's steady bias is
    # integrated away: RMS 0.026 vs 0.028 m measured, either feedforward then tracks.)
    _, hold_t = flight("obstacle", "tuned_proportional", 0, feedforward="hold")
    _, naive_t = flight("obstacle", "tuned_proportional", 0, feedforward="naive")
    assert hold_t.rms_error_m < naive_t.rms_error_m
    _, hold_i = flight("obstacle", "tuned", 0, feedforward="hold")
    _, naive_i = flight("obstacle", "tuned", 0, feedforward="naive")
    assert max(hold_i.rms_error_m, naive_i.rms_error_m) < 0.05


def test_zero_margin_obstacle_plan_leaves_no_room_for_tracking() -> None:
    """The catalogue obstacle mission as is (safety_margin 0): the plan clears the sphere
    (inflated by the vehicle radius) by ~1 cm. Flown with all disturbances the vehicle
    stays within the tracking error of that (never 3 cm inside), which is why the other
    tests plan with a 5 cm margin: no 10 Hz loop here tracks to 1 cm under this noise."""
    clearances = []
    for seed in range(6):
        mission, f = flight("obstacle", "tuned", seed, margin_m=0.0)
        assert f.terminal_error_m <= mission.tolerance_m
        clearances.append(f.min_clearance_m)
    print(f"obstacle, zero margin: min clearances {np.round(clearances, 3).tolist()} m")
    assert min(clearances) > -0.03
