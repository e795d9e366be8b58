"""Figures of recorded runs in the paper's style (matplotlib, Agg, no pyplot state).

* ``altitude``: altitude vs time with the destination (paper Fig. 3);
* ``path3d``: 3-D flight path vs reference with the obstacles (sphere wireframe, shaft
  cylinder) and the destination (Figs. 4 and 5), equal scale on the three axes;
* ``path_views``: the same path seen from above (x-y) and from the side (x-z), obstacle
  outlines inflated by nothing (the clearance numbers count the vehicle radius);
* ``states``: the 12 states of eq. 10 vs time, reference dashed, flown solid;
* ``inputs``: the 4 inputs of eq. 12, reference dashed; solid, what the rotors deliver on
  average over each control period (the recorded rotor commands through first-order motors,
  the mixer of eqs. 6-9 and eq. 14 at the recorded state,
  :func:`quad_analysis.metrics.hold_mean_squared_speeds`); light grey, the same map applied
  to the raw commands (which include the LQR's motor-lag lead);
* ``tracking_error``: position and attitude error to the reference, distance to the goal;
* ``rotors``: the four rotor speed commands with the hover speed and the limits.

Every builder returns a :class:`matplotlib.figure.Figure` (tests read pixel positions
from it); :func:`write_figures` saves them as PNG at a fixed size (no tight bounding box, so
pixel coordinates follow ``ax.transData``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from quad_analysis.analysis import RunData, Series
from quad_msgs_py.mission import Cylinder, Obstacle, Shaft, Sphere
from quad_msgs_py.vehicle import VehicleParams

__all__ = [
    "DPI",
    "FLOWN",
    "GOAL",
    "INPUT_LABELS",
    "OBSTACLE",
    "RAW",
    "REFERENCE",
    "RUN_COLOURS",
    "STATE_LABELS",
    "altitude_compare_figure",
    "altitude_figure",
    "compare_figures",
    "inputs_figure",
    "path3d_figure",
    "path_views_figure",
    "report_figures",
    "rotors_figure",
    "save",
    "states_figure",
    "tracking_error_figure",
    "write_all",
]


FloatArray = NDArray[np.float64]

FLOWN = "tab:blue"
REFERENCE = "black"
GOAL = "tab:red"
OBSTACLE = "tab:gray"
RAW = "#b0b0b0"
DPI = 100
RUN_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")

STATE_LABELS = (
    "x [m]",
    "y [m]",
    "z [m]",
    "xd [m/s]",
    "yd [m/s]",
    "zd [m/s]",
    "phi [deg]",
    "theta [deg]",
    "psi [deg]",
    "phid [deg/s]",
    "thetad [deg/s]",
    "psid [deg/s]",
)
INPUT_LABELS = (
    "u1 [m/s^2]",
    "u2 = phi_dd [deg/s^2]",
    "u3 = theta_dd [deg/s^2]",
    "u4 = psi_dd [deg/s^2]",
)
#: angle columns shown in degrees
_DEG_STATES = slice(6, 12)


def _figure(width_in: float, height_in: float) -> Figure:
    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def _title(run: RunData, what: str) -> str:
    name = run.mission.name if run.mission else "unknown mission"
    partial = " (PARTIAL bag)" if run.partial else ""
    return f"{what}: {name}, {run.label}{partial}"


def altitude_figure(run: RunData, series: Series) -> Figure:
    """Altitude z vs sim time, flown solid, reference dashed, destination dotted (Fig. 3)."""
    fig = _figure(7.0, 4.0)
    ax = fig.add_subplot()
    t = run.state_stamp_s
    # flown on top of the reference, the destination underneath both
    ax.plot(t, run.pos_w_m[:, 2], color=FLOWN, lw=1.8, label="Flight path", zorder=3)
    ax.plot(t, series.ref_states[:, 2], color=REFERENCE, ls="--", lw=1.2, label="Reference")
    if run.mission is not None:
        goal_z = run.mission.goal_w_m[2]
        ax.axhline(goal_z, color=GOAL, ls=":", lw=1.5, label="Destination", zorder=1)
        tol = run.mission.tolerance_m
        ax.axhspan(goal_z - tol, goal_z + tol, color=GOAL, alpha=0.08, lw=0)
    lo, hi, beyond = _view_box([run], [series])
    if beyond > 0.0:
        ax.set_ylim(lo[2], hi[2])
        _clip_note(ax, beyond)
    ax.set_xlabel("Time (seconds)")
    ax.set_ylabel("Altitude, z (metres)")
    ax.set_title(_title(run, "Altitude"))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    return fig


def _sphere_wire(ax: Any, sphere: Sphere) -> None:
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 12j]
    c, r = sphere.center_w_m, sphere.radius_m
    ax.plot_wireframe(
        c[0] + r * np.cos(u) * np.sin(v),
        c[1] + r * np.sin(u) * np.sin(v),
        c[2] + r * np.cos(v),
        color=OBSTACLE,
        lw=0.6,
        alpha=0.7,
    )


def _cylinder_wire(
    ax: Any, center_xy: Sequence[float], radius: float, z0: float, z1: float
) -> None:
    th, z = np.mgrid[0 : 2 * np.pi : 32j, z0:z1:6j]
    ax.plot_wireframe(
        center_xy[0] + radius * np.cos(th),
        center_xy[1] + radius * np.sin(th),
        z,
        color=OBSTACLE,
        lw=0.6,
        alpha=0.7,
    )


def _finite_rows(points: FloatArray) -> FloatArray:
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p[np.all(np.isfinite(p), axis=1)]


def _scene_points(runs: Sequence[RunData], series: Sequence[Series] | None) -> FloatArray:
    """What the mission is about: references, start, goal (obstacles are added by callers)."""
    parts = [_finite_rows(r.pos_w_m[:1]) for r in runs]
    if series is not None:
        parts += [_finite_rows(s.ref_states[:, 0:3]) for s in series]
    first = runs[0]
    if first.mission is not None:
        parts.append(np.asarray([first.mission.goal_w_m], dtype=float))
    found = [p for p in parts if p.size]
    return np.vstack(found) if found else np.zeros((1, 3))


def _z_range(run: RunData, series: Sequence[Series] | None = None) -> tuple[float, float]:
    z = _scene_points([run], series)[:, 2]
    return float(z.min()), float(z.max())


def _view_box(
    runs: Sequence[RunData], series: Sequence[Series] | None
) -> tuple[FloatArray, FloatArray, float]:
    """Bounds of the view and how far the flown paths leave it (0 when they do not).

    The view holds the scene (references, goal, obstacles) padded by max(1 m, half its
    size); a path that diverges beyond that (hundreds of metres with a failing controller)
    is clipped instead of shrinking the mission to a dot.
    """
    scene = _scene_points(runs, series)
    first = runs[0]
    if first.mission is not None:
        lo_z, hi_z = float(scene[:, 2].min()), float(scene[:, 2].max())
        extra = _obstacle_points(first.mission.obstacles, lo_z, hi_z)
        if extra:
            scene = np.vstack([scene, np.asarray(extra, dtype=float)])
    lo, hi = scene.min(axis=0), scene.max(axis=0)
    pad = max(1.0, 0.5 * float(np.max(hi - lo)))
    box_lo, box_hi = lo - pad, hi + pad
    flown = _finite_rows(np.vstack([r.pos_w_m for r in runs]))
    if flown.size == 0:
        return lo, hi, 0.0
    outside = np.maximum(box_lo - flown, 0.0) + np.maximum(flown - box_hi, 0.0)
    beyond = float(np.max(np.linalg.norm(outside, axis=1)))
    if beyond == 0.0:
        return np.minimum(lo, flown.min(axis=0)), np.maximum(hi, flown.max(axis=0)), 0.0
    return box_lo, box_hi, beyond


def _clip_note(ax: Any, beyond_m: float) -> None:
    """Say on the axes that (and by how much) a flown path leaves the view."""
    if beyond_m > 0.0:
        where = ax.text2D if hasattr(ax, "text2D") else ax.text  # 3-D axes need text2D
        where(
            0.99,
            0.01,
            f"flown path leaves the view by up to {beyond_m:.3g} m (clipped)",
            transform=ax.transAxes,
            ha="right",
            va="bottom",
            fontsize=8,
            color=GOAL,
        )


def _draw_obstacles_3d(ax: Any, obstacles: Sequence[Obstacle], lo: float, hi: float) -> None:
    for obstacle in obstacles:
        if isinstance(obstacle, Sphere):
            _sphere_wire(ax, obstacle)
        elif isinstance(obstacle, Shaft):
            _cylinder_wire(
                ax,
                obstacle.center_xy_w_m,
                obstacle.radius_m,
                min(lo, obstacle.top_z_m - 1.0),
                obstacle.top_z_m,
            )
        elif isinstance(obstacle, Cylinder):
            _cylinder_wire(ax, obstacle.center_xy_w_m, obstacle.radius_m, lo - 0.5, hi + 0.5)


def _obstacle_points(obstacles: Sequence[Obstacle], z_lo: float, z_hi: float) -> list[list[float]]:
    out: list[list[float]] = []
    for o in obstacles:
        if isinstance(o, Sphere):
            c, r = o.center_w_m, o.radius_m
            out += [[c[0] - r, c[1] - r, c[2] - r], [c[0] + r, c[1] + r, c[2] + r]]
        elif isinstance(o, Shaft | Cylinder):
            c2, r = o.center_xy_w_m, o.radius_m
            out += [[c2[0] - r, c2[1] - r, z_lo], [c2[0] + r, c2[1] + r, z_hi]]
    return out


def path3d_figure(runs: Sequence[RunData], series: Sequence[Series] | None = None) -> Figure:
    """3-D flight path(s) vs reference with the obstacles and the destination (Figs. 4, 5)."""
    fig = _figure(7.5, 6.5)
    ax: Any = fig.add_subplot(projection="3d")
    first = runs[0]
    lo, hi, beyond = _view_box(runs, series)
    clip = {"axlim_clip": True} if beyond > 0.0 else {}
    for i, run in enumerate(runs):
        colour = FLOWN if len(runs) == 1 else RUN_COLOURS[i % len(RUN_COLOURS)]
        label = "Flight path" if len(runs) == 1 else f"{run.label}"
        p = run.pos_w_m
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=1.8, label=label, **clip)
        if series is not None:
            ref = series[i].ref_states[:, 0:3]
            ax.plot(
                ref[:, 0],
                ref[:, 1],
                ref[:, 2],
                color=REFERENCE if len(runs) == 1 else colour,
                ls="--",
                lw=1.0,
                label="Reference trajectory" if len(runs) == 1 else None,
            )
    if len(runs) > 1 and series is not None:
        ax.plot([], [], color=REFERENCE, ls="--", lw=1.0, label="references (dashed)")
    if len(runs) == 1 and len(first.trajectories) > 1:
        # replanning: every plan whole, faint (the dashed reference is the one in force)
        for traj in first.trajectories:
            q = traj.pos_w_m
            ax.plot(q[:, 0], q[:, 1], q[:, 2], color=REFERENCE, ls=":", lw=0.6, alpha=0.5, **clip)
        plans = f"{len(first.trajectories)} plans (whole)"
        ax.plot([], [], color=REFERENCE, ls=":", lw=0.6, label=plans)
    if first.mission is not None:
        g = first.mission.goal_w_m
        ax.scatter([g[0]], [g[1]], [g[2]], color=GOAL, marker="*", s=120, label="Destination")
        z_lo, z_hi = _z_range(first, series)
        _draw_obstacles_3d(ax, first.mission.obstacles, z_lo, z_hi)
        if first.mission.obstacles:
            ax.plot([], [], color=OBSTACLE, lw=0.8, label="Obstacle")
    # equal scale on the three axes, so that the sphere is round and the shaft upright
    centre = (lo + hi) / 2.0
    half = max(float(np.max(hi - lo)) * 0.55, 0.5)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    _clip_note(ax, beyond)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.set_xlabel("x, east (metres)")
    ax.set_ylabel("y, north (metres)")
    ax.set_zlabel("Altitude, z (metres)")
    ax.view_init(elev=22.0, azim=-60.0)
    ax.set_title(_title(first, "Flight path") if len(runs) == 1 else "Flight paths")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def _outline_2d(ax: Axes, obstacle: Obstacle, plane: str, z_lo: float, x_span: Any) -> None:
    th = np.linspace(0.0, 2.0 * np.pi, 120)
    if isinstance(obstacle, Sphere):
        c, r = obstacle.center_w_m, obstacle.radius_m
        other = c[1] if plane == "xy" else c[2]
        ax.fill(c[0] + r * np.cos(th), other + r * np.sin(th), color=OBSTACLE, alpha=0.35, lw=0)
    elif isinstance(obstacle, Shaft | Cylinder):
        c2, r = obstacle.center_xy_w_m, obstacle.radius_m
        if plane == "xy":
            ax.plot(c2[0] + r * np.cos(th), c2[1] + r * np.sin(th), color=OBSTACLE, lw=2.0)
        else:
            top = obstacle.top_z_m if isinstance(obstacle, Shaft) else ax.get_ylim()[1]
            for wall in (c2[0] - r, c2[0] + r):
                ax.plot([wall, wall], [z_lo, top], color=OBSTACLE, lw=2.5)
            if isinstance(obstacle, Shaft):  # the ground around the shaft's mouth
                left, right = min(x_span[0], c2[0] - r - 1.0), max(x_span[1], c2[0] + r + 1.0)
                for a, b in ((left, c2[0] - r), (c2[0] + r, right)):
                    ax.plot([a, b], [top, top], color=OBSTACLE, lw=1.2, ls="-")


def path_views_figure(runs: Sequence[RunData], series: Sequence[Series] | None = None) -> Figure:
    """Top (x-y) and side (x-z) views of the path(s), obstacles shaded/outlined."""
    fig = _figure(11.0, 4.8)
    axes = fig.subplots(1, 2)
    first = runs[0]
    lo, hi, beyond = _view_box(runs, series)
    for plane, ax, (i0, i1) in (("xy", axes[0], (0, 1)), ("xz", axes[1], (0, 2))):
        for i, run in enumerate(runs):
            colour = FLOWN if len(runs) == 1 else RUN_COLOURS[i % len(RUN_COLOURS)]
            p = run.pos_w_m
            label = "Flight path" if len(runs) == 1 else run.label
            ax.plot(p[:, i0], p[:, i1], color=colour, lw=1.8, label=label, zorder=3)
            if series is not None:
                ref = series[i].ref_states
                ax.plot(
                    ref[:, i0],
                    ref[:, i1],
                    color=REFERENCE if len(runs) == 1 else colour,
                    ls="--",
                    lw=1.0,
                    label="Reference" if len(runs) == 1 else None,
                )
        if len(runs) > 1 and series is not None:
            ax.plot([], [], color=REFERENCE, ls="--", lw=1.0, label="references (dashed)")
        if first.mission is not None:
            g = first.mission.goal_w_m
            ax.plot([g[i0]], [g[i1]], "*", color=GOAL, ms=12, label="Destination", zorder=4)
            for obstacle in first.mission.obstacles:
                _outline_2d(ax, obstacle, plane, float(lo[2]) - 0.5, (lo[0], hi[0]))
        if beyond > 0.0:
            ax.set_xlim(lo[i0], hi[i0])
            ax.set_ylim(lo[i1], hi[i1])
            _clip_note(ax, beyond)
        # fixed limits (clipped view) keep the scale equal by shrinking the box instead
        ax.set_aspect("equal", adjustable="box" if beyond > 0.0 else "datalim")
        ax.set_xlabel("x, east (metres)")
        ax.set_ylabel("y, north (metres)" if plane == "xy" else "Altitude, z (metres)")
        ax.set_title("seen from above" if plane == "xy" else "seen from the side (south)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(_title(first, "Flight path") if len(runs) == 1 else "Flight paths")
    return fig


def states_figure(run: RunData, series: Series) -> Figure:
    """The 12 states of eq. 10 vs time: reference dashed, flown solid (angles in degrees)."""
    fig = _figure(12.0, 9.0)
    axes = fig.subplots(4, 3, sharex=True)
    t = run.state_stamp_s
    scale = np.ones(12)
    scale[_DEG_STATES] = 180.0 / np.pi
    for i in range(12):
        ax = axes[i // 3, i % 3]
        ax.plot(t, series.ref_states[:, i] * scale[i], color=REFERENCE, ls="--", lw=1.0)
        ax.plot(t, run.states[:, i] * scale[i], color=FLOWN, lw=1.3)
        ax.set_ylabel(STATE_LABELS[i])
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("Time (seconds)")
    axes[0, 0].plot([], [], color=FLOWN, label="flown")
    axes[0, 0].plot([], [], color=REFERENCE, ls="--", label="reference")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(_title(run, "States (eq. 10)"))
    return fig


def inputs_figure(run: RunData, series: Series) -> Figure:
    """The inputs of eq. 12: reference dashed, delivered solid, raw commands light grey."""
    fig = _figure(10.0, 7.0)
    axes = fig.subplots(2, 2, sharex=True)
    t = run.command_stamp_s
    scale = np.array([1.0, 180.0 / np.pi, 180.0 / np.pi, 180.0 / np.pi])
    for i in range(4):
        ax = axes[i // 2, i % 2]
        ax.step(t, series.inputs_cmd[:, i] * scale[i], where="post", color=RAW, lw=0.8)
        ax.plot(t, series.ref_inputs[:, i] * scale[i], color=REFERENCE, ls="--", lw=1.0)
        ax.step(t, series.inputs[:, i] * scale[i], where="post", color=FLOWN, lw=1.4)
        ax.set_ylabel(INPUT_LABELS[i])
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("Time (seconds)")
    axes[0, 0].plot([], [], color=FLOWN, label="delivered: hold mean with motor lag")
    axes[0, 0].plot([], [], color=RAW, label="raw rotor commands (LQR lead included)")
    axes[0, 0].plot([], [], color=REFERENCE, ls="--", label="reference (flatness)")
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.suptitle(_title(run, "Inputs (eq. 12)"))
    return fig


def tracking_error_figure(runs: Sequence[RunData], series: Sequence[Series]) -> Figure:
    """Position and attitude tracking error, and distance to the goal with the tolerance."""
    fig = _figure(8.0, 7.5)
    axes = fig.subplots(3, 1, sharex=True)
    for i, (run, ser) in enumerate(zip(runs, series, strict=True)):
        colour = FLOWN if len(runs) == 1 else RUN_COLOURS[i % len(RUN_COLOURS)]
        label = None if len(runs) == 1 else run.label
        t = run.state_stamp_s
        axes[0].plot(t, ser.pos_error_m, color=colour, lw=1.3, label=label)
        axes[1].plot(t, np.degrees(ser.att_error_rad), color=colour, lw=1.3, label=label)
        # log scale: the interesting part is the last centimetres; keep zeros drawable
        axes[2].plot(t, np.maximum(ser.goal_distance_m, 1e-4), color=colour, lw=1.3, label=label)
    first = runs[0]
    if first.mission is not None:
        axes[2].axhline(first.mission.tolerance_m, color=GOAL, ls=":", label="tolerance")
    axes[0].set_ylabel("|p - p_ref| (metres)")
    axes[1].set_ylabel("|eta - eta_ref| (degrees)")
    axes[2].set_ylabel("distance to goal (metres)")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("Time (seconds)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    if len(runs) > 1 or first.mission is not None:
        axes[2].legend(loc="best", fontsize=8)
    if len(runs) > 1:
        axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(_title(first, "Tracking error") if len(runs) == 1 else "Tracking error")
    return fig


def rotors_figure(run: RunData, vehicle: VehicleParams) -> Figure:
    """The four rotor speed commands with the hover speed and the rotor-speed limits."""
    fig = _figure(8.0, 4.0)
    ax = fig.add_subplot()
    names = ("1 front", "2 back", "3 left", "4 right")
    for i in range(4):
        ax.step(
            run.command_stamp_s,
            run.rotor_speed_cmd_rad_s[:, i],
            where="post",
            lw=1.1,
            label=f"rotor {names[i]}",
        )
    ax.axhline(vehicle.hover_rotor_speed_rad_s, color="black", ls="--", lw=0.8, label="hover")
    for limit in (vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s):
        ax.axhline(limit, color=GOAL, ls=":", lw=1.2)
    ax.set_xlabel("Time (seconds)")
    ax.set_ylabel("rotor speed command (rad/s)")
    ax.set_title(_title(run, "Rotor commands"))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=3)
    return fig


def altitude_compare_figure(runs: Sequence[RunData], series: Sequence[Series]) -> Figure:
    """Altitude vs time of several runs overlaid, each with its reference dashed."""
    fig = _figure(7.5, 4.2)
    ax = fig.add_subplot()
    for i, (run, ser) in enumerate(zip(runs, series, strict=True)):
        colour = RUN_COLOURS[i % len(RUN_COLOURS)]
        ax.plot(run.state_stamp_s, run.pos_w_m[:, 2], color=colour, lw=1.6, label=run.label)
        ax.plot(run.state_stamp_s, ser.ref_states[:, 2], color=colour, ls="--", lw=0.9)
    if runs[0].mission is not None:
        ax.axhline(runs[0].mission.goal_w_m[2], color=GOAL, ls=":", label="Destination")
    lo, hi, beyond = _view_box(runs, series)
    if beyond > 0.0:
        ax.set_ylim(lo[2], hi[2])
        _clip_note(ax, beyond)
    ax.set_xlabel("Time (seconds)")
    ax.set_ylabel("Altitude, z (metres)")
    ax.set_title("Altitude (dashed: each run's reference)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return fig


def save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def report_figures(run: RunData, series: Series, vehicle: VehicleParams) -> dict[str, Figure]:
    """Every figure of ``quad report``, by file stem."""
    return {
        "altitude": altitude_figure(run, series),
        "path3d": path3d_figure([run], [series]),
        "path_views": path_views_figure([run], [series]),
        "states": states_figure(run, series),
        "inputs": inputs_figure(run, series),
        "tracking_error": tracking_error_figure([run], [series]),
        "rotors": rotors_figure(run, vehicle),
    }


def compare_figures(runs: Sequence[RunData], series: Sequence[Series]) -> dict[str, Figure]:
    """Every overlaid figure of ``quad compare``, by file stem."""
    return {
        "compare_path3d": path3d_figure(runs, series),
        "compare_path_views": path_views_figure(runs, series),
        "compare_tracking_error": tracking_error_figure(runs, series),
        "compare_altitude": altitude_compare_figure(runs, series),
    }


def write_all(figures: dict[str, Figure], out_dir: Path) -> dict[str, Path]:
    """Save each figure as ``out_dir/<stem>.png``."""
    return {name: save(fig, out_dir / f"{name}.png") for name, fig in figures.items()}
