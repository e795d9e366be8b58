"""A minimal Foxglove WebSocket client (``websockets``): the protocol as a viewer speaks it.

For the tests and ``quad bench foxglove``: it connects with the ``foxglove.sdk.v1``
subprotocol, collects the server's ``advertise`` operations, subscribes to chosen topics,
and parses binary frames (opcode 1 message data: u32 subscription id, u64 log time, payload;
opcode 2 time: u64 ns), little endian as the spec says.
"""

from __future__ import annotations

import json
import struct
import time
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Final

from websockets.exceptions import ConnectionClosed
from websockets.typing import Subprotocol

from quad_bag.layout import BagError

__all__ = ["SUBPROTOCOL", "Advertised", "FoxgloveClient", "Frame", "parse_binary"]

SUBPROTOCOL: Final = "foxglove.sdk.v1"
OP_MESSAGE_DATA: Final = 1
OP_TIME: Final = 2


@dataclass(frozen=True)
class Advertised:
    """One advertised channel."""

    id: int
    topic: str
    encoding: str
    schema_name: str
    schema_encoding: str
    schema: str


@dataclass(frozen=True)
class Frame:
    """One binary server message: message data (``subscription`` set) or a time."""

    opcode: int
    log_time_ns: int
    payload: bytes = b""
    subscription: int = -1


def parse_binary(frame: bytes) -> Frame:
    """Parse a binary server message; another opcode or a short frame raises BagError."""
    if len(frame) >= 13 and frame[0] == OP_MESSAGE_DATA:
        sub, log_ns = struct.unpack_from("<IQ", frame, 1)
        return Frame(OP_MESSAGE_DATA, log_ns, bytes(frame[13:]), sub)
    if len(frame) >= 9 and frame[0] == OP_TIME:
        return Frame(OP_TIME, struct.unpack_from("<Q", frame, 1)[0])
    raise BagError(
        f"foxglove frame: expected opcode 1 (>= 13 bytes) or 2 (>= 9 bytes), "
        f"got opcode {frame[:1].hex() or 'none'} in {len(frame)} bytes"
    )


@dataclass
class FoxgloveClient:
    """A synchronous client; ``max_queue`` bounds what its reader thread buffers unread."""

    url: str
    max_queue: int | None = 16
    #: how long close() waits for the server's answer (a client that stopped reading gets none)
    close_timeout_s: float = 1.0
    channels: dict[str, Advertised] = field(default_factory=dict)
    received: Counter[str] = field(default_factory=Counter)
    closed: bool = False
    _ws: Any = None
    _subs: dict[int, str] = field(default_factory=dict)

    def connect(self, timeout_s: float = 10.0) -> FoxgloveClient:
        from websockets.sync.client import connect

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self._ws = connect(
                    self.url,
                    subprotocols=[Subprotocol(SUBPROTOCOL)],
                    max_queue=self.max_queue,
                    open_timeout=timeout_s,
                    compression=None,
                    close_timeout=self.close_timeout_s,
                    legacy=True,  # a connection object to keep, closed by close()
                )
                return self
            except OSError:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.1)

    def close(self) -> None:
        if self._ws is not None:
            self._ws.close()

    def __enter__(self) -> FoxgloveClient:
        return self.connect() if self._ws is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_for_topics(self, wanted: Iterable[str], timeout_s: float = 10.0) -> None:
        """Read JSON operations until every topic in ``wanted`` is advertised."""
        missing = set(wanted)
        deadline = time.monotonic() + timeout_s
        while missing - set(self.channels):
            left = deadline - time.monotonic()
            if left <= 0:
                raise BagError(
                    f"foxglove advertise: expected {sorted(missing)}, got {sorted(self.channels)}"
                )
            try:
                message = self._ws.recv(timeout=left)
            except TimeoutError:
                continue
            if isinstance(message, str):
                self._on_json(json.loads(message))

    def _on_json(self, op: dict[str, Any]) -> None:
        if op.get("op") == "advertise":
            for ch in op.get("channels", []):
                self.channels[ch["topic"]] = Advertised(
                    int(ch["id"]),
                    ch["topic"],
                    ch["encoding"],
                    ch["schemaName"],
                    ch.get("schemaEncoding", ""),
                    ch.get("schema", ""),
                )

    def subscribe(self, names: Iterable[str]) -> None:
        subs = []
        for name in names:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = name
            subs.append({"id": sub_id, "channelId": self.channels[name].id})
        self._ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def recv_frames(self, timeout_s: float, count: int | None = None) -> list[tuple[str, Frame]]:
        """Message-data frames arriving within ``timeout_s`` (at most ``count``), (topic, frame)."""
        out: list[tuple[str, Frame]] = []
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0 and (count is None or len(out) < count):
            try:
                message = self._ws.recv(timeout=left)
            except TimeoutError:
                break
            except ConnectionClosed:  # the server stopped: what came is what there is
                self.closed = True
                break
            if isinstance(message, str):
                self._on_json(json.loads(message))
                continue
            frame = parse_binary(message)
            if frame.opcode == OP_MESSAGE_DATA:
                topic = self._subs.get(frame.subscription, "?")
                self.received[topic] += 1
                out.append((topic, frame))
        return out
