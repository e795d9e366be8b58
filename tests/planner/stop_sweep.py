"""Stopping plans over a flight: the closed form against the NLP of the mission's form.

``python -m tests.planner.stop_sweep [--step S] [--nlp]``: for each paper mission, its plan
from hover, and at every ``S`` seconds of it (default 0.25) the stop of
:func:`quad_planner.replan.stopping_point` from the plan's reference there, made by
:meth:`quad_planner.planner.Planner.stop` (closed form) and, with ``--nlp``, by
:meth:`~quad_planner.planner.Planner.plan` (IPOPT, the mission's basis, as the hold did
before). Prints one JSON line per mission and method: how many pass, median wall ms and
(NLP) median iterations.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace

import numpy as np

from quad_msgs_py.mission import load_catalog, parse_mission
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.planner import Planner, load_planner_config
from quad_planner.replan import stopping_point


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=float, default=0.25)
    parser.add_argument("--nlp", action="store_true")
    args = parser.parse_args()
    vehicle = load_vehicle()
    planner = Planner(vehicle, load_planner_config())
    catalog = load_catalog()
    for mission in ("vertical", "obstacle", "well"):
        spec = parse_mission(mission, catalog, clearance_m=vehicle.collision_radius_m)
        first = planner.plan(spec, VehicleState.hover(), 0.0)
        assert first.plan is not None, first.reason
        methods = ["closed form", "nlp"] if args.nlp else ["closed form"]
        rows: dict[str, list[tuple[bool, float, int]]] = {m: [] for m in methods}
        for t in np.arange(0.5, spec.horizon_s - 0.5, args.step):
            ref = first.plan.start_at(float(t))
            _, rest, horizon = stopping_point(ref)
            stop = replace(spec, goal_w_m=(rest[0], rest[1], rest[2]), horizon_s=horizon)
            for method in methods:
                t0 = time.perf_counter()
                if method == "nlp":
                    state = VehicleState(
                        float(t), ref.pos_derivs[0], ref.pos_derivs[1], np.zeros(3), np.zeros(3)
                    )
                    result = planner.plan(stop, state, float(t), start_flat=ref)
                else:
                    result = planner.stop(stop, ref, float(t))
                rows[method].append((result.ok, time.perf_counter() - t0, result.iterations))
        for method, got in rows.items():
            print(
                json.dumps(
                    {
                        "mission": mission,
                        "method": method,
                        "passed": sum(ok for ok, _, _ in got),
                        "stops": len(got),
                        "median_ms": round(1e3 * float(np.median([w for _, w, _ in got])), 1),
                        "median_iterations": float(np.median([i for _, _, i in got])),
                    }
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
