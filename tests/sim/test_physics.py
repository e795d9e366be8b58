"""Physics of the full model: hover, free fall, yaw torque, mixing (eqs. 6-9), motor chain."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.core import SimConfig, Simulation, hover_command, hover_rotor_speed_rad_s
from quad_sim.model import rigid_rhs_function


def test_hover_rotor_speed_carries_the_weight(vehicle: VehicleParams) -> None:
    w = hover_rotor_speed_rad_s(vehicle)
    assert 4 * vehicle.thrust_coeff_N_s2_per_rad2 * w**2 == pytest.approx(
        vehicle.mass_kg * vehicle.gravity_mps2, rel=1e-14
    )
    assert w == pytest.approx(vehicle.hover_rotor_speed_rad_s, rel=1e-14)
    np.testing.assert_array_equal(hover_command(vehicle), np.full(4, w))


@pytest.mark.parametrize("yaw", [0.0, 2.0])
def test_hover_equilibrium_holds_for_10_s(
    vehicle: VehicleParams, calm: SimConfig, yaw: float
) -> None:
    sim = Simulation(vehicle, calm, initial=VehicleState.hover((1.0, -2.0, 3.0), yaw_rad=yaw))
    for _ in range(100):
        sim.advance(hover_command(vehicle), 0.1)
    state = sim.state
    assert sim.time_s == pytest.approx(10.0, abs=1e-12)
    drift = np.linalg.norm(state.pos_w_m - np.array([1.0, -2.0, 3.0]))
    assert drift < 1e-3
    assert drift < 1e-9  # in fact exact up to rounding: thrust equals weight, no torque
    np.testing.assert_allclose(state.euler_rad, [0.0, 0.0, yaw], atol=1e-12)
    np.testing.assert_allclose(sim.rotor_speed_rad_s, hover_command(vehicle), rtol=1e-12)


def test_free_fall_with_motor_spin_down(dragless: VehicleParams, calm: SimConfig) -> None:
    """Rotors cut at t = 0: w = w_h exp(-t/tau), so zdd = -g + g exp(-2t/tau) (closed form)."""
    sim = Simulation(dragless, calm, initial=VehicleState.hover((0.0, 0.0, 100.0)))
    g, tau = dragless.gravity_mps2, dragless.motor_time_constant_s
    for _ in range(20):
        sim.advance(np.zeros(4), 0.1)
    t = sim.time_s
    vz = -g * t + g * tau / 2 * (1 - math.exp(-2 * t / tau))
    z = 100.0 - g * t * t / 2 + g * tau / 2 * (t - tau / 2 * (1 - math.exp(-2 * t / tau)))
    state = sim.state
    assert state.vel_w_mps[2] == pytest.approx(vz, abs=1e-6)
    assert state.pos_w_m[2] == pytest.approx(z, abs=1e-5)  # RK4: ~2 um after a 19 m drop
    np.testing.assert_allclose(state.pos_w_m[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(
        sim.rotor_speed_rad_s, dragless.hover_rotor_speed_rad_s * math.exp(-t / tau), rtol=1e-9
    )


def test_free_fall_with_drag_approaches_terminal_velocity(
    vehicle: VehicleParams, calm: SimConfig
) -> None:
    """vzdot = -g + g exp(-2t/tau) - (D_z/m) vz: closed form with drag against still air."""
    sim = Simulation(vehicle, calm, initial=VehicleState.hover((0.0, 0.0, 500.0)))
    g, tau = vehicle.gravity_mps2, vehicle.motor_time_constant_s
    c = vehicle.drag_coeff_N_s_per_m[2] / vehicle.mass_kg
    for _ in range(50):
        sim.advance(np.zeros(4), 0.1)
    t = sim.time_s
    a = 2 / tau
    vz = -g / c * (1 - math.exp(-c * t)) + g / (c - a) * (math.exp(-a * t) - math.exp(-c * t))
    assert sim.state.vel_w_mps[2] == pytest.approx(vz, abs=1e-6)
    assert -g / c < vz < -0.5 * g / c  # on its way to the terminal speed m g / D_z


def _yaw_command(vehicle: VehicleParams, delta: float) -> np.ndarray:
    """Same total thrust, clockwise pair (3, 4) faster: a pure +z torque (eq. 9)."""
    wh2 = vehicle.hover_rotor_speed_rad_s**2
    return np.sqrt(np.array([wh2 - delta, wh2 - delta, wh2 + delta, wh2 + delta]))


def test_pure_yaw_torque_gives_yaw_only(vehicle: VehicleParams, calm: SimConfig) -> None:
    diagonal = dataclasses.replace(vehicle, inertia_kg_m2=np.diag(np.diag(vehicle.inertia_kg_m2)))
    sim = Simulation(diagonal, calm)
    delta = 2.0e5
    cmd = _yaw_command(diagonal, delta)
    for _ in range(10):
        sim.advance(cmd, 0.1)
    state = sim.state
    assert state.euler_rad[2] > 0.1  # turned anticlockwise seen from above (z up)
    np.testing.assert_allclose(state.euler_rad[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(state.euler_rate_rad_s[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(state.pos_w_m[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(state.vel_w_mps[:2], 0.0, atol=1e-12)
    # Equal sums of squared *steady* speeds: only the motor transient (w, not w^2, is
    # first order) dips the thrust briefly, so the height changes by a fraction of a mm.
    assert abs(state.pos_w_m[2]) < 1e-3
    # After the motor lag the yaw acceleration is tau_z / J_zz (eq. 9).
    tau_z = diagonal.torque_coeff_Nm_s2_per_rad2 * 4 * delta
    rhs = rigid_rhs_function(diagonal)
    x = np.zeros(13)
    x[9] = 1.0
    xdot = np.asarray(rhs(x, cmd, np.zeros(3), -1e9)).ravel()
    np.testing.assert_allclose(xdot[10:13], [0.0, 0.0, tau_z / diagonal.inertia_kg_m2[2, 2]])


def test_full_inertia_couples_yaw_torque_through_products_of_inertia(
    vehicle: VehicleParams,
) -> None:
    """With the real tensor, omegadot = J^-1 tau: the products of inertia couple the axes."""
    rhs = rigid_rhs_function(vehicle)
    x = np.zeros(13)
    x[9] = 1.0
    delta = 2.0e5
    xdot = np.asarray(rhs(x, _yaw_command(vehicle, delta), np.zeros(3), -1e9)).ravel()
    tau = np.array([0.0, 0.0, vehicle.torque_coeff_Nm_s2_per_rad2 * 4 * delta])
    np.testing.assert_allclose(xdot[10:13], np.linalg.solve(vehicle.inertia_kg_m2, tau))


def test_gyroscopic_term(vehicle: VehicleParams) -> None:
    """No torque, spinning body: J omegadot = -omega x J omega (Euler's equation)."""
    rhs = rigid_rhs_function(vehicle)
    x = np.zeros(13)
    x[9] = 1.0
    omega = np.array([3.0, -2.0, 5.0])
    x[10:13] = omega
    xdot = np.asarray(rhs(x, hover_command(vehicle), np.zeros(3), -1e9)).ravel()
    j = vehicle.inertia_kg_m2
    np.testing.assert_allclose(j @ xdot[10:13], -np.cross(omega, j @ omega), rtol=1e-10)


def wrench_from_model(vehicle: VehicleParams, rotor: np.ndarray) -> np.ndarray:
    """[thrust, tau_x, tau_y, tau_z] recovered from the model's accelerations at rest."""
    rhs = rigid_rhs_function(vehicle)
    x = np.zeros(13)
    x[9] = 1.0
    xdot = np.asarray(rhs(x, rotor, np.zeros(3), -1e9)).ravel()
    thrust = vehicle.mass_kg * (xdot[5] + vehicle.gravity_mps2)
    torque = vehicle.inertia_kg_m2 @ xdot[10:13]
    return np.concatenate([[thrust], torque])


def test_mixing_matches_eqs_6_to_9(vehicle: VehicleParams) -> None:
    rng = np.random.default_rng(3)
    kt, kq, arm = (
        vehicle.thrust_coeff_N_s2_per_rad2,
        vehicle.torque_coeff_Nm_s2_per_rad2,
        vehicle.arm_length_m,
    )
    for _ in range(20):
        w = rng.uniform(500.0, 2500.0, 4)
        tau = kt * w**2  # rotor thrusts tau_i
        ups = kq * w**2  # rotor drag torques upsilon_i
        expected = [
            tau.sum(),  # eq. 6
            arm * (tau[2] - tau[3]),  # eq. 7: left minus right -> +x (roll)
            arm * (tau[1] - tau[0]),  # eq. 8, z up: front lifts nose -> -y torque
            -ups[0] - ups[1] + ups[2] + ups[3],  # eq. 9: anticlockwise 1,2 vs clockwise 3,4
        ]
        np.testing.assert_allclose(wrench_from_model(vehicle, w), expected, rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(vehicle.mixer @ w**2, expected, rtol=1e-12, atol=1e-18)


def _after(vehicle: VehicleParams, calm: SimConfig, rotor: int, factor: float) -> VehicleState:
    diagonal = dataclasses.replace(vehicle, inertia_kg_m2=np.diag(np.diag(vehicle.inertia_kg_m2)))
    cmd = hover_command(diagonal)
    cmd[rotor] *= factor
    sim = Simulation(diagonal, calm)
    for _ in range(3):
        sim.advance(cmd, 0.1)
    return sim.state


def test_rotor_layout(vehicle: VehicleParams, calm: SimConfig) -> None:
    """+ layout (Fig. 1): 1 front (+x), 2 back, 3 left (+y), 4 right; 1, 2 anticlockwise."""
    front = _after(vehicle, calm, 0, 1.01)
    assert front.euler_rad[1] < -1e-3  # nose up: negative pitch, thrust tilts backwards
    assert front.euler_rad[2] < -1e-4  # anticlockwise rotor faster: reaction turns body cw
    back = _after(vehicle, calm, 1, 1.01)
    assert back.euler_rad[1] > 1e-3
    assert back.vel_w_mps[0] > 0.0  # nose down, moves forward (eq. 15: xdd = u1 sin(theta))
    left = _after(vehicle, calm, 2, 1.01)
    assert left.euler_rad[0] > 1e-3  # left side up: positive roll
    assert left.vel_w_mps[1] < 0.0  # eq. 16: ydd = -u1 sin(phi)
    assert left.euler_rad[2] > 1e-4  # clockwise rotor faster: body turns anticlockwise
    right = _after(vehicle, calm, 3, 1.01)
    assert right.euler_rad[0] < -1e-3


def test_motor_first_order_response_and_limits(vehicle: VehicleParams, calm: SimConfig) -> None:
    sim = Simulation(vehicle, calm, initial=VehicleState.hover((0.0, 0.0, 1000.0)))
    wh = vehicle.hover_rotor_speed_rad_s
    tau = vehicle.motor_time_constant_s
    target = np.array([wh + 100.0, wh - 100.0, 5000.0, -300.0])  # last two beyond the limits
    sim.advance(target, tau)
    # The battery voltage caps the speed at k_v V_batt (= the speed limit, to the rounding of
    # k_v in vehicle.yaml); negative commands clip to zero volts.
    top = min(
        vehicle.rotor_speed_max_rad_s,
        vehicle.motor_speed_per_volt_rad_s_per_V * vehicle.battery_voltage_V,
    )
    expected_ss = np.array([wh + 100.0, wh - 100.0, top, 0.0])
    np.testing.assert_allclose(
        sim.rotor_speed_rad_s, expected_ss + (wh - expected_ss) * math.exp(-1.0), rtol=1e-12
    )
    sim.advance(target, 20 * tau)
    np.testing.assert_allclose(sim.rotor_speed_rad_s, expected_ss, rtol=1e-8, atol=1e-5)


def test_thrust_capacity_matches_planner_u1_max(vehicle: VehicleParams, calm: SimConfig) -> None:
    """Full voltage on every rotor gives u1 = u1_max (the planner's bound)."""
    rhs = rigid_rhs_function(vehicle)
    x = np.zeros(13)
    x[9] = 1.0
    full = np.full(4, vehicle.rotor_speed_max_rad_s)
    xdot = np.asarray(rhs(x, full, np.zeros(3), -1e9)).ravel()
    assert xdot[5] + vehicle.gravity_mps2 == pytest.approx(vehicle.u1_max_mps2, rel=1e-12)
    assert 20.0 < vehicle.u1_max_mps2 < 30.0
    sim = Simulation(vehicle, calm)
    sim.advance(np.full(4, 1e4), 0.5)  # far above the limit: the battery voltage caps it
    np.testing.assert_allclose(sim.rotor_speed_rad_s, full, rtol=1e-6)


def test_drag_acts_against_air_relative_velocity(vehicle: VehicleParams) -> None:
    rhs = rigid_rhs_function(vehicle)
    x = np.zeros(13)
    x[9] = 1.0
    x[3:6] = [1.0, 0.0, 0.0]
    wind = np.array([1.0, 0.0, 0.0])  # moving with the air: no drag
    xdot = np.asarray(rhs(x, hover_command(vehicle), wind, -1e9)).ravel()
    np.testing.assert_allclose(xdot[3:6], 0.0, atol=1e-12)
    still = np.asarray(rhs(x, hover_command(vehicle), np.zeros(3), -1e9)).ravel()
    assert still[3] == pytest.approx(-vehicle.drag_coeff_N_s_per_m[0] / vehicle.mass_kg)
    # Wind region: below above_z the wind is masked, so the drag is the still-air drag.
    masked = np.asarray(rhs(x, hover_command(vehicle), wind, 0.5)).ravel()
    np.testing.assert_allclose(masked[3:6], still[3:6])
    # Yawed 90 deg: body x is world y, so world-x air speed sees the body-y coefficient.
    yawed = x.copy()
    yawed[6:10] = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]
    turned = dataclasses.replace(vehicle, drag_coeff_N_s_per_m=np.array([1e-3, 5e-3, 2e-3]))
    xdot = np.asarray(rigid_rhs_function(turned)(yawed, hover_command(vehicle), np.zeros(3), -1e9))
    assert xdot.ravel()[3] == pytest.approx(-5e-3 / vehicle.mass_kg, rel=1e-9)
