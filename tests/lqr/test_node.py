"""The LQR node over real DDS (in-process, private Context): ticks, switch, watchdog, rates.

A driver node plays the sim in lockstep: it publishes ``/clock(t_k)`` then ``state(t_k)``
from the real sim core, waits for the command stamped ``t_k`` and advances the sim by one
period with it. A twin :class:`TrackingController` fed the same states must produce the very
same commands (the node is a thin shell).
"""

from __future__ import annotations

import math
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


class PolyFlat:
    """A 9th-order flat trajectory (per axis) with given position derivatives 0..4 at both
    ends; exact derivatives, so a second one can start from a first one mid-flight."""

    def __init__(self, start: np.ndarray, end: np.ndarray, duration_s: float) -> None:
        rows = []
        for tt in (0.0, duration_s):
            for d in range(5):
                row = np.zeros(10)
                for p in range(d, 10):
                    row[p] = math.factorial(p) / math.factorial(p - d) * tt ** (p - d)
                rows.append(row)
        rhs = np.concatenate([start, end])  # (10, 3)
        self.coeffs = np.linalg.solve(np.array(rows), rhs)
        self.duration_s = duration_s

    def derivs(self, t_s: np.ndarray | float, count: int = 5) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        out = np.zeros((count, t.size, 3))
        for axis in range(3):
            c = self.coeffs[:, axis]
            for d in range(count):
                out[d, :, axis] = np.polynomial.polynomial.polyval(t, c)
                c = np.polynomial.polynomial.polyder(c)
        return out

    def reference(self, start_stamp_s: float) -> ReferenceTrajectory:
        t = np.linspace(0.0, self.duration_s, round(self.duration_s / 0.02) + 1)
        yaw = np.zeros((3, t.size))
        return reference_from_flat(t, self.derivs(t), yaw, start_stamp_s=start_stamp_s)


def _rest(pos: tuple[float, float, float]) -> np.ndarray:
    out = np.zeros((5, 3))
    out[0] = pos
    return out


def _send(rig: Rig, traj: ReferenceTrajectory) -> None:
    n = len(rig.node.controller._pending)
    rig.driver.traj_pub.publish(convert.trajectory_to_msg(traj))
    assert rig.spin_until(lambda: len(rig.node.controller._pending) > n, 5.0)
    rig.twin.set_trajectory(convert.trajectory_from_msg(convert.trajectory_to_msg(traj)))


@pytest.mark.parametrize("rate_hz", [10.0, 50.0, 100.0])
def test_state_in_command_out_at_each_tick(ros_context: Any, rate_hz: float) -> None:
    rig = Rig(ros_context, rate_hz)
    try:
        first = rig.tick(0)  # the first state gives the first command at once (t = 0)
        np.testing.assert_allclose(first.rotor_speed_cmd_rad_s, VEHICLE.hover_rotor_speed_rad_s)
        for k in range(1, round(1.0 * rate_hz)):
            rig.tick(k, check_wait=k <= 3)
        stamps = [c.stamp_s for c in rig.driver.commands]
        np.testing.assert_allclose(np.diff(stamps), 1.0 / rate_hz, atol=1e-9)  # one per tick
        assert rig.node.controller.mode == "hold"
        np.testing.assert_allclose(rig.sim.state.pos_w_m, 0.0, atol=0.05)
    finally:
        rig.close()


