"""The differential-flatness map, z up, exact for any yaw (paper eqs. 13, 24-27).

Flat outputs are ``(x, y, z, psi)`` (eq. 11). With our convention ``R = Rz(psi) Ry(theta)
Rx(phi)`` (body FLU -> world ENU, :mod:`quad_msgs_py.attitude`) the translational dynamics
(eqs. 15-17, z up, generalised to any yaw) are

    acc + g e_z = u1 R e_z = u1 Rz(psi) [s_theta c_phi, -s_phi, c_theta c_phi]^T.

So with the thrust vector ``f = acc + g e_z`` and ``h = (a, b, c) = Rz(-psi) f`` (``f`` seen in
the yaw-only frame):

    u1    = |f|                                    (eq. 13)
    theta = atan2(a, c)                            (eq. 24; = atan(x_dd / (g + z_dd)) at psi = 0)
    phi   = atan2(-b, sqrt(a^2 + c^2))             (eq. 25; = asin(-y_dd / u1))

The Euler rates (eqs. 26-27) follow from the jerk and the Euler accelerations (the inputs
u2..u4 of eq. 12) from the snap, by differentiating these expressions exactly: ``h_dot`` and
``h_ddot`` are obtained from ``f_dot`` (jerk), ``f_ddot`` (snap) and the yaw derivatives (the
rotation ``Rz(-psi)`` moves with ``psi_dot``). The map is singular only for ``f = 0`` (free
fall); the planner keeps ``u1 > 1`` (paper section 4.2).

Everything here is pure numpy and vectorised over samples.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quad_msgs_py.attitude import rotation_matrix
from quad_msgs_py.types import ReferenceTrajectory, VehicleState
from quad_msgs_py.vehicle import GRAVITY_MPS2

__all__ = [
    "attitude_from_flat",
    "flat_start_from_state",
    "reference_from_flat",
    "rest_to_rest_reference",
]


FloatArray = NDArray[np.float64]

#: ``d/dt Rz(-psi) = psi_dot * J @ Rz(-psi)``.
_J = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])

# Minimum-snap-like rest-to-rest profile: 9th-order polynomial s(tau) on [0, 1] with
# s(0) = 0, s(1) = 1 and derivatives 1..4 zero at both ends (ascending powers).
_REST_TO_REST = np.array([0, 0, 0, 0, 0, 126, -420, 540, -315, 70], dtype=float)


def _rot_z_inv(psi: FloatArray) -> FloatArray:
    """(N, 3, 3) stack of ``Rz(-psi)``."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.zeros((psi.size, 3, 3))
    out[:, 0, 0], out[:, 0, 1] = c, s
    out[:, 1, 0], out[:, 1, 1] = -s, c
    out[:, 2, 2] = 1.0
    return out


def _apply(rot: FloatArray, vec: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("nij,nj->ni", rot, vec), dtype=float)


