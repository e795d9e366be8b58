"""One planner session: the planner node's protocol, pure, for the node and the campaign alike.

A :class:`PlannerSession` holds what the planner knows of one vehicle (the newest state, the
plan in force, the extra obstacles, the replan schedule) and decides, for every event, what
the planner says and does. It is clock-injected (states carry the sim time; a wall clock is
passed in for the latency metrics only), never publishes, never waits and starts no thread.
The ``quad_planner`` node calls it under its lock and solves in its worker thread; the
campaign (:mod:`quad_campaign.replanning`) calls the same methods one after another while its
sim is paused. Both drive it the same way::

    session.accept(spec)                  # a mission request accepted      -> Reply
    session.on_obstacles(extra)           # /quad/obstacles                 -> Reply
    session.on_state(state, now_s)        # /quad/state (admitted, judged)  -> Reply
    work = session.take()                 # the next plan to make (None: nothing queued)
    solved = session.solve(work, cancel)  # the solve itself: no session state is touched
    answer = session.settle(solved, preempted=...)  # the verdict: publish, keep or hold
    answer = session.stop(answer.hold)    # a hold: the stopping plan (also unlocked)
    session.schedule_s()                  # what the status events announce (next_check_s)

A :class:`Reply` or :class:`Answer` lists the status events in the order they are sent; an
answer's trajectory is published before them (in lockstep the sim resumes on the event).

**One rule each, whatever the shell** (the node and the campaign had two copies that had
drifted apart):

* *late*: a replan is late when the newest state is past its takeover less half a control
  period (the planner's ``control_rate_hz``): the LQR must have the plan before it
  commands the takeover tick, at any control rate (the node's copy had a fixed 0.05 s,
  right only at 10 Hz). A solve polls the same rule (:meth:`late`) to give up early.
* *superseded*: a replan is kept when a newer plan came first or a newer request preempted
  it after its solver stopped polling (``preempted``, the shell's flag).
* *obstacles*: :func:`~quad_planner.replan.obstacle_response`; a cut plan's replan avoids the
  new obstacles or the mission fails and the vehicle holds on a stopping plan
  (:meth:`stop`), else on a hover reference at the measured position.
* *schedule*: the next periodic replan, else the arrival check at the plan's end, then each
  control period after it until ``reached`` or ``failed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from quad_msgs_py.admit import StateStream
from quad_msgs_py.ending import NOT_REACHED
from quad_msgs_py.mission import MissionSpec, Obstacle
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent, VehicleState
from quad_planner.parameters import PlannerParameters
from quad_planner.planner import FlatPlan, Planner, PlanResult, StartFlat
from quad_planner.protocol import ArrivalVerdict, choose_start, judge_arrival
from quad_planner.replan import (
    DeviationTracker,
    Handover,
    ObstacleResponse,
    Trigger,
    Verdict,
    due_trigger,
    first_violation,
    handover_start,
    hover_reference,
    next_periodic_s,
    obstacle_response,
    remaining_mission,
    replan_verdict,
    stopping_point,
)

__all__ = [
    "CHECK_SLACK_S",
    "SOURCE",
    "Active",
    "Answer",
    "Hold",
    "Job",
    "PlannerSession",
    "Reply",
    "Solved",
    "Work",
]

SOURCE = "planner"
#: a state this close before an announced check is at it [s] (the sim's gate counts a tick
#: this close as at it too: quad_sim.lockstep.DUE_TOLERANCE_S)
CHECK_SLACK_S = 1e-6
#: a replan is late this fraction of a control period before its takeover
LATE_FRACTION_OF_PERIOD = 0.5


@dataclass(frozen=True)
class Active:
    """The plan in force: its mission (with the extra obstacles it avoids), the planner's
    flat plan and the published trajectory."""

    spec: MissionSpec
    plan: FlatPlan
    trajectory: ReferenceTrajectory


@dataclass(frozen=True)
class Job:
    """One plan to make: a mission's first plan (``trigger`` None), a new mission mid-flight
    (``MISSION``, no handover yet) or a replan of the plan in force (with its handover)."""

    spec: MissionSpec
    trigger: Trigger | None = None
    handover: Handover | None = None
    request_stamp_s: float = 0.0
    request_wall_s: float = 0.0
    #: an obstacle replan: the plan in force is cut (no plan: hold, not keep)
    plan_cut: str | None = None
    #: obstacle replanning is off (``replan_obstacles: false``): no solve, the stopping plan
    stop_only: bool = False


@dataclass(frozen=True)
class Work:
    """A job taken for solving, with what the session knew when it was taken."""

    job: Job
    state: VehicleState | None
    active: Active | None
    start_stamp_s: float = 0.0
    start_flat: StartFlat | None = None
    from_reference: bool = False
    warm_start: FlatPlan | None = None
    #: sent before the solve (a new mission mid-flight is announced as a replan)
    events: tuple[StatusEvent, ...] = ()
    replan_metrics: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Solved:
    """A solve's result (None: nothing was solved) and when it began (wall clock)."""

    work: Work
    result: PlanResult | None
    wall0_s: float


