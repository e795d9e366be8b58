"""The planner node: missions in, checked optimal trajectories out (thin rclpy shell).

Subscribes ``/quad/mission`` (std_msgs/String, YAML; the planner is its only subscriber) and
``/quad/state``; publishes ``/quad/trajectory`` (transient_local), ``/quad/planned_path``,
``/quad/markers``, the text of each accepted request on ``/quad/mission/accepted`` (latched,
for the sim and the recorder) and status events on ``/quad/status``. Every request is
answered exactly once, ``accepted`` or ``rejected``, naming it by text and digest
(:mod:`quad_msgs_py.requests`). Planning runs in a worker thread so the node's other callbacks
(state, reached detection) keep running; one plan at a time, and a mission that arrives while
planning replaces any queued one and preempts the running solve (the solver polls a flag once
per iteration; the preempted request is answered ``failed``, preempted). A rejected or failed
request leaves the current plan in force.

Start of a plan: ``start_stamp_s`` = stamp of the latest state + ``start_delay_s``. With an
active plan that the vehicle tracks within ``replan_from_reference_m``, the new plan starts
from that plan's reference at the start time (its full flat state, so the reference is
continuous and the LQR switches without a jump); otherwise from the measured state
predicted to the start time (:func:`quad_planner.planner.predict_start`; in hover that is
the measured state itself). These decisions, and the reached check, are
:mod:`quad_planner.protocol` (pure, tested without DDS).

**The node is wiring.** What the planner decides on each event (the schedule, the triggers,
the keep/publish verdict, the superseded and late checks, the hold) is one
:class:`quad_planner.session.PlannerSession`, the campaign's too: each callback converts its
message, calls the session under the node's lock and publishes the reply; the worker thread
takes the session's queued job, solves it outside the lock and publishes the answer.

**Replanning** (``replan`` true; :mod:`quad_planner.replan`, the paper's dual loop): on each
state of a flight the node checks the triggers (periodic, deviation), on ``/quad/obstacles``
the rest of the plan against the new obstacles, and a new mission mid-flight is a replan
too. A replan is announced ``replanning`` (its trigger, request and takeover stamps), solved
warm-started from the plan in force, from that plan's reference at the takeover plus a
bounded correction, and published as a trajectory starting at the takeover, with a
``planned`` event naming the trigger. A replan that fails or would take over too late is
answered ``replan_kept`` and the plan in force stays (late: the newest state is past the
takeover less half a control period, of ``control_rate_hz``, by default the LQR's
``rate_hz``); an obstacle that cuts the plan in force and leaves no plan is ``failed``
(with the reason) and the vehicle is sent to hover where its reference stops (a stopping
plan, else a hover at the measured position).
Accepted obstacle lists are re-published on ``/quad/obstacles/accepted`` for the sim and
the recorder. In lockstep the sim holds on ``replanning`` until the trajectory or a
``replan_kept``/``failed`` comes, as for a first plan, so a replan never depends on wall
time; the takeover is fixed in sim time (request stamp + ``replan_lead_s``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import MarkerArray

from quad_msgs_py import convert, requests, topics
from quad_msgs_py.cdr import odometry_view
from quad_msgs_py.errors import MissionError, QuadError
from quad_msgs_py.guard import InputError
from quad_msgs_py.mission import (
    MissionSpec,
    load_catalog,
    parse_mission,
    parse_obstacles,
)
from quad_msgs_py.node import run_node
from quad_msgs_py.settings import from_mapping
from quad_msgs_py.shell import GuardedNode
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent, VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.config import load_planner_config
from quad_planner.geometry import inflate
from quad_planner.nlp import NlpKey, import_scipy
from quad_planner.parameters import PlannerParameters, load_planner_parameters
from quad_planner.planner import Planner, PlanResult
from quad_planner.session import PlannerSession, Reply, Work

__all__ = [
    "ROUND_S",
    "STATE_WAIT_S",
    "WORKER_JOIN_S",
    "PlannerNode",
    "main",
]


STATE_WAIT_S = 10.0
#: shortest wall time between two executor rounds [s] (quad_msgs_py.node.run_node): the
#: drained state subscription then takes a lockstep burst per round, not one state
ROUND_S = 0.005
#: the contract's state QoS with room for a whole flight's states (50 Hz x 200 s)
STATE_QOS = QoSProfile(
    history=convert.QOS_STREAM.history,
    depth=10_000,
    reliability=convert.QOS_STREAM.reliability,
    durability=convert.QOS_STREAM.durability,
)
#: how long publishing a plan waits for its readers' acknowledgements at most [s]
PLAN_ACK_WAIT_S = 0.5
#: how long stopping waits for a plan under way [s] (the orchestrator sends SIGTERM after 5 s)
WORKER_JOIN_S = 3.0


class PlannerNode(GuardedNode):
    """ROS 2 shell around :class:`quad_planner.session.PlannerSession`: each callback
    converts, calls the session under the node's lock and publishes what it returns; the
    worker thread solves what the session queues."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_planner", source="planner", unthrottled=(topics.MISSION,), **kwargs)
        self.settings = self._declare_parameters()
        self.path_dt_s = self.settings.path_dt_s
        self.prepare_mission = self.settings.prepare_mission
        self.vehicle = load_vehicle(self.settings.vehicle_file or None)
        self.catalog = load_catalog()
        planner_config = load_planner_config(self.settings.planner_config or None, self.vehicle)
        if not self.settings.time_limits:
            planner_config = planner_config.without_time_limits()
        self.planner = Planner(self.vehicle, planner_config)
        self.session = PlannerSession(self.planner, self.settings)
        self.replan = self.session.replan

        # the session is used under this lock, from the executor's callbacks and the worker
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        # status events go out one at a time (the executor's and the worker's), so that the
        # schedule each carries (next_check_s) reaches the sim in the order it was decided
        self._status_lock = threading.Lock()
        self._stop = False
        # set by a newer request (and by stopping): the running solve gives up at its next
        # iteration (Planner.plan's cancel)
        self._preempt = threading.Event()

        self.traj_pub = self.create_publisher(
            MultiDOFJointTrajectory, topics.TRAJECTORY, convert.QOS_LATCHED
        )
        self.path_pub = self.create_publisher(Path, topics.PLANNED_PATH, convert.QOS_LATCHED)
        self.marker_pub = self.create_publisher(MarkerArray, topics.MARKERS, convert.QOS_LATCHED)
        self.accepted_pub = self.create_publisher(
            String, topics.MISSION_ACCEPTED, convert.TOPIC_QOS[topics.MISSION_ACCEPTED]
        )
        self._ledger = requests.RequestLedger()
        # two parameters: rclpy passes the message info too (rclpy's stubs say one)
        on_mission: Callable[..., None] = self._on_mission
        self.create_subscription(String, topics.MISSION, on_mission, convert.QOS_EVENTS)
        # A deep queue: behind a fast lockstep flight this wait-set executor lags the stream,
        # and a KEEP_LAST 200 queue then drops states, so 'reached' came at whichever state
        # survived (25.56 s instead of 25.1 s: a run no longer equal to its in-process twin)
        # Drained (quad_msgs_py.shell): the planner takes its state backlog itself, with its
        # clock brought up to the newest /clock before each state (_clock_caught_up)
        # Raw: each state unpacked in place (quad_msgs_py.cdr.odometry_view: the same numbers
        # at a tenth of rclpy's deserialisation)
        self.create_subscription(
            Odometry,
            topics.STATE,
            self._on_state_cdr,
            STATE_QOS,
            raw=True,
            drain=True,
            drain_while=self._clock_caught_up,
        )
        self.obstacles_pub = self.create_publisher(
            String, topics.OBSTACLES_ACCEPTED, convert.TOPIC_QOS[topics.OBSTACLES_ACCEPTED]
        )
        self.create_subscription(
            String, topics.OBSTACLES, self._on_obstacles, convert.TOPIC_QOS[topics.OBSTACLES]
        )
        self._worker = threading.Thread(target=self._work, name="planner", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"planner ready: backend {self.settings.backend}, tilt disc "
            f"{self.planner.config.tilt_disc_radius_deg:.1f} deg, "
            f"start delay {self.settings.start_delay_s} s, "
            f"control {self.settings.control_rate_hz:g} Hz, "
            "replanning "
            + (
                f"on (period {self.replan.period_s:g} s, deviation {self.replan.deviation_m:g} m, "
                f"obstacles {self.replan.obstacles}, lead {self.replan.lead_s:g} s)"
                if self.replan.enabled
                else "off"
            )
        )

    def _declare_parameters(self) -> PlannerParameters:
        """Every field of :class:`PlannerParameters` a ROS parameter, its default the
        configuration's; the section built again from what the node got (checked)."""
        raw: dict[str, Any] = {}
        for name, default in vars(load_planner_parameters()).items():
            # numbers take ints or floats (``-p control_rate_hz:=50``); checked below
            dynamic = isinstance(default, int | float) and not isinstance(default, bool)
            descriptor = ParameterDescriptor(dynamic_typing=dynamic)
            raw[name] = self.declare_parameter(name, default, descriptor).value
        return from_mapping(PlannerParameters, raw, "ROS parameters")

    # --- callbacks ----------------------------------------------------------------------
    def _status(self, event: str, mission: str, reason: Any = None, **metrics: Any) -> None:
        if self._stop:
            return
        with self._status_lock:
            with self._lock:
                stamp = self.session.stamp_s
                metrics = {**metrics, "next_check_s": self.session.announce()}
            status = StatusEvent(event, mission, stamp, "planner", reason, metrics)
            self.publish_status(status)
        text = f"{event} {mission}: {reason or ''}".strip()
        # rclpy forbids one call site logging at two severities: one call per severity
        if event in ("rejected", "failed"):
            self.get_logger().warning(text)
        elif event in ("planned", "replanning"):
            self.get_logger().info(f"{text} {metrics}")
        else:
            self.get_logger().info(text)

    def _send(self, events: Iterable[StatusEvent]) -> None:
        """The session's events, each stamped and scheduled as it goes out."""
        for e in events:
            self._status(e.event, e.mission, e.reason, **e.metrics)

    def _on_mission(self, msg: String, info: Any) -> None:
        """One request, one answer (``info``: rclpy's message info, for :mod:`requests`)."""
        request = requests.request_fields(msg.data)
        key = requests.sample_key(info, request["request_sha256"])
        with self._lock:
            first = self._ledger.first_time(key)
        if not first:
            self.get_logger().warning(
                f"request {request['request_sha256']} delivered again: already answered"
            )
            return
        try:
            spec = parse_mission(
                msg.data, self.catalog, clearance_m=self.vehicle.collision_radius_m
            )
        except MissionError as exc:
            self._status("rejected", "", str(exc), **request)
            return
        self.accepted_pub.publish(convert.mission_to_msg(msg.data))
        self._status(
            "accepted",
            spec.name,
            goal=list(spec.goal_w_m),
            horizon_s=spec.horizon_s,
            **request,
        )
        with self._wake:
            self._reply(self.session.accept(spec))
            self._wake.notify()

    def _reply(self, reply: Reply) -> list[StatusEvent]:
        """Act on the session's reply (under the lock); the events to send after it."""
        if reply.preempt:
            self._preempt.set()
        if self.session.queued is not None:
            self._wake.notify()
        return reply.events

    def _on_obstacles(self, msg: String) -> None:
        """The extra obstacles of the active mission (each message replaces the last)."""
        try:
            extra = parse_obstacles(msg.data)
        except MissionError as exc:
            raise InputError(str(exc)) from None
        self.obstacles_pub.publish(String(data=msg.data))
        with self._wake:
            events = self._reply(self.session.on_obstacles(extra))
        self._send(events)

    def _clock_caught_up(self) -> bool:
        """Before each state taken from the backlog, the node's clock from the newest /clock
        waiting (rclpy's time source takes it only in the executor's own rounds): a state
        drained ahead of an untaken /clock would be refused as more than 1 s in the future
        (seen: a 'reached' missed on the obstacle)."""
        source = self._time_source
        sub = getattr(source, "_clock_sub", None)
        if sub is not None:
            try:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, False)
                if got is not None:
                    source.clock_callback(got[0])
            except Exception as exc:  # a hostile /clock: reported as rclpy's round would
                self.guard.handle(topics.CLOCK, exc)
        return True

    def _on_state_cdr(self, data: bytes) -> None:
        self._on_state(odometry_view(data))  # not an Odometry's: ValueError, to the guard

    def _on_state(self, msg: Any) -> None:
        state = convert.state_from_msg(msg)
        now_s = self.get_clock().now().nanoseconds * 1e-9
        with self._wake:
            first = self.session.state is None
            reply = self.session.on_state(state, now_s)
            resynced = self.session.stream.resynced if state.is_finite() else None
            if first and self.session.state is not None:
                self._wake.notify()  # a plan may be waiting for its first state
            events = self._reply(reply)
        if resynced is not None:
            self.get_logger().warning(
                f"{topics.STATE}: following a new state stream at {resynced[1]:.3f} s "
                f"(the newest state before was stamped {resynced[0]:.3f} s)"
            )
        self._send(events)

    # --- planning worker ------------------------------------------------------------------
    def _prepare(self) -> None:
        """Plan ``prepare_mission`` once from hover at the origin and discard the plan: what
        stays is the planner's NLP structure cache, so the real request only solves."""
        try:
            spec = parse_mission(
                self.prepare_mission, self.catalog, clearance_m=self.vehicle.collision_radius_m
            )
            wall0 = time.perf_counter()
            self.planner.plan(spec, VehicleState.hover(), 0.0, self.settings.backend)
            self.get_logger().info(
                f"prepared {spec.name!r}: NLP structure built in "
                f"{time.perf_counter() - wall0:.2f} s"
            )
        except (MissionError, QuadError) as exc:
            self.get_logger().warning(f"prepare_mission not prepared: {exc}")

    def _take(self) -> Work | None:
        """The next job (None: stopping), once a state has come (a mission can arrive before
        the first state: it waits for one, briefly)."""
        with self._wake:
            while self.session.queued is None and not self._stop:
                self._wake.wait()
            deadline = time.monotonic() + STATE_WAIT_S
            while self.session.state is None and not self._stop and time.monotonic() < deadline:
                self._wake.wait(timeout=0.1)
            if self._stop:
                return None
            self._preempt.clear()
            return self.session.take()

    def _work(self) -> None:
        if self.prepare_mission.strip():
            self._prepare()
        while (work := self._take()) is not None:
            try:
                self._make(work)
            except QuadError as exc:
                self._release()
                self._status("failed", work.job.spec.name, str(exc))
            except Exception as exc:  # a bug in one plan must not kill the node
                self._release()
                name = work.job.spec.name
                self.get_logger().error(f"planning {name} raised {type(exc).__name__}: {exc}")
                self._status("failed", name, f"internal error: {type(exc).__name__}: {exc}")

    def _release(self) -> None:
        """A job that raised: the session takes the next one."""
        with self._lock:
            self.session.release()

    def _make(self, work: Work) -> None:
        """Solve ``work`` outside the lock, judge it under it, publish what the session says."""
        self._send(work.events)
        job = work.job
        takeover = job.handover.takeover_s if job.handover is not None else None

        def cancel() -> bool:
            if self._preempt.is_set():
                return True
            if takeover is None or job.plan_cut is not None:
                return False
            # polled by the solver, so that a slow solve gives up instead of holding the
            # planner (realtime: IPOPT ran 10 s into its iteration limit round a pop-up
            # sphere, the node starved of the GIL meanwhile). In lockstep the sim holds while
            # the replan is solved and the states stop before the takeover, so a run does not
            # depend on wall time. (The node's ROS clock is not used: in a `quad run`
            # lockstep flight it read 51.4 s while the states taken were at 9.8 s.)
            with self._lock:
                return self.session.late(takeover, self.session.stamp_s)

        solved = self.session.solve(work, cancel)
        if self._stop:  # stopped while solving: the node is going away
            return
        with self._lock:
            answer = self.session.settle(solved, preempted=self._preempt.is_set())
        if answer.hold is not None:
            answer = self.session.stop(answer.hold)
        first = answer.first_plan
        if first is not None and self.replan.enabled and self.replan.obstacles:
            # before publishing: the sim holds for a first plan, so this costs wall time
            # only; built after it, the flight ran on without replans meanwhile (the
            # triggers wait for an idle worker) and a lockstep run depended on wall time
            # (the paper well, seed 0: into the shaft wall instead of 0.128 m)
            self._prepare_popup(job.spec, first)
        if answer.trajectory is not None:
            self._publish_trajectory(answer.trajectory)
            self.path_pub.publish(convert.path_to_msg(answer.trajectory, self.path_dt_s))
        if answer.markers is not None:
            self.marker_pub.publish(convert.markers_to_msg(answer.markers))
        self._send(answer.events)
        if first is not None and self.replan.obstacles and not self.replan.enabled:
            # obstacle replans only (the default): built after the plan is out, in the worker's
            # idle time, since without periodic triggers nothing waits on the worker meanwhile
            # (an obstacle report queues its replan; in lockstep the sim pauses on its
            # 'replanning'), and the first plan of every run does not wait for it
            self._prepare_popup(job.spec, first)

    def _publish_trajectory(self, traj: ReferenceTrajectory) -> None:
        """Publish a plan as its CDR bytes (quad_msgs_py.wire: 1-2 ms where filling the
        rclpy message took 0.2-0.5 s), then wait until every reader has it (at most
        ``PLAN_ACK_WAIT_S``), so that the ``planned`` event that follows does not overtake
        it: a large plan goes out in fragments, and a reader that acts on ``planned`` found
        no plan yet (tests/planner/test_node.py). In the worker thread: no callback waits."""
        self.traj_pub.publish(convert.trajectory_to_cdr(traj))
        self.traj_pub.wait_for_all_acked(Duration(seconds=PLAN_ACK_WAIT_S))

    def _prepare_popup(self, spec: MissionSpec, result: PlanResult) -> None:
        """Build the NLP structure of this mission with one sphere more, so that a pop-up
        obstacle's replan only solves. Realtime (quad serve, loaded 2-core machine), the
        first replan round a pop-up sphere took 3.4 s from request to plan, 0.32 s of it
        IPOPT: the rest built the structure, and the vehicle touched the sphere meanwhile.
        Lockstep runs are unchanged (the sim holds while a replan is solved)."""
        n_spheres, n_cylinders, n_shafts = inflate(spec.obstacles, 0.0).signature
        key = NlpKey(
            str(result.basis),
            int(result.order),
            n_spheres + 1,
            n_cylinders,
            n_shafts,
            spec.end_at_rest,
            geofence=False,  # a pop-up in the open; near the geofence it is built on use
        )
        wall0 = time.perf_counter()
        self.planner.problem(key)
        self.get_logger().info(
            f"prepared {spec.name!r} with one more sphere: NLP structure in "
            f"{time.perf_counter() - wall0:.2f} s"
        )

    def destroy_node(self) -> None:
        with self._wake:
            self._stop = True
            self._preempt.set()
            self._wake.notify()
        # a plan under way finishes (it publishes nothing once stopped); an endless one is
        # left to the process exit (quad_msgs_py.node.run_node)
        self._worker.join(timeout=WORKER_JOIN_S)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # One thread: the callbacks are short (planning runs in the node's own worker thread),
    # and rclpy's MultiThreadedExecutor cost 0.84 CPU-s/s (this one 0.10) in an idle quad
    # serve, for the 50 Hz state stream alone.
    # scipy (0.4 CPU-s) imports while the node waits for the recorder (quad_planner.nlp)
    threading.Thread(target=import_scipy, name="import-scipy", daemon=True).start()
    return run_node(PlannerNode, name="quad_planner", args=args, round_s=ROUND_S)


if __name__ == "__main__":
    raise SystemExit(main())
