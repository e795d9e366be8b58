"""Run metrics from plain arrays (pure): tracking error, terminal error, clearance.

Shared by the orchestrator's live summary and by ``quad report`` on recorded bags, so both
compute the same numbers the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py.mission import MissionSpec, Obstacle
from quad_msgs_py.types import ReferenceTrajectory

FloatArray = NDArray[np.float64]


def reference_position_at(traj: ReferenceTrajectory, stamp_s: FloatArray) -> FloatArray:
    """Reference position [m, world] at absolute sim times, held at the ends."""
    rel = np.clip(np.asarray(stamp_s, dtype=float) - traj.start_stamp_s, 0.0, traj.duration_s)
    return np.column_stack([np.interp(rel, traj.t_s, traj.pos_w_m[:, i]) for i in range(3)])


def tracking_errors_m(
    trajs: Sequence[ReferenceTrajectory], stamp_s: FloatArray, pos_w_m: FloatArray
) -> FloatArray:
    """Position error to the reference in force at each state time (NaN before the first).

    A trajectory is in force from its start stamp until the next one starts (the LQR's
    switching rule); after its end its final point is held.
    """
    stamp = np.asarray(stamp_s, dtype=float)
    err = np.full(stamp.shape, np.nan)
    ordered = sorted(trajs, key=lambda t: t.start_stamp_s)
    for i, traj in enumerate(ordered):
        until = ordered[i + 1].start_stamp_s if i + 1 < len(ordered) else math.inf
        mask = (stamp >= traj.start_stamp_s) & (stamp < until)
        if np.any(mask):
            ref = reference_position_at(traj, stamp[mask])
            err[mask] = np.linalg.norm(np.asarray(pos_w_m)[mask] - ref, axis=1)
    return err


def clearance_m(obstacles: Sequence[Obstacle], pos_w_m: FloatArray, radius_m: float) -> FloatArray:
    """(N, n_obstacles) clearance of the vehicle's sphere to each obstacle (negative = contact)."""
    pos = np.asarray(pos_w_m, dtype=float)
    out = np.empty((pos.shape[0], len(obstacles)))
    for j, obstacle in enumerate(obstacles):
        out[:, j] = [obstacle.clearance_m((p[0], p[1], p[2])) - radius_m for p in pos]
    return out


@dataclass(frozen=True)
class FlightMetrics:
    """Summary numbers of one flight."""

    terminal_error_m: float
    max_tracking_error_m: float
    rms_tracking_error_m: float
    min_clearance_m: float
    sim_time_s: float


def flight_metrics(
    mission: MissionSpec,
    trajs: Sequence[ReferenceTrajectory],
    stamp_s: FloatArray,
    pos_w_m: FloatArray,
    radius_m: float,
) -> FlightMetrics:
    """Metrics of a flight sampled at ``stamp_s`` (at least one sample)."""
    pos = np.asarray(pos_w_m, dtype=float).reshape(-1, 3)
    if pos.shape[0] == 0:
        nan = math.nan
        return FlightMetrics(nan, nan, nan, nan, 0.0)
    err = tracking_errors_m(trajs, stamp_s, pos)
    valid = err[np.isfinite(err)]
    clear = clearance_m(mission.obstacles, pos, radius_m)
    return FlightMetrics(
        terminal_error_m=float(np.linalg.norm(pos[-1] - np.array(mission.goal_w_m))),
        max_tracking_error_m=float(valid.max()) if valid.size else math.nan,
        rms_tracking_error_m=float(np.sqrt(np.mean(valid**2))) if valid.size else math.nan,
        min_clearance_m=float(clear.min()) if clear.size else math.inf,
        sim_time_s=float(np.asarray(stamp_s)[-1]),
    )
