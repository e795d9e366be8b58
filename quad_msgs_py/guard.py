"""One guard for every callback of every node: no single message may kill a node.

A subscription callback that raises inside ``rclpy.spin`` ends the node, and with it the
flight. :class:`CallbackGuard` wraps each callback once, at creation (see
:class:`quad_msgs_py.shell.GuardedNode`), so no handler can forget it:

* an input the handler refuses (:class:`InputError`, ``ValueError``, any
  :class:`~quad_msgs_py.errors.QuadError` such as a ``MissionError``) becomes a ``rejected``
  incident with the handler's reason;
* anything else (a bug the message exposed) becomes an ``error`` incident naming the
  exception type, so it is fixed rather than hidden;
* exceptions listed in ``passthrough`` (rclpy's ``ExternalShutdownException``) and
  ``BaseException``s that are not ``Exception`` (``KeyboardInterrupt``, ``SystemExit``) are
  re-raised: they end the node on purpose.

Handlers validate before they change anything, so a refused message leaves the node's state
(the last safe plan, the last good command) as it was.

Incidents are reported through an injected callable (the shell publishes them on
``/quad/status``) and throttled per topic on an injected clock: a flood of 10,000 bad
messages gives one report per ``min_interval_s`` with the count suppressed in between, not
10,000 status events. Topics where every rejection must be answered (``/quad/mission``) are
wrapped with ``throttle=False``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Final, ParamSpec

from quad_msgs_py.errors import QuadError
from quad_msgs_py.types import StatusEvent

__all__ = [
    "ERROR",
    "REJECTED",
    "CallbackGuard",
    "Incident",
    "InputError",
    "incident_event",
]

P = ParamSpec("P")

REJECTED: Final = "rejected"
ERROR: Final = "error"
#: Longest reason carried in an incident (a hostile message may be megabytes).
MAX_REASON_CHARS: Final = 400


class InputError(QuadError):
    """Raised by a handler to refuse a message; the text is the reason users see."""


@dataclass(frozen=True)
class Incident:
    """One refused message or failed callback, ready to report."""

    topic: str
    event: str  # REJECTED or ERROR
    reason: str
    suppressed: int = 0  # incidents of this topic not reported since the previous report
    total: int = 1  # incidents of this topic so far, this one included


@dataclass
class _TopicCount:
    total: int = 0
    suppressed: int = 0
    last_report_s: float = -math.inf


def _classify(exc: Exception) -> str:
    return REJECTED if isinstance(exc, ValueError | QuadError) else ERROR


def _reason(exc: Exception, event: str) -> str:
    text = str(exc) or type(exc).__name__
    if event == ERROR:
        text = f"{type(exc).__name__}: {text}"
    if len(text) > MAX_REASON_CHARS:
        text = text[: MAX_REASON_CHARS - 3] + "..."
    return text


@dataclass
class CallbackGuard:
    """Wraps callbacks so that an exception becomes a reported :class:`Incident`.

    ``report`` receives each incident that passes the throttle; ``now_s`` is the clock of the
    throttle (wall time in the nodes, a counter in tests). If ``report`` itself raises (e.g.
    the publisher is gone during shutdown), that is swallowed too: reporting must not kill.
    """

    report: Callable[[Incident], None]
    now_s: Callable[[], float]
    passthrough: tuple[type[BaseException], ...] = ()
    min_interval_s: float = 1.0
    #: Exceptions that mean "the node is being torn down" (a publisher destroyed under a
    #: running callback): dropped without a report.
    ignore: tuple[type[Exception], ...] = ()
    counts: dict[str, _TopicCount] = field(default_factory=dict)

    def wrap(
        self, topic: str, callback: Callable[P, object], *, throttle: bool = True
    ) -> Callable[P, None]:
        """``callback`` guarded; incidents carry ``topic`` (a topic name or a timer's name)."""

        @functools.wraps(callback)
        def guarded(*args: P.args, **kwargs: P.kwargs) -> None:
            try:
                callback(*args, **kwargs)
            except self.passthrough:
                raise
            except self.ignore:
                return
            except Exception as exc:
                self.handle(topic, exc, throttle=throttle)

        return guarded

    def handle(self, topic: str, exc: Exception, *, throttle: bool = True) -> Incident | None:
        """Count ``exc`` for ``topic``; return the incident if it was reported."""
        event = _classify(exc)
        count = self.counts.setdefault(topic, _TopicCount())
        count.total += 1
        now = self.now_s()
        if throttle and now - count.last_report_s < self.min_interval_s:
            count.suppressed += 1
            return None
        incident = Incident(topic, event, _reason(exc, event), count.suppressed, count.total)
        count.suppressed = 0
        count.last_report_s = now
        try:
            self.report(incident)
        except self.passthrough:
            raise
        except Exception:
            return None
        return incident

    def total(self, topic: str | None = None) -> int:
        """Incidents counted on ``topic`` (all topics when None)."""
        if topic is not None:
            count = self.counts.get(topic)
            return 0 if count is None else count.total
        return sum(c.total for c in self.counts.values())


def incident_event(incident: Incident, source: str, mission: str, stamp_s: float) -> StatusEvent:
    """The ``/quad/status`` event of an incident."""
    return StatusEvent(
        event=incident.event,
        mission=mission,
        stamp_s=stamp_s,
        source=source,
        reason=f"{incident.topic}: {incident.reason}",
        metrics={
            "topic": incident.topic,
            "suppressed": incident.suppressed,
            "incidents": incident.total,
        },
    )
