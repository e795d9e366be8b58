"""The ``quad_lqr`` node: the LQR trajectory follower at a fixed rate on the ROS clock.

``python -m quad_lqr.node [--ros-args -p profile:=tuned -p rate_hz:=10.0 ...]``. Topics
(DESIGN.md section 4): in ``/quad/state`` (Odometry), ``/quad/trajectory``
(MultiDOFJointTrajectory, latched), ``/quad/status`` (only to learn the mission name); out
``/quad/actuator_cmd`` (JointState, rotor speeds) and ``failsafe``/``recovered`` events on
``/quad/status``. Parameters default from ``config/controller.yaml``: ``profile``,
``rate_hz``, ``watchdog_periods``, ``controller_config`` and ``vehicle_file`` (paths, empty =
the project's config).

**Ticks.** ``t_k = k / rate_hz`` on the node's clock (sim time with ``use_sim_time``). A
timer on that clock marks tick ``k`` due; the command for it is computed from a state
stamped at or after ``t_k``: when the freshest state is older, the node waits for it instead
of using a stale one (in lockstep the sim publishes ``/clock(t_k)`` just before
``state(t_k)``, and does not advance until the command stamped ``t_k`` has arrived). Exactly
one command per tick, stamped ``t_k``. The very first command is sent as soon as the first
state arrives (t = 0 in lockstep, where no timer fires until the clock advances). In
realtime the same rule costs at most one state period of latency.

**Watchdog.** At a due tick, a state older than ``watchdog_periods`` control periods (or a
non-finite one) switches to the failsafe: the tick is commanded at once with
:meth:`quad_lqr.controller.TrackingController.failsafe_step` (level attitude, zero rates,
slow descent, flown blind on the dead-reckoned last good state) and a ``failsafe`` event is
published. The first fresh finite state afterwards resumes tracking without a jump in
command (bumpless) and publishes ``recovered``.

**Trajectories.** Each one received is scheduled: it replaces the current one at its
``start_stamp_s`` (no jump in command, see the controller). Before the first and after the
last the vehicle holds its position.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_lqr.controller import TrackingController
from quad_lqr.gains import load_profile, read_controller_config
from quad_msgs_py import convert, topics
from quad_msgs_py.admit import StateStream, admit_trajectory_bytes, admitted_trajectory
from quad_msgs_py.errors import QuadError
from quad_msgs_py.node import default_executor as executor_for
from quad_msgs_py.node import run_node
from quad_msgs_py.shell import GuardedNode
from quad_msgs_py.types import ActuatorCommand, StatusEvent, VehicleState
from quad_msgs_py.vehicle import load_vehicle

SOURCE = "quad_lqr"
#: A state this close before a tick counts as stamped at the tick [s].
STAMP_EPS_S = 1e-6


class LqrNode(GuardedNode):
    """ROS 2 shell around :class:`quad_lqr.controller.TrackingController`."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_lqr", source=SOURCE, **kwargs)
        config_path = self.declare_parameter("controller_config", "").value or None
        raw = read_controller_config(config_path)
        profile_name = self.declare_parameter("profile", str(raw.get("profile", "tuned"))).value
        rate_hz = float(self.declare_parameter("rate_hz", float(raw.get("rate_hz", 10.0))).value)
        self.watchdog_periods = float(
            self.declare_parameter(
                "watchdog_periods", float(raw.get("watchdog_periods", 3.0))
            ).value
        )
        vehicle_file = self.declare_parameter("vehicle_file", "").value or None
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise QuadError(f"parameter rate_hz: expected a positive number, got {rate_hz}")
        self.vehicle = load_vehicle(vehicle_file)
        self.profile = load_profile(str(profile_name), config_path)
        self.controller = TrackingController(self.vehicle, self.profile, rate_hz)
        self.rate_hz = rate_hz
        self.period_ns = round(1e9 / rate_hz)
        self.period_s = self.period_ns * 1e-9

        self.latest_state: VehicleState | None = None
        self.last_tick: int | None = None  # index of the last commanded tick
        self.last_sent: ActuatorCommand | None = None  # the last command published
        self.due_tick: int | None = None  # a tick whose command waits for its state
        self.in_failsafe = False
        self.failsafe_since_s = 0.0
        self.mission = ""
        self.commands_sent = 0
        self.trajectories_accepted = 0
        self.state_stream = StateStream()
        #: Wall-clock lateness of each timer callback behind its tick (for `quad bench`).
        self.tick_lateness_s: list[float] = []
        self.command_log: list[ActuatorCommand] = []
        self.keep_log = False

        qos = convert.TOPIC_QOS
        self.cmd_pub = self.create_publisher(
            JointState, topics.ACTUATOR_CMD, qos[topics.ACTUATOR_CMD]
        )
        # The trajectory subscription first: when a plan and a state are both waiting, the
        # executor takes them in creation order, and the plan must go first.
        # Raw: an oversized trajectory is refused by its byte count before rclpy spends
        # seconds deserialising it (quad_msgs_py.cdr).
        self.create_subscription(
            MultiDOFJointTrajectory,
            topics.TRAJECTORY,
            self._on_trajectory,
            qos[topics.TRAJECTORY],
            raw=True,
        )
        self.create_subscription(Odometry, topics.STATE, self._on_state, qos[topics.STATE])
        self.create_subscription(String, topics.STATUS, self._on_status, qos[topics.STATUS])
        self.watch_single_publisher([topics.STATE])
        self.timer: Any = None
        self._align_timer: Any = None
        self._start_timer()
        d = self.controller.design
        self.get_logger().info(
            f"LQR profile {self.profile.name!r} ({self.profile.gain} gain, "
            f"{self.profile.feedforward} feedforward) at {rate_hz:g} Hz; horizontal position "
            f"gain {abs(d.K[2, 0]):.3g}, watchdog {self.watchdog_periods:g} periods"
        )

    # --- time ---------------------------------------------------------------------------

    def _start_timer(self) -> None:
        """A periodic timer whose calls fall on the tick grid ``k / rate``.

        rclpy timers run at creation + n periods. With sim time the node starts at t = 0
        (on the grid); otherwise (wall clock, or a late start in sim time) a one-shot first
        waits for the next grid point.
        """
        delay_ns = (-self._now_ns()) % self.period_ns
        if delay_ns == 0 or self.period_ns - delay_ns < 1_000_000:  # on or just past the grid
            self.timer = self.create_timer(self.period_s, self._on_timer)
            return
        self._align_timer = self.create_timer(delay_ns * 1e-9, self._on_align)

    def _on_align(self) -> None:
        if self._align_timer is not None:
            self._align_timer.cancel()
            self.destroy_timer(self._align_timer)
            self._align_timer = None
        # Called late (e.g. the executor was not spinning yet)? Aim at the next grid point.
        self._start_timer()
        if self.timer is not None:
            self._on_timer()

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _tick_stamp_s(self, k: int) -> float:
        return k * self.period_ns * 1e-9

    def _tick_of(self, stamp_s: float) -> int:
        """The tick at or just before ``stamp_s``."""
        return math.floor(stamp_s / self.period_s + 1e-6)

    # --- callbacks ----------------------------------------------------------------------

    def mission_name(self) -> str:
        return self.mission

    def _on_state(self, msg: Odometry) -> None:
        try:
            state = convert.state_from_msg(msg)
        except ValueError:
            # An unusable pose (e.g. a zero or NaN quaternion): a non-finite state.
            nan3 = np.full(3, math.nan)
            state = VehicleState(convert.time_from_msg(msg.header.stamp), nan3, nan3, nan3, nan3)
        previous = self.latest_state
        # Refuse states from the past or the future (quad_msgs_py.admit): they come from a
        # replaying or fighting publisher, never from the sim.
        self.state_stream.admit(state, self._now_ns() * 1e-9)
        if self.state_stream.resynced is not None:
            self._report_resync(self.state_stream.resynced)
        self._rearm_if_clock_went_back()
        first = previous is None
        repeat = (
            previous is not None
            and self.last_sent is not None
            and state.stamp_s == previous.stamp_s == self.last_sent.stamp_s
        )
        self.latest_state = state
        if repeat and self.last_sent is not None:
            # The lockstep sim re-sends the state of a tick while it waits (paused at t = 0
            # until the mission is planned): answer with the same command again. Idempotent
            # for the sim (newest per stamp), and a subscriber that matched late (the
            # recorder) still gets the tick's command.
            self.cmd_pub.publish(convert.command_to_msg(self.last_sent))
            return
        if first and self.last_tick is None:
            # The first command comes with the first state (no timer fires at t = 0 in
            # lockstep until the clock advances).
            self._command(self._tick_of(state.stamp_s), state)
            return
        # The clock may have passed a tick the timer has not reported yet (a timer created
        # off the tick phase, e.g. after a late start): the tick is due all the same.
        self._mark_due(self._now_ns() // self.period_ns)
        self._try_fulfil()

    def _on_trajectory(self, data: bytes) -> None:
        # Checked before anything changes: a refused plan leaves the current one in force
        # (the guard reports it as `rejected` on /quad/status).
        admit_trajectory_bytes(len(data))
        msg = deserialize_message(data, MultiDOFJointTrajectory)
        traj = admitted_trajectory(msg, self._now_ns() * 1e-9, self.mission)
        shift = self.controller.set_trajectory(traj)
        self.trajectories_accepted += 1
        if shift > 0.0:
            self.get_logger().warning(
                f"trajectory arrived {shift:.3f} s late while holding: starts at the next tick"
            )
        self.get_logger().info(
            f"trajectory {traj.mission!r}: {traj.num_samples} samples, "
            f"{traj.start_stamp_s:.3f} -> {traj.end_stamp_s:.3f} s"
        )

    def _on_status(self, msg: String) -> None:
        try:
            event = convert.status_from_msg(msg)
        except ValueError:
            return
        if event.source != SOURCE and event.event in ("accepted", "planned") and event.mission:
            self.mission = event.mission

    def _on_timer(self) -> None:
        now_ns = self._now_ns()
        k = now_ns // self.period_ns
        if self.keep_log:
            self.tick_lateness_s.append((now_ns - k * self.period_ns) * 1e-9)
        if self.latest_state is None or not self._mark_due(k):
            return
        t_k = self._tick_stamp_s(k)
        state = self.latest_state
        age = t_k - state.stamp_s
        if not state.is_finite() or age > self.watchdog_periods * self.period_s + STAMP_EPS_S:
            reason = (
                "non-finite state"
                if not state.is_finite()
                else f"state {age:.3f} s old (> {self.watchdog_periods:g} periods)"
            )
            self._failsafe(k, reason, age)
            return
        self._try_fulfil()

    def _report_resync(self, stamps: tuple[float, float]) -> None:
        self._event(
            "warning",
            stamps[1],
            f"{topics.STATE}: following a new state stream at {stamps[1]:.3f} s (the newest "
            f"state before was stamped {stamps[0]:.3f} s: forged, or the sim restarted)",
            {"topic": topics.STATE, "from_s": stamps[0], "to_s": stamps[1]},
        )

    def _rearm_if_clock_went_back(self) -> None:
        """Re-arm the tick grid after ``/clock`` jumped back behind the last commanded tick.

        The clock only goes back when something else publishes ``/clock`` (or the sim
        restarted). Without this the node would wait for ticks it believes it has commanded
        and a lockstep sim would wait for it: a deadlock. With it, the next due tick is
        commanded as usual and a ``warning`` says what happened.
        """
        now_tick = self._now_ns() // self.period_ns
        if self.last_tick is None or now_tick >= self.last_tick:
            return
        self._event(
            "warning",
            self._tick_stamp_s(now_tick),
            f"{topics.CLOCK} went back from tick {self.last_tick} to {now_tick} "
            "(another /clock publisher?): ticks re-armed",
            {"from_tick": self.last_tick, "to_tick": now_tick},
        )
        self.last_tick = now_tick - 1
        self.due_tick = None

    # --- commanding ---------------------------------------------------------------------

    def _mark_due(self, k: int) -> bool:
        """Tick ``k`` is due (the clock has reached it) unless it was commanded already."""
        if self.last_tick is not None and k <= self.last_tick:
            return False
        self.due_tick = k if self.due_tick is None else max(self.due_tick, k)
        return True

    def _try_fulfil(self) -> None:
        k, state = self.due_tick, self.latest_state
        if k is None or state is None:
            return
        t_k = self._tick_stamp_s(k)
        if state.stamp_s < t_k - STAMP_EPS_S:
            return  # wait for the state of this tick
        self._command(k, state)

    def _command(self, k: int, state: VehicleState) -> None:
        t_k = self._tick_stamp_s(k)
        if not state.is_finite():
            self._failsafe(k, "non-finite state", 0.0)
            return
        # Reference and feedback at the state's time; in lockstep that is t_k exactly.
        cmd = self.controller.step(state)
        if self.in_failsafe:
            self.in_failsafe = False
            self._event(
                "recovered",
                t_k,
                None,
                {"failsafe_duration_s": t_k - self.failsafe_since_s, "tick": k},
            )
        self._publish(ActuatorCommand(t_k, cmd.rotor_speed_cmd_rad_s), k)

    def _failsafe(self, k: int, reason: str, age_s: float) -> None:
        t_k = self._tick_stamp_s(k)
        cmd = self.controller.failsafe_step(t_k)
        if not self.in_failsafe:
            self.in_failsafe = True
            self.failsafe_since_s = t_k
            self.get_logger().warning(f"failsafe at t={t_k:.3f} s: {reason}")
            self._event(
                "failsafe",
                t_k,
                reason,
                {
                    "state_age_s": age_s,
                    "action": "level attitude, slow descent "
                    f"({self.profile.failsafe_descent_mps:g} m/s), dead-reckoned",
                },
            )
        self._publish(cmd, k)

    def _publish(self, cmd: ActuatorCommand, k: int) -> None:
        self.cmd_pub.publish(convert.command_to_msg(cmd))
        self.last_sent = cmd
        self.last_tick = k
        self.due_tick = None
        self.commands_sent += 1
        if self.keep_log:
            self.command_log.append(cmd)

    def _event(
        self, event: str, stamp_s: float, reason: str | None, metrics: dict[str, Any]
    ) -> None:
        status = StatusEvent(
            event=event,
            mission=self.mission,
            stamp_s=stamp_s,
            source=SOURCE,
            reason=reason,
            metrics=metrics,
        )
        self.publish_status(status)


def measure_tick_jitter(profile_name: str, rate_hz: float, duration_s: float) -> dict[str, Any]:
    """Realtime tick jitter of the node over ``duration_s`` of wall time (``quad bench
    control``): the node on the wall clock, a 100 Hz state source in another executor
    thread; timer lateness behind the tick grid and the spread of command intervals."""

    context = rclpy.Context()
    rclpy.init(context=context)
    arrivals: list[float] = []
    try:
        node = LqrNode(
            context=context,
            parameter_overrides=[
                Parameter("use_sim_time", value=False),
                Parameter("rate_hz", value=float(rate_hz)),
                Parameter("profile", value=profile_name),
            ],
        )
        node.keep_log = True
        peer = Node("bench_state_source", context=context)
        qos = convert.TOPIC_QOS
        pub = peer.create_publisher(Odometry, topics.STATE, qos[topics.STATE])

        def publish_state() -> None:
            stamp = peer.get_clock().now().nanoseconds * 1e-9
            pub.publish(convert.state_to_msg(replace(VehicleState.hover(), stamp_s=stamp)))

        peer.create_timer(0.01, publish_state)
        peer.create_subscription(
            JointState,
            topics.ACTUATOR_CMD,
            lambda _m: arrivals.append(time.monotonic()),
            qos[topics.ACTUATOR_CMD],
        )
        peer_exec = SingleThreadedExecutor(context=context)
        peer_exec.add_node(peer)
        thread = threading.Thread(target=peer_exec.spin, daemon=True)
        thread.start()
        lqr_exec = executor_for(node)  # the one run_node gives the node in quad serve
        lqr_exec.add_node(node)
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            lqr_exec.spin_once(timeout_sec=0.05)
        lateness = np.array(node.tick_lateness_s[1:]) * 1e3
        failsafe = node.in_failsafe
        lqr_exec.shutdown()
        peer_exec.shutdown()
        thread.join(timeout=2.0)
        node.destroy_node()
        peer.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    period_ms = 1e3 / rate_hz
    intervals = np.diff(np.array(arrivals)) * 1e3 if len(arrivals) > 2 else np.zeros(1)
    dev = np.abs(intervals - period_ms)
    return {
        "duration_s": duration_s,
        "rate_hz": rate_hz,
        "ticks": int(lateness.size),
        "commands": len(arrivals),
        "timer_lateness_ms": {
            "p50": float(np.percentile(lateness, 50)) if lateness.size else math.nan,
            "p99": float(np.percentile(lateness, 99)) if lateness.size else math.nan,
        },
        "command_interval_jitter_ms": {
            "p50": float(np.percentile(dev, 50)),
            "p99": float(np.percentile(dev, 99)),
        },
        "ended_in_failsafe": failsafe,
    }


def main(args: list[str] | None = None) -> int:
    return run_node(LqrNode, name="quad_lqr", args=args)


if __name__ == "__main__":
    sys.exit(main())
