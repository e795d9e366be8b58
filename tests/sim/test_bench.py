"""``quad bench sim`` runs and reports (speed itself is not asserted in tests)."""

from __future__ import annotations

import json

import pytest

from quad_sim.bench import main


def test_bench_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--runs", "2", "--duration", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["mission"] == "well"
    assert result["runs"] == 2
    assert result["real_time_factor_median"] > 0.0
    assert result["substeps_per_tick"] == 15
    assert result["disturbances"] == {"wind_drift": True, "gusts": True, "voltage_noise": True}


def test_bench_text(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--runs", "1", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert "real-time factor" in out
