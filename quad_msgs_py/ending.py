"""How a run ends, in one place (pure): the orchestrator, ``QuadGraph``, the analysis of a bag
and the campaign all end a flight by these rules.

* :class:`End`, what ended a run, and :class:`Outcome`, a kind with its detail and the sim
  time of the ending event; :meth:`Outcome.text` is the ``outcome`` string of ``quad run
  --json``, the campaign's ``runs.csv`` and ``summary.json`` (``reached``, ``collision: ...``).
* :func:`ends_a_flight`, :func:`ending_outcome` and :func:`event_outcome`: which status events
  end a flight, and the outcome each stands for.
* :data:`SETTLE_MARGIN_S` and :func:`backstop_s`: the sim time past which a flight that has
  not ended is stopped.
* :data:`STAMP_EPS_S`: two sim-time stamps this close are the same instant.

This lives below every package that ends flights (quad_lqr's ticks share the stamp
tolerance), so none of them keeps a copy.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final

from quad_msgs_py import topics
from quad_msgs_py.types import StatusEvent

__all__ = [
    "BACKSTOP_SLACK_S",
    "ENDING_EVENTS",
    "NOT_REACHED",
    "SETTLE_MARGIN_S",
    "STAMP_EPS_S",
    "End",
    "Outcome",
    "backstop_s",
    "ending_event",
    "ending_outcome",
    "ends_a_flight",
    "event_outcome",
]

#: Two stamps closer than this [s] are the same instant: the sim's float sums land within
#: ulps of the tick grid, so a state "at" a tick may be stamped a hair before it.
STAMP_EPS_S: Final = 1e-6
#: Sim seconds after the horizon a flight gets to end on its own: the planner answers
#: ``failed`` (not reached) 10 s after the horizon (its ``not_reached_after_s``).
SETTLE_MARGIN_S: Final = 15.0
#: Sim seconds beyond the settle margin before the backstop stops the flight.
BACKSTOP_SLACK_S: Final = 5.0
#: The planner's reason for a flight that ran its horizon and missed the goal
#: (``failed: not reached: ...``), and the timeout's detail.
NOT_REACHED: Final = "not reached"


class End(enum.StrEnum):
    """What ended a run; the value is the word the outputs carry."""

    REACHED = "reached"
    REJECTED = "rejected"
    FAILED = "failed"
    #: the planner's ``failed`` verdict on a flight that ran its horizon off the goal
    NOT_REACHED = "failed: not reached"
    COLLISION = "collision"
    #: the LQR's watchdog took over (an external plant's state stream stopped or went bad)
    FAILSAFE = "failsafe"
    #: sim time ran past the backstop without a verdict
    TIMEOUT = "timeout"
    WALL_TIMEOUT = "wall timeout"
    CHILD_DIED = "child died"
    INTERRUPTED = "interrupted"
    NOT_READY = "not ready"
    #: reached by the planner's check, but the bag's terminal error is above the tolerance
    TERMINAL_ERROR = "terminal error"
    #: stopped at a sim time the caller asked for (a campaign run compared with a bag)
    STOPPED = "stopped"
    #: never got as far as an outcome (an exception out of the orchestrator itself)
    ERROR = "error"


#: ends whose text is the kind, then the detail (the others' detail is a sentence of its own)
_PREFIXED = frozenset(
    {End.REJECTED, End.FAILED, End.NOT_REACHED, End.COLLISION, End.TIMEOUT, End.FAILSAFE}
)
#: ends of a flight that the pass criteria judge: it flew to a verdict (else it broke down)
_FLOWN = frozenset({End.REACHED, End.COLLISION, End.NOT_REACHED, End.TIMEOUT})


@dataclass(frozen=True)
class Outcome:
    """How a run ended: kind, detail, and the sim time of the ending event (inf if none)."""

    kind: End
    detail: str = ""
    stamp_s: float = math.inf

    def text(self) -> str:
        """The outputs' ``outcome``: the kind, then its detail."""
        if self.kind in _PREFIXED:
            return f"{self.kind.value}: {self.detail}".strip()
        return self.detail or self.kind.value

    def success(self, serve: bool) -> bool:
        """A run succeeds by reaching its goal; a serve by being stopped on request."""
        return self.kind is (End.INTERRUPTED if serve else End.REACHED)

    @property
    def flown(self) -> bool:
        """The flight ran to a verdict the criteria can judge (not a failed plan, a dead
        child or an interruption)."""
        return self.kind in _FLOWN


#: ends of a flight announced on /quad/status, by event name
_EVENT_ENDS: Final = {
    "reached": End.REACHED,
    "rejected": End.REJECTED,
    "failed": End.FAILED,
    "collision": End.COLLISION,
}
#: status events after which a mission is over
ENDING_EVENTS: Final = frozenset(_EVENT_ENDS)


def ends_a_flight(event: StatusEvent, request_topic: str = topics.MISSION) -> bool:
    """Not a node's refusal of one stream message (``rejected`` with a ``topic`` that is not
    the mission request: quad_msgs_py.guard), which ends nothing; every other event does."""
    if event.event != "rejected":
        return True
    return event.metrics.get("topic") in (None, request_topic)


def _event_outcome(kind: End, event: StatusEvent) -> Outcome:
    reason = event.reason or ""
    if kind is End.REACHED:
        return Outcome(kind, "", event.stamp_s)
    if kind is End.FAILED and reason.startswith(f"{NOT_REACHED}: "):
        return Outcome(End.NOT_REACHED, reason[len(NOT_REACHED) + 2 :], event.stamp_s)
    return Outcome(kind, reason, event.stamp_s)


def _ends(failsafe_ends: bool) -> dict[str, End]:
    return {**_EVENT_ENDS, "failsafe": End.FAILSAFE} if failsafe_ends else _EVENT_ENDS


def event_outcome(event: StatusEvent) -> Outcome:
    """The outcome a status event that ends a flight stands for (``failsafe`` included);
    ValueError for an event that ends none (``planned``, ``info``)."""
    kind = _ends(True).get(event.event)
    if kind is None:
        raise ValueError(
            f"event: expected one that ends a flight ({sorted(_ends(True))}), got {event.event!r}"
        )
    return _event_outcome(kind, event)


def ending_event(
    events: Iterable[StatusEvent],
    request_topic: str = topics.MISSION,
    *,
    failsafe_ends: bool = False,
) -> StatusEvent | None:
    """The first status event that ends a flight; None while none has come.

    A ``rejected`` about a stream message does not end it (:func:`ends_a_flight`). With
    ``failsafe_ends`` (a run against an external plant) the LQR's ``failsafe`` ends it too:
    the state stream stopped or went bad, in a plant quad neither owns nor can hold.
    """
    ends = _ends(failsafe_ends)
    return next((e for e in events if e.event in ends and ends_a_flight(e, request_topic)), None)


def ending_outcome(
    events: Iterable[StatusEvent],
    request_topic: str = topics.MISSION,
    *,
    failsafe_ends: bool = False,
) -> Outcome | None:
    """The :func:`ending_event` as an outcome; None while none has come."""
    event = ending_event(events, request_topic, failsafe_ends=failsafe_ends)
    if event is None:
        return None
    return _event_outcome(_ends(failsafe_ends)[event.event], event)


def backstop_s(horizon_s: float, start_s: float = 0.0) -> float:
    """The sim time past which a flight started at ``start_s`` that has not ended is
    stopped (a ``timeout``): its horizon, the settle margin and the slack after it."""
    return start_s + horizon_s + SETTLE_MARGIN_S + BACKSTOP_SLACK_S
