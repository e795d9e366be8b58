"""``quad send``: the pure core (when to publish, whose events, how it ends) and the real
command against the in-process graph."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import Any

import pytest

from quad_bringup.send import SendCore, SendSettings, Verdict
from quad_msgs_py.requests import request_digest

TEXT = "{goal: [1, 0, 1], horizon: 6}"


def answer(kind: str, text: str = TEXT, **extra: Any) -> dict[str, Any]:
    return {"event": kind, "source": "planner", "request_sha256": request_digest(text), **extra}


def test_publishes_once_the_planner_matched_and_resends_only_after_silence() -> None:
    core = SendCore(TEXT, SendSettings(resend_after_s=3.0, max_sends=2), now_s=0.0)
    assert not core.should_publish(0.1, planner_matched=False)  # nobody to send to yet
    assert core.should_publish(0.2, planner_matched=True)
    assert not core.should_publish(3.1, planner_matched=True)  # 2.9 s: still waiting
    assert core.check(3.1, True) is None
    assert core.should_publish(3.2, planner_matched=True)  # 3 s of silence: again
    assert not core.should_publish(9.0, planner_matched=True)  # at most max_sends
    assert core.check(6.1, True) is None
    result = core.check(6.2, True)
    assert result is not None and result.verdict is Verdict.NO_ANSWER and result.sends == 2


def test_an_answer_ends_the_sending_and_only_its_own_digest_counts() -> None:
    core = SendCore(TEXT, SendSettings(), now_s=0.0)
    assert core.should_publish(0.0, True)
    assert core.on_event(answer("accepted", text="{goal: [2, 0, 1], horizon: 6}")) is None
    assert core.on_event({"event": "planned", "source": "planner"}) is None  # not ours yet
    result = core.on_event(answer("accepted"))
    assert result is not None and result.verdict is Verdict.DONE and result.answer is not None
    assert not core.should_publish(10.0, True)


def test_a_rejection_is_refused_with_the_planners_reason() -> None:
    core = SendCore(TEXT, SendSettings(until="reached"), now_s=0.0)
    core.should_publish(0.0, True)
    result = core.on_event(answer("rejected", reason="horizon: expected at most 600 s, got 900"))
    assert result is not None and result.verdict is Verdict.REFUSED
    assert result.verdict.value == 1 and "horizon" in result.reason


def test_following_the_request_until_reached_or_superseded() -> None:
    core = SendCore(TEXT, SendSettings(until="reached"), now_s=0.0)
    core.should_publish(0.0, True)
    assert core.on_event(answer("accepted")) is None
    assert core.on_event({"event": "failsafe", "source": "quad_sim"}) is None  # not the planner
    assert core.on_event({"event": "planned", "source": "planner"}) is None
    result = core.on_event({"event": "reached", "source": "planner"})
    assert result is not None and result.verdict is Verdict.DONE
    assert [e["event"] for e in core.mine] == ["accepted", "planned", "reached"]

    other = SendCore(TEXT, SendSettings(until="planned"), now_s=0.0)
    other.should_publish(0.0, True)
    other.on_event(answer("accepted"))
    result = other.on_event(answer("accepted", text="name: well", request="name: well"))
    assert result is not None and result.verdict is Verdict.SUPERSEDED
    assert "name: well" in result.reason

    failing = SendCore(TEXT, SendSettings(until="planned"), now_s=0.0)
    failing.should_publish(0.0, True)
    failing.on_event(answer("accepted"))
    result = failing.on_event({"event": "failed", "source": "planner", "reason": "infeasible"})
    assert result is not None and result.verdict is Verdict.REFUSED


def test_no_planner_and_the_overall_timeout_end_it() -> None:
    core = SendCore(TEXT, SendSettings(match_timeout_s=2.0), now_s=0.0)
    assert core.check(1.9, planner_matched=False) is None
    result = core.check(2.1, planner_matched=False)
    assert result is not None and result.verdict is Verdict.NO_ANSWER
    assert "ROS_DOMAIN_ID" in result.reason
    slow = SendCore(TEXT, SendSettings(until="reached", timeout_s=10.0), now_s=0.0)
    slow.should_publish(0.0, True)
    slow.on_event(answer("accepted"))
    result = slow.check(10.5, True)
    assert result is not None and "'reached'" in result.reason


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("until", "landed", "until"),
        ("resend_after_s", 0.0, "resend_after_s"),
        ("max_sends", 0, "max_sends"),
    ],
)
def test_settings_name_the_bad_field(field: str, value: Any, expected: str) -> None:
    with pytest.raises(ValueError, match=expected):
        SendSettings(**{field: value})


@pytest.mark.ros
@pytest.mark.slow
def test_quad_send_against_the_in_process_graph() -> None:
    """The real command in its own process: a mission followed until planned (exit 0, its
    events as JSON lines), then a malformed one (exit 1, the planner's reason)."""
    from quad_bringup.testing import QuadGraph

    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with QuadGraph() as graph:

        def send(*argv: str) -> tuple[int, list[dict[str, Any]]]:
            cmd = [sys.executable, "-m", "quad_bringup.cli", "send", "--domain"]
            proc = subprocess.Popen(
                [*cmd, str(graph.domain_id), *argv], stdout=subprocess.PIPE, text=True, env=env
            )
            assert graph.spin_until(lambda: proc.poll() is not None, 60.0)
            out, _ = proc.communicate()
            return proc.returncode, [json.loads(line) for line in out.splitlines()]

        code, lines = send("{goal: [1, 0, 1], horizon: 6}", "--until", "planned")
        assert code == 0, lines
        assert [e.get("event") for e in lines[:-1]] == ["accepted", "planned"]
        assert lines[-1]["verdict"] == "done" and lines[-1]["sends"] == 1
        assert lines[-1]["request_sha256"] == request_digest("{goal: [1, 0, 1], horizon: 6}")
        code, lines = send("{goal: [1, 0, 1], horizon: 900}")
        assert code == 1, lines
        assert lines[0]["event"] == "rejected" and "horizon" in lines[0]["reason"]
        assert lines[-1]["verdict"] == "refused"
