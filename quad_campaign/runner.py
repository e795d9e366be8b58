"""One run of the graph's closed loop, in-process from the pure cores (no DDS).

:func:`fly` drives the cores the graph's nodes are shells of, in the order the lockstep graph
runs them (the recipe of :mod:`quad_lqr.ticks`, "Closed loop without DDS"), with every
message's conversion applied where the graph applies it (:mod:`quad_msgs_py.encode`), so a
campaign run and a recorded ``quad run`` of the same mission, profile, preset and seed give
the same states, bit for bit (``tests/campaign/test_graph.py``):

1. The sim (:class:`~quad_sim.core.Simulation` behind the node's
   :class:`~quad_sim.lockstep.LockstepGate`) starts paused at t = 0 with the mission's wind
   and obstacles; its state(0) reaches the LQR (:class:`~quad_lqr.ticks.TickCore`), which
   commands tick 0 at once from it (holding the first position: no plan yet).
2. The plan (made from state(0) as the planner node makes it, :mod:`quad_campaign.plans`)
   reaches the LQR as decoded from its message and ends the sim's planning pause; the sim
   applies the mission again (a new collision record).
3. Each tick the gate hands over the tick's command and the sim integrates it in
   ``state_rate / control_rate`` chunks (:func:`~quad_sim.lockstep.integrate_tick`); after
   each chunk ``/clock(t)`` (the LQR core's timer on the tick grid) then ``state(t)`` (the
   core's state callback); its commands go through their message to the gate. The planner
   judges every state after the plan's end (:func:`quad_planner.protocol.judge_arrival`).
   States between ticks skip the ``Odometry`` round trip where it provably changes nothing
   any reader decides (:mod:`quad_campaign.between`); their rows keep only positions.
4. With replanning (``replan``: the planner node's parameters, :mod:`.replanning`), every
   state also goes, decoded, to the planner node's triggers; a ``replanning`` event pauses
   the sim's gate at its next tick, where the replan is solved and handed to the LQR core
   and the gate (or ``replan_kept`` ends the pause). The between-ticks shortcut is off then:
   the planner reads every state's velocity.
5. The run ends as the orchestrator ends it: at the first reached, failed or collision event,
   or when sim time passes its backstop (:func:`quad_msgs_py.ending.backstop_s`, counted
   from the end of a ground start's take-off); states after that stamp are not part of the
   flight. Metrics are :mod:`quad_analysis.metrics`' on those states (a ground start's
   references shifted by the time the LQR held their clock on the pad, the reference it flew).
   The run is the one flight record (:class:`quad_analysis.flight.Flight`); its events are
   the status events the cores made that a reader of the record needs: the LQR's
   ``lifted_off`` and the planner session's replanning events.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_analysis.flight import Flight
from quad_analysis.metrics import flown_references
from quad_campaign.between import (
    between_state,
    between_ticks,
    judge_reads_speed,
    readout_keeps_finite,
)
from quad_campaign.parameters import lqr_settings, planner_parameters
from quad_campaign.replanning import Replanner
from quad_lqr.controller import TrackingController
from quad_lqr.controller_config import LqrNodeSettings
from quad_lqr.gains import ControllerProfile
from quad_lqr.ticks import SOURCE as LQR_SOURCE
from quad_lqr.ticks import CommandKind, TickActions, TickCore
from quad_msgs_py.admit import admit_command
from quad_msgs_py.encode import stamp_as_received, state_as_received
from quad_msgs_py.ending import NOT_REACHED, STAMP_EPS_S, End, Outcome, backstop_s
from quad_msgs_py.guard import InputError
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState
from quad_msgs_py.vehicle import VehicleParams
from quad_planner.parameters import PlannerParameters
from quad_planner.planner import FlatPlan
from quad_planner.protocol import ArrivalVerdict, judge_arrival
from quad_sim.config import SimConfig
from quad_sim.core import Simulation
from quad_sim.lockstep import Blocked, LockstepGate, LockstepTick, integrate_tick

__all__ = ["Flight", "fly", "takeoff_s"]

FloatArray = NDArray[np.float64]

#: Controllers after tick 0 kept per process (one per plan and profile).
MAX_TEMPLATES = 16
_TEMPLATES: dict[tuple[Any, ...], tuple[TickCore, tuple[Any, ...]]] = {}
#: The decoded state between ticks that the recorder's rows leave out (only positions).
_NAN9 = np.full(9, math.nan)


def takeoff_s(mission: MissionSpec, trajectory: ReferenceTrajectory) -> float:
    """How much longer than the mission's horizon a ground start's reference is (its
    take-off, :mod:`quad_planner.takeoff`); 0 for a start in hover."""
    if not mission.start_on_ground:
        return 0.0
    return max(float(trajectory.t_s[-1]) - mission.horizon_s, 0.0)


def fly(
    vehicle: VehicleParams,
    mission: MissionSpec,
    *,
    trajectory: ReferenceTrajectory,
    received: ReferenceTrajectory,
    profile: ControllerProfile,
    sim_config: SimConfig,
    seed: int,
    lqr: LqrNodeSettings | None = None,
    planner: PlannerParameters | None = None,
    cache_key: str | None = None,
    stop_at_s: float | None = None,
    flat_plan: FlatPlan | None = None,
) -> Flight:
    """Fly ``mission`` along its plan (see the module docstring).

    ``trajectory`` is the planner's plan (its end times the reached check), ``received`` the
    same as the LQR decodes it from ``/quad/trajectory`` (:func:`trajectory_as_received`);
    the plan must have been made from hover at the origin at t = 0, starting at
    ``trajectory.start_stamp_s`` (:mod:`quad_campaign.plans`). With ``cache_key`` (the
    plan's key) the LQR core after tick 0 is kept per process and copied for later runs.
    ``stop_at_s`` ends the flight at that sim time instead (the end of a recorded run, to
    compare the same stretch of flight). ``lqr`` and ``planner`` are the LQR's and the
    planner's node parameters (default: the configuration's, as the graph's nodes read
    them); with ``planner.replan`` the planner's session replans as the node does, from
    ``flat_plan``, the planner's own plan of ``trajectory``.
    """
    lqr = lqr or lqr_settings()
    planner = planner or planner_parameters(replan=False)
    rates = {sim_config.control_rate_hz, lqr.rate_hz, planner.control_rate_hz}
    if len(rates) != 1:
        raise ValueError(
            "control rate: expected one for the sim, the LQR and the planner, got "
            f"{sim_config.control_rate_hz:g}, {lqr.rate_hz:g} and {planner.control_rate_hz:g} Hz"
        )
    sim = Simulation(vehicle, sim_config, mission, seed=seed)
    gate = LockstepGate(sim_config.control_rate_hz, start_paused=sim_config.start_paused)
    chunks = max(1, round(sim_config.state_rate_hz / sim_config.control_rate_hz))
    goal = mission.goal_w_m
    end_sim_s = backstop_s(mission.horizon_s + takeoff_s(mission, trajectory))
    w_max = vehicle.rotor_speed_max_rad_s
    plan_end_s = trajectory.end_stamp_s
    replanner: Replanner | None = None
    if planner.replan:
        if flat_plan is None:
            raise ValueError("replan: expected the planner's flat plan, got none")
        replanner = Replanner(planner, mission, flat_plan, trajectory)
    shortcut = replanner is None
    references = [received]

    stamps: list[float] = []
    rows: list[FloatArray] = []
    cmd_stamps: list[float] = []
    cmds: list[FloatArray] = []
    failsafe = False
    status_events: list[StatusEvent] = []
    core: TickCore

    def deliver(actions: TickActions) -> None:
        """The LQR's commands, through their message, to the sim's gate (as the graph)."""
        nonlocal failsafe
        for event in actions.events:
            if event.status == "lifted_off":  # as the LQR node says it (quad_lqr.node)
                status_events.append(
                    StatusEvent(
                        event.status,
                        mission.name,
                        event.stamp_s,
                        LQR_SOURCE,
                        event.reason,
                        dict(event.metrics),
                    )
                )
        for action in actions.commands:
            if action.kind is CommandKind.FAILSAFE:
                failsafe = True
            if action.kind is CommandKind.REPEAT:
                continue  # the same command again: the gate keeps the first
            cmd = ActuatorCommand(
                stamp_as_received(action.command.stamp_s), action.command.rotor_speed_cmd_rad_s
            )
            admit_command(cmd, w_max)
            gate.on_command(cmd)
            cmd_stamps.append(cmd.stamp_s)
            cmds.append(np.asarray(cmd.rotor_speed_cmd_rad_s, dtype=float))

    def offer(state: VehicleState, now_ns: int) -> None:
        """The state to the LQR core; one its stream refuses (a tumbling vehicle past the
        300 m/s sanity gate) is dropped as the node's guard drops it (a `rejected` event),
        and the core's watchdog flies the failsafe on the last state it took."""
        try:
            actions = core.on_state(state, now_ns)
        except InputError:
            return
        if actions.actions:  # most states (all between ticks) make the core act on nothing
            deliver(actions)

    def publish() -> VehicleState:
        """``/clock(t)`` then ``state(t)``: the LQR core's timer on the grid, then the state.

        Between ticks the state goes undecoded where no reader can tell (:mod:`.between`).
        """
        raw = sim.readout()
        now_ns = round(raw.time_s * 1e9)
        if shortcut and between_ticks(core, now_ns) and readout_keeps_finite(raw):
            state = between_state(raw)
            if not judge_reads_speed(state, goal, mission.tolerance_m, plan_end_s):
                stamps.append(state.stamp_s)
                rows.append(np.concatenate([state.pos_w_m, _NAN9]))
                offer(state, now_ns)
                return state
        state = state_as_received(raw.state())
        stamps.append(state.stamp_s)
        rows.append(state.as_vector())
        if now_ns % core.period_ns == 0 and stamps[:-1]:
            deliver(core.on_timer(now_ns))
        offer(state, now_ns)
        return state

    # t = 0: state(0); the LQR commands tick 0 from it at once (no plan yet: it holds)
    template_key = None
    state0 = state_as_received(sim.state)
    if cache_key is not None:
        template_key = (
            cache_key,
            repr(vehicle),  # and its arrays: the LQR's gains and mixer are the vehicle's
            np.asarray(vehicle.mixer).tobytes(),
            np.asarray(vehicle.inertia_kg_m2).tobytes(),
            repr(profile),
            lqr.rate_hz,
            lqr.watchdog_periods,
            state0.as_vector().tobytes(),
        )
    template = _TEMPLATES.get(template_key) if template_key is not None else None
    if template is not None:
        # The LQR after tick 0 and the plan is the same for every seed (state(0) carries no
        # noise yet): a copy of it, instead of designing the gains and the feedforward again.
        core = copy.deepcopy(template[0])
        stamps.append(state0.stamp_s)
        rows.append(state0.as_vector())
        deliver(TickActions(template[1]))
    else:
        core = TickCore(
            TrackingController(
                vehicle,
                profile,
                lqr.rate_hz,
                start_on_ground=mission.start_on_ground,
            ),
            lqr.watchdog_periods,
        )
        stamps.append(state0.stamp_s)
        rows.append(state0.as_vector())
        first = core.on_state(state0, round(sim.time_s * 1e9))
        deliver(first)
        # the plan arrives: the LQR schedules it (the sim is paused for planning meanwhile)
        core.on_trajectory(received)
        if template_key is not None:
            if len(_TEMPLATES) >= MAX_TEMPLATES:
                _TEMPLATES.pop(next(iter(_TEMPLATES)))
            _TEMPLATES[template_key] = (copy.deepcopy(core), first.actions)
    gate.on_mission(mission, sim.time_s)
    flown = gate.on_trajectory(stamp_as_received(received.start_stamp_s))
    sim.set_mission(flown if flown is not None else mission)

    ending: Outcome | None = None
    seen_collisions = len(sim.collisions)
    while ending is None:
        step = gate.take_tick()
        if step is Blocked.PLANNING and replanner is not None and replanner.pending:
            # the planner's worker while the sim waits for the replan
            published, answers = replanner.solve()
            if published is not None:
                core.on_trajectory(published.received)
                references.append(published.received)
                gate.on_trajectory(stamp_as_received(published.received.start_stamp_s))
                plan_end_s = published.trajectory.end_stamp_s
            for answer in answers:
                gate.on_status(answer)
            status_events.extend(answers)
            continue
        if not isinstance(step, LockstepTick):
            blocked = f"error: the sim's gate is blocked ({step.name})"
            ending = Outcome(End.ERROR, blocked, sim.time_s)
            break
        for _ in integrate_tick(sim, step, chunks):
            state = publish()
            events = sim.collisions
            if len(events) > seen_collisions:
                first_hit = events[seen_collisions]
                touched = f"touched obstacle {first_hit.obstacle_index} ({first_hit.kind})"
                ending = Outcome(End.COLLISION, touched, first_hit.time_s)
                break
            if replanner is not None:
                for said in replanner.on_state(state, round(state.stamp_s * 1e9) * 1e-9):
                    gate.on_status(said)
                    status_events.append(said)
            if stop_at_s is not None:
                if state.stamp_s >= stop_at_s - STAMP_EPS_S:
                    ending = Outcome(End.STOPPED, "", state.stamp_s)
                    break
                continue
            # the planner's verdict on each state after the plan's end (finite states only;
            # before the end it has none, on the stamp alone)
            if state.stamp_s - plan_end_s >= 0.0 and state.is_finite():
                arrival = judge_arrival(
                    state,
                    goal,
                    mission.tolerance_m,
                    plan_end_s,
                    reached_speed_mps=planner.reached_speed_mps,
                    not_reached_after_s=planner.not_reached_after_s,
                )
                if arrival is not None and arrival.verdict is ArrivalVerdict.REACHED:
                    ending = Outcome(End.REACHED, "", state.stamp_s)
                    break
                if arrival is not None:
                    ending = Outcome(End.NOT_REACHED, arrival.missed(), state.stamp_s)
                    break
            if state.stamp_s > end_sim_s:
                late = f"{NOT_REACHED} {end_sim_s:.1f} s after start"
                ending = Outcome(End.TIMEOUT, late, state.stamp_s)
                break

    end_stamp = ending.stamp_s
    stamp_arr = np.asarray(stamps, dtype=float)
    keep = stamp_arr <= end_stamp
    cmd_arr = np.asarray(cmd_stamps, dtype=float)
    ckeep = cmd_arr <= end_stamp
    ground = core.controller.ground
    return Flight(
        mission=mission,
        ending=ending,
        stamps_s=stamp_arr[keep],
        states=np.asarray(rows, dtype=float).reshape(-1, 12)[keep],
        # the LQR flew the plans later by the time it held their clock on the pad: the
        # tracking error is against the reference it flew (quad_lqr/takeoff.py)
        references=flown_references(references, status_events),
        collision_radius_m=vehicle.collision_radius_m,
        shaft_top_tolerance_m=sim_config.shaft_top_tolerance_m,
        events=tuple(status_events),
        command_stamps_s=cmd_arr[ckeep],
        commands=np.asarray(cmds, dtype=float).reshape(-1, 4)[ckeep],
        collisions=len([e for e in sim.collisions if e.time_s <= end_stamp]),
        failsafe=failsafe,
        replans=0 if replanner is None else replanner.requests,
        replans_kept=0 if replanner is None else replanner.kept,
        battery_charge=None if sim.battery is None else sim.battery.charge,
        liftoff_s=None if ground is None else ground.liftoff_stamp_s,
        clock_hold_s=core.controller.clock_hold_s,
    )
