"""quad_foxglove: the live Foxglove view of a running graph (``quad serve --foxglove``).

``python -m quad_bringup.foxglove_node --ros-args -p address:=127.0.0.1:8765``

A thin rclpy shell around :class:`quad_bag.foxglove_ws.FoxgloveRelay`: raw subscriptions to
the contract's topics hand the received CDR bytes, undecoded, to the relay's bounded queue;
its sender thread gives them to the Foxglove SDK. ``/tf`` is derived from each state (the
wheels have no ``tf2_msgs``; :mod:`quad_bag.tf`).

Why it cannot slow the graph: it is a process of its own; the streams (state, commands,
wind) are subscribed only **while a client subscribes** to them (or to ``/tf``, derived from
the state), so a bridge nobody watches costs the graph nothing, and **best effort**, so DDS
writers keep no history and resend nothing for it and a bridge that falls behind loses
samples instead of holding anyone back; once woken, a callback takes the backlog of every
subscription itself (rclpy's executor costs more per message than relaying does); the events
and latched topics (status, trajectory, path, markers) are reliable (few messages, and a
late joiner needs the latched ones); the callbacks only append to a bounded queue that drops
its oldest entry (counted) when full; the SDK's per-client outbox drops the oldest for a
client that does not read. Mission requests are never subscribed (``topics.REQUEST_TOPICS``)
and ``/clock`` is not relayed (the server announces each state's stamp as its time instead).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, fields
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from quad_bag import message_definition, relay
from quad_bag.foxglove_ws import FoxgloveRelay, RelayTopic
from quad_msgs_py import topics
from quad_msgs_py.convert import QOS_STREAM, TOPIC_QOS
from quad_msgs_py.errors import ConfigError, QuadError
from quad_msgs_py.node import run_node
from quad_msgs_py.shell import GuardedNode, message_class

__all__ = ["BridgeConfig", "FoxgloveBridgeNode", "main"]

#: subscription depth per topic: what may queue in DDS between two executor wake-ups
DEPTH = 50
#: wall period of the check which streams some client wants
FOLLOW_PERIOD_S = 0.2
#: rounds of taking the backlog in one callback (bounded: the executor must see signals)
MAX_DRAIN_ROUNDS = 50


@dataclass(frozen=True)
class BridgeConfig:
    """Bridge settings (each a ROS parameter)."""

    address: str = relay.DEFAULT_ADDRESS
    queue_capacity: int = 2000
    client_backlog: int = 256

    def __post_init__(self) -> None:
        if min(self.queue_capacity, self.client_backlog) <= 0:
            raise ConfigError(
                "queue_capacity, client_backlog: expected > 0, got "
                f"{self.queue_capacity}, {self.client_backlog}"
            )


def relayed_topics() -> dict[str, str]:
    """The contract's topics the live view gets: all but requests and ``/clock``."""
    return {
        name: msgtype
        for name, msgtype in topics.TOPIC_TYPES.items()
        if name not in topics.REQUEST_TOPICS and name != topics.CLOCK
    }


class FoxgloveBridgeNode(GuardedNode):
    """Relays the graph to Foxglove clients; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("quad_foxglove", source="quad_foxglove", report_status=False, **kwargs)
        for f in fields(BridgeConfig):
            self.declare_parameter(f.name, f.default)
        cfg = BridgeConfig(
            **{f.name: self.get_parameter(f.name).value for f in fields(BridgeConfig)}
        )
        try:
            address = relay.parse_address(cfg.address, field_name="address")
        except QuadError as exc:
            raise ConfigError(str(exc)) from exc
        chosen = relayed_topics()
        latched = {n for n in chosen if TOPIC_QOS[n].durability == DurabilityPolicy.TRANSIENT_LOCAL}
        self.relay = FoxgloveRelay(
            address,
            [RelayTopic(n, t, message_definition(t), n in latched) for n, t in chosen.items()],
            derive_tf=True,
            queue_capacity=cfg.queue_capacity,
            client_backlog=cfg.client_backlog,
            log=self.get_logger().info,
        )
        self.address = self.relay.address
        self._types = chosen
        self._last_seq: dict[str, int] = {}
        self._streams = {n for n in chosen if TOPIC_QOS[n] is QOS_STREAM}
        self._subs: dict[str, Any] = {
            n: self._subscribe(n, t) for n, t in chosen.items() if n not in self._streams
        }
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(FOLLOW_PERIOD_S, self._follow_clients, clock=steady)

    def _follow_clients(self) -> None:
        """Subscribe to a stream while some client wants it; drop it when none does."""
        wanted = self.relay.wanted_topics()
        for name in sorted(self._streams):
            if name in wanted and name not in self._subs:
                self._subs[name] = self._subscribe(name, self._types[name])
            elif name not in wanted and name in self._subs:
                self.destroy_subscription(self._subs.pop(name))
                self._last_seq.pop(name, None)  # a gap while unsubscribed is no loss

    def _drain(self) -> None:
        """Relay what every subscription holds already, without a trip through the executor."""
        for _ in range(MAX_DRAIN_ROUNDS):
            taken = 0
            for name, sub in list(self._subs.items()):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is not None:
                    self._take(name, got[0], got[1])
                    taken += 1
            if not taken:
                return

    def _subscribe(self, name: str, msgtype: str) -> Any:
        contract = TOPIC_QOS[name]
        stream = contract is QOS_STREAM
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=DEPTH,
            reliability=ReliabilityPolicy.BEST_EFFORT if stream else contract.reliability,
            durability=contract.durability,
        )

        def on_message(data: bytes, info: dict[str, Any]) -> None:
            self._take(name, data, info)
            self._drain()

        return self.create_subscription(message_class(msgtype), name, on_message, qos, raw=True)

    def _take(self, name: str, data: bytes, info: dict[str, Any]) -> None:
        """Relay one message; a jump in the DDS sequence numbers counts samples never taken."""
        seq = info.get("publication_sequence_number")
        last = self._last_seq.get(name)
        if seq is not None and last is not None and seq > last + 1:
            self.relay.stats.missed[name] += seq - last - 1
        if seq is not None:
            self._last_seq[name] = seq
        self.relay.offer(name, data)

    def destroy_node(self) -> None:
        self.relay.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(FoxgloveBridgeNode, name="quad_foxglove", args=args)


if __name__ == "__main__":
    sys.exit(main())
