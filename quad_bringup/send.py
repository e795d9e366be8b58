"""``quad send``: a mission request that is confirmed, not fire-and-forget (pure core).

``ros2 topic pub --once`` publishes one sample and exits; DDS does not promise that sample to a
reader that matches the writer a moment too late (README, "Sending missions"). ``quad send``
closes the loop on the planner's answer: it publishes, waits for the ``accepted`` or
``rejected`` that names its text by ``request_sha256`` (:mod:`quad_msgs_py.requests`), and
publishes again only when no answer came within ``resend_after_s``. A second send is a new
sample, so it is made only after the planner has had ample time to answer the first (it answers
in milliseconds), which keeps a slow answer from turning into two plans.

With ``until`` = ``planned`` or ``reached`` it follows the accepted request: the planner's next
``planned`` / ``failed`` / ``reached`` events are this request's until another request is
accepted (then it was superseded). Those later events carry no digest, so this is the order of
the planner's one status stream, which DDS keeps per writer.

No rclpy here: :mod:`quad_bringup.send_node` converts messages and calls :class:`SendCore`
with the wall time.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any, Final

from quad_msgs_py.requests import request_digest

__all__ = [
    "UNTIL",
    "SendCore",
    "SendResult",
    "SendSettings",
    "Verdict",
]

#: How far ``quad send`` follows a request.
UNTIL: Final = ("accepted", "planned", "reached")


class Verdict(enum.Enum):
    """How a send ended, with the process exit code it maps to."""

    DONE = 0  # the event asked for arrived
    REFUSED = 1  # rejected, or failed (planning or flight)
    NO_ANSWER = 2  # no answer after every send, or no planner to send to
    SUPERSEDED = 3  # another request was accepted before ours reached ``until``


@dataclass(frozen=True)
class SendSettings:
    """``resend_after_s``: wait this long for an answer before sending again (``max_sends`` in
    all); ``match_timeout_s``: wait this long for the planner's subscription; ``timeout_s``:
    give up on the whole request (including the flight, for ``until: reached``)."""

    until: str = "accepted"
    resend_after_s: float = 3.0
    max_sends: int = 3
    match_timeout_s: float = 20.0
    timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.until not in UNTIL:
            raise ValueError(f"until: expected one of {list(UNTIL)}, got {self.until!r}")
        for name in ("resend_after_s", "match_timeout_s", "timeout_s"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"{name}: expected a positive number of seconds, got {value!r}")
        if self.max_sends < 1:
            raise ValueError(f"max_sends: expected at least 1, got {self.max_sends!r}")


@dataclass(frozen=True)
class SendResult:
    verdict: Verdict
    reason: str
    sends: int
    answer: dict[str, Any] | None  # the accepted/rejected event naming the request


class SendCore:
    """One request's life: when to publish, which status events are its own, how it ended.

    Drive it with :meth:`should_publish` (call, then publish if True), :meth:`on_event` for
    every ``/quad/status`` event, and :meth:`check` for timeouts; each returns the
    :class:`SendResult` once the request is over.
    """

    def __init__(self, text: str, settings: SendSettings, now_s: float) -> None:
        self.text = text
        self.digest = request_digest(text)
        self.settings = settings
        self.sends = 0
        self.answer: dict[str, Any] | None = None
        self.mine: list[dict[str, Any]] = []  # the events that belong to this request
        self.started_s = now_s
        self._last_send_s = -float("inf")
        self.result: SendResult | None = None

    # --- publishing --------------------------------------------------------------------------

    def should_publish(self, now_s: float, planner_matched: bool) -> bool:
        """True when the request is to be published now (and counted as sent)."""
        if self.result is not None or self.answer is not None or not planner_matched:
            return False
        if self.sends >= self.settings.max_sends:
            return False
        if self.sends and now_s - self._last_send_s < self.settings.resend_after_s:
            return False
        self.sends += 1
        self._last_send_s = now_s
        return True

    # --- answers -----------------------------------------------------------------------------

    def on_event(self, event: dict[str, Any]) -> SendResult | None:
        """Take one status event; the result once the request is over."""
        if self.result is not None:
            return self.result
        kind = event.get("event")
        if self.answer is None:
            if kind in ("accepted", "rejected") and event.get("request_sha256") == self.digest:
                self.answer = event
                self.mine.append(event)
                if kind == "rejected":
                    return self._end(Verdict.REFUSED, str(event.get("reason") or "rejected"))
                if self.settings.until == "accepted":
                    return self._end(Verdict.DONE, "accepted")
            return None
        if event.get("source") != "planner":
            return None
        if kind == "accepted":  # another request took over the planner
            return self._end(Verdict.SUPERSEDED, f"superseded by {event.get('request', '?')!r}")
        if kind in ("planned", "failed", "reached", "replanning", "replan_kept"):
            self.mine.append(event)
        if kind == "failed":
            return self._end(Verdict.REFUSED, str(event.get("reason") or "failed"))
        if kind == self.settings.until:
            return self._end(Verdict.DONE, str(kind))
        return None

    def check(self, now_s: float, planner_matched: bool) -> SendResult | None:
        """Time-outs: no planner to send to, no answer after the last send, the whole budget."""
        if self.result is not None:
            return self.result
        waited = now_s - self.started_s
        if self.sends == 0 and not planner_matched and waited > self.settings.match_timeout_s:
            return self._end(
                Verdict.NO_ANSWER,
                f"no planner subscribed to the mission topic after {waited:.1f} s "
                "(is quad serve running in this ROS_DOMAIN_ID?)",
            )
        last_send_unanswered = (
            self.answer is None
            and self.sends >= self.settings.max_sends
            and now_s - self._last_send_s >= self.settings.resend_after_s
        )
        if last_send_unanswered:
            return self._end(Verdict.NO_ANSWER, f"no answer to {self.sends} sends of {self.digest}")
        if waited > self.settings.timeout_s:
            waiting_for = "an answer" if self.answer is None else f"'{self.settings.until}'"
            return self._end(
                Verdict.NO_ANSWER, f"timed out after {waited:.1f} s waiting for {waiting_for}"
            )
        return None

    def _end(self, verdict: Verdict, reason: str) -> SendResult:
        self.result = SendResult(verdict, reason, self.sends, self.answer)
        return self.result