def test_trajectory_replaced_at_its_start_without_a_jump(ros_context: Any) -> None:
    rig = Rig(ros_context, 10.0)
    try:
        flat_a = PolyFlat(_rest((0.0, 0.0, 0.0)), _rest((2.0, 0.0, 1.0)), 4.0)
        _send(rig, flat_a.reference(start_stamp_s=0.5))
        for k in range(20):
            rig.tick(k)
        assert rig.node.controller.mode == "track"
        # B leaves A's exact flat state at 2.5 s (mid-flight, moving) for another goal; it
        # arrives early and must wait for its start.
        t_switch = 2.5
        flat_b = PolyFlat(flat_a.derivs(t_switch - 0.5)[:, 0, :], _rest((1.0, 1.0, 0.5)), 3.0)
        _send(rig, flat_b.reference(start_stamp_s=t_switch))
        cmds = np.array([rig.tick(k).rotor_speed_cmd_rad_s for k in range(20, 60)])
        steps = np.abs(np.diff(cmds, axis=0)).max(axis=1)  # steps[i]: cmds[i] -> cmds[i+1]
        switch = round(t_switch * 10) - 20 - 1  # the step into the first tick of B
        others = np.delete(steps, switch)
        assert steps[switch] <= np.percentile(others, 90) + 5.0, (steps[switch], others)
        assert rig.node.controller.mode == "hold"  # B ended at 5.5 s
        np.testing.assert_allclose(rig.sim.state.pos_w_m, [1.0, 1.0, 0.5], atol=0.1)
    finally:
        rig.close()


def test_watchdog_failsafe_and_recovery(ros_context: Any) -> None:
    rig = Rig(ros_context, 10.0)
    try:
        for k in range(10):
            rig.tick(k)
        # The state stops (the clock goes on): within 3 periods the node waits, beyond it
        # commands the failsafe at every tick and says so once.
        last_state_k = 9
        n = len(rig.driver.commands)
        for k in range(10, 16):
            rig.driver.publish(k * rig.dt, None)
            rig.spin_until(lambda: False, 0.03)
            age = (k - last_state_k) * rig.dt
            if age <= 3 * rig.dt + 1e-9:
                assert len(rig.driver.commands) == n, f"command without a fresh state at {k}"
            else:
                assert rig.spin_until(lambda n=n: len(rig.driver.commands) > n, 2.0)
                n = len(rig.driver.commands)
                assert rig.driver.commands[-1].stamp_s == pytest.approx(k * rig.dt)
                rig.sim.advance(rig.driver.commands[-1].rotor_speed_cmd_rad_s, rig.dt)
            if k < 13:
                rig.sim.advance(rig.driver.commands[-1].rotor_speed_cmd_rad_s, rig.dt)
        assert rig.spin_until(lambda: any(e.event == "failsafe" for e in rig.driver.events), 2.0)
        failsafe = [e for e in rig.driver.events if e.event == "failsafe"]
        assert len(failsafe) == 1 and failsafe[0].source == "quad_lqr"
        assert failsafe[0].stamp_s == pytest.approx(1.3) and "old" in (failsafe[0].reason or "")
        assert rig.node.controller.mode == "failsafe"
        # Fresh state returns: commands resume at the tick, "recovered" is published.
        rig.twin = rig.node.controller  # the twin no longer shares the history; skip it
        for k in range(16, 26):
            n = len(rig.driver.commands)
            rig.driver.publish(k * rig.dt, rig.state_at(k))
            assert rig.spin_until(lambda n=n: len(rig.driver.commands) > n, 2.0)
            rig.sim.advance(rig.driver.commands[-1].rotor_speed_cmd_rad_s, rig.dt)
        assert rig.spin_until(lambda: any(e.event == "recovered" for e in rig.driver.events), 2.0)
        recovered = next(e for e in rig.driver.events if e.event == "recovered")
        assert recovered.stamp_s == pytest.approx(1.6)
        assert rig.node.controller.mode == "hold"
        # A non-finite state goes straight to the failsafe at its tick.
        bad = VehicleState(2.6, np.full(3, np.nan), np.zeros(3), np.zeros(3), np.zeros(3))
        n = len(rig.driver.commands)
        rig.driver.publish(2.6, bad)
        assert rig.spin_until(lambda: len(rig.driver.commands) > n, 2.0)
        assert rig.spin_until(
            lambda: sum(e.event == "failsafe" for e in rig.driver.events) == 2, 2.0
        )
        assert "non-finite" in (rig.driver.events[-1].reason or "")
        assert np.all(np.isfinite(rig.driver.commands[-1].rotor_speed_cmd_rad_s))
    finally:
        rig.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_node_process_exits_cleanly_on_signals(sig: signal.Signals) -> None:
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
        proc.send_signal(sig)
        assert proc.wait(timeout=10.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
