"""The flatness map (eqs. 13, 24-27, z up, any yaw) against finite differences, against the
rotation convention, and against an independent integration of eqs. 15-17."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quad_msgs_py.attitude import rotation_matrix
from quad_msgs_py.types import VehicleState
from quad_planner.flatness import (
    attitude_from_flat,
    flat_start_from_state,
    reference_from_flat,
    rest_to_rest_reference,
)

G = 9.81


def _sines(t: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Smooth flat outputs with exact derivatives 0..4 (sums of sines), yaw up to +-2 rad."""
    rng = np.random.default_rng(seed)
    amp = rng.normal(scale=0.6, size=(3, 3))
    freq = rng.uniform(0.5, 1.8, size=(3, 3))
    phase = rng.uniform(0.0, 6.0, size=(3, 3))
    pos = np.zeros((5, t.size, 3))
    for axis in range(3):
        for k in range(5):
            for j in range(3):
                w = freq[axis, j]
                pos[k, :, axis] += (
                    amp[axis, j] * w**k * np.sin(w * t + phase[axis, j] + k * np.pi / 2)
                )
    yaw = np.zeros((3, t.size))
    w_yaw = rng.uniform(0.5, 1.5)
    for k in range(3):
        yaw[k] = 2.0 * w_yaw**k * np.sin(w_yaw * t + 0.3 + k * np.pi / 2)
    return pos, yaw


@pytest.mark.parametrize("seed", range(4))
def test_thrust_and_attitude_reproduce_the_acceleration(seed: int) -> None:
    """acc + g e_z = u1 R(phi, theta, psi) e_z with R = Rz Ry Rx (eqs. 15-17 for any yaw)."""
    t = np.linspace(0.0, 5.0, 51)
    pos, yaw = _sines(t, seed)
    u1, euler, _, _ = attitude_from_flat(pos, yaw)
    for i in range(t.size):
        thrust_w = u1[i] * rotation_matrix(euler[i])[:, 2]
        np.testing.assert_allclose(thrust_w, pos[2, i] + [0.0, 0.0, G], atol=1e-12)
    np.testing.assert_allclose(euler[:, 2], yaw[0])  # psi is the flat output itself


@pytest.mark.parametrize("seed", range(4))
def test_rates_and_accelerations_match_finite_differences(seed: int) -> None:
    t = np.linspace(0.0, 4.0, 40001)
    pos, yaw = _sines(t, seed)
    _, euler, rate, acc = attitude_from_flat(pos, yaw)
    dt = t[1] - t[0]
    fd_rate = np.gradient(euler, dt, axis=0)[5:-5]
    fd_acc = np.gradient(rate, dt, axis=0)[5:-5]
    np.testing.assert_allclose(rate[5:-5], fd_rate, atol=2e-7 * max(1.0, np.abs(rate).max()))
    np.testing.assert_allclose(acc[5:-5], fd_acc, atol=2e-7 * max(1.0, np.abs(acc).max()))


