"""``quad bench inprocess``: a mission through the in-process graph of ``quad_bringup.testing``.

What one test with the ``quad_graph`` fixture costs: per repeat a fresh graph (a private
Context, domain and nodes), the mission flown to its end, the graph closed, timed from the
start of the graph to the end of the close, in this process after its imports (paid once
per test session; timed separately). Medians; the planner's share is its ``planned``
event's wall time (building the NLP and solving it).
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Sequence
from typing import Any

from quad_msgs_py.argv import QuadArgumentParser


def main(argv: Sequence[str]) -> int:
    parser = QuadArgumentParser(prog="quad bench inprocess", description=__doc__)
    parser.add_argument("--mission", default="vertical")
    parser.add_argument("--profile", default="tuned")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--record", action="store_true", help="with the recorder (temp bag)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(list(argv))

    t0 = time.perf_counter()
    from quad_bringup.inprocess_node import node_constructors
    from quad_bringup.testing import QuadGraph

    node_constructors()  # rclpy and every node's imports

    imports_s = time.perf_counter() - t0
    rows: list[dict[str, Any]] = []
    for i in range(args.repeats):
        t1 = time.perf_counter()
        graph = QuadGraph(seed=i, profile=args.profile, record=args.record)
        graph.start()
        t2 = time.perf_counter()
        try:
            flight = graph.fly(f"name: {args.mission}", expect=None)
        finally:
            t3 = time.perf_counter()
            graph.close()
        t4 = time.perf_counter()
        planned = [e for e in flight.events if e.event == "planned"]
        rows.append(
            {
                "seed": i,
                "outcome": flight.outcome,
                "end_to_end_s": t4 - t1,
                "start_s": t2 - t1,
                "fly_s": t3 - t2,
                "plan_wall_s": planned[0].metrics.get("wall_time_s") if planned else None,
                "close_s": t4 - t3,
                "sim_time_s": float(flight.stamps_s[-1]) if flight.stamps_s.size else 0.0,
            }
        )

    def median(key: str) -> float:
        values = [float(r[key]) for r in rows if r[key] is not None]
        return statistics.median(values) if values else float("nan")

    summary = {
        "mission": args.mission,
        "profile": args.profile,
        "repeats": args.repeats,
        "recorded": args.record,
        "imports_s": imports_s,
        "median_end_to_end_s": median("end_to_end_s"),
        "median_start_s": median("start_s"),
        "median_fly_s": median("fly_s"),
        "median_plan_wall_s": median("plan_wall_s"),
        "median_close_s": median("close_s"),
        "all_reached": all(r["outcome"] == "reached" for r in rows),
        "runs": rows,
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"in-process graph, {args.mission} ({args.profile}), {args.repeats} graphs:")
    end_to_end = summary["median_end_to_end_s"]
    print(f"  end to end (start, fly, close)  median {end_to_end:.2f} s (aim < 3 s)")
    print(
        f"    start {summary['median_start_s']:.2f} s, fly {summary['median_fly_s']:.2f} s "
        f"(planner {summary['median_plan_wall_s']:.2f} s), close {summary['median_close_s']:.2f} s"
    )
    print(f"  imports, once per process  {imports_s:.2f} s")
    print(f"  all reached: {summary['all_reached']}")
    return 0
