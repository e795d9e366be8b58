"""Attitude conventions: rotations, quaternions, Euler-rate kinematics (property-based)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from quad_msgs_py import attitude

angle = st.floats(-np.pi + 1e-6, np.pi - 1e-6)
pitch = st.floats(-1.4, 1.4)  # away from the 3-2-1 singularity at +-90 deg
rate = st.floats(-5.0, 5.0)
eulers = st.tuples(angle, pitch, angle).map(np.array)
rates = st.tuples(rate, rate, rate).map(np.array)


def test_rotation_matches_paper_translational_equations_at_zero_yaw() -> None:
    # eqs. 15-17 (z up): R e_z = [s_theta c_phi, -s_phi, c_theta c_phi] at psi = 0
    phi, theta = 0.3, -0.2
    z_b = attitude.rotation_matrix([phi, theta, 0.0])[:, 2]
    expected = [np.sin(theta) * np.cos(phi), -np.sin(phi), np.cos(theta) * np.cos(phi)]
    np.testing.assert_allclose(z_b, expected, atol=1e-15)


@given(eulers)
def test_rotation_is_orthonormal_and_inverts(euler: np.ndarray) -> None:
    rot = attitude.rotation_matrix(euler)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) > 0.999
    np.testing.assert_allclose(attitude.euler_from_rotation(rot), euler, atol=1e-9)


@given(eulers)
def test_quaternion_round_trip(euler: np.ndarray) -> None:
    quat = attitude.quaternion_from_euler(euler)
    assert abs(np.linalg.norm(quat) - 1.0) < 1e-12
    np.testing.assert_allclose(
        attitude.rotation_from_quaternion(quat), attitude.rotation_matrix(euler), atol=1e-12
    )
    np.testing.assert_allclose(attitude.euler_from_quaternion(quat), euler, atol=1e-9)


@given(eulers, rates)
def test_body_rates_match_differentiated_rotation(euler: np.ndarray, eta_dot: np.ndarray) -> None:
    # omega_b^x = R^T R_dot: the body rates are defined by the rotation itself
    h = 1e-6
    r_dot = (
        attitude.rotation_matrix(euler + h * eta_dot)
        - attitude.rotation_matrix(euler - h * eta_dot)
    ) / (2 * h)
    skew = attitude.rotation_matrix(euler).T @ r_dot
    omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    np.testing.assert_allclose(
        attitude.body_rates_from_euler_rates(euler, eta_dot),
        omega,
        atol=1e-6 * (1 + abs(omega).max()),
    )
    np.testing.assert_allclose(
        attitude.euler_rates_from_body_rates(euler, omega), eta_dot, atol=1e-5
    )


@settings(max_examples=50)
@given(eulers, rates, rates)
def test_body_acceleration_is_derivative_of_body_rate(
    euler: np.ndarray, eta_dot: np.ndarray, eta_ddot: np.ndarray
) -> None:
    h = 1e-6

    def omega_at(s: float) -> np.ndarray:
        eta = euler + s * eta_dot + 0.5 * s * s * eta_ddot
        return attitude.body_rates_from_euler_rates(eta, eta_dot + s * eta_ddot)

    numeric = (omega_at(h) - omega_at(-h)) / (2 * h)
    analytic = attitude.body_acc_from_euler_acc(euler, eta_dot, eta_ddot)
    np.testing.assert_allclose(analytic, numeric, atol=1e-5 * (1 + abs(numeric).max()))
    np.testing.assert_allclose(
        attitude.euler_acc_from_body_acc(euler, eta_dot, analytic), eta_ddot, atol=1e-8
    )


def test_wrap_angle() -> None:
    np.testing.assert_allclose(
        attitude.wrap_angle([3 * np.pi, -3.5 * np.pi, 0.1]), [-np.pi, 0.5 * np.pi, 0.1]
    )
