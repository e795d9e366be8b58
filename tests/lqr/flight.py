"""Closed-loop flights of the controller core with the sim core (no DDS), for the tests."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quad_lqr.controller import TrackingController
from quad_lqr.gains import load_profile
from quad_lqr.sampling import ReferenceSampler
from quad_lqr.ticks import TickCommand, TickCore
from quad_msgs_py import convert
from quad_msgs_py.admit import admitted_command, admitted_trajectory
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ReferenceTrajectory, VehicleState
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.config import SimConfig
from quad_sim.core import Simulation
from quad_sim.lockstep import LockstepGate, LockstepTick, integrate_tick


@dataclass(frozen=True)
class TickFlight:
    """A core-only flight sampled at the control ticks (not the product's flight record,
    :class:`quad_analysis.flight.Flight`: no messages, no ending rules): states and commands
    per tick, errors against the reference."""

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
) -> TickFlight:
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
    return TickFlight(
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


def graph_states_in_process(
    vehicle: VehicleParams,
    config: SimConfig,
    spec: MissionSpec,
    traj: ReferenceTrajectory,
    end_s: float,
    *,
    profile: str = "tuned",
    watchdog_periods: float = 3.0,
) -> dict[int, VehicleState]:
    """The lockstep graph's states (by stamp in ns) from its cores, without DDS.

    What the sim node and the LQR node do with each other's messages, in the graph's order
    (quad_lqr.ticks, "Closed loop without DDS"): the sim publishes state(0) and the LQR
    commands it; the accepted ``spec`` pauses the sim; ``traj`` reaches the LQR and ends the
    pause; then every tick is integrated in chunks, each followed by ``/clock(t)`` (the timer
    on the tick grid) and ``state(t)``, every message through its ROS conversion.
    """
    sim = Simulation(vehicle, config, None, seed=config.seed)
    gate = LockstepGate(config.control_rate_hz, start_paused=config.start_paused)
    core = TickCore(
        TrackingController(vehicle, load_profile(profile), config.control_rate_hz),
        watchdog_periods,
    )
    chunks = max(1, round(config.state_rate_hz / config.control_rate_hz))
    published: dict[int, VehicleState] = {}

    def publish() -> None:
        msg = convert.state_to_msg(sim.state)
        now_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        state = convert.state_from_msg(msg)
        published[now_ns] = state
        actions = list(core.on_timer(now_ns).actions) if now_ns % core.period_ns == 0 else []
        actions += core.on_state(state, now_ns).actions
        for action in actions:
            if isinstance(action, TickCommand):
                cmd_msg = convert.command_to_msg(action.command)
                gate.on_command(admitted_command(cmd_msg, vehicle.rotor_speed_max_rad_s))

    publish()
    gate.on_mission(spec, sim.time_s)
    traj_msg = convert.trajectory_to_msg(traj)
    core.on_trajectory(admitted_trajectory(traj_msg, 0.0, spec.name))
    flown = gate.on_trajectory(convert.time_from_msg(traj_msg.header.stamp))
    assert flown is spec
    sim.set_mission(flown)
    while sim.time_s < end_s:
        step = gate.take_tick()
        assert isinstance(step, LockstepTick), f"blocked at {sim.time_s} s: {step}"
        for _ in integrate_tick(sim, step, chunks):
            publish()
    return published
