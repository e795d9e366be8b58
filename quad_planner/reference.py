"""Best-known optima of the paper's missions: an offline high-order, tight-tolerance solve.

``cost / cost_bound`` compares a plan with the shortest admissible path of a point, which no
smooth plan from rest to rest can reach (it turns round the shaft's rim and the sphere with
bounded acceleration); ``cost / best_known`` compares it with the best plan found for the
same problem (the same constraints, margins and regularisation) at order ``M = 30`` with
IPOPT at ``tol = 1e-9``, the order-independent (orthonormal) coefficient scaling and no
fallbacks. The numbers live in ``config/best_known.yaml``, written by::

    python -m quad_planner.reference --write

and :func:`load_best_known` reads them (``quad bench plan`` reports the ratio).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import yaml

from quad_msgs_py.errors import ConfigError
from quad_msgs_py.mission import load_catalog, parse_mission
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import CONFIG_DIR, load_vehicle
from quad_planner.planner import Planner, load_planner_config

__all__ = ["COMMAND", "REFERENCE_ORDER", "best_known_solve", "load_best_known"]

MISSIONS = ("well", "vertical", "obstacle")
REFERENCE_ORDER = 30
REFERENCE_TOL = 1e-9
COMMAND = "python -m quad_planner.reference --write"
PATH = CONFIG_DIR / "best_known.yaml"


def best_known_solve(mission: str, basis: str = "chebyshev") -> dict[str, object]:
    """One reference solve of a paper mission from hover at the origin (a row of the file)."""
    vehicle = load_vehicle()
    config = load_planner_config().with_changes(
        ipopt_tol=REFERENCE_TOL,
        coefficient_scaling="orthonormal",
        fallback_budget_s=0.0,
        max_iterations=3000,
        max_cpu_time_s=600.0,
    )
    planner = Planner(vehicle, config)
    spec = parse_mission(
        f"{{name: {mission}, basis: {basis}, order: {REFERENCE_ORDER}}}",
        load_catalog(),
        clearance_m=vehicle.collision_radius_m,
    )
    result = planner.plan(spec, VehicleState.hover(), 0.0)
    if not result.ok:
        raise RuntimeError(f"reference solve of {mission} failed: {result.reason}")
    return {
        "cost_mps": round(result.cost, 6),
        "cost_bound_mps": round(result.cost_bound, 6),
        "basis": basis,
        "order": REFERENCE_ORDER,
        "ipopt_tol": REFERENCE_TOL,
        "iterations": result.iterations,
        "solver_status": result.solver_status,
    }


def load_best_known(path: Path | str | None = None) -> dict[str, float]:
    """Best-known cost of eq. 29 [m/s] per paper mission (empty if the file is absent)."""
    path = Path(path) if path is not None else PATH
    if not path.exists():
        return {}
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the best-known optima: {exc}") from exc
    missions = raw.get("missions", {})
    if not isinstance(missions, dict):
        raise ConfigError(f"{path}: missions: expected a mapping, got {type(missions).__name__}")
    out: dict[str, float] = {}
    for name, row in missions.items():
        cost = row.get("cost_mps") if isinstance(row, dict) else None
        if isinstance(cost, bool) or not isinstance(cost, int | float) or cost <= 0:
            raise ConfigError(f"{path}: missions.{name}.cost_mps: expected > 0, got {cost!r}")
        out[str(name)] = float(cost)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quad_planner.reference", description=__doc__)
    parser.add_argument("--missions", default=",".join(MISSIONS))
    parser.add_argument("--write", action="store_true", help=f"write {PATH.name}")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    rows = {m: best_known_solve(m) for m in args.missions.split(",") if m}
    text = yaml.safe_dump(
        {
            "note": (
                "Best-known optima of eq. 29 for the paper's missions from hover at the origin "
                f"(order {REFERENCE_ORDER}, IPOPT tol {REFERENCE_TOL:g}); made by: {COMMAND}"
            ),
            "missions": rows,
        },
        sort_keys=False,
    )
    if args.write:
        PATH.write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
