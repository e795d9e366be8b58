"""rclpy shell of ``quad replay``: publishers with the recorded QoS, a wall-clock play loop.

Messages are published as the recorded serialized bytes (``Publisher.publish(bytes)`` is
rclpy's raw publish), so what subscribers receive is byte for byte what was recorded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

import quad_bag
from quad_bag import replay
from quad_msgs_py import topics
from quad_msgs_py.convert import QOS_STREAM
from quad_msgs_py.errors import QuadError
from quad_msgs_py.lifecycle import StopSignals, ignore_stop_signals
from quad_msgs_py.shell import message_class, qos_policies

__all__ = [
    "ReplayNode",
    "run",
]


class ReplayNode(Node):
    """Republishes ``chosen`` topics of a bag; :meth:`play` runs the passes."""

    def __init__(
        self,
        options: replay.ReplayOptions,
        info: quad_bag.BagInfo,
        chosen: list[quad_bag.TopicInfo],
        **kwargs: Any,
    ) -> None:
        super().__init__("quad_replay", **kwargs)
        self.options = options
        self.info = info
        self._pubs: dict[str, Any] = {}
        #: called with each message as it is published (the Foxglove relay of --foxglove)
        self.on_played: Callable[[quad_bag.RawMessage], None] | None = None
        self.unpublishable: list[str] = []
        for topic in chosen:
            try:
                cls = message_class(topic.msgtype)
            except QuadError:
                # /tf of a quad bag on the PyPI wheels (no tf2_msgs): still played to a relay
                self.unpublishable.append(topic.name)
                continue
            reliability, durability, depth = quad_bag.replay_qos(topic.offered_qos)
            reliability_policy, durability_policy = qos_policies(reliability, durability)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=depth,
                reliability=reliability_policy,
                durability=durability_policy,
            )
            self._pubs[topic.name] = self.create_publisher(cls, topic.name, qos)
        self._clock_pub = None
        if options.clock and topics.CLOCK not in info.counts:
            self._clock_pub = self.create_publisher(Clock, topics.CLOCK, QOS_STREAM)
        played = [t.name for t in chosen]
        messages = list(quad_bag.read_bag_raw(info.path, played))
        self.items = replay.schedule(messages, options.rate)
        self.published: dict[str, int] = dict.fromkeys(played, 0)
        self.passes = 0
        #: True once the replay must end (a signal, or the context shut down by the caller)
        self.stopping: Callable[[], bool] = lambda: not self.context.ok()

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Wait until every publisher is matched by at least one subscription."""
        deadline = time.monotonic() + timeout_s
        pubs = list(self._pubs.values()) + ([self._clock_pub] if self._clock_pub else [])
        while not self.stopping():
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return False

    def _publish_clock(self, items: list[replay.ReplayItem], elapsed_s: float) -> None:
        if self._clock_pub is None:
            return
        msg = Clock()
        ns = replay.clock_at(items, elapsed_s, self.options.rate)
        msg.clock.sec, msg.clock.nanosec = divmod(ns, 1_000_000_000)
        self._clock_pub.publish(msg)

    def play_pass(self) -> bool:
        """One pass through the bag; False when the context was shut down part way."""
        start = time.monotonic()
        clock_period_s = 1.0 / self.options.clock_hz
        self._publish_clock(self.items, 0.0)  # the pass starts at the first log time exactly
        next_clock = start + clock_period_s
        for item in self.items:
            target = start + item.offset_s
            while True:
                if self.stopping():
                    return False
                now = time.monotonic()
                if self._clock_pub is not None and now >= next_clock:
                    self._publish_clock(self.items, now - start)
                    next_clock = now + clock_period_s
                if now >= target:
                    break
                time.sleep(min(target - now, clock_period_s))
            pub = self._pubs.get(item.message.topic)
            if pub is not None:
                pub.publish(item.message.data)
            if self.on_played is not None:
                self.on_played(item.message)
            elif pub is None:
                continue  # neither on the graph nor to a relay: not played
            self.published[item.message.topic] += 1
        self._publish_clock(self.items, float("inf"))
        self.passes += 1
        return True

    def play(self) -> dict[str, int]:
        """All passes (one, or until shutdown with ``loop``); counts published per topic."""
        try:
            while self.items and self.play_pass() and self.options.loop:
                pass
            if not self.stopping():
                for pub in self._pubs.values():  # reliable delivery of the tail before exit
                    pub.wait_for_all_acked(Duration(seconds=2.0))
        except Exception:
            if self.context.ok():
                raise
            # else: a publish raced the shutdown (Ctrl-C, or the context closed by the caller)
        return dict(self.published)


def run(
    options: replay.ReplayOptions, info: quad_bag.BagInfo, chosen: list[quad_bag.TopicInfo]
) -> int:
    """``quad replay`` after argument checks: :meth:`play` until done or SIGINT/SIGTERM.

    As in :func:`quad_msgs_py.node.run_node`: the signals set a flag that the play loop
    checks, rclpy gets no signal handlers (which would shut the context down under a
    publish), and the node and context are torn down in order; exit 0.
    """
    stop = StopSignals().install()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node: ReplayNode | None = None
    relay = None
    started = time.monotonic()
    try:
        node = ReplayNode(options, info, chosen)
        node.stopping = lambda: stop.requested or not rclpy.ok()
        if node.unpublishable:
            node.get_logger().warning(
                f"not republished on the graph (type not importable here): {node.unpublishable}"
            )
        if options.foxglove is not None:
            from quad_bag.foxglove_replay import start_relay

            relay = start_relay(options.foxglove, info, chosen, log=node.get_logger().info)
            node.on_played = lambda m: relay.offer(m.topic, m.data, m.log_time_ns)
        if options.wait_for_subscribers_s > 0.0 and not node.wait_for_subscribers(
            options.wait_for_subscribers_s
        ):
            node.get_logger().warning(
                f"a topic has no subscriber after {options.wait_for_subscribers_s} s; playing"
            )
        if options.delay_s > 0.0:
            stop.wait(options.delay_s)
        node.get_logger().info(
            f"replaying {len(node.items)} messages on {sorted(node.published)} from {info.path} "
            f"at rate {options.rate}" + (" (loop)" if options.loop else "")
        )
        started = time.monotonic()
        node.play()
    finally:
        if node is not None:
            counts = ", ".join(f"{n}={c}" for n, c in sorted(node.published.items()))
            print(
                f"quad replay: published {sum(node.published.values())} messages in "
                f"{time.monotonic() - started:.2f} s ({node.passes} pass(es)): {counts}",
                flush=True,
            )
            node.destroy_node()
        if relay is not None:
            relay.close()
        rclpy.try_shutdown()
        ignore_stop_signals()  # only exiting from here (see quad_msgs_py.lifecycle)
    return 0
