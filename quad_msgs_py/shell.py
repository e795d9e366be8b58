"""The rclpy shell every quad node is built on: guarded callbacks and status reporting.

:class:`GuardedNode` is an ``rclpy.node.Node`` whose ``create_subscription`` and
``create_timer`` wrap every callback in the node's :class:`~quad_msgs_py.guard.CallbackGuard`,
so no callback of any node can be created unguarded. A refused message becomes a
``rejected`` event on ``/quad/status`` (``error`` when a handler raised something it did not
mean to), with the topic and the reason; the node keeps spinning.

It also owns the node's ``/quad/status`` publisher (``status_pub``) and can watch topics that
must have a single publisher (``/quad/actuator_cmd``, ``/quad/state``): a second one is
reported as a ``warning`` naming the publishing nodes, once per change.

The rclpy bits every shell needs are here too, once: :func:`message_class` (a generated
message class from its ``pkg/msg/Type`` name; the wheels carry no ``rosidl_runtime_py``)
and :func:`qos_policies` (rosbag2's lower-case policy names to rclpy's enums).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterable
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from std_msgs.msg import String

from quad_msgs_py import convert, topics
from quad_msgs_py.errors import QuadError
from quad_msgs_py.guard import CallbackGuard, Incident, incident_event
from quad_msgs_py.lifecycle import stop_requested
from quad_msgs_py.types import StatusEvent

__all__ = ["GuardedNode", "message_class", "qos_policies"]


def message_class(msgtype: str) -> Any:
    """The generated Python class of ``pkg/msg/Type`` (rclpy needs it even for raw
    subscriptions); a malformed or unknown name raises :class:`QuadError` saying which."""
    pkg, kind, name = [*msgtype.split("/"), "", "", ""][:3]
    if not pkg or kind != "msg" or not name or msgtype.count("/") != 2:
        raise QuadError(f"message type: expected 'pkg/msg/Type', got {msgtype!r}")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise QuadError(f"message type {msgtype!r}: not importable here ({exc})") from exc


def qos_policies(reliability: str, durability: str) -> tuple[ReliabilityPolicy, DurabilityPolicy]:
    """rosbag2's policy names (``reliable``, ``best_effort``; ``transient_local``,
    ``volatile``) as rclpy's enums; another name raises :class:`QuadError`."""
    try:
        return ReliabilityPolicy[reliability.upper()], DurabilityPolicy[durability.upper()]
    except KeyError as exc:
        raise QuadError(
            f"QoS: expected reliability reliable|best_effort and durability "
            f"transient_local|volatile, got {reliability!r}, {durability!r}"
        ) from exc


#: Most messages one drained callback takes after its own (a bound on one callback's time).
DRAIN_MAX = 500

#: How often single-publisher topics are checked [s of wall time].
PUBLISHER_WATCH_PERIOD_S = 1.0


