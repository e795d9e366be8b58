"""The planner node's decisions as pure functions: where a plan starts, whether it arrived.

No rclpy, no threads: the ``quad_planner`` node calls these with the state it holds and
publishes what they decide.

**API**::

    choose_start(state, active_plan, start_delay_s=..., replan_from_reference_m=...,
                 gravity_mps2=...)                   -> PlanStart
    judge_arrival(state, goal_w_m, tolerance_m, end_stamp_s,
                  reached_speed_mps=..., not_reached_after_s=...)  -> Arrival | None

**Start.** ``start_stamp_s`` = stamp of the latest state + ``start_delay_s``. With an active
plan that the vehicle tracks within ``replan_from_reference_m``, the new plan starts from that
plan's reference at the start time (its full flat state: the reference is continuous and the
LQR switches without a jump, :attr:`StartFrom.REFERENCE`); with no plan yet and the vehicle
holding still, from hover where it is (:attr:`StartFrom.HOVER`); otherwise from the measured
state predicted to the start time (:func:`quad_planner.planner.predict_start`, with the
active reference's thrust when there is one: :attr:`StartFrom.PREDICTED`).

**Arrival.** From the end of the plan's horizon on: ``reached`` once inside the goal's
tolerance and slower than ``reached_speed_mps``; ``not reached`` when neither has happened
``not_reached_after_s`` after the horizon.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

import numpy as np

from quad_msgs_py.types import VehicleState
from quad_planner.planner import FlatPlan, StartFlat, predict_start

__all__ = [
    "HOLD_SPEED_MPS",
    "HOLD_TILT_RAD",
    "Arrival",
    "Outcome",
    "PlanStart",
    "StartFrom",
    "choose_start",
    "holding",
    "judge_arrival",
]

#: "Holding": slower than this and tilted less than this (the LQR's position hold).
HOLD_SPEED_MPS: Final = 0.3
HOLD_TILT_RAD: Final = 0.2


class StartFrom(enum.Enum):
    """What a new plan starts from (module docstring)."""

    REFERENCE = "reference"
    HOVER = "hover"
    PREDICTED = "predicted"


@dataclass(frozen=True)
class PlanStart:
    """Plan from ``flat`` at ``stamp_s``."""

    stamp_s: float
    flat: StartFlat
    start_from: StartFrom

    @property
    def from_reference(self) -> bool:
        return self.start_from is StartFrom.REFERENCE


def holding(state: VehicleState) -> bool:
    """Whether the vehicle holds still (the LQR's position hold), by speed and tilt."""
    tilt = float(np.hypot(state.euler_rad[0], state.euler_rad[1]))
    return float(np.linalg.norm(state.vel_w_mps)) < HOLD_SPEED_MPS and tilt < HOLD_TILT_RAD


def choose_start(
    state: VehicleState,
    active_plan: FlatPlan | None,
    *,
    start_delay_s: float,
    replan_from_reference_m: float,
    gravity_mps2: float,
) -> PlanStart:
    """Where and when the plan for a new mission starts (module docstring)."""
    start_stamp = state.stamp_s + start_delay_s
    thrust = None
    if active_plan is not None:
        ref = active_plan.start_at(state.stamp_s)
        if np.linalg.norm(ref.pos_derivs[0] - state.pos_w_m) < replan_from_reference_m:
            return PlanStart(start_stamp, active_plan.start_at(start_stamp), StartFrom.REFERENCE)
        # the thrust is not in the 12-state: take the active reference's
        thrust = float(np.linalg.norm(ref.pos_derivs[2] + [0.0, 0.0, gravity_mps2]))
    elif holding(state):
        # No plan yet and the LQR holds the vehicle in place: it will still be holding at
        # the start time, so plan from hover there. Predicting the noisy measured state
        # (rates include motor noise) forward by the start delay invents accelerations
        # the vehicle does not have and can make a simple hop infeasible.
        hover = StartFlat(
            np.vstack([state.pos_w_m, np.zeros((3, 3))]),
            np.array([state.euler_rad[2], 0.0]),
        )
        return PlanStart(start_stamp, hover, StartFrom.HOVER)
    predicted = predict_start(state, start_delay_s, thrust, gravity_mps2=gravity_mps2)
    return PlanStart(start_stamp, predicted, StartFrom.PREDICTED)


class Outcome(enum.Enum):
    """The answer to a plan that has run its horizon."""

    REACHED = "reached"
    NOT_REACHED = "failed"  # the status event it is published as


@dataclass(frozen=True)
class Arrival:
    """How the vehicle ended a plan: ``error_m`` from the goal at ``speed_mps``, ``late_s``
    after the end of the horizon."""

    outcome: Outcome
    error_m: float
    speed_mps: float
    late_s: float


def judge_arrival(
    state: VehicleState,
    goal_w_m: tuple[float, float, float],
    tolerance_m: float,
    end_stamp_s: float,
    *,
    reached_speed_mps: float,
    not_reached_after_s: float,
) -> Arrival | None:
    """The outcome of a plan ending at ``end_stamp_s`` at this state, or None (not yet)."""
    elapsed = state.stamp_s - end_stamp_s
    if elapsed < 0.0:
        return None
    error = float(np.linalg.norm(state.pos_w_m - np.array(goal_w_m)))
    speed = float(np.linalg.norm(state.vel_w_mps))
    if error <= tolerance_m and speed < reached_speed_mps:
        return Arrival(Outcome.REACHED, error, speed, elapsed)
    if elapsed > not_reached_after_s:
        return Arrival(Outcome.NOT_REACHED, error, speed, elapsed)
    return None
