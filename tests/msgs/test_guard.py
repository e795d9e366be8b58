"""The callback guard: no exception a handler raises escapes, and each one is accounted for."""

from __future__ import annotations

import itertools
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from quad_msgs_py.errors import MissionError, QuadError
from quad_msgs_py.guard import ERROR, REJECTED, CallbackGuard, Incident, InputError, incident_event
from tests.tiers import examples


class ShutdownError(Exception):
    """Stands for rclpy's ExternalShutdownException (an Exception the guard must pass)."""


REFUSALS = [
    ValueError("bad value"),
    InputError("state.stamp: expected >= 1 s, got 0.5 s"),
    MissionError("goal", "3 or 4 numbers", [1, 2]),
    QuadError("planner said no"),
]
BUGS = [
    KeyError("x"),
    ZeroDivisionError("division by zero"),
    RecursionError("maximum recursion depth exceeded"),
    TypeError("unsupported operand"),
    IndexError("list index out of range"),
    AttributeError("'NoneType' object has no attribute 'x'"),
    MemoryError(),
]


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@settings(max_examples=examples(600), deadline=None)
@given(
    raised=st.lists(
        st.one_of(st.none(), st.sampled_from(REFUSALS), st.sampled_from(BUGS)), max_size=40
    ),
    steps=st.lists(st.floats(0.0, 2.0), min_size=40, max_size=40),
    throttle=st.booleans(),
)
def test_nothing_escapes_and_every_incident_is_counted(
    raised: list[Exception | None], steps: list[float], throttle: bool
) -> None:
    clock = Clock()
    reports: list[tuple[float, Incident]] = []
    guard = CallbackGuard(
        lambda inc: reports.append((clock.t, inc)), clock, passthrough=(ShutdownError,)
    )
    handled: list[int] = []

    def handler(i: int) -> None:
        exc = raised[i]
        if exc is not None:
            raise exc
        handled.append(i)

    wrapped = guard.wrap("/quad/state", handler, throttle=throttle)
    for i in range(len(raised)):
        clock.t += steps[i]
        wrapped(i)  # never raises
    failures = [e for e in raised if e is not None]
    assert handled == [i for i, e in enumerate(raised) if e is None]
    assert guard.total("/quad/state") == len(failures)
    # Every incident is reported, or counted in a later report, or still pending.
    pending = guard.counts["/quad/state"].suppressed if failures else 0
    assert len(reports) + sum(r.suppressed for _, r in reports) + pending == len(failures)
    assert all(r.event in (REJECTED, ERROR) for _, r in reports)
    if failures:
        assert reports, "the first incident is always reported"
    if throttle:
        times = [t for t, _ in reports]
        assert all(b - a >= 1.0 for a, b in itertools.pairwise(times))
    else:
        assert len(reports) == len(failures) and pending == 0


@pytest.mark.parametrize("exc", REFUSALS)
def test_a_refusal_is_rejected_with_the_handlers_reason(exc: Exception) -> None:
    reports: list[Incident] = []
    guard = CallbackGuard(reports.append, Clock())
    guard.wrap("/quad/mission", lambda: (_ for _ in ()).throw(exc), throttle=False)()
    assert [r.event for r in reports] == [REJECTED]
    assert reports[0].reason == str(exc)


@pytest.mark.parametrize("exc", BUGS)
def test_a_bug_is_an_error_naming_the_exception(exc: Exception) -> None:
    reports: list[Incident] = []
    guard = CallbackGuard(reports.append, Clock())
    guard.wrap("/quad/trajectory", lambda: (_ for _ in ()).throw(exc))()
    assert [r.event for r in reports] == [ERROR]
    assert reports[0].reason.startswith(type(exc).__name__)


def test_shutdown_and_interrupts_pass_through() -> None:
    guard = CallbackGuard(lambda _i: None, Clock(), passthrough=(ShutdownError,))

    def stop() -> None:
        raise ShutdownError

    def interrupt() -> None:
        raise KeyboardInterrupt

    with pytest.raises(ShutdownError):
        guard.wrap("/clock", stop)()
    with pytest.raises(KeyboardInterrupt):
        guard.wrap("/clock", interrupt)()
    assert guard.total() == 0


def test_a_failing_report_does_not_escape_either() -> None:
    def broken(_incident: Incident) -> None:
        raise RuntimeError("publisher destroyed")

    guard = CallbackGuard(broken, Clock())
    guard.wrap("/quad/state", lambda: (_ for _ in ()).throw(ValueError("x")))()
    assert guard.total("/quad/state") == 1


def test_huge_reasons_are_cut_and_the_event_is_valid_json() -> None:
    reports: list[Incident] = []
    guard = CallbackGuard(reports.append, Clock())
    guard.wrap("/quad/mission", lambda: (_ for _ in ()).throw(ValueError("x" * 1_000_000)))()
    assert len(reports[0].reason) <= 400
    event = incident_event(reports[0], "quad_sim", "well", 1.5)
    body = json.loads(event.to_json())
    assert body["event"] == "rejected" and body["source"] == "quad_sim"
    assert body["topic"] == "/quad/mission" and body["reason"].startswith("/quad/mission: x")


def test_wrapping_keeps_the_signature_rclpy_inspects() -> None:
    import inspect

    guard = CallbackGuard(lambda _i: None, Clock())

    def with_info(msg: object, info: object) -> None:
        del msg, info

    # rclpy picks "message only" or "message and MessageInfo" from the callback's signature.
    inspect.signature(guard.wrap("/t", with_info)).bind(object(), object())
    with pytest.raises(TypeError):
        inspect.signature(guard.wrap("/t", lambda m: None)).bind(object(), object())
