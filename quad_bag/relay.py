"""The pure parts of the Foxglove relay (:mod:`quad_bag.foxglove_ws` serves them).

A relay forwards serialized ROS messages (CDR bytes, as recorded or as received) to viewers
without decoding them. Its producer is the graph (an rclpy callback) or a replay loop and
must never wait for a viewer, so between the two sits a :class:`RelayQueue`: bounded, never
blocking, dropping its oldest entry when full and counting what it dropped per topic.
"""

from __future__ import annotations

import threading
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Final

from quad_bag.layout import BagError

__all__ = [
    "DEFAULT_ADDRESS",
    "Address",
    "RelayItem",
    "RelayQueue",
    "RelayStats",
    "SimTime",
    "parse_address",
]

#: Where the bridge listens unless told otherwise: this machine only. Another address
#: (a LAN interface, 0.0.0.0) exposes the graph's data to that network, so it must be named.
DEFAULT_ADDRESS: Final = "127.0.0.1:8765"


@dataclass(frozen=True)
class Address:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


def parse_address(text: str, *, field_name: str = "--foxglove") -> Address:
    """``HOST:PORT``, ``HOST`` (port 8765) or ``:PORT`` / ``PORT`` (host 127.0.0.1).

    Port 0 lets the OS choose a free one. A bad value raises :class:`BagError` naming the
    field, what was expected and what came.
    """
    default = parse_default()
    raw = text.strip()
    if not raw:
        return default
    host, sep, port_text = raw.rpartition(":")
    if not sep:
        host, port_text = (default.host, raw) if raw.isdigit() else (raw, str(default.port))
    host = host.strip("[]") or default.host
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535 or any(c.isspace() for c in host):
        raise BagError(
            f"{field_name}: expected HOST:PORT with a port in 0..65535 (e.g. {DEFAULT_ADDRESS}), "
            f"got {text!r}"
        )
    return Address(host, port)


def parse_default() -> Address:
    host, _, port = DEFAULT_ADDRESS.rpartition(":")
    return Address(host, int(port))


@dataclass(frozen=True)
class RelayItem:
    """One serialized message for the viewers, at ``log_time_ns`` (sim time)."""

    topic: str
    data: bytes
    log_time_ns: int


@dataclass
class RelayStats:
    """Per topic: messages offered to the relay, sent to the viewers, dropped unsent, and
    ``missed``: published but never received (the live bridge's best-effort subscriptions
    lose samples rather than slow the graph; counted from the DDS sequence numbers)."""

    received: Counter[str] = field(default_factory=Counter)
    sent: Counter[str] = field(default_factory=Counter)
    dropped: Counter[str] = field(default_factory=Counter)
    missed: Counter[str] = field(default_factory=Counter)

    def line(self) -> str:
        """One log line: totals, then the topics that lost messages."""
        lost = ", ".join(f"{t}={n}" for t, n in sorted(self.dropped.items()) if n)
        missed = ", ".join(f"{t}={n}" for t, n in sorted(self.missed.items()) if n)
        return (
            f"received {self.received.total()}, sent {self.sent.total()}, "
            f"dropped {self.dropped.total()}"
            + (f" ({lost})" if lost else "")
            + f", missed {self.missed.total()}"
            + (f" ({missed})" if missed else "")
        )


class RelayQueue:
    """A bounded FIFO that never blocks its producer: when full, the oldest item is dropped.

    Why the oldest: a viewer wants the present; a stale message behind a slow consumer is
    worth less than the new one. Thread-safe (one or more producers, one consumer). A put
    does not wake the consumer: waking a thread per message (a GIL hand-over each) cost more
    than relaying it, so the consumer takes what has gathered at its own cadence.
    """

    def __init__(self, capacity: int) -> None:
        if capacity <= 0:
            raise BagError(f"relay queue capacity: expected > 0, got {capacity}")
        self.capacity = capacity
        self.stats = RelayStats()
        self._items: deque[RelayItem] = deque()
        self._cond = threading.Condition()
        self._closed = False

    def put(self, item: RelayItem) -> None:
        with self._cond:
            self.stats.received[item.topic] += 1
            if len(self._items) >= self.capacity:
                self.stats.dropped[self._items.popleft().topic] += 1
            self._items.append(item)

    def take(self, timeout_s: float, max_items: int = 4096) -> list[RelayItem]:
        """Up to ``max_items`` oldest items, after waiting ``timeout_s`` (less if closed)."""
        with self._cond:
            if not self._closed and timeout_s > 0.0:
                self._cond.wait(timeout_s)
            n = min(max_items, len(self._items))
            return [self._items.popleft() for _ in range(n)]

    def mark_sent(self, topic: str) -> None:
        with self._cond:
            self.stats.sent[topic] += 1

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed

    def __len__(self) -> int:
        with self._cond:
            return len(self._items)


class SimTime:
    """Log time of relayed messages: the newest sim-time stamp seen, never running back.

    Stamped messages (a leading Header) carry their own sim time; the rest (``/quad/status``,
    ``/quad/markers``) are logged at the newest stamp before them, as the recorder does.
    """

    def __init__(self) -> None:
        self.now_ns = 0

    def observe(self, stamp_ns: int | None) -> int:
        """Log time of a message with ``stamp_ns`` (None: unstamped)."""
        if stamp_ns is not None and stamp_ns > self.now_ns:
            self.now_ns = stamp_ns
        return self.now_ns if stamp_ns is None else stamp_ns
