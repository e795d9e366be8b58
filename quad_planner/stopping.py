"""Stopping plans in closed form: from a flat state to rest, minimum snap (pure numpy).

When no plan avoids a new obstacle, the planner stops the vehicle ahead of it
(``quad_planner.node``'s hold). That stop used to be an NLP of the mission's own form: path
length over the horizon to a terminal ball, from the reference's full flat state. For a
short stop that form is nearly degenerate (the cheapest plan brakes at the limits to the near
edge of the ball, a vehicle at rest has no speed gradient), and IPOPT failed it often.
Measured (``python -m tests.planner.stop_sweep --nlp``: the stop of
:func:`quad_planner.replan.stopping_point` every 0.25 s along the paper missions' plans,
Laguerre M = 12): the NLP passed 24/24, 56/56 and 87/96 (vertical, obstacle, well), median
11, 192 and 152 iterations, 34-1035 ms; an earlier run, under other load (the fallbacks are
bounded by wall time), 24/24, 52/56 and 85/96. Each failure costs 3 x 300 iterations (1-3 s)
before the hover fallback, and one failed CI. This closed form passed all 176, 29-87 ms
median (mostly the sampling and the dense check).

A stop needs no optimum, only a smooth, checked, continuous one. The boundary conditions
(position to jerk at the start, rest at ``T``: velocity, acceleration and jerk zero, yaw
rate and acceleration zero) are linear in the coefficients, and the integral of the squared
snap (yaw: squared acceleration) is a quadratic form, so the minimum is one linear (KKT)
solve per axis. The caller checks the result on the dense grid like any plan.

**API**::

    stop_coefficients(start, rest_w_m, horizon_s, order) -> (M+1, 4) Chebyshev coefficients
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from quad_planner.bases import basis_derivs

FloatArray = NDArray[np.float64]

__all__ = ["STOP_BASIS", "stop_coefficients"]

#: The basis of a stopping plan: Chebyshev on [0, 1] (well conditioned at any horizon).
STOP_BASIS = "chebyshev"

#: Gauss-Legendre points of the snap integral (exact for the degree-2(M-4) integrand).
_QUADRATURE_POINTS = 16


def _min_norm_with_ends(
    order: int, horizon_s: float, derivative: int, start: FloatArray, end: FloatArray
) -> FloatArray:
    """Coefficients of the degree-``order`` polynomial on ``[0, T]`` minimising the integral
    of its squared ``derivative``-th time derivative, with its derivatives ``0..len-1`` given
    at both ends (``start``, ``end``; physical units)."""
    nodes, weights = np.polynomial.legendre.leggauss(_QUADRATURE_POINTS)
    tau = 0.5 * (nodes + 1.0)
    rows = basis_derivs(STOP_BASIS, order, tau, derivative + 1)[derivative]
    rows = rows / horizon_s**derivative
    quad = rows.T @ (0.5 * weights[:, None] * rows)
    ends = basis_derivs(STOP_BASIS, order, [0.0, 1.0], max(len(start), len(end)))
    a_eq = [ends[j, 0] / horizon_s**j for j in range(len(start))]
    a_eq += [ends[j, 1] / horizon_s**j for j in range(len(end))]
    a = np.array(a_eq)
    b = np.concatenate([start, end])
    n, m = quad.shape[0], a.shape[0]
    kkt = np.block([[quad, a.T], [a, np.zeros((m, m))]])
    rhs = np.concatenate([np.zeros(n), b])
    solution = np.linalg.solve(kkt, rhs)
    return solution[:n]


def stop_coefficients(
    start_pos_derivs: FloatArray,
    start_yaw: FloatArray,
    rest_w_m: FloatArray,
    horizon_s: float,
    order: int,
) -> FloatArray:
    """A plan from the flat start (position..jerk (4, 3), yaw and rate (2,)) to rest at
    ``rest_w_m`` after ``horizon_s``: (M+1, 4) coefficients in :data:`STOP_BASIS`.

    Position: minimum snap with position..jerk fixed at both ends (jerk, acceleration and
    velocity zero at the end). Yaw: minimum angular acceleration, ending where the start's
    yaw rate, braked evenly, takes it, at rest.
    """
    if order < 8:
        raise ValueError(f"order: expected at least 8 (8 boundary conditions), got {order}")
    if not horizon_s > 0.0:
        raise ValueError(f"horizon_s: expected a positive number, got {horizon_s}")
    pos = np.asarray(start_pos_derivs, dtype=float)
    yaw = np.asarray(start_yaw, dtype=float)
    rest = np.asarray(rest_w_m, dtype=float)
    coef = np.zeros((order + 1, 4))
    for axis in range(3):
        coef[:, axis] = _min_norm_with_ends(
            order, horizon_s, 4, pos[:, axis], np.array([rest[axis], 0.0, 0.0, 0.0])
        )
    yaw_end = yaw[0] + 0.5 * yaw[1] * horizon_s
    coef[:, 3] = _min_norm_with_ends(order, horizon_s, 2, yaw[:2], np.array([yaw_end, 0.0, 0.0]))
    return coef
