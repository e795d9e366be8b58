"""A constrained search over Bryson's allowed errors and the motor lead (``python -m
quad_lqr.design_search``; minutes): for the next design of `tuned`.

Minimise the matched loop's horizontal RMS under rotor noise (:func:`quad_lqr.motor_lag.
rotor_noise_rms_m`: what the `realistic` preset's max tracking error follows) over seven
numbers, the allowed horizontal position, velocity, tilt and roll/pitch rate errors, the
allowed roll/pitch acceleration, the allowed integrated horizontal error and the lead's
lag scale, subject to

* the stated mismatch (authority 0.72 / 0.87 / 1.09, motors 2.9x slower) with spectral
  radius <= ``--max-mismatch-radius`` (0.955; 0.983 failed 1 of 6 obstacle runs),
* motors 0.75x the file's stable with radius <= 0.98 (a margin to faster motors),
* a frame with ``--min-inertia-scale`` (0.7) of the roll/pitch inertia stable with radius
  <= 0.98 at the file's lag (the robustness curves fly 0.7x),
* the tilt disc of eq. 22 (10 Hz, u1 <= 21.33) >= ``--min-disc-deg`` (19.8, the planner's
  constraint no tighter than `tuned`'s).

The vertical weights stay (2 cm, 1 cm s: the well's take-off with 0.72x thrust), and yaw.
Nelder-Mead on the logarithms from ``--start``; the constraints as penalties. Without the
inertia constraint (``--min-inertia-scale 1``) an earlier run gave the lead design of
docs/results/robustness.md (a lead for 1.4x; the noise price of the controller before
integral action, but 0 of 50 flights with 0.7x inertia). With it, from :data:`START`: (0.048,
0.179, 0.058, 0.35, 8.9, 0.092, 1.28), every constraint met, 52.6 mm of noise RMS against
`tuned`'s 64.9; flown in part there (it loses motors at 0.5x the file's lag), not shipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from quad_lqr.controller_config import ControllerProfile
from quad_lqr.gains import design_gains, load_profile
from quad_lqr.motor_lag import (
    STATED_MISMATCH_AUTHORITY,
    STATED_MISMATCH_LAG_SCALE,
    rotor_noise_rms_m,
    spectral_radius,
)
from quad_lqr.stability import disc_radius
from quad_msgs_py.vehicle import VehicleParams, load_vehicle

__all__ = ["NAMES", "START", "Constraints", "design_cost", "main", "profile_of"]

#: the seven numbers the search moves, in order
NAMES = ("pos_xy_m", "vel_mps", "tilt_rad", "rate_rad_s", "acc_rad_s2", "int_m_s", "lead")
START = (0.05, 0.2, 0.05, 0.4, 8.0, 0.08, 1.4)
#: the noise RMS the cost is measured in (the controller before integral action: 47.2 mm)
NOISE_UNIT_M = 0.047
DT_S = 0.1


@dataclass(frozen=True)
class Constraints:
    """The search's bounds (the module docstring says why each)."""

    max_mismatch_radius: float = 0.955
    min_inertia_scale: float = 0.7
    min_disc_deg: float = 19.8


def profile_of(numbers: Sequence[float], base: ControllerProfile) -> ControllerProfile:
    """``base`` with the seven numbers (:data:`NAMES`) as its Bryson weights and lead."""
    pxy, vel, tilt, rate, acc, ixy, lead = (float(v) for v in numbers)
    allowed = [pxy, pxy, 0.02, vel, vel, 0.3, tilt, tilt, 0.1, rate, rate, 0.25]
    return dataclasses.replace(
        base,
        q_diag=1.0 / np.array(allowed) ** 2,
        r_diag=1.0 / np.array([3.0, acc, acc, 4.0]) ** 2,
        integral_q_diag=1.0 / np.array([ixy, ixy, 0.01]) ** 2,
        motor_lag_lead_scale=lead,
    )


def design_cost(
    numbers: Sequence[float],
    vehicle: VehicleParams,
    base: ControllerProfile,
    constraints: Constraints = Constraints(),
) -> float:
    """Noise RMS in units of 47 mm, plus 100 per unit of spectral radius over a bound and 0.5
    per degree of tilt disc under its bound (10 outside the lead's range or unstable)."""
    lead = float(numbers[6])
    if not 1.0 <= lead <= 1.6:
        return 10.0
    tau = vehicle.motor_time_constant_s
    gain = design_gains(profile_of(numbers, base), 1.0 / DT_S)
    noise = rotor_noise_rms_m(gain.K, vehicle, lead_lag_s=lead * tau, dt_s=DT_S)
    if not math.isfinite(noise):
        return 10.0

    def radius(lag_scale: float, authority: tuple[float, float, float, float]) -> float:
        return spectral_radius(
            gain.K,
            plant_lag_s=lag_scale * tau,
            lead_lag_s=lead * tau,
            dt_s=DT_S,
            authority=authority,
        )

    light = 1.0 / constraints.min_inertia_scale  # roll/pitch authority of a lighter frame
    penalty = 100.0 * max(
        0.0,
        radius(STATED_MISMATCH_LAG_SCALE, STATED_MISMATCH_AUTHORITY)
        - constraints.max_mismatch_radius,
    )
    penalty += 100.0 * max(0.0, radius(0.75, (1.0, 1.0, 1.0, 1.0)) - 0.98)
    penalty += 100.0 * max(0.0, radius(1.0, (1.0, light, light, 1.0)) - 0.98)
    if penalty == 0.0:  # the disc is the slow one: only for designs that pass the rest
        disc = disc_radius(gain.loop_gain, 0.8 * vehicle.u1_max_mps2, dt_s=DT_S)[0]
        penalty += 0.5 * max(0.0, constraints.min_disc_deg - disc)
    return float(noise / NOISE_UNIT_M + penalty)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quad_lqr.design_search")
    parser.add_argument("--max-mismatch-radius", type=float, default=0.955)
    parser.add_argument("--min-disc-deg", type=float, default=19.8)
    parser.add_argument("--min-inertia-scale", type=float, default=0.7)
    parser.add_argument("--evaluations", type=int, default=400)
    parser.add_argument("--start", type=float, nargs=7, default=START, metavar=NAMES)
    args = parser.parse_args(list(argv) if argv is not None else None)
    vehicle = load_vehicle()
    tuned = load_profile("tuned")
    constraints = Constraints(args.max_mismatch_radius, args.min_inertia_scale, args.min_disc_deg)
    result = scipy.optimize.minimize(
        lambda logs: design_cost(np.exp(logs), vehicle, tuned, constraints),
        np.log(args.start),
        method="Nelder-Mead",
        options={"maxfev": args.evaluations, "xatol": 1e-3, "fatol": 1e-3},
    )
    for name, value in zip(NAMES, np.exp(result.x), strict=True):
        print(f"{name:>12} = {value:.4g}", flush=True)
    print(f"cost = {result.fun:.4f} (noise RMS / 47 mm, plus penalties)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
