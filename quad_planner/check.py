"""The dense-grid check of a plan: every constraint, exactly, at <= 1 ms spacing (numpy).

The NLP only sees its collocation points; between them a plan can cut a corner. A plan is
good only if this check passes, whatever the solver said.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py.mission import Geofence
from quad_planner.flatness import attitude_from_flat
from quad_planner.geometry import InflatedObstacles, clearances

__all__ = [
    "ANGLE_TOL_RAD",
    "LENGTH_TOL_M",
    "STATE_TOL",
    "THRUST_TOL_MPS2",
    "CheckLimits",
    "CheckReport",
    "Violation",
    "check_plan",
]


FloatArray = NDArray[np.float64]

#: Numerical slack of the exact checks (the constraints are checked as stated, not relaxed).
LENGTH_TOL_M = 1e-6
ANGLE_TOL_RAD = 1e-6
THRUST_TOL_MPS2 = 1e-6
STATE_TOL = 1e-6


@dataclass(frozen=True)
class Violation:
    """One violated constraint: how far beyond its limit, where on the plan."""

    constraint: str
    excess: float
    unit: str
    time_s: float
    detail: str = ""

    def describe(self) -> str:
        extra = f" ({self.detail})" if self.detail else ""
        return (
            f"{self.constraint} violated by {self.excess:.4g} {self.unit} "
            f"at t = {self.time_s:.3f} s{extra}"
        )


@dataclass(frozen=True)
class CheckLimits:
    """The exact limits a plan must satisfy (no NLP margins)."""

    tilt_max_rad: float
    thrust_min_mps2: float
    thrust_max_mps2: float
    tolerance_m: float
    geofence: Geofence
    gravity_mps2: float


@dataclass(frozen=True)
class CheckReport:
    violations: tuple[Violation, ...]
    margins: dict[str, float]  # smallest slack per constraint (>= 0 when satisfied)
    max_tilt_rad: float
    max_thrust_mps2: float
    min_thrust_mps2: float
    cost_mps: float  # eq. 29 on the dense grid (exact |v|, trapezoid)

    @property
    def ok(self) -> bool:
        return not self.violations


def check_plan(
    t_s: FloatArray,
    derivs: FloatArray,
    *,
    start_pos_derivs: FloatArray,
    start_yaw: FloatArray,
    goal_w_m: FloatArray,
    goal_yaw_rad: float,
    end_at_rest: bool,
    inflated: InflatedObstacles,
    limits: CheckLimits,
    cost_weights: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> CheckReport:
    """Check a plan sampled at ``t_s`` (N,), ``derivs`` (5, N, 4) outputs and derivatives."""
    violations: list[Violation] = []
    margins: dict[str, float] = {}
    if not np.all(np.isfinite(derivs)):
        bad = Violation("finite", float("inf"), "", 0.0, "non-finite coefficients")
        return CheckReport((bad,), {}, np.inf, np.inf, np.nan, np.inf)

    def record(name: str, slack: FloatArray, unit: str, tol: float, detail: str = "") -> None:
        i = int(np.argmin(slack))
        worst = float(slack[i])
        margins[name] = worst
        if worst < -tol:
            violations.append(Violation(name, -worst, unit, float(t_s[i]), detail))

    pos = derivs[0, :, :3]
    u1, euler, _, _ = attitude_from_flat(derivs[:, :, :3], derivs[:3, :, 3], limits.gravity_mps2)
    tilt = np.hypot(euler[:, 0], euler[:, 1])
    record("tilt", limits.tilt_max_rad - tilt, "rad", ANGLE_TOL_RAD)
    record("thrust_max", limits.thrust_max_mps2 - u1, "m/s^2", THRUST_TOL_MPS2)
    record("thrust_min", u1 - limits.thrust_min_mps2, "m/s^2", THRUST_TOL_MPS2)
    for kind, index, clear in clearances(inflated, pos):
        record(f"obstacles[{index}] ({kind})", clear, "m", LENGTH_TOL_M)
    lo, hi = np.array(limits.geofence.min_w_m), np.array(limits.geofence.max_w_m)
    record("geofence", np.min(np.minimum(pos - lo, hi - pos), axis=1), "m", LENGTH_TOL_M)

    miss = float(np.linalg.norm(pos[-1] - goal_w_m))
    record("terminal", np.array([limits.tolerance_m - miss]), "m", LENGTH_TOL_M)
    margins["terminal_distance_m"] = miss
    yaw_err = abs(float(derivs[0, -1, 3]) - goal_yaw_rad)
    record("terminal_yaw", np.array([-yaw_err]), "rad", ANGLE_TOL_RAD)

    start = np.concatenate([derivs[:4, 0, :3].reshape(-1), derivs[:2, 0, 3]])
    wanted = np.concatenate([np.asarray(start_pos_derivs).reshape(-1), np.asarray(start_yaw)])
    scale = np.maximum(1.0, np.abs(wanted))
    record("initial_state", np.array([-np.max(np.abs(start - wanted) / scale)]), "", STATE_TOL)
    if end_at_rest:
        end = np.concatenate([derivs[1:4, -1, :3].reshape(-1), derivs[1:3, -1, 3]])
        record("end_at_rest", np.array([-np.max(np.abs(end))]), "", STATE_TOL)

    w = np.asarray(cost_weights, dtype=float)
    speed = np.sqrt(np.sum(w * derivs[1, :, :3] ** 2, axis=1))
    horizon = float(t_s[-1] - t_s[0])
    cost = float(np.trapezoid(speed, t_s)) / horizon
    return CheckReport(
        tuple(violations), margins, float(tilt.max()), float(u1.max()), float(u1.min()), cost
    )
