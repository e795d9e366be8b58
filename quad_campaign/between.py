"""States between ticks: when the ``Odometry`` round trip of a state provably changes nothing.

The sim publishes ``state_rate / control_rate`` states per control tick (5 with the
defaults); the LQR core commands from the one on the tick grid, and of the others it reads
only what :func:`between_ticks` needs. Decoding those others (a quaternion and two 3x3
solves each way, :func:`quad_msgs_py.encode.state_as_received`) was most of a campaign run's
time, so :func:`quad_campaign.runner.fly` hands them over undecoded -- the sim's own state,
with the stamp rounded to nanoseconds as the message rounds it -- whenever every reader
would decide the same on the decoded state. Exactly why (the graph's ``quad_lqr`` node calls
``TickCore.on_state(decoded, now_ns)`` for every state; the planner judges every state after
the plan's end):

* **The core acts on nothing between ticks.** With ``now_ns // period_ns == last_tick`` and
  no tick due (:func:`between_ticks`), ``on_state`` only (a) admits the state into its
  :class:`~quad_msgs_py.admit.StateStream` and (b) keeps it as ``latest_state``: the tick is
  already commanded (``_mark_due`` is false, ``_try_fulfil`` finds no due tick), the clock
  did not go back (no re-arm), and a repeat needs a stamp equal to the previous one (stamps
  strictly increase). It returns no action, whichever state it is given.
* **The stream decides the same.** It reads the stamp (identical: both carry
  ``stamp_as_received``), the position (identical: a ``Point`` carries the float64 values
  as they are), and the speed, only to compare it with ``STATE_MAX_SPEED_MPS`` = 300 m/s.
  The round trip turns the velocity by ``R(eta') R(eta)^T``, the product of two rotation
  matrices built from sines and cosines, orthogonal to a few ulps, so it keeps the speed to
  ~1e-15 relative: below :data:`MAX_SPEED_MPS` = 299 m/s both are below 300 m/s.
* **``latest_state`` is read for its stamp and finiteness only** (the next state's repeat
  test; the watchdog of the next timer, which fires before the tick's own state arrives)
  before the tick's state replaces it. A finite state stays finite through the round trip
  when :func:`round_trip_keeps_finite` holds: the quaternion of finite angles is finite and
  of norm 1, and ``W(eta)`` of ``omega_b = W eta_dot`` has determinant ``cos(theta)``, so
  with ``|theta|`` below :data:`MAX_PITCH_RAD` (80 deg) and bounded rates both solves are
  well conditioned.
* **No reader reads its attitude's numbers**, only their finiteness, so the state between
  ticks is built from the sim's :class:`~quad_sim.core.Readout` without the Euler-rate solve
  (:func:`between_state`: the rates in closed form, ``W(eta)^-1 omega_b``), and the guard
  decides on the body rates where a bound settles it (:func:`readout_keeps_finite`: with
  ``|theta| < 80 deg`` each row of ``|W^-1|`` sums to at most ``1 + sqrt(2) tan 80 deg < 9.1``,
  so body rates below :data:`MAX_BODY_RATE_RAD_S` give Euler rates below
  :data:`MAX_RATE_RAD_S`); elsewhere it solves, so it decides exactly as
  :func:`round_trip_keeps_finite` on the sim's full state.
* **The planner's verdict** (:func:`~quad_planner.protocol.judge_arrival`) reads the stamp
  and position, and the speed only when the position is within the goal's tolerance
  (:func:`judge_reads_speed`): before the plan's end it returns None on the stamp alone.

Anything else (a state on the tick grid, a non-finite or tumbling one, a fast one, one the
planner may judge on its speed, a core off its grid) takes the full round trip, so the
shortcut never decides anything the decoded state would decide differently. Its rows keep
only the position (the recorder's use of them; the rest is NaN, "only positions between
ticks").
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from quad_lqr.ticks import TickCore
from quad_msgs_py.encode import stamp_as_received
from quad_msgs_py.types import VehicleState
from quad_sim.core import Readout

__all__ = [
    "MAX_ABS",
    "MAX_BODY_RATE_RAD_S",
    "MAX_PITCH_RAD",
    "MAX_RATE_RAD_S",
    "MAX_SPEED_MPS",
    "between_state",
    "between_ticks",
    "judge_reads_speed",
    "readout_keeps_finite",
    "round_trip_keeps_finite",
]

#: Below this speed [m/s] the decoded speed is below the state stream's 300 m/s too.
MAX_SPEED_MPS: Final = 299.0
#: Pitch [rad] (80 deg) within which ``W(eta)`` is far from singular (det = cos(theta) > 0.17).
MAX_PITCH_RAD: Final = math.radians(80.0)
#: Any state component beyond this takes the full round trip (keeps every product finite).
MAX_ABS: Final = 1e9
#: Euler rates [rad/s] small enough that no product in the round trip overflows.
MAX_RATE_RAD_S: Final = 1e6
#: Body rates [rad/s] below which the Euler rates are below MAX_RATE_RAD_S for any
#: ``|theta| < MAX_PITCH_RAD`` (``|W^-1|`` row sums < 9.1, module docstring): no solve needed.
MAX_BODY_RATE_RAD_S: Final = 1e5


def between_ticks(core: TickCore, now_ns: int) -> bool:
    """True when a state arriving at ``now_ns`` cannot make ``core`` act: its tick is
    commanded already, none is due, and the clock is not behind (module docstring)."""
    return (
        core.latest_state is not None
        and core.last_tick is not None
        and core.due_tick is None
        and now_ns % core.period_ns != 0
        and now_ns // core.period_ns == core.last_tick
    )


def round_trip_keeps_finite(state: VehicleState) -> bool:
    """True when ``state`` is finite, and so is its round trip, with a speed below 300 m/s
    either way (module docstring)."""
    # One max over the whole state: NaN and inf fail the comparison, so this is is_finite()
    # with bounds (a conservative guard: its own rounding is far inside the margins).
    if not (math.isfinite(state.stamp_s) and float(np.abs(state.as_vector()).max()) < MAX_ABS):
        return False
    vx, vy, vz = state.vel_w_mps.tolist()
    return bool(
        abs(float(state.euler_rad[1])) < MAX_PITCH_RAD
        and float(np.abs(state.euler_rate_rad_s).max()) < MAX_RATE_RAD_S
        and math.sqrt(vx * vx + vy * vy + vz * vz) < MAX_SPEED_MPS
    )


def readout_keeps_finite(readout: Readout) -> bool:
    """:func:`round_trip_keeps_finite` of ``readout.state()``, the same decision, solving
    for the Euler rates only where the body rates do not settle it (module docstring)."""
    if not math.isfinite(readout.time_s):
        return False
    pos, vel = readout.pos_w_m.tolist(), readout.vel_w_mps.tolist()
    # NaN fails every comparison: finite and bounded at once
    if not all(abs(v) < MAX_ABS for v in (*pos, *vel, *readout.euler_rad)):
        return False
    vx, vy, vz = vel
    if not (
        abs(readout.euler_rad[1]) < MAX_PITCH_RAD
        and math.sqrt(vx * vx + vy * vy + vz * vz) < MAX_SPEED_MPS
    ):
        return False
    if all(abs(w) < MAX_BODY_RATE_RAD_S for w in readout.body_rates_rad_s.tolist()):
        return True
    rates = readout.state().euler_rate_rad_s
    return bool(float(np.abs(rates).max()) < MAX_RATE_RAD_S)


def between_state(readout: Readout) -> VehicleState:
    """The state a reader gets between ticks: the stamp as a subscriber decodes it, the
    position and velocity as they are, the Euler angles, the Euler rates in closed form
    (``W^-1 omega_b``, equal to the sim's solve up to rounding; no reader reads them)."""
    phi, theta, _ = readout.euler_rad
    p, q, r = readout.body_rates_rad_s.tolist()
    sf, cf = math.sin(phi), math.cos(phi)
    yaw_rate = (q * sf + r * cf) / math.cos(theta)
    return VehicleState(
        stamp_as_received(readout.time_s),
        readout.pos_w_m,
        readout.vel_w_mps,
        np.array(readout.euler_rad),
        np.array([p + yaw_rate * math.sin(theta), q * cf - r * sf, yaw_rate]),
    )


def judge_reads_speed(
    state: VehicleState, goal_w_m: tuple[float, float, float], tolerance_m: float, end_s: float
) -> bool:
    """True when :func:`~quad_planner.protocol.judge_arrival` of a plan ending at ``end_s``
    reads the state's speed: after the end, within the tolerance (its own arithmetic)."""
    if state.stamp_s - end_s < 0.0:
        return False
    error = float(np.linalg.norm(state.pos_w_m - np.array(goal_w_m)))
    return error <= tolerance_m
