"""``quad bench run``: wall time of ``quad run well`` end to end, per phase, and the flight RTF.

Each repeat is a fresh ``quad run`` process (interpreter start, four node processes, DDS
discovery, planning, the lockstep flight, shutdown and bag finalisation), timed from spawn to
exit. The flight real-time factor is simulated seconds over the wall seconds of the flight
phase (``planned`` seen -> the run-ending event seen: planning excluded). Each run's
``phases`` (``quad run --json``) give the median wall time of each phase:

* ``<node>_imports``: spawn -> the node's ``main()`` (interpreter start, imports);
  ``<node>_gate``: -> the recorder ready (the nodes' start gate); ``<node>_build``: -> node
  built; ``<node>_ready``: spawn -> built;
* ``setup`` (config, domain, the witness), ``recorder_ready`` (spawn -> its summary file),
  ``graph_ready`` (run start -> every endpoint matched), ``discovery`` (the last node built
  -> graph ready: DDS discovery and matching);
* ``plan`` (mission sent -> ``planned`` seen), ``flight`` (-> the run-ending event seen),
  ``stop`` (-> the witness caught up), ``teardown`` (planner, LQR, sim stopped),
  ``bag_finalise`` (the recorder's stop: backlog, MCAP footer, metadata),
  ``analysis`` (flight metrics from the bag);
* ``interpreter`` (this bench's spawn of ``quad run`` -> its run start: interpreter and
  orchestrator imports) and ``exit`` (the run's end -> process exit).

Then the same mission flown three ways, each as a real-time factor (simulated seconds over
the wall seconds of the flight, the plan made before and not counted) and their ratios:

* ``core``: the bare loop, the sim core (:class:`quad_sim.core.Simulation`) and the
  controller (:class:`quad_lqr.controller.TrackingController`) stepped in turn, one sim
  advance a control tick, no messages, for as long as the campaign runner flies;
* ``runner``: the campaign's run (:func:`quad_campaign.runner.fly`): the same cores in the
  graph's order, every message's conversion applied, the planner's arrival judged;
* ``graph``: the lockstep graph over DDS, the flight phase of the ``quad run`` repeats above.

The first two run in this process (``--speed-repeats`` each, the median; under the run's
disturbance preset, seed 0); ``--no-speeds`` leaves them out.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from quad_msgs_py.argv import QuadArgumentParser

__all__ = [
    "loop_speeds",
    "main",
]


def loop_speeds(mission_name: str, profile_name: str, preset: str, repeats: int) -> dict[str, Any]:
    """Real-time factors of the bare core loop and of the campaign runner (module docstring):
    the medians of ``repeats`` flights each, and the simulated seconds they flew."""
    from quad_campaign.plans import make_plan
    from quad_campaign.runner import fly
    from quad_lqr.controller import TrackingController
    from quad_lqr.controller_config import load_profile
    from quad_msgs_py.mission import load_catalog, parse_mission
    from quad_msgs_py.types import VehicleState
    from quad_msgs_py.vehicle import load_vehicle
    from quad_planner.config import load_planner_config
    from quad_sim.config import load_sim_config
    from quad_sim.core import Simulation
    from quad_sim.disturbances import load_presets

    vehicle = load_vehicle()
    mission = parse_mission(mission_name, load_catalog(), clearance_m=vehicle.collision_radius_m)
    sim_config = load_presets().get(preset).sim_config(load_sim_config())
    plan = make_plan(
        vehicle,
        load_planner_config().without_time_limits(),  # as the lockstep planner node
        load_sim_config(),
        mission,
        backend="ipopt",
        start_delay_s=0.1,
    )
    if not plan.ok or plan.trajectory is None or plan.received is None:
        raise RuntimeError(f"quad bench run: no plan of {mission_name}: {plan.reason}")
    profile = load_profile(profile_name)
    runner_walls, sim_s = [], math.nan
    for _ in range(repeats):
        t0 = time.perf_counter()
        flight = fly(
            vehicle,
            mission,
            trajectory=plan.trajectory,
            received=plan.received,
            profile=profile,
            sim_config=sim_config,
            seed=0,
        )
        runner_walls.append(time.perf_counter() - t0)
        sim_s = float(flight.stamps_s[-1])
    core_walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sim = Simulation(vehicle, sim_config, mission, seed=0)
        controller = TrackingController(vehicle, profile)
        controller.set_trajectory(plan.received)
        for k in range(math.ceil(sim_s * controller.rate_hz)):
            s = sim.state
            state = VehicleState(
                k * controller.dt_s, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s
            )
            sim.advance(controller.step(state).rotor_speed_cmd_rad_s, controller.dt_s)
        core_walls.append(time.perf_counter() - t0)
    return {
        "sim_time_s": sim_s,
        "core_rtf": sim_s / statistics.median(core_walls),
        "runner_rtf": sim_s / statistics.median(runner_walls),
    }


def main(argv: Sequence[str]) -> int:
    parser = QuadArgumentParser(prog="quad bench run", description=__doc__)
    parser.add_argument("--mission", default="well")
    parser.add_argument("--profile", default="tuned")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-record", action="store_true", help="measure without the recorder")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--no-speeds", action="store_true", help="leave out the three speeds")
    parser.add_argument("--speed-repeats", type=int, default=3, help="flights per speed")
    args = parser.parse_args(list(argv))
    rows = []
    with tempfile.TemporaryDirectory(prefix="quad-bench-run-") as tmp:
        for i in range(args.repeats):
            cmd = [sys.executable, "-m", "quad_bringup.cli", "run", args.mission, "--json"]
            cmd += ["--profile", args.profile, "--seed", str(i)]
            cmd += ["--no-record"] if args.no_record else ["--bag", str(Path(tmp) / f"run{i}")]
            t0 = time.perf_counter()
            spawned = time.time()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - t0
            lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
            if not lines:
                print(proc.stdout + proc.stderr, file=sys.stderr)
                return 1
            body = json.loads(lines[-1])
            phases = dict(body.get("phases") or {})
            # planned -> the run-ending event: the lockstep flight alone
            flight_wall = phases.get("flight") or float("nan")
            run_wall = body.get("wall_time_s") or 0.0
            phases["interpreter"] = (body.get("started_epoch_s") or math.nan) - spawned
            phases["exit"] = wall - run_wall - phases["interpreter"]
            rows.append(
                {
                    "wall_time_s": wall,
                    "phases": phases,
                    "sim_s_after_end": body.get("sim_s_after_end"),
                    "flight_wall_time_s": flight_wall,
                    "sim_time_s": body.get("sim_time_s"),
                    "flight_rtf": (body.get("sim_time_s") or 0.0) / flight_wall,
                    "success": body.get("success"),
                }
            )
    names = list(dict.fromkeys(name for r in rows for name in r["phases"]))
    medians = {
        name: statistics.median(r["phases"][name] for r in rows if name in r["phases"])
        for name in names
    }
    summary = {
        "mission": args.mission,
        "profile": args.profile,
        "repeats": args.repeats,
        "recorded": not args.no_record,
        "median_wall_time_s": statistics.median(r["wall_time_s"] for r in rows),
        "median_flight_rtf": statistics.median(r["flight_rtf"] for r in rows),
        "median_phases_s": {name: round(v, 3) for name, v in medians.items()},
        "all_success": all(r["success"] for r in rows),
        "runs": rows,
    }
    if not args.no_speeds:
        speeds = loop_speeds(args.mission, args.profile, "realistic", args.speed_repeats)
        speeds["graph_rtf"] = summary["median_flight_rtf"]
        speeds["core_over_runner"] = speeds["core_rtf"] / speeds["runner_rtf"]
        speeds["runner_over_graph"] = speeds["runner_rtf"] / speeds["graph_rtf"]
        speeds["core_over_graph"] = speeds["core_rtf"] / speeds["graph_rtf"]
        summary["speeds"] = speeds
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"quad run {args.mission} ({args.profile}), {args.repeats} runs:")
        print(f"  end-to-end wall time  median {summary['median_wall_time_s']:.2f} s (aim < 10 s)")
        print(f"  flight real-time factor  median {summary['median_flight_rtf']:.1f}x (aim >= 30x)")
        print(f"  all successful: {summary['all_success']}")
        print("  phase                 median [s]")
        for name, value in medians.items():
            print(f"    {name:<20} {value:8.3f}")
        shown: dict[str, Any] | None = summary.get("speeds")
        if shown:
            print(f"  {args.mission} flown three ways ({shown['sim_time_s']:.1f} sim s):")
            print(f"    core loop (sim + controller, no messages)  {shown['core_rtf']:8.1f}x")
            print(f"    campaign runner (quad_campaign fly)        {shown['runner_rtf']:8.1f}x")
            print(f"    lockstep graph over DDS (flight phase)     {shown['graph_rtf']:8.1f}x")
            print(
                f"    ratios: core/runner {shown['core_over_runner']:.1f}, runner/graph "
                f"{shown['runner_over_graph']:.1f}, core/graph {shown['core_over_graph']:.1f}"
            )
    return 0
