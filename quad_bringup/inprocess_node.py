"""The rclpy side of :mod:`quad_bringup.testing`: the graph's nodes in one private Context.

The recorder (when asked), sim, LQR and planner are built with ``parameter_overrides`` from
their public constructors, in a private :class:`rclpy.Context` on their own domain, spun by
one executor in the caller's thread, and watched by a witness node that plays the user
(``/quad/mission`` out; ``/quad/status``, ``/quad/state`` and ``/quad/trajectory`` in).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory

from quad_bringup.monitor_node import deep
from quad_msgs_py import convert, topics, wire
from quad_msgs_py.admit import admit_trajectory_bytes
from quad_msgs_py.errors import QuadError
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent

__all__ = ["BUILD_ORDER", "InProcessNodes", "Witness", "node_constructors"]

#: the recorder first, so that it subscribes before anything is published; the planner last
BUILD_ORDER = ("recorder", "sim", "lqr", "planner")
#: stopped in this order (as ``quad run`` does): the recorder last sees everything
STOP_ORDER = ("planner", "lqr", "sim", "recorder")


def node_constructors() -> dict[str, Callable[..., Node]]:
    from quad_bag.recorder_node import RecorderNode
    from quad_lqr.node import LqrNode
    from quad_planner.node import PlannerNode
    from quad_sim.node import SimNode

    return {"recorder": RecorderNode, "sim": SimNode, "lqr": LqrNode, "planner": PlannerNode}


class Witness(Node):
    """Plays the user: sends missions, keeps every status event, state and plan it sees."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_test_user", **kwargs)
        self._lock = threading.Lock()
        self.events: list[StatusEvent] = []
        self.unparsable_status = 0
        self.stamps_s: list[float] = []
        self.states: list[np.ndarray] = []
        self.trajectories: list[ReferenceTrajectory] = []
        self.mission_pub = self.create_publisher(String, topics.MISSION, convert.QOS_EVENTS)
        self.status_sub = self.create_subscription(
            String, topics.STATUS, self._on_status, deep(topics.STATUS)
        )
        self.state_sub = self.create_subscription(
            Odometry, topics.STATE, self._on_state, deep(topics.STATE)
        )
        self.trajectory_sub = self.create_subscription(
            MultiDOFJointTrajectory,
            topics.TRAJECTORY,
            self._on_trajectory,
            convert.QOS_LATCHED,
            raw=True,
        )

    def _on_status(self, msg: String) -> None:
        try:
            event = convert.status_from_msg(msg)
        except ValueError:  # not a status event: some other publisher's junk
            self.unparsable_status += 1
            return
        with self._lock:
            self.events.append(event)

    def _on_state(self, msg: Odometry) -> None:
        try:
            state = convert.state_from_msg(msg)
        except ValueError:
            return
        with self._lock:
            self.stamps_s.append(state.stamp_s)
            self.states.append(state.as_vector())

    def _on_trajectory(self, data: bytes) -> None:
        try:
            admit_trajectory_bytes(len(data))
            traj = wire.trajectory_from_cdr(data)  # the LQR's numpy reading, the same record
        except (ValueError, QuadError):
            return
        with self._lock:
            self.trajectories.append(traj)

    def send_mission(self, yaml_text: str) -> None:
        self.mission_pub.publish(convert.mission_to_msg(yaml_text))

    def snapshot(self) -> tuple[list[StatusEvent], list[float], list[np.ndarray], list[Any]]:
        with self._lock:
            return (
                list(self.events),
                list(self.stamps_s),
                list(self.states),
                list(self.trajectories),
            )

    def latest_stamp_s(self) -> float:
        with self._lock:
            return max(self.stamps_s[-1], 0.0) if self.stamps_s else 0.0

    def event_count(self) -> int:
        with self._lock:
            return len(self.events)

    def events_since(self, index: int) -> list[StatusEvent]:
        with self._lock:
            return self.events[index:]


@contextmanager
def _discovery_on_localhost() -> Iterator[None]:
    """LOCALHOST discovery unless the caller chose a range; rcl reads it at init only."""
    key = "ROS_AUTOMATIC_DISCOVERY_RANGE"
    if os.environ.get(key):
        yield
        return
    os.environ[key] = "LOCALHOST"
    try:
        yield
    finally:
        os.environ.pop(key, None)


class InProcessNodes:
    """The nodes of one graph in a private Context and one executor (see the module doc)."""

    def __init__(self, params: Mapping[str, Mapping[str, Any]], domain_id: int) -> None:
        self.context = rclpy.Context()
        with _discovery_on_localhost():
            # no signal handlers: a Ctrl-C stays the test runner's, not a shutdown of this
            rclpy.init(
                context=self.context,
                domain_id=domain_id,
                signal_handler_options=SignalHandlerOptions.NO,
            )
        self.nodes: dict[str, Node] = {}
        self.extra: list[Node] = []
        self.executor = SingleThreadedExecutor(context=self.context)
        try:
            make = node_constructors()
            for role in BUILD_ORDER:
                if role not in params:
                    continue
                values = params[role]
                node = make[role](
                    context=self.context,
                    parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
                )
                self.nodes[role] = node
                self.executor.add_node(node)
                unknown = sorted(k for k in values if not node.has_parameter(k))
                if unknown:
                    known = sorted(node.get_parameters_by_prefix(""))
                    raise QuadError(
                        f"{role} parameters {unknown}: expected parameters of the {role} node "
                        f"({', '.join(known)}), got names it does not declare"
                    )
            self.witness = Witness(context=self.context)
            self.executor.add_node(self.witness)
        except BaseException:
            self.close()
            raise

    def add_node(self, node: Node) -> None:
        self.extra.append(node)
        self.executor.add_node(node)

    def spin_once(self, timeout_s: float) -> None:
        self.executor.spin_once(timeout_sec=timeout_s)

    def not_ready(self) -> list[str]:
        """What the witness has not matched yet (empty when the graph is ready)."""
        w = self.witness
        wanted = (
            ("/quad/mission subscribers (the planner)", w.mission_pub.get_subscription_count, 1),
            ("/quad/status publishers", w.status_sub.get_publisher_count, 3),
            ("/quad/state publishers", w.state_sub.get_publisher_count, 1),
            ("/quad/trajectory publishers", w.trajectory_sub.get_publisher_count, 1),
        )
        out = [f"{what}: {count()}/{n}" for what, count, n in wanted if count() < n]
        recorder = self.nodes.get("recorder")
        if recorder is not None:
            matched = recorder.summary().matched_publishers  # type: ignore[attr-defined]
            for name in sorted(topics.TOPIC_TYPES.keys() - topics.REQUEST_TOPICS):
                graph = w.count_publishers(name)
                if matched.get(name, 0) < graph:
                    out.append(f"recorder on {name}: {matched.get(name, 0)}/{graph} publishers")
        return out

    def finalize_recording(self) -> Path | None:
        recorder = self.nodes.get("recorder")
        if recorder is None:
            return None
        recorder.finalize("test")  # type: ignore[attr-defined]
        return Path(recorder.bag_dir)  # type: ignore[attr-defined]

    def close(self) -> None:
        """Executor, then the nodes (planner first, recorder last), then the context."""
        try:
            self.executor.shutdown()
            for node in self.extra:
                node.destroy_node()
            for role in STOP_ORDER:
                if role in self.nodes:
                    self.nodes.pop(role).destroy_node()
            witness = getattr(self, "witness", None)
            if witness is not None:
                witness.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)
