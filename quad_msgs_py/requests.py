"""Mission requests: how an answer names its request, and how a request is answered only once.

Pure Python (no rclpy). The planner answers every request on ``/quad/mission`` exactly once on
``/quad/status`` (``accepted`` or ``rejected``), and the answer carries
:func:`request_fields`: the request's text (its first :data:`REQUEST_TEXT_CHARS` characters)
and ``request_sha256``, the first :data:`DIGEST_HEX_CHARS` hex digits of the SHA-256 of the
whole text in UTF-8, so a user can tell which answer is theirs::

    printf '%s' 'name: well' | sha256sum | cut -c1-16

Duplicates: DDS delivers a sample once per reader, but a node that subscribes twice, or a
middleware that redelivers, must not make the planner answer twice. :class:`RequestLedger`
remembers the samples it answered by :func:`sample_key`: the writer's source timestamp and
publication sequence number (what rclpy's ``MessageInfo`` offers; Jazzy's does not carry the
publisher's GID) plus the digest. A restarted planner starts with an empty ledger; it is not
re-sent old requests because its request subscription is volatile (it never receives a
transient_local writer's history).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from collections.abc import Mapping
from typing import Any, Final

__all__ = [
    "DIGEST_HEX_CHARS",
    "REQUEST_TEXT_CHARS",
    "RequestLedger",
    "SampleKey",
    "request_digest",
    "request_fields",
    "sample_key",
]


REQUEST_TEXT_CHARS: Final = 200
DIGEST_HEX_CHARS: Final = 16

#: (source timestamp [ns], publication sequence number, digest) of one delivered sample.
SampleKey = tuple[int, int, str]


def request_digest(text: str) -> str:
    """The first :data:`DIGEST_HEX_CHARS` hex digits of SHA-256(``text`` as UTF-8)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:DIGEST_HEX_CHARS]


def request_fields(text: str) -> dict[str, Any]:
    """What an answer carries about its request: ``request`` (bounded) and ``request_sha256``."""
    fields: dict[str, Any] = {
        "request": text[:REQUEST_TEXT_CHARS],
        "request_sha256": request_digest(text),
    }
    if len(text) > REQUEST_TEXT_CHARS:
        fields["request_chars"] = len(text)
    return fields


def sample_key(info: Mapping[str, Any] | None, digest: str) -> SampleKey | None:
    """The identity of one delivered sample, from rclpy's message info; None if it lacks one."""
    if info is None:
        return None
    stamp = info.get("source_timestamp")
    seq = info.get("publication_sequence_number")
    if not isinstance(stamp, int) or not isinstance(seq, int) or stamp <= 0 or seq <= 0:
        return None
    return (stamp, seq, digest)


class RequestLedger:
    """The last ``capacity`` samples answered; :meth:`first_time` is False for a repeat."""

    def __init__(self, capacity: int = 1024) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity: expected > 0, got {capacity}")
        self.capacity = capacity
        self._seen: OrderedDict[SampleKey, None] = OrderedDict()

    def first_time(self, key: SampleKey | None) -> bool:
        """Record ``key``; True unless it was recorded before (a key of None always answers)."""
        if key is None:
            return True
        if key in self._seen:
            self._seen.move_to_end(key)
            return False
        self._seen[key] = None
        if len(self._seen) > self.capacity:
            self._seen.popitem(last=False)
        return True

    def __len__(self) -> int:
        return len(self._seen)
