"""Closed-loop flights of the controller core with the sim core (no ROS), for the tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_lqr.controller import TrackingController
from quad_lqr.reference import ReferenceSampler
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ReferenceTrajectory, VehicleState
from quad_sim.core import Simulation


@dataclass(frozen=True)
class Flight:
    """What a flight produced: states and commands per tick, errors against the reference."""

    stamps_s: np.ndarray
    states: np.ndarray  # (n, 12)
    commands: np.ndarray  # (n, 4) rotor speeds
    tracking_error_m: np.ndarray  # |pos - pos_ref(t)| per tick, while the reference runs
    terminal_error_m: float  # |pos - goal| at the end of the flight
    collisions: int
    min_clearance_m: float

    @property
    def max_error_m(self) -> float:
        return float(self.tracking_error_m.max())

    @property
    def rms_error_m(self) -> float:
        return float(np.sqrt(np.mean(self.tracking_error_m**2)))


def fly(
    ctrl: TrackingController,
    sim: Simulation,
    duration_s: float,
    traj: ReferenceTrajectory | None = None,
    goal_w_m: np.ndarray | None = None,
) -> Flight:
    """Lockstep at the controller's rate: state at t_k -> command -> hold for one period."""
    if traj is not None:
        ctrl.set_trajectory(traj)
    sampler = ReferenceSampler(traj) if traj is not None else None
    n = math.floor(duration_s * ctrl.rate_hz + 1e-9)
    t0 = sim.time_s
    stamps, states, commands, errors = [], [], [], []
    for k in range(n):
        s = sim.state
        t_k = t0 + k * ctrl.dt_s  # exact tick stamps (the sim's float sum may differ by ulps)
        state = VehicleState(t_k, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s)
        cmd = ctrl.step(state)
        stamps.append(t_k)
        states.append(state.as_vector())
        commands.append(cmd.rotor_speed_cmd_rad_s)
        if sampler is not None and traj is not None and t_k <= traj.end_stamp_s + 1e-9:
            x_ref, _ = sampler.at(t_k - traj.start_stamp_s)
            errors.append(float(np.linalg.norm(state.pos_w_m - x_ref[0:3])))
        sim.advance(cmd.rotor_speed_cmd_rad_s, ctrl.dt_s)
    final = sim.state.pos_w_m
    goal = goal_w_m if goal_w_m is not None else (traj.pos_w_m[-1] if traj is not None else final)
    return Flight(
        stamps_s=np.array(stamps),
        states=np.array(states),
        commands=np.array(commands),
        tracking_error_m=np.array(errors) if errors else np.zeros(1),
        terminal_error_m=float(np.linalg.norm(final - np.asarray(goal, dtype=float))),
        collisions=len(sim.collisions),
        min_clearance_m=float(sim.min_clearance_m),
    )


def mission_goal(mission: MissionSpec) -> np.ndarray:
    return np.asarray(mission.goal_w_m, dtype=float)
