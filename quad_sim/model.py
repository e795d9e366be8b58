"""Continuous-time full nonlinear quadrotor model (paper section 3 with the complete rotation).

State of the rigid body (13): ``[pos_w (3), vel_w (3), quat_wb (x, y, z, w), omega_b (3)]``,
world ENU (z up), body FLU. Plus the four rotor speeds for the motor chain (17 in all).

* Rotor ``i`` thrust ``k_T w_i^2`` along body +z and drag torque ``+-k_Q w_i^2``; total
  thrust and torques by :attr:`quad_msgs_py.vehicle.VehicleParams.mixer` (eqs. 6-9, z up).
* Translation: ``m vdot_w = R [0, 0, T] + R F_drag_b - m g e_z`` with linear drag
  ``F_drag_b = -D R^T (v_w - wind_w)`` against the air-relative velocity in body axes.
* Rotation: ``qdot = q (x) [omega_b, 0] / 2`` and Euler's equation
  ``J omegadot_b = tau_b - omega_b x J omega_b`` with the full inertia tensor (eq. 14 is its
  kinematic half written in Euler angles; the rotor gyroscopic term is omitted because the
  vehicle file has no rotor inertia).
* Motors: ``wdot_i = (k_v V_i - w_i) / tau_motor`` with ``V_i`` clipped to the battery range,
  i.e. a first-order lag towards ``w_ss = k_v V`` (also clipped to the speed limits).

Everything is written with CasADi operations so one expression gives the numerical
integrator (:mod:`quad_sim.integrator`), the reference right-hand side for ``solve_ivp`` and
the exact Jacobian at hover (the test against the paper's eq. 18).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from quad_msgs_py.vehicle import VehicleParams

__all__ = [
    "FULL_STATES",
    "NO_REGION_Z_M",
    "RIGID_STATES",
    "ROTOR",
    "full_rhs_function",
    "quat_derivative",
    "rigid_body_rhs",
    "rigid_rhs_function",
    "rotation_from_quat",
    "steady_rotor_speed",
    "wind_at",
]


RIGID_STATES = 13
FULL_STATES = 17
#: Slices of the rigid-body state vector.
POS, VEL, QUAT, OMEGA = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 13)
ROTOR = slice(13, 17)
#: A threshold below every reachable altitude: "no wind region" in the CasADi functions.
NO_REGION_Z_M = -1.0e9


def rotation_from_quat(q: ca.SX) -> ca.SX:
    """Body -> world rotation of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def quat_derivative(q: ca.SX, omega_b: ca.SX) -> ca.SX:
    """``qdot = q (x) (omega_b, 0) / 2`` for ``q = (x, y, z, w)`` (body-frame rates)."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    p, r_, s = omega_b[0], omega_b[1], omega_b[2]
    return 0.5 * ca.vertcat(
        w * p + y * s - z * r_,
        w * r_ + z * p - x * s,
        w * s + x * r_ - y * p,
        -x * p - y * r_ - z * s,
    )


def wind_at(pos_w: ca.SX, wind_w: ca.SX, above_z_m: ca.SX) -> ca.SX:
    """The wind acts only at or above ``above_z_m`` (mission "well": not inside the shaft)."""
    return ca.if_else(pos_w[2] >= above_z_m, wind_w, ca.SX.zeros(3))


def rigid_body_rhs(
    vehicle: VehicleParams, x: ca.SX, rotor_rad_s: ca.SX, wind_w: ca.SX, above_z_m: ca.SX
) -> ca.SX:
    """Time derivative of the 13 rigid-body states for given rotor speeds and wind."""
    mixer = ca.DM(vehicle.mixer)
    inertia = ca.DM(np.asarray(vehicle.inertia_kg_m2, dtype=float))
    inertia_inv = ca.DM(np.linalg.inv(np.asarray(vehicle.inertia_kg_m2, dtype=float)))
    drag = ca.DM(np.asarray(vehicle.drag_coeff_N_s_per_m, dtype=float))
    q = x[QUAT]
    omega = x[OMEGA]
    rot = rotation_from_quat(q)
    wrench = ca.mtimes(mixer, rotor_rad_s**2)  # [T, tau_x, tau_y, tau_z], eqs. 6-9
    air_b = ca.mtimes(rot.T, x[VEL] - wind_at(x[POS], wind_w, above_z_m))
    force_b = ca.vertcat(0, 0, wrench[0]) - drag * air_b
    acc_w = ca.mtimes(rot, force_b) / vehicle.mass_kg - ca.vertcat(0, 0, vehicle.gravity_mps2)
    omega_dot = ca.mtimes(inertia_inv, wrench[1:4] - ca.cross(omega, ca.mtimes(inertia, omega)))
    return ca.vertcat(x[VEL], acc_w, quat_derivative(q, omega), omega_dot)


def steady_rotor_speed(vehicle: VehicleParams, voltage_V: ca.SX) -> ca.SX:
    """Steady-state rotor speed of the linear motor map ``k_v V`` after both limits."""
    volts = ca.fmin(ca.fmax(voltage_V, 0.0), vehicle.battery_voltage_V)
    speed = vehicle.motor_speed_per_volt_rad_s_per_V * volts
    return ca.fmin(ca.fmax(speed, vehicle.rotor_speed_min_rad_s), vehicle.rotor_speed_max_rad_s)


def full_rhs_function(vehicle: VehicleParams) -> ca.Function:
    """``f(x17, voltage_V(4), wind_w(3), above_z_m) -> x17dot``: rigid body plus motors.

    The reference model for ``solve_ivp``: the motor lag is integrated as an ODE here, while
    :mod:`quad_sim.integrator` uses its exact solution over each hold.
    """
    x = ca.SX.sym("x", FULL_STATES)
    volts = ca.SX.sym("voltage_V", 4)
    wind = ca.SX.sym("wind_w", 3)
    above = ca.SX.sym("above_z_m")
    rotor = x[ROTOR]
    rotor_dot = (steady_rotor_speed(vehicle, volts) - rotor) / vehicle.motor_time_constant_s
    rhs = ca.vertcat(rigid_body_rhs(vehicle, x[0:RIGID_STATES], rotor, wind, above), rotor_dot)
    return ca.Function("quad_full_rhs", [x, volts, wind, above], [rhs])


def rigid_rhs_function(vehicle: VehicleParams) -> ca.Function:
    """``f(x13, rotor_rad_s(4), wind_w(3), above_z_m) -> x13dot`` (rotor speeds as inputs)."""
    x = ca.SX.sym("x", RIGID_STATES)
    rotor = ca.SX.sym("rotor_rad_s", 4)
    wind = ca.SX.sym("wind_w", 3)
    above = ca.SX.sym("above_z_m")
    rhs = rigid_body_rhs(vehicle, x, rotor, wind, above)
    return ca.Function("quad_rigid_rhs", [x, rotor, wind, above], [rhs])
