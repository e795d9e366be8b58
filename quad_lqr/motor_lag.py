"""The sampled loop with the motors: which real motor lags a design survives, and what it
costs under rotor noise (pure: numpy and scipy).

The gains (:mod:`quad_lqr.gains`) are designed on the hover model without motors; the
controller inverts a first-order motor lag with its lead (:class:`quad_lqr.mixing.
MotorLagCompensator`), designed for ``lead_scale`` times the vehicle's motor time constant.
A real vehicle's motors are not its file's (the stated mismatch's are 2.9x slower), and at
10 Hz that decides stability: the controller before integral action (0.5 rad/s of allowed
rate error, the lead for the file's 25 ms) tumbles at 2.9x (spectral radius 1.026), which is
why `tuned` damps its rates. This module closes the loop with a plant lag and input
authority of its own and says:

* :func:`spectral_radius` of the closed loop: hover model (12) + the plant's rotor lag in
  input space (4) + the lead's predicted rotor state (4) + the integrator (3), the exact
  zero-order hold of each command over ``dt``; the lead linearised (command =
  ``(desired - b1 predicted) / (1 - b1)``, ``b1`` of the lead's lag, so the mean over the
  hold is the one asked for when the plant is the lead's).
* :func:`stable_lag_window`: the plant lags (as multiples of the file's) it is stable for.
* :func:`rotor_noise_rms_m`: the stationary horizontal position error [m RMS] of the matched
  loop when every rotor's speed is off by an independent ``noise_fraction`` of hover speed,
  held over each tick (the `realistic` preset's per-motor voltage noise is that kind of
  input): the price of damping, the number to compare designs by.

``tests/lqr/test_motor_lag.py`` checks the loop against the sim (the radius predicts which
plants tumble: slower and faster motors, lighter frames) and the designs' numbers;
``quad stability`` prints them per profile.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from quad_lqr.model import NU, NX, hover_model
from quad_msgs_py.vehicle import VehicleParams, input_from_squared_speeds

__all__ = [
    "STATED_MISMATCH_AUTHORITY",
    "STATED_MISMATCH_LAG_SCALE",
    "LagMargin",
    "closed_loop",
    "lag_margin",
    "rotor_noise_rms_m",
    "spectral_radius",
    "stable_lag_window",
]

FloatArray = NDArray[np.float64]

#: The stated mismatch (config/disturbances.yaml ``stated_mismatch``) as the loop sees it:
#: input authority per eq. 12 channel (thrust 0.72x, roll/pitch 0.87x, yaw 1.09x) and motors
#: 2.9x slower. ``tests/lqr/test_motor_lag.py`` derives both from the sim's plant.
STATED_MISMATCH_AUTHORITY = (0.72, 0.87, 0.87, 1.09)
STATED_MISMATCH_LAG_SCALE = 2.9

#: Plant lags :func:`stable_lag_window` tries, as multiples of the file's.
LAG_SCALES = tuple(round(0.05 * k, 2) for k in range(2, 101))


def _hold(plant_lag_s: float, dt_s: float, authority: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Exact zero-order hold of the hover model behind a first-order lag per input."""
    a, b = hover_model()
    n = NX + NU
    ac = np.zeros((n, n))
    ac[:NX, :NX], ac[:NX, NX:] = a, b * authority
    ac[NX:, NX:] = -np.eye(NU) / plant_lag_s
    bc = np.zeros((n, NU))
    bc[NX:, :] = np.eye(NU) / plant_lag_s
    m = np.zeros((n + NU, n + NU))
    m[:n, :n], m[:n, n:] = ac * dt_s, bc * dt_s
    e = scipy.linalg.expm(m)
    return e[:n, :n], e[:n, n:]


def closed_loop(
    gain: FloatArray,
    *,
    plant_lag_s: float,
    lead_lag_s: float,
    dt_s: float,
    authority: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
) -> tuple[FloatArray, FloatArray]:
    """``(Z, G)``: the closed loop ``z+ = Z z + G w`` (23 states, see the module docstring)
    with ``w`` an input disturbance held over the tick (eq. 12 units). ``gain`` is 4 x 12
    (eq. 5) or 4 x 15 (LQI, :mod:`quad_lqr.integral`; the integrator free)."""
    ad, bd = _hold(plant_lag_s, dt_s, np.asarray(authority, dtype=float))
    n = NX + NU
    size = n + NU + 3
    r = dt_s / lead_lag_s
    b1, decay = (1.0 - math.exp(-r)) / r, math.exp(-r)
    desired = np.zeros((NU, size))
    desired[:, :NX] = -gain[:, :NX]
    if gain.shape[1] == NX + 3:
        desired[:, n + NU :] = -gain[:, NX:]
    predicted = np.zeros((NU, size))
    predicted[:, n : n + NU] = np.eye(NU)
    command = (desired - b1 * predicted) / (1.0 - b1)
    z = np.zeros((size, size))
    z[:n, :n] = ad
    z[:n, :] += bd @ command
    z[n : n + NU, :] = command * (1.0 - decay) + decay * predicted
    if gain.shape[1] == NX + 3:
        z[n + NU :, n + NU :] = np.eye(3)
        z[n + NU :, 0:3] += dt_s * np.eye(3)
    g = np.zeros((size, NU))
    g[:n, :] = bd
    return z, g


