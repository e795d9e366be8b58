"""Run metrics from plain arrays (pure): tracking error, terminal error, clearance.

Shared by the orchestrator's live summary and by ``quad report`` on recorded bags, so both
compute the same numbers the same way.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py.mission import MissionSpec, Obstacle, Shaft, obstacle_clearances_m
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent
from quad_msgs_py.vehicle import VehicleParams, inputs_from_squared_speeds_rows

__all__ = [
    "FlightMetrics",
    "attitude_errors_rad",
    "clearance_m",
    "flight_metrics",
    "flown_references",
    "hold_intervals_s",
    "hold_mean_squared_speeds",
    "inputs_from_rotor_speeds",
    "inputs_from_squared_speeds",
    "median",
    "reference_at",
    "reference_in_force",
    "reference_position_at",
    "rms",
    "time_at_limits_s",
    "tolerance_times_s",
    "tracking_errors_m",
    "unique_stamps",
]


FloatArray = NDArray[np.float64]


def unique_stamps(
    stamps: Sequence[float], rows: Sequence[FloatArray], width: int = 12
) -> tuple[FloatArray, FloatArray]:
    """Sorted by stamp, the last row of each stamp kept: the sim re-sends state(t) while it
    waits, and a recorded stream repeats a stamp where a publisher re-sent it."""
    if not stamps:
        return np.zeros(0), np.zeros((0, width))
    s = np.asarray(stamps, dtype=float)
    r = np.asarray(rows, dtype=float).reshape(-1, width)
    order = np.argsort(s, kind="stable")
    s, r = s[order], r[order]
    keep = np.append(np.diff(s) > 0, True)
    return s[keep], r[keep]


def reference_position_at(traj: ReferenceTrajectory, stamp_s: FloatArray) -> FloatArray:
    """Reference position [m, world] at absolute sim times, held at the ends."""
    rel = np.clip(np.asarray(stamp_s, dtype=float) - traj.start_stamp_s, 0.0, traj.duration_s)
    return np.column_stack([np.interp(rel, traj.t_s, traj.pos_w_m[:, i]) for i in range(3)])


def flown_references(
    trajs: Sequence[ReferenceTrajectory], events: Iterable[StatusEvent]
) -> tuple[ReferenceTrajectory, ...]:
    """The references as the LQR flew them. A ground start's LQR held the plan's clock on the
    pad (quad_lqr/takeoff.py) and says for how long in its ``lifted_off`` event (``metrics``
    ``clock_hold_s``): every reference that started before the lift-off flew that much
    later. Without the event, unchanged."""
    for e in events:
        if e.event != "lifted_off":
            continue
        hold = float(e.metrics.get("clock_hold_s", 0.0))
        if hold <= 0.0:
            break
        return tuple(
            replace(t, start_stamp_s=t.start_stamp_s + hold) if t.start_stamp_s < e.stamp_s else t
            for t in trajs
        )
    return tuple(trajs)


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


def clearance_m(
    obstacles: Sequence[Obstacle],
    pos_w_m: FloatArray,
    radius_m: float,
    shaft_top_tolerance_m: float = 0.0,
) -> FloatArray:
    """(N, n_obstacles) clearance of the vehicle's sphere to each obstacle (negative = contact).

    ``shaft_top_tolerance_m`` lowers a shaft's top plane as the sim's collision check does
    (config/sim.yaml), so the summary and the sim agree on what a wall hit is.
    """
    pos = np.asarray(pos_w_m, dtype=float).reshape(-1, 3)
    out = np.empty((pos.shape[0], len(obstacles)))
    for j, obstacle in enumerate(obstacles):
        out[:, j] = obstacle_clearances_m(obstacle, pos, shaft_top_tolerance_m) - radius_m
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
    *,
    shaft_top_tolerance_m: float = 0.0,
) -> FlightMetrics:
    """Metrics of a flight sampled at ``stamp_s`` (at least one sample)."""
    pos = np.asarray(pos_w_m, dtype=float).reshape(-1, 3)
    if pos.shape[0] == 0:
        nan = math.nan
        return FlightMetrics(nan, nan, nan, nan, 0.0)
    err = tracking_errors_m(trajs, stamp_s, pos)
    valid = err[np.isfinite(err)]
    clear = clearance_m(mission.obstacles, pos, radius_m, shaft_top_tolerance_m)
    return FlightMetrics(
        terminal_error_m=float(np.linalg.norm(pos[-1] - np.array(mission.goal_w_m))),
        max_tracking_error_m=float(valid.max()) if valid.size else math.nan,
        rms_tracking_error_m=float(np.sqrt(np.mean(valid**2))) if valid.size else math.nan,
        min_clearance_m=float(clear.min()) if clear.size else math.inf,
        sim_time_s=float(np.asarray(stamp_s)[-1]),
    )


# --- extensions for `quad report` (pure, array in, array out) ----------------------------


def reference_at(traj: ReferenceTrajectory, stamp_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Reference states (N, 12, eq. 10) and inputs (N, 4, eq. 12) at absolute sim times.

    Linear interpolation between samples, held at the ends (as the LQR holds the final point
    once the horizon is over).
    """
    rel = np.clip(np.asarray(stamp_s, dtype=float) - traj.start_stamp_s, 0.0, traj.duration_s)
    states, inputs = traj.states, traj.inputs
    x = np.column_stack([np.interp(rel, traj.t_s, states[:, i]) for i in range(12)])
    u = np.column_stack([np.interp(rel, traj.t_s, inputs[:, i]) for i in range(4)])
    return x.reshape(-1, 12), u.reshape(-1, 4)