def attitude_from_flat(
    pos_derivs_w: ArrayLike, yaw_derivs: ArrayLike, gravity_mps2: float = GRAVITY_MPS2
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Thrust and attitude with their derivatives from the flat outputs (eqs. 13, 24-27).

    ``pos_derivs_w``: (5, N, 3) position and its time derivatives 0..4 (world, z up);
    ``yaw_derivs``: (3, N) ``psi, psi_dot, psi_ddot``. Returns ``u1`` (N,) [m/s^2], Euler
    angles, Euler rates and Euler accelerations, each (N, 3) in ``(phi, theta, psi)`` order.
    """
    d = np.asarray(pos_derivs_w, dtype=float)
    y = np.asarray(yaw_derivs, dtype=float)
    if d.ndim != 3 or d.shape[0] != 5 or d.shape[2] != 3:
        raise ValueError(f"pos_derivs_w: expected shape (5, N, 3), got {d.shape}")
    n = d.shape[1]
    if y.shape != (3, n):
        raise ValueError(f"yaw_derivs: expected shape (3, {n}), got {y.shape}")
    psi, dpsi, ddpsi = y[0], y[1], y[2]
    f = d[2] + np.array([0.0, 0.0, gravity_mps2])
    fd, fdd = d[3], d[4]
    rinv = _rot_z_inv(psi)
    h = _apply(rinv, f)
    rfd = _apply(rinv, fd)
    hd = rfd + dpsi[:, None] * (h @ _J.T)
    hdd = _apply(rinv, fdd) + dpsi[:, None] * (rfd @ _J.T)
    hdd += ddpsi[:, None] * (h @ _J.T) + dpsi[:, None] * (hd @ _J.T)
    a, b, c = h.T
    ad, bd, cd = hd.T
    add, bdd, cdd = hdd.T

    u1 = np.sqrt(a * a + b * b + c * c)
    if np.any(u1 < 1e-9):
        raise ValueError("flatness: thrust vector acc + g e_z vanishes (free fall, singular map)")
    rho2 = a * a + c * c
    rho = np.sqrt(rho2)
    theta = np.arctan2(a, c)
    phi = np.arctan2(-b, rho)

    # theta = atan2(a, c): rate N/D, N = c a' - a c', D = a^2 + c^2 (eq. 26 generalised).
    num_t = c * ad - a * cd
    dtheta = num_t / rho2
    num_t_d = c * add - a * cdd
    rho2_d = 2.0 * (a * ad + c * cd)
    ddtheta = (num_t_d * rho2 - num_t * rho2_d) / rho2**2

    # phi = atan2(-b, rho): rate (b rho' - rho b') / u1^2 (eq. 27 generalised).
    rho_d = (a * ad + c * cd) / rho
    rho_dd = ((ad * ad + a * add + cd * cd + c * cdd) * rho - (a * ad + c * cd) * rho_d) / rho2
    num_p = b * rho_d - rho * bd
    u12 = u1 * u1
    dphi = num_p / u12
    num_p_d = b * rho_dd - rho * bdd
    u12_d = 2.0 * (a * ad + b * bd + c * cd)
    ddphi = (num_p_d * u12 - num_p * u12_d) / u12**2

    euler = np.stack([phi, theta, psi], axis=1)
    rate = np.stack([dphi, dtheta, dpsi], axis=1)
    acc = np.stack([ddphi, ddtheta, ddpsi], axis=1)
    return u1, euler, rate, acc


def reference_from_flat(  # noqa: PLR0917 (signature agreed with quad_lqr)
    t_s: ArrayLike,
    pos_derivs_w: ArrayLike,
    yaw_derivs: ArrayLike,
    start_stamp_s: float = 0.0,
    mission: str = "",
    gravity_mps2: float = GRAVITY_MPS2,
) -> ReferenceTrajectory:
    """Full 12-state + input reference from flat outputs sampled at ``t_s`` (eqs. 13, 24-27).

    ``pos_derivs_w``: (5, N, 3) position and derivatives 0..4 (world, z up); ``yaw_derivs``:
    (3, N) ``psi, psi_dot, psi_ddot``. ``t_s`` are times relative to ``start_stamp_s``.
    """
    d = np.asarray(pos_derivs_w, dtype=float)
    _, euler, rate, acc = attitude_from_flat(d, yaw_derivs, gravity_mps2)
    return ReferenceTrajectory(
        start_stamp_s=float(start_stamp_s),
        t_s=np.asarray(t_s, dtype=float),
        pos_w_m=d[0],
        vel_w_mps=d[1],
        acc_w_mps2=d[2],
        euler_rad=euler,
        euler_rate_rad_s=rate,
        euler_acc_rad_s2=acc,
        mission=mission,
        gravity_mps2=gravity_mps2,
    )


def flat_start_from_state(
    state: VehicleState,
    thrust_mps2: float | None = None,
    thrust_rate_mps3: float = 0.0,
    gravity_mps2: float = GRAVITY_MPS2,
) -> tuple[FloatArray, FloatArray]:
    """Flat-output derivatives at a vehicle state (the inverse map, for initial constraints).

    The 12-state fixes position, velocity, the thrust direction ``R e_z`` and its rate, but
    not the thrust magnitude ``u1`` (an input). ``thrust_mps2`` defaults to the thrust that
    holds altitude at the current attitude, ``g / (cos theta cos phi)`` (exactly ``g`` in
    hover); ``thrust_rate_mps3`` is ``u1_dot``. Returns ``(pos_derivs (4, 3), yaw_derivs (2,))``:
    position, velocity, acceleration and jerk (world), and ``psi, psi_dot``.
    """
    phi, theta, psi = state.euler_rad
    dphi, dtheta, dpsi = state.euler_rate_rad_s
    if thrust_mps2 is None:
        thrust_mps2 = gravity_mps2 / max(np.cos(theta) * np.cos(phi), 0.1)
    rot = rotation_matrix(state.euler_rad)
    n_w = rot[:, 2]
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    m = np.array([st * cf, -sf, ct * cf])
    m_dot = np.array(
        [ct * cf * dtheta - st * sf * dphi, -cf * dphi, -st * cf * dtheta - ct * sf * dphi]
    )
    k_mat = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    rz = rotation_matrix([0.0, 0.0, psi])
    n_dot = rz @ (dpsi * (k_mat @ m) + m_dot)
    acc = thrust_mps2 * n_w - np.array([0.0, 0.0, gravity_mps2])
    jerk = thrust_rate_mps3 * n_w + thrust_mps2 * n_dot
    pos_derivs = np.stack([state.pos_w_m, state.vel_w_mps, acc, jerk])
    return pos_derivs, np.array([psi, dpsi])


def _poly_derivs(coeffs: FloatArray, tau: FloatArray, count: int) -> FloatArray:
    """Values of an ascending-power polynomial and its first ``count - 1`` derivatives."""
    out = np.empty((count, tau.size))
    c = coeffs.copy()
    for k in range(count):
        out[k] = np.polynomial.polynomial.polyval(tau, c)
        c = np.asarray(np.polynomial.polynomial.polyder(c), dtype=float)
    return out


def rest_to_rest_reference(
    start_w: Sequence[float] | ArrayLike,
    goal_w: Sequence[float] | ArrayLike,
    duration_s: float,
    *,
    start_yaw_rad: float = 0.0,
    goal_yaw_rad: float | None = None,
    sample_dt_s: float = 0.01,
    start_stamp_s: float = 0.0,
    mission: str = "",
    gravity_mps2: float = GRAVITY_MPS2,
) -> ReferenceTrajectory:
    """A straight rest-to-rest flight (for tests): 9th-order profile, exact flat reference.

    Position and yaw follow ``start + (goal - start) s(t / T)`` with ``s`` the 9th-order
    polynomial whose derivatives 1..4 vanish at both ends, so the vehicle starts and ends in
    hover (zero velocity, acceleration, jerk and snap; level attitude, zero rates).
    """
    if not np.isfinite(duration_s) or duration_s <= 0.0:
        raise ValueError(f"duration_s: expected a positive number, got {duration_s}")
    if not np.isfinite(sample_dt_s) or sample_dt_s <= 0.0:
        raise ValueError(f"sample_dt_s: expected a positive number, got {sample_dt_s}")
    p0 = np.asarray(start_w, dtype=float).reshape(3)
    p1 = np.asarray(goal_w, dtype=float).reshape(3)
    yaw1 = start_yaw_rad if goal_yaw_rad is None else goal_yaw_rad
    n = round(duration_s / sample_dt_s) + 1
    t = np.linspace(0.0, duration_s, max(n, 2))
    s = _poly_derivs(_REST_TO_REST, t / duration_s, 5)
    s *= (1.0 / duration_s) ** np.arange(5)[:, None]  # chain rule d/dt = (1/T) d/dtau
    pos_derivs = s[:, :, None] * (p1 - p0)[None, None, :]
    pos_derivs[0] += p0
    yaw = s[:3] * (yaw1 - start_yaw_rad)
    yaw[0] += start_yaw_rad
    return reference_from_flat(t, pos_derivs, yaw, start_stamp_s, mission, gravity_mps2)
