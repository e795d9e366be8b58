"""The tracking law of eq. 5, ``u = u_ref - K (x - x_traj)``, with its input limits.

The gain ``K`` is designed on eq. 18 at hover and ``psi = 0`` where a pitch moves the vehicle
along world x and a roll along world -y. At another heading the same gain is right in the
heading frame (the model is invariant to a rotation about the vertical), so the horizontal
position and velocity errors are rotated by ``Rz(-psi_ref)`` before the gain; the Euler-angle
errors already live in that frame. The yaw error is wrapped to [-pi, pi).

Large errors (a recovery after the failsafe, a far hold target) are saturated before the
gain (:func:`saturate_error`): the linear law would otherwise ask for a tilt and a thrust
change proportional to metres of error and leave the region where eq. 18 holds. Within the
limits (decimetres; tracking errors are centimetres) the law is exactly eq. 5.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quad_lqr.model import PSI

__all__ = [
    "TWO_PI",
    "limit_input",
    "saturate_error",
    "tracking_error",
    "tracking_input",
]


FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


def tracking_error(x: FloatArray, x_ref: FloatArray) -> FloatArray:
    """``x - x_traj`` (12,) with the yaw error wrapped and the horizontal position and
    velocity errors expressed in the reference heading frame."""
    e = x - x_ref
    e[PSI] = (e[PSI] + math.pi) % TWO_PI - math.pi
    c, s = math.cos(x_ref[PSI]), math.sin(x_ref[PSI])
    for i in (0, 3):  # position, velocity: Rz(-psi) on the horizontal components
        ex, ey = e[i], e[i + 1]
        e[i] = c * ex + s * ey
        e[i + 1] = -s * ex + c * ey
    return e


def saturate_error(
    e: FloatArray, horizontal_m: float, vertical_m: float, speed_mps: float
) -> FloatArray:
    """Clip the horizontal position error to a norm, the vertical one to a magnitude, and
    the velocity error to a norm (in place; returns ``e``)."""
    h = math.hypot(e[0], e[1])
    if h > horizontal_m:
        e[0:2] *= horizontal_m / h
    e[2] = min(max(e[2], -vertical_m), vertical_m)
    v = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
    if v > speed_mps:
        e[3:6] *= speed_mps / v
    return e


def tracking_input(u_ref: FloatArray, gain: FloatArray, error: FloatArray) -> FloatArray:
    """Eq. 5: ``u = u_ref - K e`` (4,)."""
    return np.asarray(u_ref - gain @ error, dtype=float)


def limit_input(
    u: FloatArray, u1_min_mps2: float, u1_max_mps2: float, euler_acc_max_rad_s2: FloatArray
) -> FloatArray:
    """Thrust within ``[u1_min, u1_max]`` and each Euler acceleration within its bound."""
    out = np.empty(4)
    out[0] = min(max(float(u[0]), u1_min_mps2), u1_max_mps2)
    for i in range(3):
        bound = float(euler_acc_max_rad_s2[i])
        out[i + 1] = min(max(float(u[i + 1]), -bound), bound)
    return out