def test_independent_integration_of_eqs_15_to_17_follows_the_reference() -> None:
    """Integrate x_dd = u1 R e_z - g e_z (eqs. 15-17, z up) and eta_dd = (u2, u3, u4) from the
    reference's initial state with the reference's inputs: the states must be the reference."""
    ref = rest_to_rest_reference(
        [0.0, 0.0, 0.0], [3.0, -2.0, 1.5], 6.0, goal_yaw_rad=1.2, sample_dt_s=0.001
    )
    t, inputs = ref.t_s, ref.inputs

    def rhs(time_s: float, x: np.ndarray) -> np.ndarray:
        u = np.array([np.interp(time_s, t, inputs[:, j]) for j in range(4)])
        thrust_w = u[0] * rotation_matrix(x[6:9])[:, 2]
        acc = thrust_w - np.array([0.0, 0.0, G])
        return np.concatenate([x[3:6], acc, x[9:12], u[1:4]])

    sol = solve_ivp(rhs, (0.0, t[-1]), ref.states[0], t_eval=t[::500], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(sol.y.T[:, 0:6], ref.states[::500, 0:6], atol=2e-4)
    np.testing.assert_allclose(sol.y.T[:, 6:12], ref.states[::500, 6:12], atol=2e-5)


def test_level_flight_matches_eqs_24_and_25_at_zero_yaw() -> None:
    """At psi = 0: theta = atan(x_dd / (g + z_dd)), phi = asin(-y_dd / u1)."""
    t = np.linspace(0.0, 3.0, 31)
    pos, yaw = _sines(t, 7)
    yaw[:] = 0.0
    u1, euler, _, _ = attitude_from_flat(pos, yaw)
    acc = pos[2]
    np.testing.assert_allclose(euler[:, 1], np.arctan(acc[:, 0] / (G + acc[:, 2])), atol=1e-12)
    np.testing.assert_allclose(euler[:, 0], np.arcsin(-acc[:, 1] / u1), atol=1e-12)
    np.testing.assert_allclose(u1, np.linalg.norm(acc + np.array([0.0, 0.0, G]), axis=1))


def test_reference_record_carries_the_map() -> None:
    t = np.linspace(0.0, 2.0, 201)
    pos, yaw = _sines(t, 3)
    ref = reference_from_flat(t, pos, yaw, start_stamp_s=4.5, mission="m")
    u1, euler, rate, acc = attitude_from_flat(pos, yaw)
    assert ref.start_stamp_s == 4.5 and ref.mission == "m"
    np.testing.assert_allclose(ref.thrust_per_mass_mps2, u1)
    np.testing.assert_allclose(ref.inputs[:, 1:], acc)
    np.testing.assert_allclose(ref.states[:, 6:9], euler)
    np.testing.assert_allclose(ref.states[:, 9:12], rate)


def test_free_fall_is_rejected() -> None:
    pos = np.zeros((5, 3, 3))
    pos[2, :, 2] = -G  # acc + g e_z = 0: no attitude defined
    with pytest.raises(ValueError, match="free fall"):
        attitude_from_flat(pos, np.zeros((3, 3)))


def test_rest_to_rest_starts_and_ends_in_hover() -> None:
    ref = rest_to_rest_reference([1.0, 2.0, 0.0], [4.0, -1.0, 2.0], 5.0, start_yaw_rad=0.5)
    for i in (0, -1):
        np.testing.assert_allclose(ref.vel_w_mps[i], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.acc_w_mps2[i], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.euler_rad[i, :2], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.euler_rate_rad_s[i], 0.0, atol=1e-12)
        np.testing.assert_allclose(ref.inputs[i], [G, 0.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(ref.pos_w_m[-1], [4.0, -1.0, 2.0])
    assert ref.num_samples == 501 and ref.euler_rad[-1, 2] == pytest.approx(0.5)


@pytest.mark.parametrize("seed", range(3))
def test_flat_start_inverts_the_map(seed: int) -> None:
    """The 12-state plus u1 and u1_dot gives back position..jerk and psi, psi_dot exactly."""
    t = np.linspace(0.0, 3.0, 30001)
    pos, yaw = _sines(t, seed)
    u1, euler, rate, _ = attitude_from_flat(pos, yaw)
    u1_dot = np.gradient(u1, t[1] - t[0])
    i = 12345
    state = VehicleState(t[i], pos[0, i], pos[1, i], euler[i], rate[i])
    derivs, yaw_start = flat_start_from_state(state, u1[i], u1_dot[i])
    np.testing.assert_allclose(derivs, pos[:4, i], atol=1e-6)
    np.testing.assert_allclose(yaw_start, yaw[:2, i], atol=1e-12)


def test_flat_start_of_hover_is_at_rest() -> None:
    derivs, yaw = flat_start_from_state(VehicleState.hover((1.0, 2.0, 3.0), yaw_rad=0.7))
    np.testing.assert_allclose(derivs[0], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(derivs[1:], 0.0, atol=1e-12)
    np.testing.assert_allclose(yaw, [0.7, 0.0])
