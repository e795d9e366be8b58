"""The campaign against the real thing: a recorded ``quad run``, Dask's real clusters.

Marked ros/slow: these start processes (the graph of ``quad run``; a Dask scheduler and
workers).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quad_campaign import cli
from quad_campaign.execute import stream_rows
from quad_campaign.runner import fly
from quad_lqr.gains import load_profile
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.config import load_sim_config
from quad_sim.disturbances import load_presets

REPO = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_a_campaign_run_flies_what_quad_run_records(
    tmp_path: Path, vehicle: VehicleParams, vertical: tuple[MissionSpec, Any]
) -> None:
    """Same mission, profile, preset and seed: bit-identical states and commands, the same
    terminal and max tracking error over the same stretch of flight."""
    from quad_analysis.analysis import analyse

    bag = tmp_path / "bag"
    args = ["vertical", "--profile", "paper", "--disturbances", "paper", "--seed", "3"]
    proc = subprocess.run(
        [sys.executable, "-m", "quad_bringup.cli", "run", *args, "--bag", str(bag), "--json"],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=REPO,
        check=False,
    )
    summary = json.loads(proc.stdout.splitlines()[-1])
    assert summary["criteria_set"] == "paper", summary
    run, _, metrics = analyse(bag)
    mission, plan = vertical
    cfg = load_presets().get("paper").sim_config(load_sim_config())
    kwargs: dict[str, Any] = dict(
        trajectory=plan.trajectory,
        received=plan.received,
        profile=load_profile("paper"),
        sim_config=cfg,
        seed=3,
    )
    # exact: the graph's processes and the campaign run the same pure cores on one machine
    # (graph vs campaign is promised bit for bit there; docs/portability.md)
    np.testing.assert_array_equal(run.trajectories[0].states, plan.received.states)
    same = fly(vehicle, mission, **kwargs, stop_at_s=run.end_stamp_s)
    np.testing.assert_array_equal(same.stamps_s, run.state_stamp_s)
    np.testing.assert_array_equal(same.states[:, 0:3], run.states[:, 0:3])
    ticks = np.isfinite(same.states[:, 3])  # the full state where the LQR took one
    assert ticks.sum() >= 70
    np.testing.assert_array_equal(same.states[ticks], run.states[ticks])
    np.testing.assert_array_equal(same.command_stamps_s, run.command_stamp_s)
    np.testing.assert_array_equal(same.commands, run.rotor_speed_cmd_rad_s)
    # one flight record: the bag's and the campaign's measure the same stretch alike
    recorded = run.flight
    assert recorded.outcome == "reached" and same.ending.stamp_s == recorded.end_stamp_s
    assert same.metrics == recorded.metrics
    assert (same.collisions, same.failsafe, same.replans) == (0, False, 0)
    assert (recorded.collisions, recorded.failsafe, recorded.replans) == (0, False, 0)
    assert same.metrics.terminal_error_m == metrics.terminal_error_m
    assert same.metrics.max_tracking_error_m == metrics.max_tracking_error_m
    assert summary["terminal_error_m"] == metrics.terminal_error_m
    # The campaign's own run ends at the first state where the planner's reached rule holds;
    # the graph's planner can only be later (it judges the states it has taken so far).
    own = fly(vehicle, mission, **kwargs)
    assert own.outcome == "reached" and summary["outcome"] == "reached"
    assert own.end_stamp_s <= run.end_stamp_s
    n = own.stamps_s.size
    np.testing.assert_array_equal(own.states[:, 0:3], run.states[:n, 0:3])


def _rows(batches: Any) -> list[dict[str, Any]]:
    rows = [row for batch in batches for row in batch]
    for row in rows:
        row.pop("wall_time_s")
    return sorted(rows, key=lambda r: r["run_id"])


def test_rows_do_not_depend_on_the_workers_nor_on_the_cluster(tmp_path: Path) -> None:
    small = ["--missions", "vertical", "--profiles", "tuned,paper", "--disturbances", "paper"]
    campaign = cli.prepare([*small, "--seeds", "3"])
    plans = campaign.plans(lambda _t: None)

    def rows(**where: Any) -> list[dict[str, Any]]:
        return _rows(
            stream_rows(
                campaign.cells, campaign.runs, plans, campaign.keys, log=lambda _t: None, **where
            )
        )

    one = rows(workers=1, scheduler=None)
    two = rows(workers=2, scheduler=None)
    assert len(one) == 6 and one == two
    assert all(r["success"] is True and not r["error"] for r in one)

    # the same campaign on a cluster started by hand: `dask scheduler` + two `dask worker`
    dask = str(Path(sys.executable).parent / "dask")
    file = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            [
                dask,
                "scheduler",
                "--scheduler-file",
                str(file),
                "--port",
                "0",
                "--host",
                "127.0.0.1",
            ],
            cwd=REPO,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [dask, "worker", address, "--nthreads", "1", "--no-dashboard"],
                    cwd=REPO,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
        out = tmp_path / "external"
        code = cli.main(
            [*small, "--seeds", "3", "--scheduler", address, "--out", str(out), "--no-figures"]
        )
        assert code == 0
        from quad_campaign.outputs import read_runs

        external = read_runs(out / "runs.csv")
        for row in external:
            row.pop("wall_time_s")
            row.pop("plan_time_s")  # planned again by this campaign: a wall-clock time
        expected = [{k: v for k, v in r.items() if k != "plan_time_s"} for r in one]
        assert sorted(external, key=lambda r: r["run_id"]) == expected
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)
