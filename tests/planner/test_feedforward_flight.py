"""Plans flown open loop in the full sim core: rotor commands from u_ref alone.

The flatness map gives the inputs; Euler's equation gives the body torques
(``tau = J omega_dot + omega x J omega``, with omega and omega_dot from the Euler rates and
accelerations); the inverse of the mixer (eqs. 6-9) gives squared rotor speeds, and the
motor lag is inverted exactly on the hold grid. No feedback at all: noise, wind and drag
are off (the flat model has no drag), so any error is the plan's own inconsistency or the
discretisation of the hold, and it shrinks with the hold.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quad_msgs_py import attitude
from quad_msgs_py.mission import MissionSpec, load_catalog, parse_mission
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import VehicleParams, load_vehicle
from quad_planner.flatness import attitude_from_flat
from quad_planner.planner import FlatPlan, Planner
from quad_sim import core as sim_core


@pytest.fixture(scope="module")
def dragless() -> VehicleParams:
    return dataclasses.replace(load_vehicle(), drag_coeff_N_s_per_m=np.zeros(3))


def _rotor_speeds(vehicle: VehicleParams, plan: FlatPlan, t: np.ndarray) -> np.ndarray:
    d = plan.derivs(t, 5)
    u1, euler, rate, eacc = attitude_from_flat(d[:, :, :3], d[:3, :, 3], vehicle.gravity_mps2)
    inertia = vehicle.inertia_kg_m2
    mixer_inv = np.linalg.inv(vehicle.mixer)
    out = np.empty((t.size, 4))
    for i in range(t.size):
        omega = attitude.body_rates_from_euler_rates(euler[i], rate[i])
        omega_dot = attitude.body_acc_from_euler_acc(euler[i], rate[i], eacc[i])
        torque = inertia @ omega_dot + np.cross(omega, inertia @ omega)
        wrench = np.concatenate([[vehicle.mass_kg * u1[i]], torque])
        out[i] = np.sqrt(np.maximum(mixer_inv @ wrench, 0.0))
    return out


def _fly(
    vehicle: VehicleParams, spec: MissionSpec, plan: FlatPlan, hold_s: float
) -> tuple[float, int]:
    """Max position error [m] against the plan and the number of collisions."""
    config = dataclasses.replace(
        sim_core.load_sim_config(), wind_drift=False, gusts=False, voltage_noise=False
    )
    sim = sim_core.Simulation(vehicle, config, spec, seed=0)
    t = np.arange(0.0, plan.horizon_s + 0.5 * hold_s, hold_s)
    speeds = _rotor_speeds(vehicle, plan, t)
    positions = plan.derivs(t, 1)[0, :, :3]
    decay = np.exp(-hold_s / vehicle.motor_time_constant_s)
    rotor = sim_core.hover_command(vehicle)
    worst = 0.0
    for i in range(t.size - 1):
        # first-order motor: the command that brings the rotor to the next speed in one hold
        sim.advance((speeds[i + 1] - decay * rotor) / (1.0 - decay), hold_s)
        rotor = speeds[i + 1]
        worst = max(worst, float(np.linalg.norm(sim.state.pos_w_m - positions[i + 1])))
    return worst, len(sim.collisions)


@pytest.mark.slow
def test_obstacle_plan_flown_open_loop(dragless: VehicleParams) -> None:
    spec = parse_mission("obstacle", load_catalog(), clearance_m=dragless.collision_radius_m)
    result = Planner(dragless).plan(spec, VehicleState.hover(), 0.0)
    assert result.ok and result.plan is not None
    coarse, _ = _fly(dragless, spec, result.plan, 0.002)
    fine, collisions = _fly(dragless, spec, result.plan, 0.0005)
    # 15 s of open-loop flight round the sphere within 10 cm; the error is the hold's (it
    # falls with the hold about linearly), not the flatness map's
    assert fine < 0.12
    assert collisions == 0
    assert fine < 0.4 * coarse


@pytest.mark.slow
def test_yawing_plan_flown_open_loop(dragless: VehicleParams) -> None:
    spec = parse_mission("{goal: [3, 2, 1, 1.2], horizon: 8}", load_catalog())
    result = Planner(dragless).plan(spec, VehicleState.hover(), 0.0)
    assert result.ok and result.plan is not None
    worst, _ = _fly(dragless, spec, result.plan, 0.0005)
    assert worst < 0.05
