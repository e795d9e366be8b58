"""Replanning in a campaign run: the planner node's dual loop, in lockstep, from its core.

With replanning on, :func:`quad_campaign.runner.fly` gives every state (decoded, as the
planner node takes it from ``/quad/state``) to a :class:`Replanner`, which does what the
``quad_planner`` node does on a state and in its worker, with the same functions of
:mod:`quad_planner.replan` and the same :class:`~quad_planner.planner.Planner`:

* **On each state** (``_check_triggers``): nothing before the plan in force has taken over;
  else the :class:`~quad_planner.replan.DeviationTracker` takes the state, and with no replan
  under way :func:`~quad_planner.replan.due_trigger` decides. A request
  (``_request_replan``) fixes the takeover at ``stamp + lead_s``, the remaining mission
  (:func:`~quad_planner.replan.remaining_mission`, at least ``min_horizon_s``) and the start
  (:func:`~quad_planner.replan.handover_start` from the tracker's deviation), and announces
  ``replanning``; the sim's gate takes the announcement and pauses at its next tick.
* **While the sim is paused** (``_replan``, the node's worker): the plan, warm-started from the
  plan in force, from the handover's flat start at the takeover. A plan that fails, or whose
  takeover the vehicle has passed, is ``replan_kept`` (the sim's pause ends, the plan in force
  stays); a plan is published: the LQR core takes it as decoded from ``/quad/trajectory``,
  the gate's pause ends, the tracker restarts, and the planner judges arrival against its end.

**Equivalence.** The paper well (paper profile and preset, seed 0) flown by the in-process
graph with ``replan: true`` and by this runner: the same 22 requests at the same stamps, the
same 23 plans and every state bit-identical (``tests/campaign/test_replanning.py``). One
thing could differ elsewhere: the graph's sim pauses at the first tick boundary after the
``replanning`` event reaches it, and a request at a tick's own state races the LQR's command
for the next tick, so across processes it may pause one tick later than the runner, which
pauses at the first. The pause only decides which tick the LQR last commanded when it takes
the plan, the anchor of its feedforward's tick grid: the same grid, its times rounded from
another tick's stamp, so such a run would differ by rounding, not in what it flies.
As in the graph, a replan's outcome can depend on the machine where IPOPT's CPU-time limit
or the planner's wall-clock fallback budget (``config/planner.yaml``, 5 s and 3 s) is
reached; a replan of the well took about 0.3 s on this loaded machine, none needed a fallback.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Any

from quad_msgs_py.admit import StateStream
from quad_msgs_py.encode import trajectory_as_received
from quad_msgs_py.guard import InputError
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent, VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.config import load_node_defaults, load_planner_config
from quad_planner.planner import FlatPlan, Planner
from quad_planner.replan import (
    DeviationTracker,
    Handover,
    ReplanConfig,
    Trigger,
    due_trigger,
    handover_start,
    remaining_mission,
    replan_verdict,
)
from quad_planner.replan import Verdict as ReplanVerdict

__all__ = ["Replanned", "Replanner", "replan_config"]

#: the planner node's "late" rule: the LQR must have a plan half a tick before its takeover
LATE_FRACTION_OF_TICK = 0.5
SOURCE = "planner"


@functools.cache
def replan_config(enabled: bool) -> ReplanConfig:
    """The planner node's replanning parameters (``config/planner.yaml``, node section), as
    ``quad run --replan`` sets them in lockstep (its lead: the yaml's)."""
    p = load_node_defaults()
    return ReplanConfig(
        enabled=enabled,
        period_s=float(p["replan_period_s"]),
        deviation_m=float(p["replan_deviation_m"]),
        obstacles=bool(p["replan_obstacles"]),
        lead_s=float(p["replan_lead_s"]),
        min_horizon_s=float(p["replan_min_horizon_s"]),
        max_correction_m=float(p["replan_max_correction_m"]),
        max_correction_mps=float(p["replan_max_correction_mps"]),
        velocity_filter_s=float(p["replan_velocity_filter_s"]),
    )


@functools.cache
def _planner() -> Planner:
    """One planner per process (its NLP structures cached across runs, as in the node), as
    the campaign's first plans are made (the default vehicle and planner config, without
    time limits as in a lockstep graph: quad_bringup.parameters)."""
    return Planner(load_vehicle(), load_planner_config().without_time_limits())


@dataclass(frozen=True)
class _Job:
    spec: MissionSpec
    trigger: Trigger
    handover: Handover
    request_stamp_s: float


@dataclass(frozen=True)
class Replanned:
    """A replan published: the planner's trajectory and the LQR's decoded copy."""

    trajectory: ReferenceTrajectory
    received: ReferenceTrajectory


@dataclass
class Replanner:
    """The planner node's replanning for one flight (module docstring)."""

    cfg: ReplanConfig
    mission: MissionSpec
    plan: FlatPlan
    trajectory: ReferenceTrajectory
    backend: str = "ipopt"
    control_period_s: float = 0.1
    tracker: DeviationTracker = field(init=False)
    last_request_s: float = field(init=False)
    job: _Job | None = field(default=None, init=False)
    events: list[StatusEvent] = field(default_factory=list, init=False)
    requests: int = field(default=0, init=False)
    kept: int = field(default=0, init=False)
    newest: VehicleState | None = field(default=None, init=False)
    stream: StateStream = field(default_factory=StateStream, init=False)

    def __post_init__(self) -> None:
        self.tracker = DeviationTracker(self.cfg.velocity_filter_s)
        self.last_request_s = self.plan.start_stamp_s  # a first plan's start

    @property
    def plan_end_s(self) -> float:
        """The end of the plan in force (the arrival judge's)."""
        return self.trajectory.end_stamp_s

    def _status(
        self, event: str, reason: str | None, stamp_s: float, **metrics: Any
    ) -> StatusEvent:
        ev = StatusEvent(event, self.mission.name, stamp_s, SOURCE, reason, metrics)
        self.events.append(ev)
        return ev

    def on_state(self, state: VehicleState, now_s: float) -> StatusEvent | None:
        """The node's ``_on_state`` up to its arrival judge, at clock ``now_s``: the
        ``replanning`` event of a request, or None. A non-finite state, or one its state
        stream refuses (the node's guard drops it), changes nothing."""
        if not state.is_finite():
            return None
        try:
            self.stream.admit(state, now_s)
        except InputError:
            return None
        self.newest = state
        plan = self.plan
        if not self.cfg.enabled or state.stamp_s < plan.start_stamp_s:
            return None  # one replan at a time: the last one has not taken over yet
        deviation = self.tracker.update(state, plan)
        if self.job is not None:
            return None  # the worker is solving
        end_s = plan.start_stamp_s + plan.horizon_s
        trigger = due_trigger(
            self.cfg, state.stamp_s, self.last_request_s, end_s, deviation.distance_m
        )
        if trigger is None:
            return None
        takeover = state.stamp_s + self.cfg.lead_s
        rest = remaining_mission(self.mission, end_s, takeover, self.cfg)
        if rest is None:
            rest = replace(self.mission, horizon_s=self.cfg.min_horizon_s)
        handover = handover_start(plan, takeover, self.tracker.latest, self.cfg)
        self.job = _Job(rest, trigger, handover, state.stamp_s)
        self.last_request_s = state.stamp_s
        self.requests += 1
        return self._status(
            "replanning",
            trigger.value,
            state.stamp_s,
            trigger=trigger.value,
            request_stamp_s=state.stamp_s,
            takeover_stamp_s=takeover,
            horizon_s=rest.horizon_s,
        )

    def solve(self) -> Replanned | StatusEvent:
        """The node's worker on the pending request (the sim paused): the plan published, or
        the ``replan_kept`` event."""
        job, self.job = self.job, None
        assert job is not None and self.newest is not None
        takeover = job.handover.takeover_s
        metrics = {
            "trigger": job.trigger.value,
            "request_stamp_s": job.request_stamp_s,
            "takeover_stamp_s": takeover,
        }
        result = _planner().plan(
            job.spec,
            self.newest,
            takeover,
            self.backend,
            start_flat=job.handover.flat,
            warm_start=self.plan,
        )
        now_s = self.newest.stamp_s
        solved = result.ok and result.trajectory is not None and result.plan is not None
        late = now_s > takeover - LATE_FRACTION_OF_TICK * self.control_period_s
        # the node's own rule; no obstacles arrive mid-flight in a campaign (cut is False), so
        # a replan is published or kept, never failed-and-held
        verdict = replan_verdict(solved=solved, cut=False, late=late, superseded=False)
        if verdict is not ReplanVerdict.PUBLISH or result.trajectory is None or result.plan is None:
            self.kept += 1
            reason = (
                result.reason or "no plan"
                if not solved
                else f"late: the vehicle was at t={now_s:.3f} s for a takeover at {takeover:.3f} s"
            )
            return self._status("replan_kept", reason, now_s, **metrics)
        traj = result.trajectory
        self.plan, self.trajectory = result.plan, traj
        self.tracker.reset()
        self._status("planned", None, now_s, replan=True, start_stamp_s=takeover, **metrics)
        return Replanned(traj, trajectory_as_received(traj))
