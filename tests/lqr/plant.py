"""A small independent rigid-body plant for the controller's unit tests.

Not the project's simulator (quad_sim): a few lines of numpy that fly rotor-speed commands
through the same physics (first-order motors, thrust/torque coefficients, Euler's equation,
linear rotor drag against the air, constant wind) with RK4, so the controller core can be
tested in closed loop quickly and without depending on another package.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py import attitude
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import VehicleParams

FloatArray = NDArray[np.float64]


class SimplePlant:
    """State: position, world velocity, Euler angles, body rates, rotor speeds."""

    def __init__(
        self,
        vehicle: VehicleParams,
        state: VehicleState | None = None,
        *,
        wind_w_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
        voltage_noise_V: float = 0.0,
        seed: int = 0,
        substep_s: float = 0.002,
    ) -> None:
        self.v = vehicle
        s = state if state is not None else VehicleState.hover()
        self.pos = s.pos_w_m.copy()
        self.vel = s.vel_w_mps.copy()
        self.euler = s.euler_rad.copy()
        self.omega = attitude.body_rates_from_euler_rates(s.euler_rad, s.euler_rate_rad_s)
        self.rotor = np.full(4, vehicle.hover_rotor_speed_rad_s)
        self.time_s = s.stamp_s
        self.wind = np.asarray(wind_w_mps, dtype=float)
        self.noise_V = voltage_noise_V
        self.rng = np.random.default_rng(seed)
        self.h = substep_s
        self.J = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        self.Jinv = np.linalg.inv(self.J)
        self.M = np.asarray(vehicle.mixer, dtype=float)
        self.drag = np.asarray(vehicle.drag_coeff_N_s_per_m, dtype=float)

    @property
    def state(self) -> VehicleState:
        rate = attitude.euler_rates_from_body_rates(self.euler, self.omega)
        return VehicleState(self.time_s, self.pos, self.vel, self.euler, rate)

    def _rhs(self, y: FloatArray, w_ss: FloatArray) -> FloatArray:
        pos, vel, eul, om, rot = y[0:3], y[3:6], y[6:9], y[9:12], y[12:16]
        del pos
        wrench = self.M @ (rot * rot)
        R = attitude.rotation_matrix(eul)
        air_b = R.T @ (vel - self.wind)
        force_b = np.array([0.0, 0.0, wrench[0]]) - self.drag * air_b
        acc = R @ force_b / self.v.mass_kg - np.array([0.0, 0.0, self.v.gravity_mps2])
        eul_dot = attitude.euler_rates_from_body_rates(eul, om)
        om_dot = self.Jinv @ (wrench[1:] - np.cross(om, self.J @ om))
        rot_dot = (w_ss - rot) / self.v.motor_time_constant_s
        return np.concatenate([vel, acc, eul_dot, om_dot, rot_dot])

    def advance(self, rotor_cmd_rad_s: FloatArray, duration_s: float) -> None:
        volts = np.asarray(rotor_cmd_rad_s, dtype=float) / self.v.motor_speed_per_volt_rad_s_per_V
        volts = np.clip(volts, 0.0, self.v.battery_voltage_V)
        if self.noise_V > 0.0:
            volts = volts + self.rng.normal(0.0, self.noise_V, 4)
        w_ss = np.clip(
            self.v.motor_speed_per_volt_rad_s_per_V * np.clip(volts, 0, self.v.battery_voltage_V),
            self.v.rotor_speed_min_rad_s,
            self.v.rotor_speed_max_rad_s,
        )
        y = np.concatenate([self.pos, self.vel, self.euler, self.omega, self.rotor])
        n = max(1, math.ceil(duration_s / self.h - 1e-9))
        h = duration_s / n
        for _ in range(n):
            k1 = self._rhs(y, w_ss)
            k2 = self._rhs(y + 0.5 * h * k1, w_ss)
            k3 = self._rhs(y + 0.5 * h * k2, w_ss)
            k4 = self._rhs(y + h * k3, w_ss)
            y = y + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        self.pos, self.vel, self.euler = y[0:3], y[3:6], y[6:9]
        self.omega, self.rotor = y[9:12], y[12:16]
        self.time_s += duration_s
