"""The sim node: integrates the full model, publishes ``/clock``, ``/quad/state`` and more.

``python -m quad_sim.node [--ros-args -p name:=value ...]``; every key of ``config/sim.yaml``
is a parameter (plus ``vehicle_file``). Topics (DESIGN.md section 4):

* in: ``/quad/actuator_cmd`` (JointState, rotor speeds), ``/quad/mission/accepted`` (String
  YAML, latched: the planner's copy of each request it accepted, for the wind and obstacles of
  the mission being flown; the raw ``/quad/mission`` is the planner's alone),
  ``/quad/trajectory`` and ``/quad/status`` (only to end the lockstep planning pause);
* out: ``/clock``, ``/quad/state`` (Odometry), ``/quad/wind`` (Vector3Stamped, world frame,
  the wind at the vehicle), ``/quad/collision`` (PointStamped) and a ``collision``
  StatusEvent on ``/quad/status``.

**Lockstep** (default): sim time advances past control tick ``t_k`` only once a command
stamped ``t_k`` has arrived (the newest per stamp is kept). The sim starts paused at t = 0
(``start_paused``) until the first command and the first mission message have arrived; after
each mission message it stays paused until a new trajectory arrives or the planner publishes
``failed`` (planning takes no sim time). While it waits it re-publishes
``/clock`` and the state every ``paused_republish_period_s`` of wall time and logs why
(throttled). Each tick is integrated in ``state_rate / control_rate`` chunks, publishing
``state(t)`` after each chunk, and ``/clock(t)``, then ``state(t)`` and the wind, after the
last one (on the tick grid; see ``_publish_now``).

**Realtime**: a steady wall timer paces sim time at ``rate_factor`` x wall time and holds
the newest command (ZOH); if commands stop for more than ``COMMAND_TIMEOUT_PERIODS`` control
periods of sim time (the LQR died or hangs), sim time holds (``failsafe`` event, state
re-published) until a command arrives (``recovered``), instead of flying the last rotor
speeds open loop. Until the
first command arrives the vehicle waits on the pad at t = 0 (state and ``/clock`` re-published
every ``paused_republish_period_s``), so the LQR's first command, which it sends on the first
state, starts the clock; flying open loop while the controller starts would tumble it.

An accepted mission sets the wind and obstacles once its plan arrives (a failed one, like a
rejected request, which never reaches the sim, leaves the previous one in force); the
``mission`` parameter sets them from t = 0.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_msgs_py import convert, topics
from quad_msgs_py.admit import MAX_COMMAND_TICKS_AHEAD, admitted_command
from quad_msgs_py.cdr import leading_stamp_ns
from quad_msgs_py.errors import MissionError, QuadError
from quad_msgs_py.guard import InputError
from quad_msgs_py.mission import MissionSpec, load_catalog, parse_mission
from quad_msgs_py.node import run_node
from quad_msgs_py.shell import GuardedNode
from quad_msgs_py.types import StatusEvent
from quad_msgs_py.vehicle import load_vehicle
from quad_sim.collision import CollisionEvent
from quad_sim.config import SimConfig, config_from_mapping, load_sim_config
from quad_sim.core import Simulation, hover_command

SOURCE = "quad_sim"
#: Ticks integrated per callback at most, so one callback never holds the executor long.
MAX_TICKS_PER_CALLBACK = 10
#: Commands whose stamp is this far from the tick grid are rejected in lockstep [s].
STAMP_TOLERANCE_S = 1e-6
#: A plan counts for a mission if it starts no earlier than this before the mission arrived.
PLAN_START_SLACK_TICKS = 1.5
#: Realtime: with no command newer than this many control periods of sim time (the LQR
#: process died or hangs), sim time holds instead of flying the last command open loop.
COMMAND_TIMEOUT_PERIODS = 5


class SimNode(GuardedNode):
    """ROS 2 shell around :class:`quad_sim.core.Simulation` (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(
            "quad_sim", source=SOURCE, unthrottled=(topics.MISSION_ACCEPTED,), **kwargs
        )
        self.cfg = self._declare_config()
        vehicle_file = self.declare_parameter("vehicle_file", "").value
        self.vehicle = load_vehicle(vehicle_file or None)
        self.catalog = load_catalog()
        initial_mission = self._parse(self.cfg.mission) if self.cfg.mission.strip() else None
        if self.cfg.mission.strip() and initial_mission is None:
            raise QuadError(f"parameter mission: not a valid mission: {self.cfg.mission[:80]!r}")
        self.sim = Simulation(self.vehicle, self.cfg, initial_mission, seed=self.cfg.seed)
        self.mission: MissionSpec | None = initial_mission
        self.pending_mission: MissionSpec | None = None
        self.lockstep = self.cfg.clock_mode == "lockstep"
        period = self.cfg.control_period_s
        self.chunks = max(1, round(self.cfg.state_rate_hz / self.cfg.control_rate_hz))
        self.chunk_s = period / self.chunks

        # Lockstep bookkeeping.
        self.tick = round(self.sim.time_s * self.cfg.control_rate_hz)
        self.commands: dict[int, Any] = {}
        self.have_command = False
        self.have_mission = not self.cfg.start_paused
        self.awaiting_plan = False
        self.mission_arrival_s = 0.0
        self.latest_command: Any = None
        self.latest_command_stamp_s = -math.inf
        self.published_collisions = 0
        self._hover = hover_command(self.vehicle)
        self._wait_since: float | None = None
        self._last_wait_log = -math.inf
        self._last_wait_reason = ""
        self._holding = False  # realtime: sim time held for want of commands

        qos = convert.TOPIC_QOS
        self.clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos[topics.CLOCK])
        self.state_pub = self.create_publisher(Odometry, topics.STATE, qos[topics.STATE])
        self.wind_pub = self.create_publisher(Vector3Stamped, topics.WIND, qos[topics.WIND])
        self.collision_pub = self.create_publisher(
            PointStamped, topics.COLLISION, qos[topics.COLLISION]
        )
        self.create_subscription(
            JointState, topics.ACTUATOR_CMD, self._on_command, qos[topics.ACTUATOR_CMD]
        )
        self.create_subscription(
            String, topics.MISSION_ACCEPTED, self._on_mission, qos[topics.MISSION_ACCEPTED]
        )
        # Raw: the sim needs only the plan's start stamp, read from the bytes (a plan of
        # thousands of points would otherwise be deserialised for nothing).
        self.create_subscription(
            MultiDOFJointTrajectory,
            topics.TRAJECTORY,
            self._on_trajectory,
            qos[topics.TRAJECTORY],
            raw=True,
        )
        self.create_subscription(String, topics.STATUS, self._on_status, qos[topics.STATUS])
        self.watch_single_publisher([topics.ACTUATOR_CMD])

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.cfg.paused_republish_period_s, self._on_republish, clock=steady)
        if not self.lockstep:
            self._rt_wall0: float | None = None
            self._rt_sim0 = self.sim.time_s
            wall_period = self.chunk_s / self.cfg.rate_factor
            self.create_timer(wall_period, self._on_realtime, clock=steady)
        self.get_logger().info(
            f"{self.cfg.clock_mode} sim of {self.vehicle.name}: control "
            f"{self.cfg.control_rate_hz:g} Hz, state {self.cfg.state_rate_hz:g} Hz, "
            f"seed {self.cfg.seed}, disturbances "
            f"drift={self.cfg.wind_drift} gusts={self.cfg.gusts} "
            f"voltage_noise={self.cfg.voltage_noise} (sigma {self.cfg.voltage_noise_sigma_V} V)"
            + (f", mission {initial_mission.name}" if initial_mission else "")
        )
        self._publish_now()

    # --- parameters ------------------------------------------------------------------------

    def _declare_config(self) -> SimConfig:
        defaults = load_sim_config()
        raw: dict[str, Any] = {}
        for name, default in vars(defaults).items():
            # Numbers accept ints or floats (``-p rate_factor:=2`` is fine); checked below.
            dynamic = isinstance(default, int | float) and not isinstance(default, bool)
            descriptor = ParameterDescriptor(dynamic_typing=dynamic)
            raw[name] = self.declare_parameter(name, default, descriptor).value
        return config_from_mapping(raw, "ROS parameters")

    # --- publishing --------------------------------------------------------------------------

    def _publish_now(self) -> None:
        """``/clock(t)`` first, then the state and the wind at t.

        Lockstep budget: between control ticks only the state (the bag keeps it at the state
        rate); ``/clock`` and the wind go out on the tick grid. Every message costs each
        Python subscriber (rclpy's executor, per message), and between ticks no node needs
        the time: the LQR commands at ticks and the wind changes slowly. Realtime publishes
        all three at every chunk (there, nodes read the clock between ticks).
        """
        t = self.sim.time_s
        on_tick = abs(t - round(t * self.cfg.control_rate_hz) * self.cfg.control_period_s)
        if self.lockstep and on_tick > STAMP_TOLERANCE_S:
            self.state_pub.publish(convert.state_to_msg(self.sim.state))
            self._publish_collisions()
            return
        self.clock_pub.publish(convert.clock_to_msg(t))
        self.state_pub.publish(convert.state_to_msg(self.sim.state))
        wind = Vector3Stamped()
        wind.header.stamp = convert.time_to_msg(t)
        wind.header.frame_id = topics.WORLD_FRAME
        w = self.sim.wind_w_mps
        wind.vector.x, wind.vector.y, wind.vector.z = float(w[0]), float(w[1]), float(w[2])
        self.wind_pub.publish(wind)
        self._publish_collisions()

    def _publish_collisions(self) -> None:
        events = self.sim.collisions
        for event in events[self.published_collisions :]:
            self._publish_collision(event)
        self.published_collisions = len(events)

    def _publish_collision(self, event: CollisionEvent) -> None:
        point = PointStamped()
        point.header.stamp = convert.time_to_msg(event.time_s)
        point.header.frame_id = topics.WORLD_FRAME
        point.point.x, point.point.y, point.point.z = event.pos_w_m
        self.collision_pub.publish(point)
        name = self.mission.name if self.mission else ""
        status = StatusEvent(
            event="collision",
            mission=name,
            stamp_s=event.time_s,
            source=SOURCE,
            reason=f"touched obstacle {event.obstacle_index} ({event.kind})",
            metrics={
                "time_s": event.time_s,
                "pos_w_m": list(event.pos_w_m),
                "obstacle_index": event.obstacle_index,
                "kind": event.kind,
                "clearance_m": event.clearance_m,
            },
        )
        self.publish_status(status)
        self.get_logger().warning(
            f"collision at t={event.time_s:.3f} s with obstacle {event.obstacle_index} "
            f"({event.kind}) at {[round(v, 3) for v in event.pos_w_m]} m, "
            f"clearance {event.clearance_m:.3f} m"
        )

    # --- subscriptions -------------------------------------------------------------------------

    def mission_name(self) -> str:
        return self.mission.name if self.mission else ""

    def status_stamp_s(self) -> float:
        return self.sim.time_s

    def _on_command(self, msg: JointState) -> None:
        # Every check comes before any change: a refused command leaves the held one in
        # force (quad_msgs_py.admit; the guard reports it as `rejected`).
        cmd = admitted_command(msg, self.vehicle.rotor_speed_max_rad_s)
        if not self.lockstep:
            self.have_command = True
            if cmd.stamp_s >= self.latest_command_stamp_s:
                self.latest_command = cmd.rotor_speed_cmd_rad_s
                self.latest_command_stamp_s = cmd.stamp_s
            return
        k = round(cmd.stamp_s * self.cfg.control_rate_hz)
        if abs(cmd.stamp_s - k * self.cfg.control_period_s) > STAMP_TOLERANCE_S:
            raise InputError(
                f"actuator command.stamp: expected a time on the {self.cfg.control_rate_hz:g} Hz "
                f"tick grid, got {cmd.stamp_s:.9f} s"
            )
        if k > self.tick + MAX_COMMAND_TICKS_AHEAD:
            raise InputError(
                f"actuator command.stamp: expected at most {MAX_COMMAND_TICKS_AHEAD} ticks "
                f"ahead of t={self.tick * self.cfg.control_period_s:.3f} s, got {cmd.stamp_s:.3f} s"
            )
        self.have_command = True
        if cmd.stamp_s >= self.latest_command_stamp_s:
            self.latest_command = cmd.rotor_speed_cmd_rad_s
            self.latest_command_stamp_s = cmd.stamp_s
        if k < self.tick:
            self.get_logger().debug(f"stale command for tick {k} (now at tick {self.tick})")
            return
        held = self.commands.get(k)
        if held is not None and not np.array_equal(held, cmd.rotor_speed_cmd_rad_s):
            # The controller re-sends a tick's command unchanged; a different one for the same
            # tick comes from a second publisher. The first stays: it was valid when it came.
            raise InputError(
                f"actuator command for t={cmd.stamp_s:.3f} s: expected one command per tick, got "
                f"a second, different one (kept the first; is another node publishing on "
                f"{topics.ACTUATOR_CMD}?)"
            )
        self.commands[k] = cmd.rotor_speed_cmd_rad_s
        self._step_lockstep()

    def _parse(self, text: str) -> MissionSpec | None:
        try:
            return parse_mission(text, self.catalog, clearance_m=self.vehicle.collision_radius_m)
        except MissionError as exc:
            self.get_logger().warning(f"ignoring invalid mission: {exc}")
            return None

    def _on_mission(self, msg: String) -> None:
        spec = self._parse(msg.data)
        if spec is None:
            return
        self.have_mission = True
        self.pending_mission = spec
        self.mission_arrival_s = self.sim.time_s
        if self.lockstep:
            self.awaiting_plan = True
            self.get_logger().info(
                f"mission {spec.name!r} at t={self.sim.time_s:.3f} s: paused for planning"
            )
        self._step_lockstep()

    def _on_trajectory(self, data: bytes) -> None:
        stamp_ns = leading_stamp_ns(data)
        if stamp_ns is None:
            raise InputError("trajectory.header.stamp: expected a CDR-encoded time, got none")
        start_s = stamp_ns * 1e-9
        slack = PLAN_START_SLACK_TICKS * self.cfg.control_period_s
        if self.pending_mission is None or start_s < self.mission_arrival_s - slack:
            return  # an old (latched) plan, not the answer to the pending mission
        self._apply_pending()
        self._step_lockstep()

    def _on_status(self, msg: String) -> None:
        try:
            event = convert.status_from_msg(msg)
        except ValueError:
            return
        # "rejected" is never about a mission of ours: only accepted requests reach the sim
        if event.source == SOURCE or event.event != "failed":
            return
        pending = self.pending_mission
        if pending is not None and event.mission and event.mission != pending.name:
            return  # about another request (e.g. an invalid one this node ignored)
        if self.pending_mission is not None or self.awaiting_plan:
            self.get_logger().info(
                f"planner {event.event} the mission ({event.reason}): previous wind and "
                "obstacles stay in force"
            )
            self.pending_mission = None
            self.awaiting_plan = False
            self._step_lockstep()

    def _apply_pending(self) -> None:
        spec = self.pending_mission
        self.pending_mission = None
        self.awaiting_plan = False
        if spec is None:
            return
        self.mission = spec
        self.sim.set_mission(spec)
        self.published_collisions = 0
        self._publish_collisions()
        self.get_logger().info(f"flying mission {spec.name!r} from t={self.sim.time_s:.3f} s")

    # --- lockstep ---------------------------------------------------------------------------

    def _blocked(self) -> str:
        """Why the next tick cannot run yet ('' if it can)."""
        if self.cfg.start_paused and not (self.have_command and self.have_mission):
            missing = [
                what
                for what, ok in (("command", self.have_command), ("mission", self.have_mission))
                if not ok
            ]
            waiting = " and the first ".join(missing)
            return f"paused at t={self.sim.time_s:.3f} s until the first {waiting} arrive"
        if self.awaiting_plan:
            return (
                f"paused at t={self.sim.time_s:.3f} s for planning: waiting for "
                f"{topics.TRAJECTORY} or a failed status"
            )
        if self.tick not in self.commands:
            t_k = self.tick * self.cfg.control_period_s
            return f"waiting for the command stamped t={t_k:.3f} s on {topics.ACTUATOR_CMD}"
        return ""

    def _step_lockstep(self) -> None:
        if not self.lockstep:
            return
        for _ in range(MAX_TICKS_PER_CALLBACK):
            reason = self._blocked()
            if reason:
                self._note_wait(reason)
                return
            self._wait_since = None
            cmd = self.commands.pop(self.tick)
            for k in [k for k in self.commands if k < self.tick]:
                del self.commands[k]
            t_next = (self.tick + 1) * self.cfg.control_period_s
            for i in range(self.chunks):
                if i == self.chunks - 1:
                    self.sim.advance(cmd, t_next - self.sim.time_s)  # land on the grid
                else:
                    self.sim.advance(cmd, self.chunk_s)
                self._publish_now()
            self.tick += 1

    def _note_wait(self, reason: str) -> None:
        now = time.monotonic()
        if self._wait_since is None or reason != self._last_wait_reason:
            self._wait_since = now
            self._last_wait_reason = reason
            if reason.startswith("paused"):
                self.get_logger().info(reason)
                self._last_wait_log = now
            return
        waited = now - self._wait_since
        period = self.cfg.wait_log_period_s
        if waited >= period and now - self._last_wait_log >= period:
            self.get_logger().warning(f"{reason} (for {waited:.1f} s of wall time)")
            self._last_wait_log = now

    def _on_republish(self) -> None:
        if self.lockstep:
            reason = self._blocked()
            if reason:
                self._note_wait(reason)
                self._publish_now()
            else:
                self._step_lockstep()
        elif self.latest_command is None:
            self._note_wait("waiting on the pad for the first command on /quad/actuator_cmd")
            self._publish_now()
        elif self._holding:  # a restarted controller needs a state to answer
            self._publish_now()

    # --- realtime ---------------------------------------------------------------------------

    def _on_realtime(self) -> None:
        if self.latest_command is None:
            # on the pad until a controller speaks: flying the hover command open loop while
            # the LQR process is still starting would tumble the vehicle under motor noise
            return
        now = time.monotonic()
        if self._rt_wall0 is None:
            self._rt_wall0 = now
            self._rt_sim0 = self.sim.time_s
        if self._command_stale():
            self._rt_wall0 = None  # resume paced from where it held, without catching up
            return
        target = self._rt_sim0 + (now - self._rt_wall0) * self.cfg.rate_factor
        cmd = self.latest_command
        for _ in range(MAX_TICKS_PER_CALLBACK):
            if self.sim.time_s + 0.5 * self.chunk_s > target:
                break
            self.sim.advance(cmd, self.chunk_s)
            self._publish_now()

    def _command_stale(self) -> bool:
        """Realtime command watchdog: hold sim time while the controller is silent.

        The vehicle must not fly its last rotor speeds open loop for ever when the LQR
        process dies (``quad serve`` restarts it). Holding the sim time is the sim's stand-in
        for the vehicle hovering in place: the state is re-published while held, so a
        restarted controller gets one, answers, and the flight goes on from the same state.
        A ``failsafe`` event marks the hold and ``recovered`` its end.
        """
        age_s = self.sim.time_s - self.latest_command_stamp_s
        stale = age_s > COMMAND_TIMEOUT_PERIODS * self.cfg.control_period_s + STAMP_TOLERANCE_S
        if stale != self._holding:
            self._holding = stale
            name = self.mission.name if self.mission is not None else ""
            if stale:
                reason = f"no actuator command for {age_s:.2f} s of sim time"
                self.get_logger().warning(f"{reason}: holding sim time at {self.sim.time_s:.3f} s")
                metrics: dict[str, Any] = {"action": "sim time held until a command arrives"}
                status = StatusEvent("failsafe", name, self.sim.time_s, SOURCE, reason, metrics)
            else:
                self.get_logger().info(
                    f"actuator commands again: resuming at {self.sim.time_s:.3f} s"
                )
                status = StatusEvent("recovered", name, self.sim.time_s, SOURCE, None, {})
            self.publish_status(status)
        return stale


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, name="quad_sim", args=args)


if __name__ == "__main__":
    sys.exit(main())
