"""The sampled loop with the motors (quad_lqr/motor_lag.py): against the sim, why `tuned` has
its rate damping, and why a lead for a slower motor was not kept."""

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
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_sim.config import load_sim_config
from quad_sim.core import Simulation
from quad_sim.plant import STATED_MISMATCH, PlantOverrides, plant_vehicle
from tests.lqr.flight import fly

VEHICLE = load_vehicle()
TAU = VEHICLE.motor_time_constant_s
TUNED = load_profile("tuned")
PROPORTIONAL = load_profile("tuned_proportional")
CALM = load_sim_config().without_disturbances()

#: `tuned` before integral action (the headline campaign's "before"): 0.5 rad/s of rate
#: error, 3 cm vertically, no integrator
BEFORE = dataclasses.replace(
    PROPORTIONAL,
    q_diag=1.0 / np.array([0.05, 0.05, 0.03, 0.3, 0.3, 0.3, 0.1, 0.1, 0.1, 0.5, 0.5, 0.5]) ** 2,
)
#: the design tried instead of rate damping: a lead for 1.4x the lag, less damping (the
#: weights of a constrained search, docs/results/robustness.md)
LEAD = dataclasses.replace(
    TUNED,
    q_diag=1.0
    / np.array([0.045, 0.045, 0.02, 0.24, 0.24, 0.3, 0.055, 0.055, 0.1, 0.4, 0.4, 0.25]) ** 2,
    r_diag=1.0 / np.array([3.0, 12.0, 12.0, 4.0]) ** 2,
    integral_q_diag=1.0 / np.array([0.095, 0.095, 0.01]) ** 2,
    motor_lag_lead_scale=1.4,
)


def _radius(
    profile: ControllerProfile,
    lag_scale: float,
    authority: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
) -> float:
    gain = design_gains(profile, 10.0).K
    return spectral_radius(
        gain,
        plant_lag_s=lag_scale * TAU,
        lead_lag_s=profile.motor_lag_lead_scale * TAU,
        dt_s=0.1,
        authority=authority,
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
    profile: ControllerProfile, plant: PlantOverrides, seconds: float = 12.0
) -> float:
    """Largest tilt [rad] of a calm hover from a 5 cm, 0.05 rad offset on ``plant``."""
    cfg = dataclasses.replace(CALM, plant=plant)
    start = VehicleState(
        0.0, np.array([0.05, 0.0, 0.0]), np.zeros(3), np.array([0.05, 0.0, 0.0]), np.zeros(3)
    )
    ctrl = TrackingController(VEHICLE, profile)
    flight = fly(ctrl, Simulation(VEHICLE, cfg, initial=start), seconds)
    tilt = np.abs(flight.states[:, 6:8])
    return float(np.nanmax(tilt)) if np.all(np.isfinite(tilt)) else float("inf")


@pytest.mark.parametrize(
    ("profile", "motor_scale", "inertia_scale", "stable"),
    [
        (BEFORE, 2.9, 1.0, False),  # radius 1.026: the stated mismatch's motors tumble it
        (BEFORE, 2.0, 1.0, True),
        (TUNED, 2.9, 1.0, True),  # the rate damping keeps 0.35-3.2x stable
        (TUNED, 3.6, 1.0, False),
        (TUNED, 1.0, 0.7, True),
        (LEAD, 2.9, 1.0, True),  # the lead moves the window to 0.75-3.15x ...
        (LEAD, 0.5, 1.0, False),
        (LEAD, 1.0, 0.7, False),  # ... and loses a frame with 0.7x the roll/pitch inertia
    ],
)
def test_the_loops_radius_predicts_the_sim(
    profile: ControllerProfile, motor_scale: float, inertia_scale: float, stable: bool
) -> None:
    """The linear sampled loop with the lag and the plant's authority says which plants the
    nonlinear sim tumbles."""
    authority = (1.0, 1.0 / inertia_scale, 1.0 / inertia_scale, 1.0)
    assert (_radius(profile, motor_scale, authority) < 1.0) == stable
    plant = PlantOverrides(motor_time_constant_scale=motor_scale, inertia_xy_scale=inertia_scale)
    tilt = _hover_tilt_after(profile, plant)
    if stable:
        assert tilt < 0.06  # the 0.05 rad offset, damped out
    else:
        assert tilt > 0.5  # diverging


def test_tuned_keeps_the_stated_mismatchs_motors_stable_by_rate_damping() -> None:
    """Why `tuned` has 0.25 rad/s of rate error: with the previous weights (0.5 rad/s, 3 cm)
    and the lead for the file's lag the loop with 2.9x slower motors is unstable; `tuned`
    is stable to 3.2x (with the integrator; its slowest matched mode is the integrator's)."""
    assert _radius(BEFORE, 2.9) == pytest.approx(1.026, abs=0.001)
    assert _radius(TUNED, 2.9) == pytest.approx(0.960, abs=0.001)
    assert _radius(PROPORTIONAL, 2.9) < 0.94
    assert _radius(TUNED, 3.2) < 1.0 < _radius(TUNED, 3.4)
    assert _radius(TUNED, 1.0) < 0.95
    margin = _margin(TUNED)
    assert margin.window == (0.35, 3.2)
    assert margin.stated_mismatch_radius < 0.95


def test_the_lead_design_tracks_as_before_but_loses_lighter_frames() -> None:
    """What the lead for 1.4x the lag buys and costs (docs/results/robustness.md): the noise
    price of the controller before integral action (the damped `tuned` pays 1.37x) and the
    stated mismatch inside its window, but faster motors and more roll/pitch authority
    outside it (a frame with 0.7x the inertia: radius 1.3, where `tuned` has 0.94)."""
    lead, tuned, before = _margin(LEAD), _margin(TUNED), _margin(BEFORE)
    assert lead.window == (0.75, 3.15)
    assert lead.stated_mismatch_radius < 0.96
    assert lead.noise_rms_m <= before.noise_rms_m
    assert tuned.noise_rms_m / before.noise_rms_m == pytest.approx(1.376, abs=0.01)
    lighter = (1.0, 1.0 / 0.7, 1.0 / 0.7, 1.0)
    assert _radius(LEAD, 1.0, lighter) > 1.3
    assert _radius(TUNED, 1.0, lighter) < 0.95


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
