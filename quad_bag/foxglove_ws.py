"""A Foxglove WebSocket server that relays serialized ROS messages (``foxglove-sdk``).

Used by the live bridge (:mod:`quad_bringup.foxglove_node`, fed by raw rclpy subscriptions)
and by ``quad replay BAG --foxglove`` (fed by the replay loop). No rclpy here.

* **No re-encoding.** One SDK channel per topic, schema encoding ``ros2msg`` with the full
  concatenated ``.msg`` definition (as in the bags), message encoding ``cdr``: the bytes the
  graph published, or the bag holds, are what a client receives.
* **/tf.** A source without ``/tf`` (the live graph on the PyPI wheels, an older bag) gets it
  derived from each ``/quad/state`` (:mod:`quad_bag.tf`), only while a client subscribes.
* **Sim time.** Messages are logged at their header stamp (sim time; unstamped ones at the
  newest stamp before them) and the server announces the newest state stamp as its time
  (``Capability.Time``), so plots and the 3D panel run on the flight's timeline.
* **Latched topics** (trajectory, path, markers, accepted mission: published once per
  mission) are sent again to each new subscriber, as a transient_local subscription would
  get them.
* **Never blocking the producer.** :meth:`FoxgloveRelay.offer` only appends to a bounded
  :class:`~quad_bag.relay.RelayQueue` (oldest dropped and counted when full); a sender thread
  hands messages to the SDK, whose per-client outbox (``client_backlog`` messages) drops the
  oldest for a client that does not read. A stalled or dead client costs the graph nothing.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from quad_bag import tf
from quad_bag.msgdefs import definition_has_leading_stamp
from quad_bag.relay import Address, RelayItem, RelayQueue, RelayStats, SimTime
from quad_msgs_py import topics
from quad_msgs_py.cdr import leading_stamp_ns

__all__ = ["FoxgloveRelay", "RelayTopic"]

#: wall period of the drop report (log line and a status message to the clients)
STATS_PERIOD_S = 10.0
#: wall period of the sender: what gathered in the queue goes out in one batch (a viewer
#: draws at tens of Hz; a wake-up per message cost more CPU than the relaying itself)
SEND_PERIOD_S = 0.02
#: wall period of the server-time announcement (the newest state's stamp)
TIME_PERIOD_S = 0.1


@dataclass(frozen=True)
class RelayTopic:
    """A topic to advertise: its type, full ``ros2msg`` definition, and whether it is latched."""

    name: str
    msgtype: str
    msgdef: str
    latched: bool = False


class FoxgloveRelay:
    """The server, its channels and the sender thread; :meth:`offer` from any thread."""

    def __init__(
        self,
        address: Address,
        relay_topics: Sequence[RelayTopic],
        *,
        derive_tf: bool,
        queue_capacity: int = 2000,
        client_backlog: int = 256,
        name: str = "quad",
        log: Callable[[str], None] = print,
    ) -> None:
        self._log = log
        self.queue = RelayQueue(queue_capacity)
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        self._stamped: dict[str, bool] = {}
        self._latched = {t.name for t in relay_topics if t.latched}
        self._latest: dict[str, tuple[bytes, int]] = {}
        wanted = list(relay_topics)
        self.derive_tf = derive_tf and not any(t.name == tf.TF_TOPIC for t in wanted)
        if self.derive_tf:
            tf.warm_up()
            wanted.append(RelayTopic(tf.TF_TOPIC, tf.TF_MSGTYPE, tf.tf_message_definition()))
        for topic in wanted:
            schema = foxglove.Schema(
                name=topic.msgtype, encoding="ros2msg", data=topic.msgdef.encode("utf-8")
            )
            self._channels[topic.name] = foxglove.Channel(
                topic.name, schema=schema, message_encoding="cdr", context=self._context
            )
            self._stamped[topic.name] = definition_has_leading_stamp(topic.msgdef, topic.msgtype)
        self._sim = SimTime()
        # The SDK's own log (connections; "outbox for client ... full" when a client does not
        # read and its oldest messages are dropped: the SDK counts those per client but does
        # not expose the count) goes to this process's log. Only the first call has effect.
        foxglove.set_log_level("INFO")
        self._server = foxglove.start_server(
            name=name,
            host=address.host,
            port=address.port,
            capabilities=[Capability.Time],
            server_listener=_Listener(self),
            context=self._context,
            message_backlog_size=client_backlog,
        )
        self.address = Address(address.host, self._server.port)
        self._reported_drops = 0
        self._thread = threading.Thread(target=self._send_loop, name="foxglove-relay", daemon=True)
        self._thread.start()
        log(
            f"foxglove bridge on ws://{self.address} ({len(self._channels)} channels: "
            f"{', '.join(sorted(self._channels))})"
        )

    @property
    def topics(self) -> list[str]:
        return sorted(self._channels)

    @property
    def stats(self) -> RelayStats:
        return self.queue.stats

    def wanted_topics(self) -> set[str]:
        """Topics some client subscribes to (the state too while ``/tf`` is derived for one)."""
        wanted = {name for name, ch in self._channels.items() if ch.has_sinks()}
        if self.derive_tf and tf.TF_TOPIC in wanted:
            wanted.add(topics.STATE)
        return wanted

    def offer(self, topic: str, data: bytes, log_time_ns: int | None = None) -> None:
        """Queue one serialized message (never blocks; ``None``: log at its sim-time stamp)."""
        self.queue.put(RelayItem(topic, data, -1 if log_time_ns is None else log_time_ns))

    def close(self) -> RelayStats:
        """Send what is queued (up to 2 s), stop the server; the final counts."""
        self.queue.close()
        self._thread.join(timeout=2.0)
        self._server.stop()
        cpu = time.process_time()
        self._log(f"foxglove bridge stopped: {self.stats.line()}; process cpu {cpu:.2f} s")
        return self.stats

    # -- the sender thread

    def _send_loop(self) -> None:
        next_report = time.monotonic() + STATS_PERIOD_S
        next_time = 0.0
        while True:
            batch = self.queue.take(timeout_s=SEND_PERIOD_S)
            newest_state_ns = -1
            for item in batch:
                try:
                    log_ns = self._send(item)
                except Exception as exc:  # one bad message never stops the relay
                    self._log(f"foxglove bridge: {item.topic} not relayed: {exc}")
                    continue
                if item.topic == topics.STATE:
                    newest_state_ns = max(newest_state_ns, log_ns)
            now = time.monotonic()
            if newest_state_ns >= 0 and now >= next_time:
                # at most 10 Hz: time messages travel in the SDK's control queue, and a
                # client whose control queue fills is disconnected (one per state did that)
                self._server.broadcast_time(newest_state_ns)
                next_time = now + TIME_PERIOD_S
            if not batch and self.queue.closed:
                return
            if time.monotonic() >= next_report:
                next_report = time.monotonic() + STATS_PERIOD_S
                self._report_drops()

    def _send(self, item: RelayItem) -> int:
        """Hand one message to the SDK; its log time."""
        channel = self._channels.get(item.topic)
        if channel is None:
            return -1
        stamp = leading_stamp_ns(item.data) if self._stamped[item.topic] else None
        log_ns = self._sim.observe(stamp) if item.log_time_ns < 0 else item.log_time_ns
        if item.topic in self._latched:
            self._latest[item.topic] = (item.data, log_ns)
        channel.log(item.data, log_time=log_ns)
        self.queue.mark_sent(item.topic)
        if item.topic == topics.STATE:
            tf_channel = self._channels.get(tf.TF_TOPIC) if self.derive_tf else None
            if tf_channel is not None and tf_channel.has_sinks():
                tf_channel.log(tf.tf_from_state_cdr(item.data), log_time=log_ns)
                self.queue.mark_sent(tf.TF_TOPIC)
        return log_ns

    def _report_drops(self) -> None:
        lost = self.stats.dropped.total() + self.stats.missed.total()
        if lost == self._reported_drops:
            return
        self._reported_drops = lost
        line = f"foxglove bridge falling behind: {self.stats.line()}"
        self._log(line)
        self._server.publish_status(line, foxglove.StatusLevel.Warning, id="quad-relay-drops")

    def resend_latched(self, topic: str) -> None:
        """A new subscriber of a latched topic gets its newest message (SDK thread)."""
        latest = self._latest.get(topic)
        channel = self._channels.get(topic)
        if latest is not None and channel is not None:
            channel.log(latest[0], log_time=latest[1])


class _Listener(ServerListener):
    """Only subscriptions matter here (the protocol's other callbacks keep their no-ops)."""

    def __init__(self, relay: FoxgloveRelay) -> None:
        self._relay = relay

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        del client
        self._relay.resend_latched(channel.topic)
