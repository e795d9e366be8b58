"""The ``quad_lqr`` node: the LQR trajectory follower at a fixed rate on the ROS clock.

``python -m quad_lqr.node [--ros-args -p profile:=tuned -p rate_hz:=10.0 ...]``. Topics
(docs/design.md#the-topic-contract): in ``/quad/state`` (Odometry), ``/quad/trajectory``
(MultiDOFJointTrajectory, latched), ``/quad/status`` (only to learn the mission name); out
``/quad/actuator_cmd`` (JointState, rotor speeds) and ``failsafe``/``recovered`` events on
``/quad/status``. Parameters (:class:`quad_lqr.controller_config.LqrNodeParameters`, built with
``from_mapping``): ``profile``, ``rate_hz`` and ``watchdog_periods`` default from
``config/controller.yaml`` (or ``controller_config``), ``vehicle_file`` (empty = the
project's), and for an external plant ``check_state_stream``, ``state_rate_hz`` and
``take_states_at_tick``.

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
last the vehicle holds its position. Decoding and building one is slow (the well's 25 s,
2501-point plan: 0.1-0.26 s to deserialise, 0.13-0.29 s to convert and check, 0.05-0.1 s
for the feedforward, on the loaded 2-core machine), and on the executor it starved the
ticks: in realtime every replan put the LQR and the sim into failsafe (states 0.42-0.46 s
old). So the callback only checks the byte count, reads the start stamp from the bytes and
registers the trajectory with the core; a worker thread decodes, checks and builds it, and
installs it under the node's lock between two ticks. A tick at or after its start waits for
it (in lockstep always, in realtime at most ``BUILD_WAIT_S``; see the core); until it is in
force the current trajectory is flown.

The rules above are :class:`quad_lqr.ticks.TickCore` (pure, clock-injected, unit-tested
without DDS); this module converts messages, reads the clock and publishes what it returns.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from typing import Any

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_lqr.controller import PreparedTrajectory, TrackingController
from quad_lqr.controller_config import LqrNodeParameters, load_controller_config
from quad_lqr.errors import ControllerError
from quad_lqr.gains import load_profile
from quad_lqr.ticks import (
    SOURCE,
    CommandKind,
    Notice,
    TickActions,
    TickCommand,
    TickCore,
    first_timer_delay_ns,
    unusable_state,
)
from quad_msgs_py import convert, topics
from quad_msgs_py.admit import admit_trajectory_bytes, admitted_trajectory_cdr
from quad_msgs_py.cdr import leading_stamp_ns, odometry_frames, odometry_view
from quad_msgs_py.node import run_node
from quad_msgs_py.settings import from_mapping
from quad_msgs_py.shell import GuardedNode
from quad_msgs_py.stream_check import StateStreamCheck, StreamCheckConfig
from quad_msgs_py.types import ActuatorCommand, StatusEvent
from quad_msgs_py.vehicle import load_vehicle

#: builds that found their basis stale before one is built under the lock (a late plan
#: while holding in realtime moves its start every tick, and could otherwise chase it)
MAX_STALE_BUILDS = 2
#: states taken from the queue before a tick at most (take_states_at_tick)
MAX_TAKEN_AT_TICK = 1000
#: how long stopping waits for a build under way [s]
BUILD_JOIN_S = 2.0


class LqrNode(GuardedNode):
    """ROS 2 shell around :class:`quad_lqr.ticks.TickCore` (the protocol) and its
    :class:`~quad_lqr.controller.TrackingController`: each callback converts, calls the
    core with the node's clock and publishes what it returns."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_lqr", source=SOURCE, **kwargs)
        config_path = self.declare_parameter("controller_config", "").value or None
        params = self._declare_parameters(load_controller_config(config_path).node_parameters())
        rate_hz, watchdog_periods = params.rate_hz, params.watchdog_periods
        self.take_states_at_tick = params.take_states_at_tick
        self.stream_check = (
            StateStreamCheck(
                StreamCheckConfig(
                    world_frame=topics.WORLD_FRAME,
                    body_frame=topics.body_frame_of_node(self.get_namespace()),
                    nominal_rate_hz=params.state_rate_hz,
                )
            )
            if params.check_state_stream
            else None
        )
        vehicle_file, profile_name = params.vehicle_file or None, params.profile
        self.vehicle = load_vehicle(vehicle_file)
        self.profile = load_profile(str(profile_name), config_path)
        # armed on the pad (a ground start): landed until lift-off (quad_lqr/takeoff.py)
        start_on_ground = bool(self.declare_parameter("start_on_ground", False).value)
        self.controller = TrackingController(
            self.vehicle, self.profile, rate_hz, start_on_ground=start_on_ground
        )
        self.ticks = TickCore(self.controller, watchdog_periods)
        self.rate_hz = rate_hz
        self.period_ns = self.ticks.period_ns
        self.period_s = self.ticks.period_s
        self.mission = ""
        self.trajectories_accepted = 0
        #: Wall-clock lateness of each timer callback behind its tick (for `quad bench`).
        self.tick_lateness_s: list[float] = []
        self.command_log: list[ActuatorCommand] = []
        self.keep_log = False
        #: wall time [s] of each trajectory from its callback to installed (for measurements)
        self.build_wall_s: list[float] = []
        #: how far past its start each trajectory was installed [s of the clock] (0: in time)
        self.install_late_s: list[float] = []
        # The executor's callbacks and the build worker both drive the core under this lock
        # (each holds it for one core call and its publishing, so commands stay in order).
        self._lock = threading.Lock()
        self._builds: queue.Queue[tuple[int, bytes, float, str, float] | None] = queue.Queue()
        self._builder = threading.Thread(target=self._build_loop, name="lqr-build", daemon=True)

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
        # Raw: unpacked in place (quad_msgs_py.cdr.odometry_view), not deserialised into a
        # message object first: five states per tick on the sim <-> LQR critical path
        self._state_sub = self.create_subscription(
            Odometry, topics.STATE, self._on_state, qos[topics.STATE], raw=True
        )
        self.create_subscription(String, topics.STATUS, self._on_status, qos[topics.STATUS])
        self.watch_single_publisher([topics.STATE])
        self.timer: Any = None
        self._align_timer: Any = None
        self._builder.start()
        self._start_timer()
        d = self.controller.design
        self.get_logger().info(
            f"LQR profile {self.profile.name!r} ({self.profile.gain} gain, "
            f"{self.profile.feedforward} feedforward) at {rate_hz:g} Hz; horizontal position "
            f"gain {abs(d.K[2, 0]):.3g}, watchdog {watchdog_periods:g} periods"
        )

    def _declare_parameters(self, defaults: LqrNodeParameters) -> LqrNodeParameters:
        """Every field of :class:`LqrNodeParameters` a ROS parameter, its default the
        configuration's; the section built again from what the node got (checked)."""
        raw: dict[str, Any] = {}
        for name, default in vars(defaults).items():
            # numbers take ints or floats (``-p rate_hz:=50``); checked below
            dynamic = isinstance(default, int | float) and not isinstance(default, bool)
            descriptor = ParameterDescriptor(dynamic_typing=dynamic)
            raw[name] = self.declare_parameter(name, default, descriptor).value
        return from_mapping(LqrNodeParameters, raw, "ROS parameters")

    @property
    def in_failsafe(self) -> bool:
        return self.ticks.in_failsafe

    @property
    def commands_sent(self) -> int:
        return self.ticks.commands_sent

    # --- time ---------------------------------------------------------------------------

    def _start_timer(self) -> None:
        """A periodic timer whose calls fall on the tick grid ``k / rate``.

        rclpy timers run at creation + n periods. With sim time the node starts at t = 0
        (on the grid); otherwise (wall clock, or a late start in sim time) a one-shot first
        waits for the next grid point.
        """
        delay_ns = first_timer_delay_ns(self._now_ns(), self.period_ns)
        if delay_ns == 0:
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

    # --- callbacks ----------------------------------------------------------------------

    def mission_name(self) -> str:
        return self.mission

    def _on_state(self, data: bytes) -> None:
        msg = odometry_view(data)  # not an Odometry's bytes: ValueError, reported by the guard
        try:
            state = convert.state_from_msg(msg)
        except ValueError:
            state = unusable_state(convert.time_from_msg(msg.header.stamp))
        if self.stream_check is not None:
            self._check_stream(data, state.stamp_s, state.is_finite())
        # A state the stream refuses raises InputError: the guard reports it as `rejected`.
        with self._lock:
            self._perform(self.ticks.on_state(state, self._now_ns()))

    def _check_stream(self, data: bytes, stamp_s: float, finite: bool) -> None:
        """Warnings on /quad/status for an external stream that looks wrong (never fatal)."""
        assert self.stream_check is not None
        world, body = odometry_frames(data)
        now_ns = self._now_ns()
        now_s = now_ns * 1e-9
        # on sim time the clock reads 0 until the first /clock (rclpy's TimeSource)
        started = now_ns != 0 or not self.get_parameter("use_sim_time").value
        for warning in self.stream_check.observe(
            now_s=now_s,
            stamp_s=stamp_s,
            world_frame=world,
            body_frame=body,
            finite=finite,
            clock_started=started,
        ):
            self.get_logger().warning(f"{topics.STATE}: {warning.text}")
            metrics = {**warning.metrics, "topic": self.resolve_topic_name(topics.STATE)}
            self.publish_status(
                StatusEvent("warning", self.mission, now_s, SOURCE, warning.text, metrics)
            )

    def _on_trajectory(self, data: bytes) -> None:
        # Checked before anything changes: a refused plan leaves the current one in force
        # (the guard reports it as `rejected` on /quad/status).
        admit_trajectory_bytes(len(data))
        stamp_ns = leading_stamp_ns(data)
        with self._lock:
            now_s = self._now_ns() * 1e-9
            token = self.ticks.begin_trajectory(None if stamp_ns is None else stamp_ns * 1e-9)
        self._builds.put((token, data, now_s, self.mission, time.perf_counter()))
        if stamp_ns is not None:
            # registered: a tick at or after its start now waits for it. The lockstep sim
            # holds its planning pause until it knows (DDS hands a large plan to the sim
            # and to this node at different times; quad_sim.lockstep)
            start_s = stamp_ns * 1e-9
            self.publish_status(
                StatusEvent(
                    "info",
                    self.mission,
                    now_s,
                    SOURCE,
                    f"trajectory received, starting at t={start_s:.3f} s",
                    {"trajectory_start_s": start_s},
                )
            )

    # --- the build worker ---------------------------------------------------------------

    def _build_loop(self) -> None:
        while True:
            item = self._builds.get()
            if item is None:
                return
            token, data, now_s, mission, wall0 = item
            prepared: PreparedTrajectory | None = None
            try:
                prepared = self._build(data, now_s, mission)
            except Exception as exc:  # refused (InputError, ValueError) or a bug: reported
                self.guard.handle(topics.TRAJECTORY, exc)
            try:
                self._install(token, prepared)
            except Exception as exc:  # a bug in one plan must not stop the worker
                self.guard.handle(topics.TRAJECTORY, exc)
                with self._lock:
                    self.ticks.building.pop(token, None)
                continue
            if prepared is None:
                continue
            self.build_wall_s.append(time.perf_counter() - wall0)
            traj = prepared.basis.traj
            if prepared.shift_s > 0.0:
                self.get_logger().warning(
                    f"trajectory arrived {prepared.shift_s:.3f} s late while holding: "
                    "starts at the next tick"
                )
            self.get_logger().info(
                f"trajectory {traj.mission!r}: {traj.num_samples} samples, "
                f"{traj.start_stamp_s:.3f} -> {traj.end_stamp_s:.3f} s, installed "
                f"{self.build_wall_s[-1]:.3f} s (wall) after it came, "
                + (
                    "before its start"
                    if self.install_late_s[-1] == 0.0
                    else f"{self.install_late_s[-1]:.3f} s after its start (taking over now)"
                )
            )

    def _build(self, data: bytes, now_s: float, mission: str) -> PreparedTrajectory:
        """Decode, check and build one trajectory (off the executor, without the lock but
        for taking the basis)."""
        traj = admitted_trajectory_cdr(data, now_s, mission)  # numpy: no message objects
        controller = self.controller
        for _ in range(MAX_STALE_BUILDS):
            with self._lock:
                basis = controller.trajectory_basis(traj)
            prepared = controller.build_trajectory(basis)
            with self._lock:
                if controller.basis_is_current(basis):
                    return prepared
        with self._lock:  # rare: the basis kept moving; build where it cannot
            return controller.build_trajectory(controller.trajectory_basis(traj))

    def _install(self, token: int, prepared: PreparedTrajectory | None) -> None:
        with self._lock:
            last = self.controller.last_stamp_s  # the tick before the install
            try:
                actions = self.ticks.end_trajectory(token, prepared, self._now_ns())
            except ControllerError:  # went stale since _build checked: build under the lock
                assert prepared is not None
                rebuilt = self.controller.build_trajectory(
                    self.controller.trajectory_basis(prepared.basis.requested)
                )
                actions = self.ticks.end_trajectory(token, rebuilt, self._now_ns())
                prepared = rebuilt
            if prepared is not None:
                self.trajectories_accepted += 1
                start = prepared.basis.traj.start_stamp_s
                self.install_late_s.append(0.0 if last is None else max(last - start, 0.0))
            self._perform(actions)

    def _on_status(self, msg: String) -> None:
        try:
            event = convert.status_from_msg(msg)
        except ValueError:
            return
        if event.source != SOURCE and event.event in ("accepted", "planned") and event.mission:
            self.mission = event.mission

    def _on_timer(self) -> None:
        if self.take_states_at_tick:
            self._take_queued_states()
        now_ns = self._now_ns()
        if self.keep_log:
            k = now_ns // self.period_ns
            self.tick_lateness_s.append((now_ns - k * self.period_ns) * 1e-9)
        with self._lock:
            self._perform(self.ticks.on_timer(now_ns))

    def _take_queued_states(self) -> None:
        """Every state already queued, through the state callback, before the tick."""
        sub = self._state_sub
        for _ in range(MAX_TAKEN_AT_TICK):
            try:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception as exc:  # destroyed, or undecodable: reported, the tick goes on
                self.guard.handle(topics.STATE, exc)
                return
            if got is None:
                return
            sub.callback(got[0])  # the guarded callback: a bad state is reported, not raised

    # --- publishing ---------------------------------------------------------------------

    def _perform(self, actions: TickActions) -> None:
        for action in actions.actions:
            if isinstance(action, TickCommand):
                self.cmd_pub.publish(convert.command_to_msg(action.command))
                if self.keep_log and action.kind is not CommandKind.REPEAT:
                    self.command_log.append(action.command)
                continue
            if action.notice is Notice.FAILSAFE:
                self.get_logger().warning(f"failsafe at t={action.stamp_s:.3f} s: {action.reason}")
            status = StatusEvent(
                event=action.status,
                mission=self.mission,
                stamp_s=action.stamp_s,
                source=SOURCE,
                reason=action.reason,
                metrics=dict(action.metrics),
            )
            self.publish_status(status)

    def destroy_node(self) -> None:
        self._builds.put(None)
        if self._builder.is_alive():
            self._builder.join(timeout=BUILD_JOIN_S)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(LqrNode, name="quad_lqr", args=args)


if __name__ == "__main__":
    sys.exit(main())
