"""The sampled loop with the motors (quad_lqr/motor_lag.py): against the sim, and why `tuned`
has its weights and its lead."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quad_lqr.controller import TrackingController
from quad_lqr.controller_config import ControllerProfile
from quad_lqr.gains import design_gains, load_profile
from quad_lqr.motor_lag import (
    STATED_MISMATCH_AUTHORITY,
    STATED_MISMATCH_LAG_SCALE,
    LagMargin,
    _rotor_input_jacobian,
    lag_margin,
    spectral_radius,
)
from quad_lqr.stability import disc_radius
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_sim.config import load_sim_config
from quad_sim.core import Simulation
from quad_sim.plant import STATED_MISMATCH, PlantOverrides, plant_vehicle
from tests.lqr.flight import fly

VEHICLE = load_vehicle()
TAU = VEHICLE.motor_time_constant_s
TUNED = load_profile("tuned")
CALM = load_sim_config().without_disturbances()

#: `tuned` before this design: 0.25 rad/s of rate error damped the loop for slow motors, the
#: lead for the file's lag
DAMPED = dataclasses.replace(
    TUNED,
    q_diag=1.0 / np.array([0.05, 0.05, 0.02, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1, 0.25, 0.25, 0.25]) ** 2,
    r_diag=1.0 / np.array([3.0, 15.0, 15.0, 4.0]) ** 2,
    integral_q_diag=1.0 / np.array([0.08, 0.08, 0.01]) ** 2,
    motor_lag_lead_scale=1.0,
)
#: and before integral action (the headline campaign's "before"): 0.5 rad/s, no integrator
PROPORTIONAL_BEFORE = dataclasses.replace(
    DAMPED,
    q_diag=1.0 / np.array([0.05, 0.05, 0.03, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1, 0.5, 0.5, 0.5]) ** 2,
    integral=False,
)


def _margin(profile: ControllerProfile) -> LagMargin:
    gain = design_gains(profile, 10.0).K
    return lag_margin(gain, VEHICLE, lead_scale=profile.motor_lag_lead_scale, dt_s=0.1)


def test_the_stated_mismatch_constants_are_the_sims_plant() -> None:
    """Input authority per eq. 12 channel of the sim's stated-mismatch plant, per command of
    the controller's model, and its motor lag."""
    plant = plant_vehicle(VEHICLE, STATED_MISMATCH)
    model, real = _rotor_input_jacobian(VEHICLE), _rotor_input_jacobian(plant)
    # the same rotor geometry: each channel scales (the inertia's products couple the
    # torques by a few per cent, which the loop analysis leaves out)
    ratio = real @ np.linalg.pinv(model)
    np.testing.assert_allclose(np.diag(ratio), STATED_MISMATCH_AUTHORITY, atol=3e-3)
    assert np.abs(ratio - np.diag(np.diag(ratio))).max() < 0.04
    assert plant.motor_time_constant_s / TAU == pytest.approx(STATED_MISMATCH_LAG_SCALE)


def _hover_tilt_after(
    profile: ControllerProfile, motor_scale: float, seconds: float = 12.0
) -> float:
    """Largest tilt [rad] of a calm hover from a 5 cm, 0.05 rad offset, motors scaled."""
    cfg = dataclasses.replace(CALM, plant=PlantOverrides(motor_time_constant_scale=motor_scale))
    start = VehicleState(
        0.0, np.array([0.05, 0.0, 0.0]), np.zeros(3), np.array([0.05, 0.0, 0.0]), np.zeros(3)
    )
    ctrl = TrackingController(VEHICLE, profile)
    flight = fly(ctrl, Simulation(VEHICLE, cfg, initial=start), seconds)
    tilt = np.abs(flight.states[:, 6:8])
    return float(np.nanmax(tilt)) if np.all(np.isfinite(tilt)) else float("inf")


@pytest.mark.parametrize(
    ("profile", "motor_scale", "stable"),
    [
        (PROPORTIONAL_BEFORE, 2.9, False),  # radius 1.05: the stated mismatch's motors tumble it
        (PROPORTIONAL_BEFORE, 2.0, True),
        (TUNED, 2.9, True),  # the lead for 1.4x moves the window to 0.75-3.15x
        (TUNED, 3.6, False),
        (TUNED, 0.5, False),  # the price: motors twice as fast as the file's
        (DAMPED, 0.5, True),
    ],
)
def test_the_loops_radius_predicts_the_sim(
    profile: ControllerProfile, motor_scale: float, stable: bool
) -> None:
    """The linear sampled loop with the lag says which plants the nonlinear sim tumbles."""
    gain = design_gains(profile, 10.0).K
    lead = profile.motor_lag_lead_scale * TAU
    rho = spectral_radius(gain, plant_lag_s=motor_scale * TAU, lead_lag_s=lead, dt_s=0.1)
    assert (rho < 1.0) == stable
    tilt = _hover_tilt_after(profile, motor_scale)
    if stable:
        assert tilt < 0.06  # the 0.05 rad offset, damped out
    else:
        assert tilt > 0.5  # diverging


def test_tuned_covers_the_stated_mismatch_and_tracks_as_before_integral_action() -> None:
    """Why `tuned` has its weights and lead (config/controller.yaml): stable for motors from
    0.75x to 3.15x the file's (the stated mismatch's 2.9x inside, radius < 0.96 with its
    authority), a tilt disc no smaller than the damped design's, and the noise price of the
    controller before integral action, where the damped design paid 1.37x."""
    tuned, damped, before = _margin(TUNED), _margin(DAMPED), _margin(PROPORTIONAL_BEFORE)
    assert tuned.window == (0.75, 3.15)
    assert tuned.stated_mismatch_radius < 0.96
    assert before.stated_mismatch_radius > 1.0
    noise = tuned.noise_rms_m, damped.noise_rms_m, before.noise_rms_m
    assert noise[0] <= noise[2]
    assert noise[1] / noise[2] == pytest.approx(1.376, abs=0.01)
    # the damped design's window reached further to fast motors: what the lead gives up
    assert damped.window[0] < 0.5 < tuned.window[0]
    r_tuned = disc_radius(design_gains(TUNED, 10.0).loop_gain, 21.333, dt_s=0.1)[0]
    r_damped = disc_radius(design_gains(DAMPED, 10.0).loop_gain, 21.333, dt_s=0.1)[0]
    assert r_tuned >= r_damped - 0.05


def test_lead_of_the_files_lag_is_the_compensator_of_before() -> None:
    """``motor_lag_lead_scale: 1`` (`paper`) commands exactly what the compensator did before
    the scale existed: its two predictions coincide."""
    paper = load_profile("paper")
    assert paper.motor_lag_lead_scale == 1.0
    ctrl = TrackingController(VEHICLE, paper)
    lag = ctrl.lag
    rng = np.random.default_rng(3)
    w = VEHICLE.hover_rotor_speed_rad_s
    for k in range(20):
        lag.command(0.1 * k, w * (1.0 + 0.05 * rng.standard_normal(4)), 0.1, blind=k > 14)
        assert lag.model_mean_sq is not None and lag.last_mean_sq is not None
        np.testing.assert_array_equal(lag.model_mean_sq, lag.last_mean_sq)
