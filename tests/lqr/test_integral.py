"""Integral action on the position error (LQI, quad_lqr/integral.py): design, rules, flight."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from quad_lqr.augment import IntegralGain, augment_discrete
from quad_lqr.controller import TrackingController
from quad_lqr.gains import design_gains, load_profile
from quad_lqr.integral import PositionIntegrator
from quad_lqr.model import discretise, hover_model
from quad_lqr.stability import disc_radius, spectral_abscissa
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.flatness import rest_to_rest_reference
from quad_sim.config import load_sim_config
from quad_sim.core import Simulation
from quad_sim.plant import STATED_MISMATCH, PlantOverrides
from tests.lqr.flight import fly

VEHICLE = load_vehicle()
TUNED = load_profile("tuned")
PROPORTIONAL = load_profile("tuned_proportional")
CALM = load_sim_config().without_disturbances()


def test_profiles_integral_on_in_tuned_and_off_in_paper() -> None:
    assert TUNED.integral and not PROPORTIONAL.integral
    paper = load_profile("paper")
    assert not paper.integral
    design = design_gains(paper)
    assert design.K.shape == (4, 12) and not design.K_xi.any()
    # the paper's weights exactly, eqs. 19-20
    np.testing.assert_array_equal(paper.q_diag, np.full(12, 1e-5))
    np.testing.assert_array_equal(paper.r_diag, [1e-5, 1e8, 1e8, 1e8])


def test_lqi_gain_is_dlqr_on_the_augmented_zoh_model() -> None:
    design = design_gains(TUNED, 10.0)
    a, b = hover_model()
    ad, bd = discretise(a, b, 0.1)
    a_aug, b_aug = augment_discrete(ad, bd, 0.1)
    q = np.diag(np.concatenate([TUNED.q_diag, TUNED.integral_q_diag]))
    k, _, _ = control.dlqr(a_aug, b_aug, q, TUNED.R)
    np.testing.assert_allclose(design.K, k, rtol=1e-9, atol=1e-9)
    assert design.K.shape == (4, 15)
    assert np.abs(np.linalg.eigvals(a_aug - b_aug @ design.K)).max() < 1.0
    # the integral gains act on the channel that moves each axis: z by thrust, x by pitch
    assert design.K_xi[0, 2] > 0 and design.K_xi[2, 0] > 0 and design.K_xi[1, 1] < 0


def test_stability_region_covers_the_augmented_loop_with_its_hold_rule() -> None:
    design = design_gains(TUNED, 10.0)
    gain = design.loop_gain
    assert isinstance(gain, IntegralGain) and gain.min_u1_mps2 == TUNED.integral_min_thrust_mps2
    u1 = np.array([1.0, 3.0, 9.81, 20.0])
    held = spectral_abscissa(0.0, 0.0, u1, design.K_x, 0.1)
    full = spectral_abscissa(0.0, 0.0, u1, design.K, 0.1)
    mixed = spectral_abscissa(0.0, 0.0, u1, gain, 0.1)
    np.testing.assert_array_equal(mixed, np.where(u1 >= gain.min_u1_mps2, full, held))
    # the integrating loop is unstable at 1 m/s^2 of thrust (why the integrator is held there)
    assert full[0] > 0.0 and held[0] < 0.0
    # and its tilt disc (eq. 22, the 10 Hz loop, u1 up to 21.3 m/s^2) is the stated 19.8 deg
    assert disc_radius(gain, 21.333, dt_s=0.1)[0] == pytest.approx(19.8, abs=0.1)


def _integrator() -> PositionIntegrator:
    d = design_gains(TUNED, 10.0)
    return PositionIntegrator(
        d.K_x, d.K_xi, 0.1, max_thrust_mps2=5.0, max_tilt_rad=0.15, min_thrust_mps2=4.0
    )


def test_integrator_rules_conditional_integration_clamp_and_thrust_hold() -> None:
    integ = _integrator()
    free = (False,) * 4
    integ.update(np.array([0.0, 0.0, -0.05]), 0.0, free, 9.81)
    assert integ.xi_w[2] == pytest.approx(-0.005)
    # thrust limited: a further error of the same sign is not integrated, the opposite is
    integ.update(np.array([0.0, 0.0, -0.05]), 0.0, (True, False, False, False), 9.81)
    assert integ.xi_w[2] == pytest.approx(-0.005)
    integ.update(np.array([0.0, 0.0, 0.02]), 0.0, (True, False, False, False), 9.81)
    assert integ.xi_w[2] == pytest.approx(-0.003)
    # low reference thrust: held
    integ.update(np.array([0.0, 0.0, -0.3]), 0.0, free, 2.0)
    assert integ.xi_w[2] == pytest.approx(-0.003)
    # clamp: the integrator adds at most 5 m/s^2 of thrust and holds at most 0.15 rad
    for _ in range(1000):
        integ.update(np.array([0.3, 0.3, -0.3]), 0.0, free, 9.81)
    term = integ.term(0.0)
    assert term[0] == pytest.approx(5.0)
    d = design_gains(TUNED, 10.0)
    tilt = -(d.K_xi[2, 0] * integ.xi_w[0]) / d.K_x[2, 7]
    assert abs(tilt) == pytest.approx(0.15)


def _hover_flight(profile: object, plant: PlantOverrides, seconds: float) -> np.ndarray:
    cfg = dataclasses.replace(CALM, plant=plant)
    ctrl = TrackingController(VEHICLE, profile)  # type: ignore[arg-type]
    flight = fly(ctrl, Simulation(VEHICLE, cfg), seconds)
    return np.asarray(flight.states[:, 2], dtype=float)


def test_offset_free_altitude_with_the_stated_mismatch() -> None:
    """Steady altitude error <= 2 cm after 3 s of hover with thrust per command
    0.72x, roll/pitch 0.87x, yaw 1.09x, motors 2.9x slower; without integral action the
    vehicle droops ~9 cm and stays there."""
    z_int = _hover_flight(TUNED, STATED_MISMATCH, 8.0)
    z_prop = _hover_flight(PROPORTIONAL, STATED_MISMATCH, 8.0)
    assert np.abs(z_int[30:]).max() <= 0.02
    assert np.abs(z_int[-10:]).max() < 0.002  # converging to zero
    assert z_prop[-10:].mean() < -0.05  # the proportional droop
    assert z_int.min() > -0.08  # the transient stays above the well's rim tolerance


def test_matched_hover_is_unchanged_by_an_integrator_that_finds_nothing() -> None:
    z = _hover_flight(TUNED, PlantOverrides(), 4.0)
    assert np.abs(z).max() < 1e-3


def test_integrator_survives_plan_switches_and_is_held_in_the_failsafe() -> None:
    cfg = dataclasses.replace(CALM, plant=PlantOverrides(thrust_coeff_scale=0.8))
    ctrl = TrackingController(VEHICLE, TUNED)
    sim = Simulation(VEHICLE, cfg)
    fly(ctrl, sim, 4.0)  # hold: the integrator finds the missing thrust
    xi_hold = ctrl.integrator.xi_w.copy()
    assert xi_hold[2] < 0.0
    # a new plan from here: no reset, so the first command of the plan does not jump
    here = sim.state.pos_w_m
    plan = rest_to_rest_reference(here, here + np.array([1.0, 0.0, 0.0]), 4.0, start_stamp_s=4.0)
    before = ctrl.integrator.term(0.0)
    flight = fly(ctrl, sim, 1.0, plan)
    assert ctrl.integrator.xi_w[2] == pytest.approx(xi_hold[2], abs=0.05)
    assert ctrl.mode == "track"
    jumps = np.abs(np.diff(flight.commands, axis=0)).max()
    assert jumps < 60.0
    # failsafe: xi frozen and still applied (the thrust it found keeps the vehicle up)
    xi_fs = ctrl.integrator.xi_w.copy()
    for k in range(10):
        cmd = ctrl.failsafe_step(5.0 + 0.1 * k)
        sim.advance(cmd.rotor_speed_cmd_rad_s, 0.1)
    np.testing.assert_array_equal(ctrl.integrator.xi_w, xi_fs)
    assert before[0] > 0.0 and ctrl.integrator.term(0.0)[0] > 0.0
    # descent at the failsafe's rate, not the 0.2 g sink of the missing thrust
    assert sim.state.vel_w_mps[2] == pytest.approx(-TUNED.failsafe_descent_mps, abs=0.1)
    # recovery integrates on from the held value
    s = sim.state
    ctrl.step(VehicleState(6.0, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s))
    assert ctrl.mode == "track" and not math.isnan(ctrl.integrator.xi_w[2])


@pytest.mark.slow
def test_hover_altitude_error_under_realistic_disturbances_and_the_stated_mismatch() -> None:
    """The 2 cm hover criterion with the wind of the vertical mission and per-motor voltage
    noise (`stated_mismatch` = `realistic` + the stated plant), 20 seeds: with integral
    action |z error| <= 2 cm after 3 s of hover (measured: median 3.7 mm, max 5.8 mm);
    without it the droop stays ~7 cm (median 6.9 cm)."""
    from quad_msgs_py.mission import load_catalog, parse_mission
    from quad_sim.disturbances import load_presets

    cfg = load_presets().get("stated_mismatch").sim_config(load_sim_config())
    mission = parse_mission("vertical", load_catalog(), clearance_m=VEHICLE.collision_radius_m)
    worst = {}
    for name, profile in (("tuned", TUNED), ("tuned_proportional", PROPORTIONAL)):
        per_seed = []
        for seed in range(20):
            flight = fly(
                TrackingController(VEHICLE, profile),
                Simulation(VEHICLE, cfg, mission, seed=seed),
                10.0,
            )
            per_seed.append(float(np.abs(flight.states[30:, 2]).max()))
        worst[name] = np.array(per_seed)
    assert worst["tuned"].max() <= 0.02
    assert np.median(worst["tuned_proportional"]) > 0.05
