"""One run of the graph's closed loop, in-process from the pure cores (no DDS).

:func:`fly` replays exactly what ``quad run MISSION`` does in lockstep (the nodes'
callbacks in the order the graph runs them), with the messages' conversions applied where the
graph applies them (:mod:`quad_msgs_py.encode`), so a campaign run and a recorded
``quad run`` of the same mission, profile, preset and seed give the same states
(``tests/campaign/test_equivalence.py``):

1. The sim starts paused at t = 0 with the mission's wind and obstacles; its state(0) reaches
   the LQR, which commands tick 0 at once from it (holding the first position: no plan yet).
2. The planner plans from state(0) (hover: :func:`quad_planner.start.first_plan_start`),
   starting ``start_delay_s`` later; the LQR takes the trajectory as decoded from its message;
   the sim applies the mission again when the plan arrives (a new collision record).
3. Each tick the sim holds the command for one control period in ``state_rate / control_rate``
   chunks (as the sim node publishes states); the LQR commands tick k from the state stamped
   t_k (the node's tick rule: never a stale state, one command per tick, failsafe on a
   non-finite state); the planner watches every state after the plan's end for ``reached``
   (inside the tolerance and slower than ``reached_speed_mps``) or ``failed`` (not reached
   ``not_reached_after_s`` after the end).
4. The run ends as the orchestrator ends it: at the first reached, failed or collision event,
   or when sim time passes the horizon + ``SETTLE_MARGIN_S`` + 5 s; states after that stamp
   are not part of the flight. Metrics are :mod:`quad_analysis.metrics`' on those states.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_analysis.metrics import FlightMetrics, flight_metrics
from quad_lqr.controller import TrackingController
from quad_lqr.gains import ControllerProfile
from quad_msgs_py.encode import stamp_as_received, state_as_received
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ReferenceTrajectory, VehicleState
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.config import SimConfig
from quad_sim.core import Simulation

__all__ = ["SETTLE_MARGIN_S", "Flight", "LoopSettings", "fly"]

FloatArray = NDArray[np.float64]

#: The orchestrator's stop rule (quad_bringup.orchestrator.SETTLE_MARGIN_S): a run that has
#: not ended is stopped this long + 5 s after the horizon, in sim time.
SETTLE_MARGIN_S = 15.0
#: Controllers after tick 0 kept per process (one per plan and profile).
MAX_TEMPLATES = 16
_TEMPLATES: dict[tuple[str, str, float, bytes], tuple[TrackingController, FloatArray]] = {}
#: The LQR node's tolerance of a state stamped just before a tick (quad_lqr.node.STAMP_EPS_S).
STAMP_EPS_S = 1e-6


@dataclass(frozen=True)
class LoopSettings:
    """The nodes' parameters that shape the loop (config/controller.yaml, planner.yaml)."""

    control_rate_hz: float = 10.0
    reached_speed_mps: float = 0.1
    not_reached_after_s: float = 10.0


@dataclass
class Flight:
    """What one run produced, as the bag of the same ``quad run`` records it."""

    outcome: str  # reached | failed: ... | collision: ... | timeout: ...
    end_stamp_s: float
    stamps_s: FloatArray  # (N,) every published state up to the end
    states: FloatArray  # (N, 12) as decoded by a subscriber; only positions between ticks
    command_stamps_s: FloatArray  # (M,)
    commands: FloatArray  # (M, 4) rotor speed commands [rad/s]
    metrics: FlightMetrics
    collisions: int
    failsafe: bool
    reached: bool
    events: list[dict[str, Any]] = field(default_factory=list)


def _tick_stamp_s(k: int, period_ns: int) -> float:
    """The LQR node's stamp of tick k (its period is whole nanoseconds)."""
    return k * period_ns * 1e-9


