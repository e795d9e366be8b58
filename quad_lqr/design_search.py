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
inertia constraint it found (0.045, 0.24, 0.057, 0.395, 12.2, 0.096, 1.385): the noise
price of the controller before integral action, but 0 of 50 flights with 0.7x inertia
(docs/results/robustness.md, "A lead for slower motors"). With it, from (0.05, 0.3, 0.1,
0.35, 15, 0.08, 1.2) in 250 evaluations: (0.045, 0.32, 0.116, 0.34, 21.8, 0.086, 1.18),
50 mm of noise RMS (1.06x before integral action, `tuned` 65 mm) but a tilt disc of 16.3
deg, under the bound: no design yet meets all four, so `tuned` keeps its rate damping.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import scipy.optimize

from quad_lqr.gains import design_gains, load_profile
from quad_lqr.motor_lag import (
    STATED_MISMATCH_AUTHORITY,
    STATED_MISMATCH_LAG_SCALE,
    rotor_noise_rms_m,
    spectral_radius,
)
from quad_lqr.stability import disc_radius
from quad_msgs_py.vehicle import load_vehicle

__all__ = ["main"]

START = (0.05, 0.2, 0.05, 0.4, 0.08, 8.0, 1.4)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m quad_lqr.design_search")
    parser.add_argument("--max-mismatch-radius", type=float, default=0.955)
    parser.add_argument("--min-disc-deg", type=float, default=19.8)
    parser.add_argument("--min-inertia-scale", type=float, default=0.7)
    parser.add_argument("--evaluations", type=int, default=400)
    parser.add_argument("--start", type=float, nargs=7, default=START)
    args = parser.parse_args(list(argv) if argv is not None else None)
    vehicle = load_vehicle()
    tuned = load_profile("tuned")
    tau, dt = vehicle.motor_time_constant_s, 0.1
    u1_max = 0.8 * vehicle.u1_max_mps2

    def cost(logs: np.ndarray) -> float:
        pxy, vel, tilt, rate, acc, ixy, lead = (float(v) for v in np.exp(logs))
        if not 1.0 <= lead <= 1.6:
            return 10.0
        allowed = [pxy, pxy, 0.02, vel, vel, 0.3, tilt, tilt, 0.1, rate, rate, 0.25]
        profile = dataclasses.replace(
            tuned,
            q_diag=1.0 / np.array(allowed) ** 2,
            r_diag=1.0 / np.array([3.0, acc, acc, 4.0]) ** 2,
            integral_q_diag=1.0 / np.array([ixy, ixy, 0.01]) ** 2,
        )
        design = design_gains(profile, 1.0 / dt)
        noise = rotor_noise_rms_m(design.K, vehicle, lead_lag_s=lead * tau, dt_s=dt)
        if not math.isfinite(noise):
            return 10.0
        mismatch = spectral_radius(
            design.K,
            plant_lag_s=STATED_MISMATCH_LAG_SCALE * tau,
            lead_lag_s=lead * tau,
            dt_s=dt,
            authority=STATED_MISMATCH_AUTHORITY,
        )
        fast = spectral_radius(design.K, plant_lag_s=0.75 * tau, lead_lag_s=lead * tau, dt_s=dt)
        light = 1.0 / args.min_inertia_scale  # roll/pitch authority of a lighter frame
        agile = spectral_radius(
            design.K,
            plant_lag_s=tau,
            lead_lag_s=lead * tau,
            dt_s=dt,
            authority=(1.0, light, light, 1.0),
        )
        penalty = 100.0 * max(0.0, mismatch - args.max_mismatch_radius)
        penalty += 100.0 * max(0.0, fast - 0.98) + 100.0 * max(0.0, agile - 0.98)
        if penalty == 0.0:  # the disc is the slow one: only for designs that pass the rest
            disc = disc_radius(design.loop_gain, u1_max, dt_s=dt)[0]
            penalty += 0.5 * max(0.0, args.min_disc_deg - disc)
        return float(noise / 0.047 + penalty)

    result = scipy.optimize.minimize(
        cost,
        np.log(args.start),
        method="Nelder-Mead",
        options={"maxfev": args.evaluations, "xatol": 1e-3, "fatol": 1e-3},
    )
    names = ("pos_xy_m", "vel_mps", "tilt_rad", "rate_rad_s", "acc_rad_s2", "int_m_s", "lead")
    for name, value in zip(names, np.exp(result.x), strict=True):
        print(f"{name:>12} = {value:.4g}", flush=True)
    print(f"cost = {result.fun:.4f} (noise RMS / 47 mm, plus penalties)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
