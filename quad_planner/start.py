"""Where a first plan starts: the planner node's rule, pure (shared with ``quad campaign``).

A plan starts ``start_delay_s`` after the newest state. With no plan yet and the vehicle held
in place by the LQR (slow and nearly level), it starts from hover at the measured position:
predicting the noisy measured state (its rates carry motor noise) forward by the delay would
invent accelerations the vehicle does not have and can make a simple hop infeasible.
Otherwise the measured state is predicted to the start (:func:`predict_start`).
"""

from __future__ import annotations

import numpy as np

from quad_msgs_py.types import VehicleState
from quad_planner.planner import StartFlat, predict_start

__all__ = ["HOLD_SPEED_MPS", "HOLD_TILT_RAD", "first_plan_start", "holding"]

#: "Holding": slower than this and tilted less than this (the LQR's position hold).
HOLD_SPEED_MPS = 0.3
HOLD_TILT_RAD = 0.2


def holding(state: VehicleState) -> bool:
    """Whether the vehicle is held in place (slow and nearly level)."""
    tilt = float(np.hypot(state.euler_rad[0], state.euler_rad[1]))
    return float(np.linalg.norm(state.vel_w_mps)) < HOLD_SPEED_MPS and tilt < HOLD_TILT_RAD


def hover_start(state: VehicleState) -> StartFlat:
    """Hover at the state's position and heading."""
    return StartFlat(
        np.vstack([state.pos_w_m, np.zeros((3, 3))]), np.array([state.euler_rad[2], 0.0])
    )


def first_plan_start(
    state: VehicleState, start_delay_s: float, gravity_mps2: float, thrust_mps2: float | None = None
) -> StartFlat:
    """The flat start of a plan with no active plan to continue (see the module docstring)."""
    if holding(state):
        return hover_start(state)
    return predict_start(state, start_delay_s, thrust_mps2, gravity_mps2=gravity_mps2)
