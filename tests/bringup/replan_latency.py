"""Replan latency of a run from its node logs: request -> new plan installed in the LQR.

``python -m tests.bringup.replan_latency LOG_DIR [LOG_DIR ...]`` (the ``logs in ...``
directory ``quad run``/``quad serve`` print). A request is the planner's ``replanning`` log
line (its wall time, its takeover stamp); the plan is in the LQR once the LQR logs the
trajectory starting at that takeover as installed (its wall time, and whether before its
start). Prints one JSON object: per trigger and overall, how many requests, how many came
into force, and the wall latency request -> installed (median, p95), plus how many were
installed after their takeover (realtime: in force late, at the next tick).

Lockstep holds sim time while a replan is solved, so there every plan in force takes over at
exactly its takeover (request + ``replan_lead_s`` of sim time); only the wall time varies.
"""

from __future__ import annotations

import ast
import json
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

_LINE = re.compile(r"^\[\w+\] \[(?P<wall>[\d.]+)\] \[(?P<node>\w+)\]: (?P<text>.*)$")
_REQUEST = re.compile(r"^replanning \S+: (?P<trigger>\w+).*? (?P<metrics>\{.*\})$")
_INSTALLED = re.compile(
    r"^trajectory '.*': \d+ samples, (?P<start>[\d.]+) -> [\d.]+ s, installed [\d.]+ s \(wall\) "
    r"after it came, (?P<when>.*)$"
)


def _lines(path: Path) -> list[tuple[float, str]]:
    out = []
    for raw in path.read_text(errors="replace").splitlines():
        m = _LINE.match(raw)
        if m:
            out.append((float(m["wall"]), m["text"]))
    return out


def latencies(log_dir: Path) -> list[dict[str, Any]]:
    """One row per replan request of the run in ``log_dir``."""
    installs: dict[str, tuple[float, bool]] = {}
    for wall, text in _lines(log_dir / "lqr.log"):
        m = _INSTALLED.match(text)
        if m:
            installs.setdefault(m["start"], (wall, m["when"] != "before its start"))
    rows = []
    for wall, text in _lines(log_dir / "planner.log"):
        m = _REQUEST.match(text)
        if not m:
            continue
        metrics = ast.literal_eval(m["metrics"])
        key = f"{float(metrics['takeover_stamp_s']):.3f}"
        got = installs.get(key)
        rows.append(
            {
                "trigger": m["trigger"],
                "takeover_stamp_s": float(metrics["takeover_stamp_s"]),
                "in_force": got is not None,
                "latency_wall_s": None if got is None else got[0] - wall,
                "late": None if got is None else got[1],
            }
        )
    return rows


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    lat = np.array([r["latency_wall_s"] for r in rows if r["in_force"]], dtype=float)
    return {
        "requests": len(rows),
        "in_force": int(lat.size),
        "installed_after_takeover": sum(1 for r in rows if r["late"]),
        "latency_wall_s_median": round(float(np.median(lat)), 3) if lat.size else None,
        "latency_wall_s_p95": round(float(np.percentile(lat, 95)), 3) if lat.size else None,
    }


def main(argv: list[str] | None = None) -> int:
    dirs = [Path(a) for a in (sys.argv[1:] if argv is None else argv)]
    rows = [r for d in dirs for r in latencies(d)]
    out: dict[str, Any] = {"all": summary(rows)}
    for trigger in sorted({r["trigger"] for r in rows}):
        out[trigger] = summary([r for r in rows if r["trigger"] == trigger])
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
