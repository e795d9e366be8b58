"""``quad stability``: the stability set S of eq. 21, the tilt disc r of eq. 22, Fig. 2.

For each profile of ``config/controller.yaml`` (or ``--profile``) it computes S twice: as
printed in the paper (continuous ``A - B K_c``) and for the loop actually flown (the gain
``K`` at the control rate on a zero-order hold), the largest disc inside each, and r
against the upper thrust bound ``u1_max``. It prints r, writes the Fig. 2 picture (PNG: the
boundary of S and the disc), ``--json`` prints everything machine-readable, and
``--write-config [FILE]`` writes a record of the analysis (top-level ``tilt_disc_radius_deg``,
the smallest r over profiles and analyses). The planner does not read it: it computes the
same r for the vehicle and controller in use (:mod:`quad_lqr.tilt_disc`).
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from quad_lqr.controller_config import ControllerFile, load_controller_config
from quad_lqr.gains import design_gains, load_profile, profile_names
from quad_lqr.motor_lag import STATED_MISMATCH_LAG_SCALE, LagMargin, lag_margin
from quad_lqr.stability import (
    U1_MIN_MPS2,
    ProfileStability,
    StabilityRegion,
    analyse_profile,
    u1_max_for_radius,
)
from quad_msgs_py.argv import QuadArgumentParser
from quad_msgs_py.errors import QuadError
from quad_msgs_py.vehicle import load_vehicle

__all__ = [
    "PAPER_RADIUS_DEG",
    "STABILITY_CONFIG",
    "main",
    "plot_regions",
]


PAPER_RADIUS_DEG = 48.0
#: a record of one analysis (bags/ is git-ignored); the planner computes r itself
STABILITY_CONFIG = Path("bags/stability.yaml")


def _settings(config: ControllerFile) -> dict[str, Any]:
    stability = config.stability_section()
    return {
        "u1_max_fraction": stability.u1_max_fraction,
        "grid_step_deg": stability.grid_step_deg,
        "u1_samples": stability.u1_samples,
        "u1_max_table_mps2": list(stability.u1_max_table_mps2),
    }


def _region_dict(region: StabilityRegion) -> dict[str, Any]:
    return {
        "radius_deg": round(region.radius_deg, 2),
        "nearest_unstable_grid_point_deg": (
            None if math.isinf(region.grid_radius_deg) else round(region.grid_radius_deg, 2)
        ),
        "stable_fraction_of_grid": round(region.stable_fraction, 4),
    }


def _profile_dict(ps: ProfileStability) -> dict[str, Any]:
    return {
        "radius_deg": round(ps.radius_deg, 2),
        "eq21_continuous": _region_dict(ps.continuous),
        "sampled_loop": _region_dict(ps.sampled),
        "max_level_u1_mps2": {
            "continuous": round(ps.max_level_u1_continuous_mps2, 2),
            "sampled": round(ps.max_level_u1_sampled_mps2, 2),
        },
        "radius_vs_u1_max_deg": {
            "u1_max_mps2": [round(float(u), 2) for u in ps.u1_max_table_mps2],
            "continuous": [round(float(r), 1) for r in ps.radius_table_continuous_deg],
            "sampled": [round(float(r), 1) for r in ps.radius_table_sampled_deg],
        },
    }


def _lag_dict(lag: LagMargin) -> dict[str, Any]:
    return {
        "lead_scale": lag.lead_scale,
        "stable_lag_scales": list(lag.window) if lag.window is not None else None,
        "stated_mismatch_radius": round(lag.stated_mismatch_radius, 4),
        "rotor_noise_rms_m": lag.noise_rms_m if math.isfinite(lag.noise_rms_m) else None,
    }


def _lag_line(lag: LagMargin) -> str:
    """The motor-lag margin of one design (quad_lqr/motor_lag.py) in words."""
    window = (
        f"stable for motor lags {lag.window[0]:g}-{lag.window[1]:g}x the vehicle's"
        if lag.window is not None
        else "unstable with the vehicle's own motors"
    )
    noise = f"{1000.0 * lag.noise_rms_m:.1f} mm" if lag.noise_rms_m < 1.0 else "unbounded"
    return (
        f"            motors (lead for {lag.lead_scale:g}x the vehicle's lag): {window}; "
        f"the stated mismatch ({STATED_MISMATCH_LAG_SCALE:g}x): radius "
        f"{lag.stated_mismatch_radius:.3f}; horizontal RMS under 1 % rotor-speed noise: {noise}"
    )


def plot_regions(results: Sequence[ProfileStability], path: Path) -> None:
    """Fig. 2: boundary of S (both analyses) and the disc S_c, pitch up, roll across."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 5.0), squeeze=False)
    circle = np.linspace(0.0, 2.0 * math.pi, 361)
    for ax, ps in zip(axes[0], results, strict=True):
        for region, color, label in (
            (ps.continuous, "tab:blue", "boundary of S (eq. 21, continuous)"),
            (ps.sampled, "tab:orange", f"boundary of S ({ps.rate_hz:g} Hz hold)"),
        ):
            phi_g, theta_g = np.meshgrid(region.phi_deg, region.theta_deg)
            if np.any(region.alpha >= 0) and np.any(region.alpha < 0):
                ax.contour(phi_g, theta_g, region.alpha, levels=[0.0], colors=[color])
            ax.plot([], [], color=color, label=label)
        r = ps.radius_deg
        ax.plot(
            r * np.cos(circle), r * np.sin(circle), "k--", label=f"boundary of S_c, r = {r:.1f} deg"
        )
        ax.set_xlabel("phi (roll) [deg]")
        ax.set_ylabel("theta (pitch) [deg]")
        ax.set_title(f"{ps.profile}: {U1_MIN_MPS2} < u1 < {ps.continuous.u1_max_mps2:.2f} m/s^2")
        ax.set_aspect("equal")
        lim = float(ps.continuous.theta_deg[-1])
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = QuadArgumentParser(
        prog="quad stability",
        description="Stability set S of eq. 21, the tilt disc r of eq. 22 and Fig. 2.",
    )
    parser.add_argument("--profile", action="append", help="profile (repeatable; default all)")
    parser.add_argument(
        "--controller",
        type=Path,
        default=None,
        help="controller YAML (default: the configuration's)",
    )
    parser.add_argument("--rate-hz", type=float, default=None, help="control rate of the hold")
    parser.add_argument("--u1-max", type=float, default=None, help="upper thrust bound [m/s^2]")
    parser.add_argument("--step-deg", type=float, default=None, help="grid step [deg]")
    parser.add_argument("--u1-samples", type=int, default=None, help="thrust samples")
    parser.add_argument(
        "--png",
        type=Path,
        default=Path("bags/stability.png"),
        help="picture (bags/ is git-ignored)",
    )
    parser.add_argument("--no-png", action="store_true", help="do not write the picture")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument(
        "--write-config",
        nargs="?",
        const=STABILITY_CONFIG,
        type=Path,
        default=None,
        help=f"write the result to {STABILITY_CONFIG} (or the given path)",
    )
    args = parser.parse_args(list(argv) if argv is not None else None)
    try:
        config = load_controller_config(args.controller)
        settings = _settings(config)
        vehicle = load_vehicle()
        rate = float(args.rate_hz if args.rate_hz is not None else config.rate_hz)
        u1_max = (
            args.u1_max
            if args.u1_max is not None
            else config.stability_section().u1_max_mps2(vehicle.u1_max_mps2)
        )
        step = args.step_deg if args.step_deg is not None else settings["grid_step_deg"]
        samples = args.u1_samples if args.u1_samples is not None else settings["u1_samples"]
        names = args.profile or list(profile_names(args.controller))
        results = []
        paper_u1: dict[str, float] = {}
        lags: dict[str, LagMargin] = {}
        for name in names:
            profile = load_profile(name, args.controller)
            design = design_gains(profile, rate, vehicle.gravity_mps2)
            paper_u1[name] = u1_max_for_radius(design.loop_gain_c, PAPER_RADIUS_DEG)
            lead = profile.motor_lag_lead_scale if profile.motor_lag_compensation else 1.0
            lags[name] = lag_margin(design.K, vehicle, lead_scale=lead, dt_s=1.0 / rate)
            results.append(
                analyse_profile(
                    name,
                    design.loop_gain_c,
                    design.loop_gain,
                    rate,
                    u1_max,
                    step_deg=step,
                    u1_count=samples,
                    u1_max_table_mps2=settings["u1_max_table_mps2"],
                )
            )
    except (QuadError, ValueError) as exc:
        print(f"quad stability: {exc}", file=sys.stderr)
        return 2
    radius = min(ps.radius_deg for ps in results)
    body: dict[str, Any] = {
        "tilt_disc_radius_deg": round(radius, 2),
        "u1_min_mps2": U1_MIN_MPS2,
        "u1_max_mps2": round(u1_max, 3),
        "vehicle_u1_max_mps2": round(vehicle.u1_max_mps2, 3),
        "rate_hz": rate,
        "grid_step_deg": step,
        "u1_samples": samples,
        "paper": {
            "radius_deg": PAPER_RADIUS_DEG,
            "u1_max_giving_48_deg_mps2": {
                k: (None if math.isnan(v) else round(v, 2)) for k, v in paper_u1.items()
            },
        },
        "profiles": {ps.profile: _profile_dict(ps) for ps in results},
        "motor_lag": {name: _lag_dict(lag) for name, lag in lags.items()},
    }
    if not args.no_png:
        plot_regions(results, args.png)
        body["png"] = str(args.png)
    if args.write_config is not None:
        header = (
            "# Written by `quad stability --write-config` (quad_lqr/stability_cli.py); do not\n"
            "# edit by hand. tilt_disc_radius_deg is r of eq. 22 (the smallest over the\n"
            "# profiles and over the continuous eq. 21 and the sampled-loop analyses); it\n"
            "# holds for references with 0.5 < u1 < u1_max_mps2. The planner reads it.\n"
        )
        args.write_config.write_text(header + yaml.safe_dump(body, sort_keys=False))
    if args.json:
        print(json.dumps(body, indent=2))
        return 0
    print(
        f"S of eq. 21 for {U1_MIN_MPS2} < u1 < {u1_max:.2f} m/s^2 "
        f"(vehicle maximum {vehicle.u1_max_mps2:.2f}), control rate {rate:g} Hz"
    )
    for ps in results:
        print(
            f"  {ps.profile:>8}: r = {ps.radius_deg:5.1f} deg  (eq. 21 continuous "
            f"{ps.continuous.radius_deg:.1f}, sampled loop {ps.sampled.radius_deg:.1f}; "
            f"paper: {PAPER_RADIUS_DEG:.0f} deg)"
        )
        print(
            f"            level attitude stable up to u1 = "
            f"{ps.max_level_u1_continuous_mps2:.2f} (continuous) / "
            f"{ps.max_level_u1_sampled_mps2:.2f} (sampled) m/s^2"
        )
        print("            r [deg] vs u1_max [m/s^2] (continuous / sampled):")
        for u, rc, rs in zip(
            ps.u1_max_table_mps2,
            ps.radius_table_continuous_deg,
            ps.radius_table_sampled_deg,
            strict=True,
        ):
            print(f"              {u:6.2f}: {rc:5.1f} / {rs:5.1f}")
        u48 = paper_u1[ps.profile]
        if not math.isnan(u48):
            print(f"            r = 48 deg (the paper's) at u1_max = {u48:.2f} m/s^2 (eq. 21)")
        print(_lag_line(lags[ps.profile]))
    print(f"tilt_disc_radius_deg = {radius:.2f} (smallest over profiles and analyses)")
    if not args.no_png:
        print(f"picture: {args.png}")
    if args.write_config is not None:
        print(f"wrote {args.write_config}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
