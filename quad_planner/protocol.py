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
LQR switches without a jump, :attr:`StartFrom.REFERENCE`); with no plan yet, from hover where
the vehicle is (:attr:`StartFrom.HOVER`: the LQR holds it there, see :func:`choose_start`);
off an active plan's reference, from the measured state predicted to the start time
(:func:`quad_planner.planner.predict_start`, with the active reference's thrust:
:attr:`StartFrom.PREDICTED`).

**Arrival.** From the end of the plan's horizon on: ``reached`` once inside the goal's
tolerance and slower than ``reached_speed_mps``; ``not reached`` when neither has happened
``not_reached_after_s`` after the horizon.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from quad_msgs_py.types import VehicleState
from quad_planner.planner import FlatPlan, StartFlat, predict_start

__all__ = [
    "Arrival",
    "ArrivalVerdict",
    "PlanStart",
    "StartFrom",
    "choose_start",
    "judge_arrival",
]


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
    if active_plan is None:
        # No plan yet: the LQR holds the vehicle at a fixed point, a closed loop that damps
        # whatever it measures now, so at the start time the vehicle hovers near here. The
        # open-loop prediction of the measured state is wrong for it: the rates carry motor
        # noise and, in realtime under load, late commands' wobble, and extrapolated over
        # the start delay (1.5 s in realtime) they invent metres of motion. Measured (CI, a
        # realtime `quad serve` on the pad, tilt 0.14 rad, rates 1.2 rad/s): the prediction
        # put the start 8.3 m from the obstacle goal 6 m away, and the hop was refused as
        # infeasible.
        hover = StartFlat(
            np.vstack([state.pos_w_m, np.zeros((3, 3))]),
            np.array([state.euler_rad[2], 0.0]),
        )
        return PlanStart(start_stamp, hover, StartFrom.HOVER)
    ref = active_plan.start_at(state.stamp_s)
    if np.linalg.norm(ref.pos_derivs[0] - state.pos_w_m) < replan_from_reference_m:
        return PlanStart(start_stamp, active_plan.start_at(start_stamp), StartFrom.REFERENCE)
    # the thrust is not in the 12-state: take the active reference's
    thrust = float(np.linalg.norm(ref.pos_derivs[2] + [0.0, 0.0, gravity_mps2]))
    predicted = predict_start(state, start_delay_s, thrust, gravity_mps2=gravity_mps2)
    return PlanStart(start_stamp, predicted, StartFrom.PREDICTED)


class ArrivalVerdict(enum.Enum):
    """The planner's answer to a plan that has run its horizon (how the whole run ended is
    :class:`quad_msgs_py.ending.Outcome`)."""

    REACHED = "reached"
    NOT_REACHED = "failed"  # the status event it is published as


@dataclass(frozen=True)
class Arrival:
    """How the vehicle ended a plan: ``error_m`` from the goal at ``speed_mps``, ``late_s``
    after the end of the horizon."""

    verdict: ArrivalVerdict
    error_m: float
    speed_mps: float
    late_s: float

    def missed(self) -> str:
        """How far off and how late a plan not reached ended (the ``failed`` reason's tail,
        the planner node's and the campaign's alike)."""
        return f"{self.error_m:.3f} m from the goal {self.late_s:.1f} s after the horizon"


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
        return Arrival(ArrivalVerdict.REACHED, error, speed, elapsed)
    if elapsed > not_reached_after_s:
        return Arrival(ArrivalVerdict.NOT_REACHED, error, speed, elapsed)
    return None
