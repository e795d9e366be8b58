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
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import QoSProfile
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from quad_msgs_py import convert, requests, topics
from quad_msgs_py.admit import StateStream
from quad_msgs_py.errors import MissionError, QuadError
from quad_msgs_py.mission import Cylinder, MissionSpec, Shaft, Sphere, load_catalog, parse_mission
from quad_msgs_py.node import run_node
from quad_msgs_py.shell import GuardedNode
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent, VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.config import load_node_defaults, load_planner_config
from quad_planner.planner import FlatPlan, Planner, PlanResult
from quad_planner.protocol import Outcome, choose_start, judge_arrival

__all__ = [
    "NODE_DEFAULTS",
    "STATE_WAIT_S",
    "WORKER_JOIN_S",
    "PlannerNode",
    "main",
]


STATE_WAIT_S = 10.0
#: the contract's state QoS with room for a whole flight's states (50 Hz x 200 s)
STATE_QOS = QoSProfile(
    history=convert.QOS_STREAM.history,
    depth=10_000,
    reliability=convert.QOS_STREAM.reliability,
    durability=convert.QOS_STREAM.durability,
)
#: how long stopping waits for a plan under way [s] (the orchestrator sends SIGTERM after 5 s)
WORKER_JOIN_S = 3.0
NODE_DEFAULTS: dict[str, Any] = {
    "start_delay_s": 0.1,  # one control period: the sim holds time while we plan (lockstep)
    "backend": "ipopt",
    "replan_from_reference_m": 0.3,
    "reached_speed_mps": 0.1,  # "settled": slower than this, inside the tolerance
    "not_reached_after_s": 10.0,  # failed "not reached" this long after the horizon
    "path_dt_s": 0.05,
    "vehicle_file": "",
    "planner_config": "",
    # a mission (YAML) to plan once at start-up from hover at the origin, result discarded:
    # the NLP structure of its shape is built (seconds of CasADi) while the rest of the graph
    # starts, instead of after the real request ("" = none; quad run passes its mission)
    "prepare_mission": "",
}


