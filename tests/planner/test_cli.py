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