@dataclass(frozen=True)
class Hold:
    """No plan avoids the obstacles: stop from the plan in force's reference at ``takeover_s``
    (the mission failed; ``reason`` says why, ``metrics`` go with the ``failed`` event)."""

    active: Active
    blocked: MissionSpec
    takeover_s: float
    state: VehicleState
    reason: str
    metrics: dict[str, Any]


@dataclass
class Reply:
    """What the shell does about an event: send ``events``, and with ``preempt`` make the
    running solve give up (the node's cancel flag; the campaign never solves meanwhile)."""

    events: list[StatusEvent] = field(default_factory=list)
    preempt: bool = False


@dataclass
class Answer:
    """The end of a job: publish ``trajectory`` (with ``markers`` of that mission, when
    given), then send ``events``; or, with ``hold``, make the stopping plan first."""

    events: list[StatusEvent] = field(default_factory=list)
    trajectory: ReferenceTrajectory | None = None
    markers: MissionSpec | None = None
    hold: Hold | None = None
    #: a first plan published: its result (the node prepares the next NLP structure from it)
    first_plan: PlanResult | None = None


class PlannerSession:
    """The planner's protocol for one vehicle (module docstring)."""

    def __init__(
        self,
        planner: Planner,
        settings: PlannerParameters,
        *,
        wall_clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.planner = planner
        self.settings = settings
        self.replan = settings.replan_config()
        #: the LQR's control period [s]: the late margin and the arrival checks follow it
        self.control_period_s = 1.0 / settings.control_rate_hz
        self.wall_clock = wall_clock
        self.tracker = DeviationTracker(self.replan.velocity_filter_s)
        self.stream = StateStream()
        self.state: VehicleState | None = None  # the newest state taken
        self.active: Active | None = None
        self.outcome_sent = True  # no mission in flight
        self.extra_obstacles: tuple[Obstacle, ...] = ()
        self.last_request_s = 0.0
        self.queued: Job | None = None
        self.busy = False  # a job is being solved
        # replans of this mission warm-start from the plan in force until extra obstacles
        # cut it: measured on the obstacle mission with a pop-up sphere, the warm start from
        # the plans round it ran into IPOPT's CPU limit (9-13 s) at every periodic replan,
        # while the polyline's regularised solve took 0.2-0.4 s (on the well, 20 seeds, the
        # warm start is what makes replans quick)
        self.warm_start_ok = True
        self.announced_s: float | None = None  # the schedule last announced
        self.passed_due_s: float | None = None  # an announced replan that did not come due
        self.requests = 0  # replan requests (``replanning`` events)
        self.kept = 0  # of them answered ``replan_kept``

    # --- status events ------------------------------------------------------------------
    @property
    def stamp_s(self) -> float:
        return 0.0 if self.state is None else self.state.stamp_s

    def _event(
        self, event: str, mission: str, reason: str | None = None, /, **metrics: Any
    ) -> StatusEvent:
        return StatusEvent(event, mission, self.stamp_s, SOURCE, reason, metrics)

    def announce(self) -> float | None:
        """The schedule a status event sent now carries (``next_check_s``), remembered as
        the one the sim's gate holds at."""
        self.announced_s = self.schedule_s()
        return self.announced_s

    def schedule_s(self) -> float | None:
        """The sim time this planner decides at next: the next periodic replan, else the
        arrival check (the first state at the plan's end, then each control period after it
        until ``reached`` or ``failed``); None: nothing.

        The node announces it for the sim's lockstep pause there: across processes the sim
        ran 60 ticks past the end of the well before the lagging node judged a state there,
        and the paper profile (no horizontal position feedback) drifted into the shaft wall
        meanwhile (4 of 10 seeds): the run's end, and so its terminal error, followed the
        node's lag."""
        if self.active is None or self.outcome_sent:
            return None
        plan = self.active.plan
        due = next_periodic_s(self.replan, self.last_request_s, plan.start_stamp_s + plan.horizon_s)
        if due is not None and due != self.passed_due_s:
            return due
        end_s = self.active.trajectory.end_stamp_s
        newest = -math.inf if self.state is None else self.state.stamp_s
        if newest < end_s - CHECK_SLACK_S:
            return end_s
        return newest + self.control_period_s

    def late(self, takeover_s: float, now_s: float) -> bool:
        """Whether a replan taking over at ``takeover_s`` can no longer be in force in time
        when the vehicle is at ``now_s`` (module docstring)."""
        margin = LATE_FRACTION_OF_PERIOD * self.control_period_s
        return now_s > takeover_s - margin

    # --- events ---------------------------------------------------------------------------
    def adopt(self, spec: MissionSpec, plan: FlatPlan, trajectory: ReferenceTrajectory) -> None:
        """``trajectory`` (of ``spec``, the planner's ``plan``) is in force from its start."""
        self.active = Active(spec, plan, trajectory)
        self.outcome_sent = False
        self.tracker.reset()
        self.last_request_s = trajectory.start_stamp_s

    @property
    def flying(self) -> bool:
        return self.active is not None and not self.outcome_sent

    def accept(self, spec: MissionSpec) -> Reply:
        """An accepted mission: its plan is queued, replacing any queued one; a running solve
        gives way. Mid-flight with replanning on it is a replan (trigger ``mission``). A
        ground start is refused with replanning on (the active plan is kept)."""
        if spec.start_on_ground and self.replan.enabled:
            reason = (
                "start_on_ground: expected replanning off (a replan does not know the "
                "take-off's held clock, quad_lqr/takeoff.py), got replan: true"
            )
            return Reply([self._event("failed", spec.name, reason)])
        self.extra_obstacles = ()  # the extra obstacles were the previous mission's
        self.warm_start_ok = True
        self.queued = Job(
            spec,
            Trigger.MISSION if self.flying and self.replan.enabled else None,
            request_stamp_s=self.stamp_s,
            request_wall_s=self.wall_clock(),
        )
        return Reply(preempt=True)

    def on_obstacles(self, extra: tuple[Obstacle, ...]) -> Reply:
        """The extra obstacles of the active mission (each list replaces the last): whatever
        the periodic-replan setting, an obstacle across the plan is never flown into."""
        self.extra_obstacles = extra
        active, state = self.active, self.state
        name = active.spec.name if active is not None else ""
        reply = Reply([self._event("info", name, f"{len(extra)} extra obstacles")])
        if not self.flying or active is None or state is None:
            return reply
        spec, plan = active.spec, active.plan
        inflation = self.planner.vehicle.collision_radius_m + spec.safety_margin_m
        hit = first_violation(plan, state.stamp_s, extra, inflation)
        response = obstacle_response(self.replan, cut=hit is not None)
        if hit is None:
            reply.events.append(
                self._event("info", spec.name, "the rest of the plan clears the new obstacles")
            )
            return reply
        stop_only = response is ObstacleResponse.STOP
        more = self._request(Trigger.OBSTACLES, state, active, hit.describe(), stop_only)
        reply.events += more.events
        reply.preempt = more.preempt
        return reply

    def on_state(self, state: VehicleState, now_s: float) -> Reply:
        """A state from ``/quad/state`` at clock ``now_s``: admitted by the state stream
        (:class:`~quad_msgs_py.guard.InputError` when refused; a non-finite one is dropped),
        then the replan triggers and the arrival judge."""
        if not state.is_finite():
            return Reply()
        self.stream.admit(state, now_s)
        self.state = state
        active = self.active
        if active is None or self.outcome_sent:
            return Reply()
        reply = self._check_triggers(state, active) if self.replan.enabled else Reply()
        reply.events += self._judge_arrival(state, active)
        return reply

    def _judge_arrival(self, state: VehicleState, active: Active) -> list[StatusEvent]:
        spec, end_s = active.spec, active.trajectory.end_stamp_s
        arrival = judge_arrival(
            state,
            spec.goal_w_m,
            spec.tolerance_m,
            end_s,
            reached_speed_mps=self.settings.reached_speed_mps,
            not_reached_after_s=self.settings.not_reached_after_s,
        )
        if arrival is None:
            announced = self.announced_s
            if (
                announced is not None
                and state.stamp_s >= announced - CHECK_SLACK_S
                and state.stamp_s >= end_s - CHECK_SLACK_S
            ):
                # judged at the announced check, not arrived yet: the sim may go on a tick
                return [
                    self._event("info", spec.name, f"not arrived yet at t={state.stamp_s:.3f} s")
                ]
            return []
        self.outcome_sent = True
        if arrival.verdict is ArrivalVerdict.REACHED:
            return [
                self._event(
                    "reached",
                    spec.name,
                    terminal_error_m=arrival.error_m,
                    speed_mps=arrival.speed_mps,
                    late_s=arrival.late_s,
                    pos_w_m=state.pos_w_m.tolist(),
                )
            ]
        return [
            self._event(
                "failed",
                spec.name,
                f"{NOT_REACHED}: {arrival.missed()}",
                terminal_error_m=arrival.error_m,
            )
        ]

    def _check_triggers(self, state: VehicleState, active: Active) -> Reply:
        plan = active.plan
        if state.stamp_s < plan.start_stamp_s:
            return Reply()  # one replan at a time: the last one has not taken over yet
        deviation = self.tracker.update(state, plan)
        if self.busy or self.queued is not None:
            return Reply()  # a re-sent state asks again once the worker is free
        end_s = plan.start_stamp_s + plan.horizon_s
        trigger = due_trigger(
            self.replan, state.stamp_s, self.last_request_s, end_s, deviation.distance_m
        )
        if trigger is not None:
            return self._request(trigger, state, active)
        announced = self.announced_s
        if (
            announced is not None
            and state.stamp_s >= announced - CHECK_SLACK_S
            and announced < end_s - CHECK_SLACK_S  # not the arrival check (_judge_arrival's)
        ):
            # the announced replan did not come due after all (next_periodic_s and
            # due_trigger agree, so this is a safety net): the sim waits there for our word
            self.passed_due_s = announced
            text = f"no replan due at t={state.stamp_s:.3f} s after all"
            return Reply([self._event("info", active.spec.name, text)])
        return Reply()

    def _request(
        self,
        trigger: Trigger,
        state: VehicleState,
        active: Active,
        cut: str | None = None,
        stop_only: bool = False,
    ) -> Reply:
        """Queue a replan of the plan in force decided at ``state``; its ``replanning``."""
        if self.queued is not None and self.queued.handover is None:
            return Reply()  # a new mission is about to be planned: it replaces this plan anyway
        takeover = state.stamp_s + self.replan.lead_s
        deviation = self.tracker.latest
        spec, plan, extra = active.spec, active.plan, self.extra_obstacles
        full = replace(spec, obstacles=spec.obstacles + extra) if extra else spec
        end_s = plan.start_stamp_s + plan.horizon_s
        rest = remaining_mission(full, end_s, takeover, self.replan)
        if rest is None:
            rest = replace(full, horizon_s=self.replan.min_horizon_s)
        handover = handover_start(plan, takeover, deviation, self.replan)
        self.last_request_s = state.stamp_s
        # a replan under way does not know the new obstacles: it gives way
        preempt = cut is not None and self.busy
        self.queued = Job(
            rest,
            trigger,
            handover,
            state.stamp_s,
            self.wall_clock(),
            plan_cut=cut,
            stop_only=stop_only,
        )
        self.requests += 1
        reason = (
            trigger.value
            + (f": {cut}" if cut else "")
            + (
                "; obstacle replanning is off (replan_obstacles false): stopping"
                if stop_only
                else ""
            )
        )
        event = self._event(
            "replanning",
            spec.name,
            reason,
            trigger=trigger.value,
            **({"stop_only": True} if stop_only else {}),
            request_stamp_s=state.stamp_s,
            takeover_stamp_s=takeover,
            horizon_s=rest.horizon_s,
            deviation_m=0.0 if deviation is None else deviation.distance_m,
            correction_m=float(np.linalg.norm(handover.correction_pos_m)),
            correction_mps=float(np.linalg.norm(handover.correction_vel_mps)),
        )
        return Reply([event], preempt)

    # --- the worker's side ---------------------------------------------------------------------
    def take(self) -> Work | None:
        """The queued job, taken for solving (the session is busy until :meth:`settle`)."""
        job, self.queued = self.queued, None
        if job is None:
            return None
        self.busy = True
        state, active = self.state, self.active
        if job.handover is not None or state is None:
            warm = (
                active.plan
                if active is not None
                and self.warm_start_ok
                and job.trigger is not Trigger.OBSTACLES
                else None
            )
            return Work(job, state, active, warm_start=warm)
        start = choose_start(
            state,
            None if active is None else active.plan,
            start_delay_s=self.settings.start_delay_s,
            replan_from_reference_m=self.settings.replan_from_reference_m,
            gravity_mps2=self.planner.vehicle.gravity_mps2,
        )
        if job.trigger is not Trigger.MISSION or active is None:
            return Work(job, state, active, start.stamp_s, start.flat, start.from_reference)
        # a new mission mid-flight: hand over from the reference, corrected and bounded
        handover = handover_start(active.plan, start.stamp_s, self.tracker.latest, self.replan)
        metrics: dict[str, Any] = {
            "trigger": job.trigger.value,
            "request_stamp_s": job.request_stamp_s,
            "takeover_stamp_s": handover.takeover_s,
        }
        announce = self._event(
            "replanning",
            job.spec.name,
            job.trigger.value,
            **metrics,
            correction_m=float(np.linalg.norm(handover.correction_pos_m)),
            correction_mps=float(np.linalg.norm(handover.correction_vel_mps)),
        )
        return Work(
            job,
            state,
            active,
            start.stamp_s,
            handover.flat,
            True,
            events=(announce,),
            replan_metrics={**metrics, "replan": True},
        )

    def solve(self, work: Work, cancel: Callable[[], bool] | None = None) -> Solved:
        """Make the plan of ``work`` (reads only ``work`` and the planner: the node runs it
        outside its lock). ``cancel`` is polled once per solver iteration."""
        wall0 = self.wall_clock()
        job = work.job
        if work.state is None or job.stop_only:
            return Solved(work, None, wall0)
        if job.handover is None:  # a mission's plan
            result = self.planner.plan(
                job.spec,
                work.state,
                work.start_stamp_s,
                self.settings.backend,
                start_flat=work.start_flat,
                cancel=cancel,
            )
            return Solved(work, result, wall0)
        result = self.planner.plan(
            job.spec,
            work.state,
            job.handover.takeover_s,
            self.settings.backend,
            start_flat=job.handover.flat,
            warm_start=work.warm_start,
            cancel=cancel,
        )
        return Solved(work, result, wall0)

    def release(self) -> None:
        """The job taken was given up (its solve raised): the next one may be taken."""
        self.busy = False

    def settle(self, solved: Solved, *, preempted: bool = False) -> Answer:
        """The verdict on a solve (``preempted``: a newer request asked the solve to give way)."""
        self.busy = False
        work = solved.work
        if work.job.handover is None:
            return self._settle_mission(solved)
        return self._settle_replan(solved, preempted)

    def _settle_mission(self, solved: Solved) -> Answer:
        work, result = solved.work, solved.result
        spec = work.job.spec
        if work.state is None or result is None:
            return Answer(
                [self._event("failed", spec.name, "no vehicle state on /quad/state to plan from")]
            )
        if not result.ok or result.trajectory is None or result.plan is None:
            reason = result.reason or "no plan"
            return Answer([self._event("failed", spec.name, reason, **result.metrics())])
        traj = result.trajectory
        self.adopt(spec, result.plan, traj)
        planned = self._event(
            "planned",
            spec.name,
            **result.metrics(),
            wall_time_s=self.wall_clock() - solved.wall0_s,
            start_stamp_s=work.start_stamp_s,
            from_reference=work.from_reference,
            **work.replan_metrics,
        )
        return Answer([planned], traj, spec, first_plan=result)

    def _settle_replan(self, solved: Solved, preempted: bool) -> Answer:
        work, result, job = solved.work, solved.result, solved.work.job
        active = work.active
        assert job.handover is not None and job.trigger is not None and active is not None
        assert work.state is not None
        spec = active.spec
        takeover = job.handover.takeover_s
        latency = self.wall_clock() - job.request_wall_s
        if job.trigger is Trigger.OBSTACLES:
            self.warm_start_ok = False
        if result is None:  # stop only: obstacle replanning is off
            reason = (
                f"{job.plan_cut}, and obstacle replanning is off (replan_obstacles false); "
                "holding: "
            )
            metrics: dict[str, Any] = {
                "trigger": job.trigger.value,
                "request_stamp_s": job.request_stamp_s,
                "takeover_stamp_s": takeover,
                "latency_wall_s": latency,
            }
            return self._hold(active, job.spec, takeover, reason, metrics)
        metrics = {
            "trigger": job.trigger.value,
            "request_stamp_s": job.request_stamp_s,
            "takeover_stamp_s": takeover,
            "latency_wall_s": latency,
            "warm_start": work.warm_start is not None,
        }
        now_s = self.stamp_s
        # a newer plan came first, or a newer request (new obstacles, a new mission)
        # preempted this one after its solver had stopped polling: it is out of date
        superseded = self.active is not active or preempted
        solved_ok = result.ok and result.trajectory is not None and result.plan is not None
        # the LQR must have it before it commands the takeover tick (realtime: a slow solve)
        late = self.late(takeover, now_s)
        verdict = replan_verdict(
            solved=solved_ok, cut=job.plan_cut is not None, late=late, superseded=superseded
        )
        reason = result.reason or "no plan"
        if reason.startswith("preempted") and not preempted:
            reason = f"late: given up at t={now_s:.3f} s for a takeover at {takeover:.3f} s"
        elif solved_ok and late:
            reason = f"late: the vehicle was at t={now_s:.3f} s for a takeover at {takeover:.3f} s"
        if verdict is Verdict.KEEP:
            self.kept += 1
            if superseded:  # a new mission's plan came first
                text = "superseded by a newer plan or request"
                return Answer([self._event("replan_kept", spec.name, text, **metrics)])
            kept = self._event("replan_kept", spec.name, reason, **result.metrics(), **metrics)
            return Answer([kept])
        if verdict is Verdict.FAIL_AND_HOLD:
            text = f"{job.plan_cut}, and no plan avoids it: {reason}; holding: "
            return self._hold(active, job.spec, takeover, text, {**result.metrics(), **metrics})
        traj = result.trajectory
        assert traj is not None and result.plan is not None
        self.active = Active(replace(spec, obstacles=job.spec.obstacles), result.plan, traj)
        self.tracker.reset()
        planned = self._event(
            "planned",
            spec.name,
            **result.metrics(),
            wall_time_s=self.wall_clock() - solved.wall0_s,
            start_stamp_s=takeover,
            from_reference=True,
            replan=True,
            late_s=max(0.0, now_s - takeover) if late else 0.0,
            **metrics,
        )
        return Answer([planned], traj, job.spec)

    def _hold(
        self,
        active: Active,
        blocked: MissionSpec,
        takeover_s: float,
        reason: str,
        metrics: dict[str, Any],
    ) -> Answer:
        self.outcome_sent = True  # the mission has ended (failed)
        assert self.state is not None
        return Answer(hold=Hold(active, blocked, takeover_s, self.state, reason, metrics))

    def stop(self, hold: Hold) -> Answer:
        """No plan avoids the new obstacles: stop where the reference is at the takeover and
        hover there; if even that stopping plan cannot be made (the vehicle is already too
        close to the obstacle to stop clear of it), hover where the vehicle is from the next
        tick. Reads only ``hold`` and the planner (outside the node's lock); the plan is
        published before the ``failed`` event (in lockstep the sim resumes on it)."""
        spec, state, takeover_s = hold.active.spec, hold.state, hold.takeover_s
        ref = hold.active.plan.start_at(takeover_s)
        here, there, horizon_s = stopping_point(ref)
        stop = replace(
            hold.blocked,
            name=spec.name,
            goal_w_m=(float(there[0]), float(there[1]), float(there[2])),
            horizon_s=horizon_s,
        )
        # closed form first (quad_planner.stopping: the NLP of the mission's form failed
        # 9-15 of 176 stops of a sweep, each after 3 x 300 iterations), the NLP second
        result = self.planner.stop(stop, ref, takeover_s)
        if not result.ok:
            result = self.planner.plan(
                stop, state, takeover_s, self.settings.backend, start_flat=ref
            )
        if result.ok and result.trajectory is not None:
            traj = result.trajectory
            described = (
                f"a stopping plan from {np.round(here, 3).tolist()} to hover at "
                f"{np.round(there, 3).tolist()}"
            )
        else:
            start = state.stamp_s + self.settings.start_delay_s
            traj = hover_reference(
                state.pos_w_m,
                float(state.euler_rad[2]),
                start,
                mission=spec.name,
                gravity_mps2=self.planner.vehicle.gravity_mps2,
            )
            described = (
                f"no stopping plan ({result.reason}): hovering at the measured position "
                f"{np.round(state.pos_w_m, 3).tolist()} from t={start:.3f} s"
            )
        failed = self._event("failed", spec.name, hold.reason + described, **hold.metrics)
        return Answer([failed], traj)