class GuardedNode(Node):
    """A Node whose callbacks cannot kill it (see the module docstring).

    ``source`` names the node in status events; ``mission_name`` (overridable) is the mission
    the events are about. ``unthrottled`` topics report every incident (missions must each
    get their answer); the others at most one per second with a count of the rest.
    ``report_status=False`` logs incidents without publishing them.
    """

    def __init__(
        self,
        node_name: str,
        *,
        source: str,
        unthrottled: Iterable[str] = (),
        report_status: bool = True,
        **kwargs: Any,
    ) -> None:
        # Before Node.__init__: it already creates a subscription (rclpy's /clock time source,
        # guarded too: a hostile /clock message must not kill the node either).
        self.source = source
        self._unthrottled = frozenset(unthrottled)
        self.guard = CallbackGuard(
            report=self._report_incident,
            now_s=time.monotonic,
            passthrough=(ExternalShutdownException,),
            ignore=(InvalidHandle,),
        )
        super().__init__(node_name, **kwargs)
        # A node that only observes (the recorder) logs its incidents instead: a publisher
        # of its own on /quad/status would change what it records.
        self.status_pub = (
            self.create_publisher(String, topics.STATUS, convert.TOPIC_QOS[topics.STATUS])
            if report_status
            else None
        )
        self._publisher_counts: dict[str, tuple[str, ...]] = {}

    # --- guarded entities ------------------------------------------------------------------

    def create_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[..., Any],
        *args: Any,
        drain: bool = False,
        drain_while: Callable[[], bool] = lambda: True,
        **kwargs: Any,
    ) -> Any:
        """A guarded subscription. ``drain=True`` (a message-only callback): once woken, the
        callback also takes every message already queued on this subscription, in order, each
        guarded on its own, instead of one executor round per message. rclpy's executor costs
        far more per message than a short callback (a wait set or an event each): a node that
        only follows a stream (the planner's states) keeps up with a lockstep flight then.
        ``drain_while`` is asked before each further take: False leaves the rest queued for
        the executor's next round (e.g. once the stream is ahead of the node's clock). A
        stopping process takes no more: a planner behind a lockstep flight had seconds of
        states queued at the stop, and drained them all before it saw the signal."""
        wrapped = self.guard.wrap(topic, callback, throttle=topic not in self._unthrottled)
        if not drain:
            return super().create_subscription(msg_type, topic, wrapped, *args, **kwargs)
        raw = bool(kwargs.get("raw", False))
        subs: list[Any] = []

        def drained(msg: Any) -> None:
            wrapped(msg)
            for _ in range(DRAIN_MAX):
                if stop_requested() or not drain_while():
                    return
                try:
                    with subs[0].handle:
                        got = subs[0].handle.take_message(subs[0].msg_type, raw)
                except InvalidHandle:
                    return  # the node is being destroyed
                except Exception as exc:  # an undecodable message: reported, the rest waits
                    self.guard.handle(topic, exc, throttle=topic not in self._unthrottled)
                    return
                if got is None:
                    return
                wrapped(got[0])

        subs.append(super().create_subscription(msg_type, topic, drained, *args, **kwargs))
        return subs[0]

    def create_timer(
        self, timer_period_sec: float, callback: Callable[..., Any], *args: Any, **kwargs: Any
    ) -> Any:
        name = f"timer {getattr(callback, '__name__', 'callback')}"
        return super().create_timer(
            timer_period_sec, self.guard.wrap(name, callback), *args, **kwargs
        )

    # --- status ----------------------------------------------------------------------------

    def mission_name(self) -> str:
        """The mission status events are about (nodes that know one override this)."""
        return ""

    def status_stamp_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def publish_status(self, event: StatusEvent) -> None:
        if self.status_pub is not None:
            self.status_pub.publish(convert.status_to_msg(event))

    def _report_incident(self, incident: Incident) -> None:
        suppressed = (
            f" ({incident.suppressed} more since the last report)" if incident.suppressed else ""
        )
        self.get_logger().warning(
            f"{incident.event} on {incident.topic}: {incident.reason}{suppressed}"
        )
        self.publish_status(
            incident_event(incident, self.source, self.mission_name(), self.status_stamp_s())
        )

    # --- single-publisher topics -----------------------------------------------------------

    def watch_single_publisher(self, topic_names: Iterable[str]) -> None:
        """Report a ``warning`` whenever one of ``topic_names`` has more than one publisher."""
        watched = tuple(topic_names)
        steady = Clock(clock_type=ClockType.STEADY_TIME)

        def check() -> None:
            for name in watched:
                infos = self.get_publishers_info_by_topic(name)
                nodes = tuple(
                    sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos)
                )
                if nodes == self._publisher_counts.get(name, ()):
                    continue
                before = self._publisher_counts.get(name, ())
                self._publisher_counts[name] = nodes
                if len(nodes) > 1:
                    self.publish_status(
                        StatusEvent(
                            event="warning",
                            mission=self.mission_name(),
                            stamp_s=self.status_stamp_s(),
                            source=self.source,
                            reason=(
                                f"{name}: {len(nodes)} publishers ({', '.join(nodes)}); "
                                "expected one"
                            ),
                            metrics={"topic": name, "publishers": list(nodes)},
                        )
                    )
                elif len(before) > 1:
                    self.get_logger().info(f"{name}: one publisher again ({', '.join(nodes)})")

        self.create_timer(PUBLISHER_WATCH_PERIOD_S, check, clock=steady)