def spectral_radius(
    gain: FloatArray,
    *,
    plant_lag_s: float,
    lead_lag_s: float,
    dt_s: float,
    authority: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
) -> float:
    """Largest |eigenvalue| of :func:`closed_loop` (< 1: stable)."""
    z, _ = closed_loop(
        gain, plant_lag_s=plant_lag_s, lead_lag_s=lead_lag_s, dt_s=dt_s, authority=authority
    )
    return float(np.abs(np.linalg.eigvals(z)).max())


def stable_lag_window(
    gain: FloatArray,
    *,
    model_lag_s: float,
    lead_lag_s: float,
    dt_s: float,
    scales: Sequence[float] = LAG_SCALES,
) -> tuple[float, float] | None:
    """The smallest and largest of ``scales`` (plant lag / ``model_lag_s``) with a stable
    loop, around the matched plant (scale 1); None if the matched loop is unstable."""
    stable = [
        s
        for s in scales
        if spectral_radius(gain, plant_lag_s=s * model_lag_s, lead_lag_s=lead_lag_s, dt_s=dt_s)
        < 1.0
    ]
    if 1.0 not in stable:
        return None
    at = stable.index(1.0)
    lo = hi = at
    while lo > 0 and scales.index(stable[lo - 1]) == scales.index(stable[lo]) - 1:
        lo -= 1
    while hi < len(stable) - 1 and scales.index(stable[hi + 1]) == scales.index(stable[hi]) + 1:
        hi += 1
    return float(stable[lo]), float(stable[hi])


def _rotor_input_jacobian(vehicle: VehicleParams) -> FloatArray:
    """d u / d (w_i^2) at level hover (eq. 12 inputs per squared rotor speed)."""
    zero = np.zeros(3)
    base = input_from_squared_speeds(vehicle, np.zeros(4), zero, zero)
    return np.stack(
        [input_from_squared_speeds(vehicle, np.eye(4)[i], zero, zero) - base for i in range(4)],
        axis=1,
    )


def rotor_noise_rms_m(
    gain: FloatArray,
    vehicle: VehicleParams,
    *,
    lead_lag_s: float,
    dt_s: float,
    noise_fraction: float = 0.01,
) -> float:
    """Stationary horizontal position error [m RMS] of the matched loop under independent
    rotor-speed noise of ``noise_fraction`` of hover speed on each rotor, held per tick
    (inf if the loop is unstable)."""
    z, g = closed_loop(
        gain, plant_lag_s=vehicle.motor_time_constant_s, lead_lag_s=lead_lag_s, dt_s=dt_s
    )
    if np.abs(np.linalg.eigvals(z)).max() >= 1.0:
        return math.inf
    w_hover = vehicle.hover_rotor_speed_rad_s
    sigma_w2 = 2.0 * w_hover * (noise_fraction * w_hover)  # d(w^2) = 2 w dw
    jac = _rotor_input_jacobian(vehicle)
    cov_u = sigma_w2**2 * (jac @ jac.T)
    p = scipy.linalg.solve_discrete_lyapunov(z, g @ cov_u @ g.T)
    return float(math.sqrt(p[0, 0] + p[1, 1]))


@dataclass(frozen=True)
class LagMargin:
    """What :func:`lag_margin` says about one design at one rate."""

    lead_scale: float
    #: plant lags (x the file's) the loop is stable for; None: unstable matched
    window: tuple[float, float] | None
    #: spectral radius with the stated mismatch's authority and lag
    stated_mismatch_radius: float
    #: horizontal position RMS [m] under 1 % rotor-speed noise, matched
    noise_rms_m: float


def lag_margin(
    gain: FloatArray, vehicle: VehicleParams, *, lead_scale: float, dt_s: float
) -> LagMargin:
    """The lag window, the stated mismatch's radius and the noise price of a design."""
    tau = vehicle.motor_time_constant_s
    lead = lead_scale * tau
    return LagMargin(
        lead_scale=lead_scale,
        window=stable_lag_window(gain, model_lag_s=tau, lead_lag_s=lead, dt_s=dt_s),
        stated_mismatch_radius=spectral_radius(
            gain,
            plant_lag_s=STATED_MISMATCH_LAG_SCALE * tau,
            lead_lag_s=lead,
            dt_s=dt_s,
            authority=STATED_MISMATCH_AUTHORITY,
        ),
        noise_rms_m=rotor_noise_rms_m(gain, vehicle, lead_lag_s=lead, dt_s=dt_s),
    )
