"""The LQR node over real DDS (in-process, private Context): its wiring to the tick core.

The protocol itself (ticks, waits, watchdog, repeats, re-arm, trajectory switch, rates) is
tested without DDS in tests/lqr/test_ticks.py. Here a driver node plays the sim in lockstep:
it publishes ``/clock(t_k)`` then ``state(t_k)`` from the real sim core, waits for the command
stamped ``t_k`` and advances the sim by one period with it. A twin
:class:`TrackingController` fed the same states must produce the very same commands (the
node is a thin shell), and the core's events come out on ``/quad/status``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_lqr.controller import TrackingController
from quad_lqr.gains import load_profile
from quad_lqr.node import LqrNode
from quad_msgs_py import convert, topics
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.flatness import reference_from_flat
from quad_sim.core import Simulation, load_sim_config

pytestmark = pytest.mark.ros
VEHICLE = load_vehicle()
ROOT = Path(__file__).resolve().parents[2]


class Driver(Node):
    def __init__(self, context: Any) -> None:
        super().__init__("lqr_test_driver", context=context)
        qos = convert.TOPIC_QOS
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, qos[topics.CLOCK])
        self.state_pub = self.create_publisher(Odometry, topics.STATE, qos[topics.STATE])
        self.traj_pub = self.create_publisher(
            MultiDOFJointTrajectory, topics.TRAJECTORY, qos[topics.TRAJECTORY]
        )
        self.status_pub = self.create_publisher(String, topics.STATUS, qos[topics.STATUS])
        self.commands: list[ActuatorCommand] = []
        self.events: list[StatusEvent] = []
        self.create_subscription(
            JointState,
            topics.ACTUATOR_CMD,
            lambda m: self.commands.append(convert.command_from_msg(m)),
            qos[topics.ACTUATOR_CMD],
        )
        self.create_subscription(
            String,
            topics.STATUS,
            lambda m: self.events.append(convert.status_from_msg(m)),
            qos[topics.STATUS],
        )

    def publish(self, t_s: float, state: VehicleState | None) -> None:
        self.clock_pub.publish(convert.clock_to_msg(t_s))
        if state is not None:
            self.state_pub.publish(convert.state_to_msg(state))


class Rig:
    """Node + driver + executor; the sim core as the plant."""

    def __init__(self, context: Any, rate_hz: float, profile: str = "tuned") -> None:
        self.rate_hz = rate_hz
        self.dt = 1.0 / rate_hz
        self.node = LqrNode(
            context=context,
            parameter_overrides=[
                Parameter("use_sim_time", value=True),
                Parameter("rate_hz", value=float(rate_hz)),
                Parameter("profile", value=profile),
            ],
        )
        self.driver = Driver(context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.driver)
        self.twin = TrackingController(VEHICLE, load_profile(profile), rate_hz)
        self.sim = Simulation(VEHICLE, load_sim_config(), seed=1)
        self.spin_until(
            lambda: (
                self.driver.state_pub.get_subscription_count() >= 1
                and self.driver.clock_pub.get_subscription_count() >= 1
                and self.node.cmd_pub.get_subscription_count() >= 1
                and self.node.status_pub.get_subscription_count() >= 1
                and self.driver.traj_pub.get_subscription_count() >= 1
            ),
            10.0,
        )
        # The node's clock follows /clock only once the time source has seen a message.
        self.driver.publish(0.0, None)
        self.spin_until(lambda: self.node.get_clock().now().nanoseconds == 0, 0.3)

    def spin_until(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not pred():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.005)
        return True

    def state_at(self, k: int) -> VehicleState:
        s = self.sim.state
        return VehicleState(k * self.dt, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s)

    def tick(self, k: int, *, check_wait: bool = False) -> ActuatorCommand:
        """Lockstep tick k: clock, (a pause without the state), state, command, advance."""
        n = len(self.driver.commands)
        state = self.state_at(k)
        self.driver.publish(k * self.dt, None)
        if check_wait:  # the clock reached t_k but its state has not come: no command yet
            self.spin_until(lambda: False, 0.03)
            assert len(self.driver.commands) == n, f"command before the state of tick {k}"
        self.driver.publish(k * self.dt, state)
        assert self.spin_until(lambda: len(self.driver.commands) > n, 5.0), f"no command {k}"
        assert len(self.driver.commands) == n + 1
        cmd = self.driver.commands[-1]
        assert cmd.stamp_s == pytest.approx(k * self.dt, abs=1e-9)
        twin = self.twin.step(state)
        np.testing.assert_allclose(cmd.rotor_speed_cmd_rad_s, twin.rotor_speed_cmd_rad_s, atol=1e-6)
        self.sim.advance(cmd.rotor_speed_cmd_rad_s, self.dt)
        return cmd

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.driver.destroy_node()


def _hop(start_stamp_s: float) -> ReferenceTrajectory:
    """A 2 s rest-to-rest climb of 0.3 m (quintic), planner-style samples every 20 ms."""
    t = np.linspace(0.0, 2.0, 101)
    tau = t / 2.0
    z = 0.3 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    dz = 0.3 * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / 2.0
    ddz = 0.3 * (60 * tau - 180 * tau**2 + 120 * tau**3) / 4.0
    derivs = np.zeros((5, t.size, 3))
    derivs[0, :, 2], derivs[1, :, 2], derivs[2, :, 2] = z, dz, ddz
    return reference_from_flat(t, derivs, np.zeros((3, t.size)), start_stamp_s=start_stamp_s)


def _send(rig: Rig, traj: ReferenceTrajectory) -> None:
    n = rig.node.trajectories_accepted
    rig.driver.traj_pub.publish(convert.trajectory_to_msg(traj))
    assert rig.spin_until(lambda: rig.node.trajectories_accepted > n, 5.0)
    rig.twin.set_trajectory(convert.trajectory_from_msg(convert.trajectory_to_msg(traj)))


def test_topics_reach_the_tick_core_and_its_actions_are_published(ros_context: Any) -> None:
    rig = Rig(ros_context, 10.0)
    try:
        # The mission name comes from another node's "planned" status; events carry it.
        planned = StatusEvent("planned", "wiring", source="planner")
        rig.driver.status_pub.publish(convert.status_to_msg(planned))
        assert rig.spin_until(lambda: rig.node.mission == "wiring", 5.0)
        first = rig.tick(0)  # the first state gives the first command at once (t = 0)
        np.testing.assert_allclose(first.rotor_speed_cmd_rad_s, VEHICLE.hover_rotor_speed_rad_s)
        _send(rig, _hop(start_stamp_s=0.3))
        for k in range(1, 10):  # the timer on /clock, the state, the twin's commands
            rig.tick(k, check_wait=k <= 2)
        assert rig.node.controller.mode == "track" and rig.node.commands_sent == 10
        # The state stops, the clock goes on: the failsafe at 1.3 s, said on /quad/status.
        for k in range(10, 14):
            rig.driver.publish(k * rig.dt, None)
            rig.spin_until(lambda: False, 0.03)
        assert rig.spin_until(lambda: any(e.event == "failsafe" for e in rig.driver.events), 2.0)
        failsafe = next(e for e in rig.driver.events if e.event == "failsafe")
        assert (failsafe.source, failsafe.mission) == ("quad_lqr", "wiring")
        assert failsafe.stamp_s == pytest.approx(1.3) and "old" in (failsafe.reason or "")
        assert rig.driver.commands[-1].stamp_s == pytest.approx(1.3) and rig.node.in_failsafe
        # A fresh state: tracking again, "recovered" published.
        rig.driver.publish(1.4, rig.state_at(14))
        assert rig.spin_until(lambda: any(e.event == "recovered" for e in rig.driver.events), 2.0)
        assert rig.driver.commands[-1].stamp_s == pytest.approx(1.4) and not rig.node.in_failsafe
        # A state the stream refuses (older than the newest) is reported, not followed.
        rig.driver.publish(1.4, rig.state_at(2))
        assert rig.spin_until(lambda: any(e.event == "rejected" for e in rig.driver.events), 2.0)
        assert rig.node.ticks.latest_state is not None
        assert rig.node.ticks.latest_state.stamp_s == pytest.approx(1.4)
    finally:
        rig.close()


def test_node_process_exits_cleanly_on_sigterm() -> None:
    """SIGTERM here; SIGINT to the node process is in tests/lqr/test_graph.py and both, at
    random moments, in tests/bringup/test_shutdown.py."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "quad_lqr.node", "--ros-args", "-p", "rate_hz:=50.0"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=dict(os.environ),
    )
    try:
        deadline = time.monotonic() + 20.0
        seen = b""
        assert proc.stdout is not None
        os.set_blocking(proc.stdout.fileno(), False)
        while b"LQR profile" not in seen and time.monotonic() < deadline:
            chunk = proc.stdout.read() or b""
            seen += chunk
            assert proc.poll() is None, seen.decode(errors="replace")
            time.sleep(0.05)
        assert b"LQR profile" in seen, seen.decode(errors="replace")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