def reference_in_force(
    trajs: Sequence[ReferenceTrajectory], stamp_s: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Reference states (N, 12) and inputs (N, 4) of the trajectory in force at each time.

    Same switching rule as :func:`tracking_errors_m`: NaN rows before the first trajectory.
    """
    stamp = np.asarray(stamp_s, dtype=float).reshape(-1)
    x = np.full((stamp.size, 12), np.nan)
    u = np.full((stamp.size, 4), np.nan)
    ordered = sorted(trajs, key=lambda t: t.start_stamp_s)
    for i, traj in enumerate(ordered):
        until = ordered[i + 1].start_stamp_s if i + 1 < len(ordered) else math.inf
        mask = (stamp >= traj.start_stamp_s) & (stamp < until)
        if np.any(mask):
            x[mask], u[mask] = reference_at(traj, stamp[mask])
    return x, u


def attitude_errors_rad(euler_rad: FloatArray, euler_ref_rad: FloatArray) -> FloatArray:
    """Norm of the Euler-angle error per sample, each angle wrapped to [-pi, pi) first."""
    diff = np.asarray(euler_rad, dtype=float) - np.asarray(euler_ref_rad, dtype=float)
    wrapped = (diff + np.pi) % (2.0 * np.pi) - np.pi
    return np.asarray(np.linalg.norm(wrapped, axis=-1), dtype=float)


def tolerance_times_s(
    stamp_s: FloatArray, distance_m: FloatArray, tolerance_m: float
) -> tuple[float, float]:
    """``(first_entry_s, settled_s)``: sim time of the first sample within ``tolerance_m``,
    and the time after which every later sample stays within it (NaN when never / not at the
    end)."""
    stamp = np.asarray(stamp_s, dtype=float)
    inside = np.asarray(distance_m, dtype=float) <= tolerance_m
    if not np.any(inside):
        return math.nan, math.nan
    first = float(stamp[np.argmax(inside)])
    if not inside[-1]:
        return first, math.nan
    outside = np.flatnonzero(~inside)
    settled = float(stamp[0]) if outside.size == 0 else float(stamp[outside[-1] + 1])
    return first, settled


def inputs_from_squared_speeds(
    vehicle: VehicleParams, squared_speed_rad2_s2: FloatArray, states: FloatArray
) -> FloatArray:
    """The paper's inputs (eq. 12) from squared rotor speeds at the given (N, 12) states:
    :func:`quad_msgs_py.vehicle.input_from_squared_speeds` row by row (the LQR's own forward
    model; all rows at once, the same bits); rows whose attitude is not finite get only
    ``u1``."""
    w2 = np.asarray(squared_speed_rad2_s2, dtype=float).reshape(-1, 4)
    x = np.asarray(states, dtype=float).reshape(-1, 12)
    out = np.full((w2.shape[0], 4), np.nan)
    out[:, 0] = (np.asarray(vehicle.mixer, dtype=float)[0] @ w2.T) / vehicle.mass_kg
    rows = np.all(np.isfinite(x[:, 6:12]), axis=1)
    if np.any(rows):
        out[rows] = inputs_from_squared_speeds_rows(vehicle, w2[rows], x[rows, 6:9], x[rows, 9:12])
    return out


def inputs_from_rotor_speeds(
    vehicle: VehicleParams, rotor_speed_rad_s: FloatArray, states: FloatArray
) -> FloatArray:
    """Inputs (eq. 12) that rotor speeds give at the states (see
    :func:`inputs_from_squared_speeds`); with the *commands*, this inverts the LQR's mixer."""
    w = np.asarray(rotor_speed_rad_s, dtype=float)
    return inputs_from_squared_speeds(vehicle, w**2, states)


def hold_intervals_s(stamp_s: FloatArray) -> FloatArray:
    """Length of each zero-order hold: to the next command, the median for the last one."""
    stamp = np.asarray(stamp_s, dtype=float).reshape(-1)
    gaps = np.diff(stamp)
    last = median(gaps) if gaps.size else 0.0
    return np.append(gaps, last)


def median(values: FloatArray) -> float:
    """``float(np.median(values))`` of a non-empty 1-D array, the same bits (the middle of
    the sorted values, or the mean of the middle two; NaN if any is NaN), without the
    first call of ``np.median`` importing ``numpy.ma`` (10 ms of a run's analysis)."""
    ordered = np.sort(np.asarray(values, dtype=float).reshape(-1))
    if np.isnan(ordered[-1]):
        return math.nan
    mid = ordered.size // 2
    if ordered.size % 2:
        return float(ordered[mid])
    return float(np.mean(ordered[mid - 1 : mid + 1]))


def hold_mean_squared_speeds(
    stamp_s: FloatArray, rotor_speed_cmd_rad_s: FloatArray, time_constant_s: float
) -> FloatArray:
    """Mean of ``w^2`` over each hold for first-order motors ``w' = (c - w) / tau``.

    The rotors start at the first command (as the LQR's lag compensator assumes) and follow
    the exact solution ``w(t) = c + (w0 - c) e^(-t/tau)`` over each hold, whose square
    averages to ``c^2 + 2 c (w0 - c) b1 + (w0 - c)^2 b2`` with
    ``b_n = tau / (n dt) (1 - e^(-n dt / tau))``. Thrust and torques are linear in ``w^2``,
    so these give the inputs the rotors deliver on average over each control period (the
    LQR commands a lead to cancel the lag, so the raw commands overstate the changes).
    """
    c = np.asarray(rotor_speed_cmd_rad_s, dtype=float).reshape(-1, 4)
    if c.shape[0] == 0 or time_constant_s <= 0.0:
        return np.asarray(c**2, dtype=float)
    dt = hold_intervals_s(stamp_s)
    n = c.shape[0]
    b1, b2, decay = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):  # math.exp, not np.exp: numpy's SIMD exp may round otherwise
        h = max(float(dt[k]), 1e-12)
        r = h / time_constant_s
        b1[k] = (1.0 - math.exp(-r)) / r
        b2[k] = (1.0 - math.exp(-2.0 * r)) / (2.0 * r)
        decay[k] = math.exp(-r)
    d = np.empty_like(c)  # the rotors' lag behind each command as the hold starts
    w0 = c[0].copy()
    for k in range(n):
        d[k] = w0 - c[k]
        w0 = c[k] + d[k] * decay[k]
    return np.asarray(c**2 + 2.0 * c * d * b1[:, None] + d**2 * b2[:, None], dtype=float)