def fly(
    vehicle: VehicleParams,
    mission: MissionSpec,
    *,
    trajectory: ReferenceTrajectory,
    received: ReferenceTrajectory,
    profile: ControllerProfile,
    sim_config: SimConfig,
    seed: int,
    settings: LoopSettings | None = None,
    cache_key: str | None = None,
    stop_at_s: float | None = None,
) -> Flight:
    """Fly ``mission`` along its plan (see the module docstring).

    ``trajectory`` is the planner's plan (its end times the reached check), ``received`` the
    same as the LQR decodes it from ``/quad/trajectory`` (:func:`trajectory_as_received`);
    the plan must have been made from hover at the origin at t = 0, starting at
    ``trajectory.start_stamp_s`` (:mod:`quad_campaign.plans`). With ``cache_key`` (the
    plan's key) the controller after tick 0 is kept per process and copied for later runs.
    ``stop_at_s`` ends the flight at that sim time instead (the end of a recorded run, to
    compare the same stretch of flight).
    """
    settings = settings or LoopSettings()
    sim = Simulation(vehicle, sim_config, mission, seed=seed)
    period_ns = round(1e9 / settings.control_rate_hz)
    chunks = max(1, round(sim_config.state_rate_hz / sim_config.control_rate_hz))
    chunk_s = sim_config.control_period_s / chunks
    goal = np.asarray(mission.goal_w_m, dtype=float)
    end_sim_s = mission.horizon_s + SETTLE_MARGIN_S + 5.0

    stamps: list[float] = []
    positions: list[FloatArray] = []
    full: dict[int, FloatArray] = {}  # index -> the whole decoded state, where one was needed
    cmd_stamps: list[float] = []
    cmds: list[FloatArray] = []

    def publish() -> VehicleState:
        """The state as its subscribers decode it (positions and stamps pass exactly)."""
        state = state_as_received(sim.state)
        full[len(stamps)] = state.as_vector()
        stamps.append(state.stamp_s)
        positions.append(state.pos_w_m)
        return state

    def publish_position() -> tuple[float, FloatArray]:
        """A state only the recorder reads: its stamp and position, the same numbers."""
        stamp = stamp_as_received(sim.time_s)
        pos = sim.pos_w_m
        stamps.append(stamp)
        positions.append(pos)
        return stamp, pos

    # t = 0: the sim's state(0), the LQR's tick-0 command from it (no plan yet: hold)
    state = publish()
    failsafe = False

    ctrl: TrackingController

    def command(k: int, state: VehicleState) -> FloatArray:
        nonlocal failsafe
        t_k = _tick_stamp_s(k, period_ns)
        if not state.is_finite():
            failsafe = True
            cmd = ctrl.failsafe_step(t_k)
        else:
            cmd = ctrl.step(state)
        cmd_stamps.append(stamp_as_received(t_k))
        cmds.append(np.asarray(cmd.rotor_speed_cmd_rad_s, dtype=float))
        return cmds[-1]

    template_key = None
    if cache_key is not None:
        template_key = (
            cache_key,
            repr(profile),
            settings.control_rate_hz,
            state.as_vector().tobytes(),
        )
    template = _TEMPLATES.get(template_key) if template_key is not None else None
    if template is not None:
        # The LQR after tick 0 and the plan is the same for every seed (state(0) carries no
        # noise yet): a copy of it, instead of designing the gains and the feedforward again.
        ctrl = copy.deepcopy(template[0])
        cmd_stamps.append(0.0)
        cmds.append(template[1].copy())
    else:
        ctrl = TrackingController(vehicle, profile, settings.control_rate_hz)
        command(0, state)
        # the plan arrives: the LQR schedules it
        ctrl.set_trajectory(received)
        if template_key is not None:
            if len(_TEMPLATES) >= MAX_TEMPLATES:
                _TEMPLATES.pop(next(iter(_TEMPLATES)))
            _TEMPLATES[template_key] = (copy.deepcopy(ctrl), cmds[-1].copy())
    held = cmds[-1]
    # ... and the sim applies the mission again
    sim.set_mission(mission)
    plan_end_s = trajectory.end_stamp_s

    outcome = ""
    end_stamp = math.inf
    reached = False
    seen_collisions = len(sim.collisions)
    tick = 0
    while not outcome:
        t_next = (tick + 1) * sim_config.control_period_s
        for i in range(chunks):
            if i == chunks - 1:
                sim.advance(held, t_next - sim.time_s)  # land on the grid, as the node does
            else:
                sim.advance(held, chunk_s)
            last = i == chunks - 1
            if last or sim.time_s >= plan_end_s - STAMP_EPS_S:
                state = publish()  # the LQR's state of the next tick; the planner's check
                stamp = state.stamp_s
            else:
                stamp, _ = publish_position()
            events = sim.collisions
            if len(events) > seen_collisions:
                first = events[seen_collisions]
                outcome = f"collision: touched obstacle {first.obstacle_index} ({first.kind})"
                end_stamp = first.time_s
                break
            if stop_at_s is not None:
                if stamp >= stop_at_s - STAMP_EPS_S:
                    outcome, end_stamp = "stopped", stamp
                    break
                continue
            # the planner's verdict on each state after the plan's end (finite states only)
            elapsed = stamp - plan_end_s
            if elapsed >= 0.0 and state.stamp_s == stamp and state.is_finite():
                error = float(np.linalg.norm(state.pos_w_m - goal))
                speed = float(np.linalg.norm(state.vel_w_mps))
                if error <= mission.tolerance_m and speed < settings.reached_speed_mps:
                    outcome, end_stamp, reached = "reached", state.stamp_s, True
                    break
                if elapsed > settings.not_reached_after_s:
                    outcome = (
                        f"failed: not reached: {error:.3f} m from the goal {elapsed:.1f} s "
                        "after the horizon"
                    )
                    end_stamp = state.stamp_s
                    break
            if stamp > end_sim_s:
                outcome = f"timeout: not reached {end_sim_s:.1f} s after start"
                end_stamp = stamp
                break
        # the state stamped t_k is the last chunk's: the LQR commands tick k from it (also
        # when that state ended the run: the LQR answers it before the graph stops)
        t_k = _tick_stamp_s(tick + 1, period_ns)
        if state.stamp_s == stamp and state.stamp_s >= t_k - STAMP_EPS_S:
            held = command(tick + 1, state)
        if outcome:
            break
        tick += 1

    stamp_arr = np.asarray(stamps, dtype=float)
    keep = stamp_arr <= end_stamp
    pos_arr = np.asarray(positions, dtype=float).reshape(-1, 3)[keep]
    states = np.full((stamp_arr.size, 12), np.nan)
    for index, row in full.items():
        states[index] = row
    states[:, 0:3] = np.asarray(positions, dtype=float).reshape(-1, 3)
    stamp_arr, state_arr = stamp_arr[keep], states[keep]
    cmd_arr = np.asarray(cmd_stamps, dtype=float)
    cmd_rows = np.asarray(cmds, dtype=float).reshape(-1, 4)
    ckeep = cmd_arr <= end_stamp
    fm = flight_metrics(
        mission,
        [received],
        stamp_arr,
        pos_arr,
        vehicle.collision_radius_m,
        shaft_top_tolerance_m=sim_config.shaft_top_tolerance_m,
    )
    return Flight(
        outcome=outcome,
        end_stamp_s=end_stamp,
        stamps_s=stamp_arr,
        states=state_arr,
        command_stamps_s=cmd_arr[ckeep],
        commands=cmd_rows[ckeep],
        metrics=fm,
        collisions=len([e for e in sim.collisions if e.time_s <= end_stamp]),
        failsafe=failsafe,
        reached=reached,
    )