class PlannerNode(GuardedNode):
    """ROS 2 shell around :class:`quad_planner.planner.Planner`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_planner", source="planner", unthrottled=(topics.MISSION,), **kwargs)
        defaults = {**NODE_DEFAULTS, **load_node_defaults()}
        params = {
            name: self.declare_parameter(name, value).value for name, value in defaults.items()
        }
        self.start_delay_s = float(params["start_delay_s"])
        self.backend = str(params["backend"])
        self.replan_from_reference_m = float(params["replan_from_reference_m"])
        self.reached_speed_mps = float(params["reached_speed_mps"])
        self.not_reached_after_s = float(params["not_reached_after_s"])
        self.path_dt_s = float(params["path_dt_s"])
        self.prepare_mission = str(params["prepare_mission"])
        self.vehicle = load_vehicle(params["vehicle_file"] or None)
        self.catalog = load_catalog()
        self.planner = Planner(self.vehicle, load_planner_config(params["planner_config"] or None))

        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queued: MissionSpec | None = None
        self._state: VehicleState | None = None
        self._stream = StateStream()
        self._active: tuple[MissionSpec, FlatPlan, ReferenceTrajectory] | None = None
        self._outcome_sent = True
        self._stop = False
        # set by a newer mission (and by stopping): the running solve gives up at its next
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
        self.create_subscription(
            Odometry,
            topics.STATE,
            self._on_state,
            STATE_QOS,
            drain=True,
            drain_while=self._clock_caught_up,
        )
        self._worker = threading.Thread(target=self._work, name="planner", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"planner ready: backend {self.backend}, tilt disc "
            f"{self.planner.config.tilt_disc_radius_deg:.1f} deg, "
            f"start delay {self.start_delay_s} s"
        )

    # --- callbacks ----------------------------------------------------------------------
    def _status(self, event: str, mission: str, reason: Any = None, **metrics: Any) -> None:
        if self._stop:
            return
        with self._lock:
            stamp = self._state.stamp_s if self._state is not None else 0.0
        status = StatusEvent(event, mission, stamp, "planner", reason, metrics)
        self.publish_status(status)
        text = f"{event} {mission}: {reason or ''}".strip()
        # rclpy forbids one call site logging at two severities: one call per severity
        if event in ("rejected", "failed"):
            self.get_logger().warning(text)
        elif event == "planned":
            self.get_logger().info(f"{text} {metrics}")
        else:
            self.get_logger().info(text)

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
            self._queued = spec
            self._preempt.set()
            self._wake.notify()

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

    def _on_state(self, msg: Odometry) -> None:
        state = convert.state_from_msg(msg)
        if not state.is_finite():
            return
        with self._lock:
            self._stream.admit(state, self.get_clock().now().nanoseconds * 1e-9)
            resynced = self._stream.resynced
        if resynced is not None:
            self.get_logger().warning(
                f"{topics.STATE}: following a new state stream at {resynced[1]:.3f} s "
                f"(the newest state before was stamped {resynced[0]:.3f} s)"
            )
        with self._wake:
            first = self._state is None
            self._state = state
            active, sent = self._active, self._outcome_sent
            if first:
                self._wake.notify()
        if active is None or sent:
            return
        spec, _, traj = active
        arrival = judge_arrival(
            state,
            spec.goal_w_m,
            spec.tolerance_m,
            traj.end_stamp_s,
            reached_speed_mps=self.reached_speed_mps,
            not_reached_after_s=self.not_reached_after_s,
        )
        if arrival is None:
            return
        self._outcome_sent = True
        if arrival.outcome is Outcome.REACHED:
            self._status(
                "reached",
                spec.name,
                terminal_error_m=arrival.error_m,
                speed_mps=arrival.speed_mps,
                late_s=arrival.late_s,
                pos_w_m=state.pos_w_m.tolist(),
            )
        else:
            self._status(
                "failed",
                spec.name,
                f"not reached: {arrival.error_m:.3f} m from the goal {arrival.late_s:.1f} s "
                "after the horizon",
                terminal_error_m=arrival.error_m,
            )

    # --- planning worker ------------------------------------------------------------------
    def _prepare(self) -> None:
        """Plan ``prepare_mission`` once from hover at the origin and discard the plan: what
        stays is the planner's NLP structure cache, so the real request only solves."""
        try:
            spec = parse_mission(
                self.prepare_mission, self.catalog, clearance_m=self.vehicle.collision_radius_m
            )
            wall0 = time.perf_counter()
            self.planner.plan(spec, VehicleState.hover(), 0.0, self.backend)
            self.get_logger().info(
                f"prepared {spec.name!r}: NLP structure built in "
                f"{time.perf_counter() - wall0:.2f} s"
            )
        except (MissionError, QuadError) as exc:
            self.get_logger().warning(f"prepare_mission not prepared: {exc}")

    def _work(self) -> None:
        if self.prepare_mission.strip():
            self._prepare()
        while True:
            with self._wake:
                while self._queued is None and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                spec, self._queued = self._queued, None
                self._preempt.clear()
                # a mission can arrive before the first state: wait for one, briefly
                deadline = time.monotonic() + STATE_WAIT_S
                while self._state is None and not self._stop and time.monotonic() < deadline:
                    self._wake.wait(timeout=0.1)
                state, active = self._state, self._active
            if spec is None:
                continue
            try:
                self._plan(spec, state, active)
            except QuadError as exc:
                self._status("failed", spec.name, str(exc))
            except Exception as exc:  # a bug in one plan must not kill the node
                self.get_logger().error(f"planning {spec.name} raised {type(exc).__name__}: {exc}")
                self._status("failed", spec.name, f"internal error: {type(exc).__name__}: {exc}")

    def _plan(
        self,
        spec: MissionSpec,
        state: VehicleState | None,
        active: tuple[MissionSpec, FlatPlan, ReferenceTrajectory] | None,
    ) -> None:
        if state is None:
            self._status(
                "failed", spec.name, f"no vehicle state on /quad/state within {STATE_WAIT_S} s"
            )
            return
        start = choose_start(
            state,
            None if active is None else active[1],
            start_delay_s=self.start_delay_s,
            replan_from_reference_m=self.replan_from_reference_m,
            gravity_mps2=self.vehicle.gravity_mps2,
        )
        start_stamp, start_flat, from_reference = start.stamp_s, start.flat, start.from_reference
        wall0 = time.perf_counter()
        result: PlanResult = self.planner.plan(
            spec,
            state,
            start_stamp,
            self.backend,
            start_flat=start_flat,
            cancel=self._preempt.is_set,
        )
        if self._stop:  # stopped while solving: the node is going away
            return
        if not result.ok or result.trajectory is None or result.plan is None:
            self._status("failed", spec.name, result.reason or "no plan", **result.metrics())
            return
        traj = result.trajectory
        self.traj_pub.publish(convert.trajectory_to_msg(traj))
        self.path_pub.publish(self._path(traj))
        self.marker_pub.publish(self._markers(spec))
        with self._lock:
            self._active = (spec, result.plan, traj)
            self._outcome_sent = False
        self._status(
            "planned",
            spec.name,
            **result.metrics(),
            wall_time_s=time.perf_counter() - wall0,
            start_stamp_s=start_stamp,
            from_reference=from_reference,
        )

    # --- visualisation ----------------------------------------------------------------
    def _path(self, traj: ReferenceTrajectory) -> Path:
        msg = Path()
        msg.header.frame_id = topics.WORLD_FRAME
        msg.header.stamp = convert.time_to_msg(traj.start_stamp_s)
        step = max(1, round(self.path_dt_s / float(traj.t_s[1] - traj.t_s[0])))
        for i in [*range(0, traj.num_samples, step), traj.num_samples - 1]:
            pose = PoseStamped()
            pose.header.frame_id = topics.WORLD_FRAME
            pose.header.stamp = convert.time_to_msg(traj.start_stamp_s + float(traj.t_s[i]))
            p = traj.pos_w_m[i]
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = map(float, p)
            pose.pose.orientation = convert.quaternion_msg(traj.euler_rad[i])
            msg.poses.append(pose)
        return msg

    def _markers(self, spec: MissionSpec) -> MarkerArray:
        out = MarkerArray()
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = topics.WORLD_FRAME
        out.markers.append(clear)
        goal_z = spec.goal_w_m[2]
        for i, obstacle in enumerate(spec.obstacles):
            m = Marker(ns="obstacles", id=i, action=Marker.ADD)
            m.header.frame_id = topics.WORLD_FRAME
            m.pose.orientation.w = 1.0
            m.color.r, m.color.g, m.color.b, m.color.a = 0.8, 0.3, 0.2, 0.6
            if isinstance(obstacle, Sphere):
                m.type = Marker.SPHERE
                (m.pose.position.x, m.pose.position.y, m.pose.position.z) = obstacle.center_w_m
                m.scale.x = m.scale.y = m.scale.z = 2.0 * obstacle.radius_m
            elif isinstance(obstacle, Cylinder):
                m.type = Marker.CYLINDER
                m.pose.position.x, m.pose.position.y = obstacle.center_xy_w_m
                m.scale.x = m.scale.y = 2.0 * obstacle.radius_m
                m.scale.z = 20.0
            elif isinstance(obstacle, Shaft):
                depth = max(1.0, obstacle.top_z_m - goal_z + 1.0)
                m.type = Marker.CYLINDER
                m.pose.position.x, m.pose.position.y = obstacle.center_xy_w_m
                m.pose.position.z = obstacle.top_z_m - 0.5 * depth
                m.scale.x = m.scale.y = 2.0 * obstacle.radius_m
                m.scale.z = depth
                m.color.a = 0.25
            out.markers.append(m)
        goal = Marker(ns="goal", id=0, type=Marker.SPHERE, action=Marker.ADD)
        goal.header.frame_id = topics.WORLD_FRAME
        goal.pose.orientation.w = 1.0
        (goal.pose.position.x, goal.pose.position.y, goal.pose.position.z) = spec.goal_w_m
        goal.scale.x = goal.scale.y = goal.scale.z = 2.0 * spec.tolerance_m
        goal.color.g, goal.color.a = 0.8, 0.5
        out.markers.append(goal)
        return out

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
    return run_node(PlannerNode, name="quad_planner", args=args)


if __name__ == "__main__":
    raise SystemExit(main())