def time_at_limits_s(
    stamp_s: FloatArray,
    rotor_speed_rad_s: FloatArray,
    min_rad_s: float,
    max_rad_s: float,
    atol_rad_s: float = 1e-6,
) -> tuple[float, FloatArray]:
    """Time the commands spent with any rotor at a limit, and the time per rotor (4,).

    Commands are held until the next one (zero-order hold), so each command counts for the
    interval to its successor; the last one counts for the median interval.
    """
    stamp = np.asarray(stamp_s, dtype=float).reshape(-1)
    w = np.asarray(rotor_speed_rad_s, dtype=float).reshape(-1, 4)
    if stamp.size == 0:
        return 0.0, np.zeros(4)
    hold = hold_intervals_s(stamp)
    at = (w <= min_rad_s + atol_rad_s) | (w >= max_rad_s - atol_rad_s)
    per_rotor = np.asarray((at * hold[:, None]).sum(axis=0), dtype=float)
    return float((np.any(at, axis=1) * hold).sum()), per_rotor


def rms(values: FloatArray, axis: int | None = None) -> FloatArray:
    """Root mean square ignoring NaN (NaN when there is nothing)."""
    v = np.asarray(values, dtype=float)
    finite = np.isfinite(v)
    count = finite.sum(axis=axis)
    total = np.where(finite, v**2, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.sqrt(total / count), dtype=float)


