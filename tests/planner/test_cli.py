"""``quad plan`` and ``quad bench plan`` end to end (through the ``quad`` entry point)."""

from __future__ import annotations

import json

import pytest

from quad_bringup.cli import main as quad


def test_quad_plan_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert quad(["plan", "vertical", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["ok"] and info["basis"] == "laguerre" and info["order"] == 12
    assert info["end_w_m"][2] == pytest.approx(5.0, abs=0.25)
    assert len(info["coefficients"]) == 13 and len(info["coefficients"][0]) == 4


def test_quad_plan_text_overrides_and_failures(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        quad(["plan", "{goal: [2, 1, 3, 0.5], horizon: 6}", "--basis", "chebyshev", "--order", "9"])
        == 0
    )
    out = capsys.readouterr().out
    assert "planned (chebyshev, M = 9, ipopt)" in out and "ratio" in out
    assert quad(["plan", "{name: obstacle, horizon: 1}"]) == 1
    assert "horizon: 1 s is too short" in capsys.readouterr().out
    assert quad(["plan", "{goal: [1, 2], horizon: 5}"]) == 2
    assert "goal: expected a list of 3 or 4 numbers" in capsys.readouterr().err


@pytest.mark.slow
def test_quad_bench_plan_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "plan", "--repeats", "1", "--bases", "laguerre", "--missions", "vertical"]
    assert quad([*argv, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["backend"], r["basis"], r["mission"]) for r in rows] == [
        ("ipopt", "laguerre", "vertical"),
        ("slsqp", "laguerre", "vertical"),
    ]
    for row in rows:
        assert row["ok"] and row["paper_iterations"] == 33
        assert row["solve_time_s"] > 0 and 0.999 <= row["cost_ratio"] <= 1.01
    assert quad(argv) == 0
    text = capsys.readouterr().out
    assert "vertical paper/ipopt" in text and "33 /" in text
    # cost / best-known (cost / bound) beside it, from the same rows
    ratio = f"{rows[0]['cost_best_known']:.4f} ({rows[0]['cost_ratio']:.4f})"
    assert "cost/best (/bound)" in text and ratio in text


def test_quad_plan_from_any_start(capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's hop from hover at (2, 0, 2), and from a flying start."""
    assert quad(["plan", "{goal: [0, 0, 1], horizon: 6}", "--start", "2,0,2,0.3", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["ok"] and info["attempt"] == "primary" and info["iterations"] <= 12
    assert info["end_w_m"] == pytest.approx([0.0, 0.0, 1.0], abs=0.125)
    argv = ["plan", "{goal: [0, 0, 1], horizon: 6}", "--start", "2,0,2", "--start-vel", "0.5,0,0"]
    assert quad(argv) == 0
    out = capsys.readouterr().out
    assert "planned" in out and "velocity [0.5, 0.0, 0.0] m/s" in out
    with pytest.raises(SystemExit) as exc:
        quad(["plan", "vertical", "--start", "1,2"])
    assert exc.value.code == 2
    assert "--start: expected 3 or 4 comma-separated numbers, got '1,2'" in capsys.readouterr().err


@pytest.mark.slow
def test_quad_bench_plan_robustness(capsys: pytest.CaptureFixture[str]) -> None:
    assert quad(["bench", "plan", "--robustness", "4", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["count"] == 4 and summary["seed"] == 0
    assert summary["false_failures"] == 0 and summary["false_plans"] == 0
    assert summary["median_solve_ms"] > 0 and summary["p99_solve_ms"] >= summary["median_solve_ms"]
    assert quad(["bench", "plan", "--robustness", "2"]) == 0
    text = capsys.readouterr().out
    assert "wrong outcomes   0" in text and "p99" in text and "planned by" in text