# --- pass criteria (config/criteria.yaml), shared by quad report, quad run, quad campaign ----

CRITERIA = ("no_collision", "within_tolerance", "reached", "down_the_shaft")


def criteria_facts(
    mission: MissionSpec,
    *,
    collided: bool,
    min_clearance_m: float,
    terminal_error_m: float,
    reached: bool,
    terminal_pos_w_m: Sequence[float] | None,
) -> dict[str, bool | None]:
    """Each criterion of :data:`CRITERIA` for one flight (None: does not apply)."""
    shafts = [o for o in mission.obstacles if isinstance(o, Shaft)]
    down: bool | None = None
    if shafts:
        p = terminal_pos_w_m
        down = p is not None and any(
            p[2] < s.top_z_m
            and math.hypot(p[0] - s.center_xy_w_m[0], p[1] - s.center_xy_w_m[1]) < s.radius_m
            for s in shafts
        )
    return {
        "no_collision": not collided and not min_clearance_m < 0.0,
        "within_tolerance": bool(terminal_error_m <= mission.tolerance_m),
        "reached": bool(reached),
        "down_the_shaft": down,
    }


@dataclass(frozen=True)
class CriteriaConfig:
    """``config/criteria.yaml``: named sets of required criteria, and who is judged by which."""

    sets: dict[str, dict[str, tuple[str, ...]]]
    default: str
    judged_by: dict[str, dict[str, str]]

    def set_for(self, profile: str, preset: str) -> str:
        """The set a profile is judged by under a disturbance preset."""
        return self.judged_by.get(profile, {}).get(preset, self.default)

    def required(self, set_name: str, mission_name: str) -> tuple[str, ...]:
        chosen = self.sets[set_name]
        return chosen.get(mission_name, chosen["default"])

    def judge(
        self, set_name: str, mission_name: str, facts: dict[str, bool | None]
    ) -> tuple[dict[str, bool], bool]:
        """(the required criteria with their values, whether all of them held)."""
        held = {name: bool(facts.get(name)) for name in self.required(set_name, mission_name)}
        return held, all(held.values())


def load_criteria(path: str | None = None) -> CriteriaConfig:
    """Read ``config/criteria.yaml`` (or ``path``); every criterion named must be known."""
    from pathlib import Path

    import yaml

    from quad_msgs_py.errors import ConfigError
    from quad_msgs_py.overlay import config_file
    from quad_msgs_py.settings import safe_load_text

    file = Path(path) if path is not None else config_file("criteria.yaml")
    try:
        raw = safe_load_text(file.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{file}: cannot read the pass criteria: {exc}") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("sets"), dict):
        raise ConfigError(f"{file}: expected a mapping with 'sets'")
    sets: dict[str, dict[str, tuple[str, ...]]] = {}
    for name, body in raw["sets"].items():
        if not isinstance(body, dict) or "default" not in body:
            raise ConfigError(f"{file}: sets.{name}: expected a mapping with 'default'")
        sets[str(name)] = {}
        for mission, names in body.items():
            if not isinstance(names, list) or not set(names) <= set(CRITERIA):
                raise ConfigError(
                    f"{file}: sets.{name}.{mission}: expected a list of {list(CRITERIA)}, "
                    f"got {names!r}"
                )
            sets[str(name)][str(mission)] = tuple(names)
    default = str(raw.get("default", "full"))
    judged = {
        str(p): {str(k): str(v) for k, v in (m or {}).items()}
        for p, m in (raw.get("judged_by") or {}).items()
    }
    for name in [default, *(v for m in judged.values() for v in m.values())]:
        if name not in sets:
            raise ConfigError(f"{file}: criteria set: expected one of {sorted(sets)}, got {name!r}")
    return CriteriaConfig(sets, default, judged)
