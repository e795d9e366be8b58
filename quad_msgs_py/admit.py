"""What the nodes accept from their input topics: pure checks that refuse with a reason.

Every node subscribes to topics any process in the domain can publish on. Decoding
(:mod:`quad_msgs_py.decode`) gives a record; these checks decide whether the record may
change what the node does. Each raises :class:`~quad_msgs_py.guard.InputError` naming the
field, what was expected and what came; the guard turns that into a ``rejected`` status event
and the node keeps its previous state. Decisions (docs/hostile-input.md):

* **states** (LQR, planner): a stamp older than the newest accepted state is refused (a
  replayed or fighting publisher cannot pull the controller back in time); so is a stamp
  more than :data:`STATE_FUTURE_TOLERANCE_S` ahead of the node's clock, and one that moved
  faster than any flight can since the previous one. Refused states that form a stream of
  their own for :data:`RESYNC_SPAN_S` are followed instead (:class:`StateStream`), so a
  forged first state cannot lock the genuine stream out. A non-finite state is
  *not* refused: it means the estimate is broken, and the LQR answers it with its failsafe.
* **trajectories** (LQR): at most :data:`MAX_TRAJECTORY_POINTS` points (checked before
  decoding), finite numbers, strictly increasing times, at most
  :data:`MAX_TRAJECTORY_DURATION_S` long (the longest mission horizon), starting at a
  non-negative stamp no more than that far ahead. One that has ended already is accepted: the
  LQR holds its end point, which is what a restarted LQR needs from the latched plan.
* **actuator commands** (sim): four finite rotor speeds in
  ``[0, rotor_speed_max]``, a finite non-negative stamp; in lockstep on the tick grid and at
  most :data:`MAX_COMMAND_TICKS_AHEAD` ticks ahead (a far-future stamp would otherwise be
  stored forever).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py.decode import command_from_msg, trajectory_from_msg
from quad_msgs_py.guard import InputError
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, VehicleState
from quad_msgs_py.wire import trajectory_from_cdr

FloatArray = NDArray[np.float64]

__all__ = [
    "MAX_COMMAND_TICKS_AHEAD",
    "MAX_TRAJECTORY_BYTES",
    "MAX_TRAJECTORY_DURATION_S",
    "MAX_TRAJECTORY_POINTS",
    "RESYNC_SPAN_S",
    "STATE_FUTURE_TOLERANCE_S",
    "STATE_MAX_GAP_S",
    "StateStream",
    "admit_command",
    "admit_state",
    "admit_trajectory",
    "admit_trajectory_bytes",
    "admit_trajectory_size",
    "admitted_command",
    "admitted_trajectory",
    "admitted_trajectory_cdr",
]

#: The longest mission horizon (quad_msgs_py.mission) is 600 s; the planner samples at 10 ms.
MAX_TRAJECTORY_DURATION_S: Final = 600.0
#: 600 s at the planner's 100 Hz, plus the end point.
MAX_TRAJECTORY_POINTS: Final = 60_001
#: A serialised trajectory of that many points (184 bytes each with one transform, velocity
#: and acceleration) plus room for the header: bigger ones are refused before deserialising,
#: which costs ~85 us a point (the largest admitted one ~5 s, once per plan).
MAX_TRAJECTORY_BYTES: Final = 184 * MAX_TRAJECTORY_POINTS + 65_536
#: A state may be stamped this far ahead of the receiving node's clock [s] (in lockstep the
#: sim publishes ``/clock(t)`` just before ``state(t)``; one tick is 0.1 s).
STATE_FUTURE_TOLERANCE_S: Final = 1.0
#: How far a genuine state's stamp can lead the receiving node's clock [s]: ``/clock`` and
#: the state travel on different topics, so one may overtake the other, by about a tick in
#: lockstep (the sim waits for each tick's command). A newest state further ahead than this,
#: while states at the clock keep coming, was forged (see :class:`StateStream`).
STATE_CLOCK_LEAD_S: Final = 0.25
#: States of one stream follow each other within this [s] (see :class:`StateStream`).
STATE_MAX_GAP_S: Final = 1.0
#: Refused states that keep coming as a stream for this long [s of their stamps] replace the
#: stream being followed (see :class:`StateStream`).
RESYNC_SPAN_S: Final = 0.5
#: ... and counts at least this many states (the sim sends 25 in that time at 50 Hz).
RESYNC_SAMPLES: Final = 10
#: Speeds no flight reaches [m/s] (a tumbling vehicle falling under full thrust gets to
#: ~180 m/s in 7 s), and the slack of the position gate [m] (see :class:`StateStream`).
STATE_MAX_SPEED_MPS: Final = 300.0
STATE_JUMP_SLACK_M: Final = 1.0
#: Candidate streams tracked at once (see :class:`StateStream`).
MAX_CANDIDATE_STREAMS: Final = 4
#: Lockstep commands may be this many ticks ahead of the sim's next tick.
MAX_COMMAND_TICKS_AHEAD: Final = 50
#: Two message stamps this close are the same stamp [s]: the wire's resolution (a ROS time is
#: whole nanoseconds). Tighter than :data:`quad_msgs_py.ending.STAMP_EPS_S`, which is about
#: the sim's float sums on the tick grid; a stream's order is judged on the stamps as sent.
WIRE_STAMP_EPS_S: Final = 1e-9


def _finite_stamp(stamp_s: float, what: str) -> None:
    if not (math.isfinite(stamp_s) and stamp_s >= 0.0):
        raise InputError(f"{what}.stamp: expected a finite time >= 0 s, got {stamp_s!r}")


def admit_state(state: VehicleState, newest_stamp_s: float | None, now_s: float) -> None:
    """Refuse a state that goes back in time or comes from the future (module docstring).

    A gap after the newest state is not refused: a reader that falls behind a burst loses
    samples (reliable KEEP_LAST), and the next one is legitimately seconds later. A forged
    clock and a forged state together are undone by :class:`StateStream`.
    """
    _finite_stamp(state.stamp_s, "state")
    if newest_stamp_s is not None and state.stamp_s < newest_stamp_s - WIRE_STAMP_EPS_S:
        raise InputError(
            f"state.stamp: expected >= {newest_stamp_s:.6f} s (the newest state), "
            f"got {state.stamp_s:.6f} s"
        )
    # A node (re)started mid-flight has no clock until its first /clock message (ROS time
    # reads 0, as it does at the start of a lockstep run): no "ahead" can be measured then.
    if now_s > 0.0 and state.stamp_s > now_s + STATE_FUTURE_TOLERANCE_S:
        raise InputError(
            f"state.stamp: expected at most {STATE_FUTURE_TOLERANCE_S:g} s ahead of the clock "
            f"({now_s:.3f} s), got {state.stamp_s:.3f} s"
        )


@dataclass
class _Candidate:
    first_s: float
    last_s: float
    count: int = 1


@dataclass
class StateStream:
    """The state stream a node follows: :func:`admit_state` plus a way back from a bad start.

    Refusing states older than the newest accepted one keeps a replaying or fighting
    publisher out, but if the newest accepted state was itself forged (the very first state
    a node saw, or a forged clock and state together) every genuine state would be refused
    for ever. So the refused states are watched too: when some of them form a stream of
    their own -- each within :data:`STATE_MAX_GAP_S` after the previous, at least
    :data:`RESYNC_SAMPLES` of them over at least :data:`RESYNC_SPAN_S` of stamps -- the
    node follows that stream instead and says so (``resynced`` holds the old and new
    stamps, once). A stream at the clock also takes over at once from a newest state stamped
    more than :data:`STATE_CLOCK_LEAD_S` ahead of the clock: no genuine state leads the clock
    that far, and waiting for the stream to re-form would leave the controller without a
    state (its watchdog fires after three periods). A few candidate streams are tracked
    at a time, the least recently extended dropped first, so forged states sprinkled among
    the genuine ones cannot keep the genuine stream from re-forming.
    """

    newest_s: float | None = None
    #: Position and stamp of the newest accepted state with a finite position.
    _last_pos: tuple[FloatArray, float] | None = field(default=None, repr=False)
    resynced: tuple[float, float] | None = field(default=None, repr=False)
    _candidates: list[_Candidate] = field(default_factory=list, repr=False)

    def admit(self, state: VehicleState, now_s: float) -> None:
        """Accept ``state`` (it becomes the newest) or raise :class:`InputError`."""
        self.resynced = None
        try:
            admit_state(state, self.newest_s, now_s)
            self._admit_motion(state)
        except InputError:
            if not (
                self._newest_is_ahead_of_the_clock(state.stamp_s, now_s)
                or self._extends_a_candidate(state.stamp_s)
            ):
                raise
            old = self.newest_s if self.newest_s is not None else math.nan
            self.resynced = (old, state.stamp_s)
            self._candidates.clear()
        self.newest_s = state.stamp_s
        if np.all(np.isfinite(state.pos_w_m)):
            self._last_pos = (np.array(state.pos_w_m, dtype=float), state.stamp_s)

    def _admit_motion(self, state: VehicleState) -> None:
        """Refuse a state that moved further than any vehicle can since the last one.

        A sanity gate, not an estimator: far above what a tumbling vehicle reaches, it only
        stops positions and speeds that no flight can have (a forged 1e3 m jump).
        """
        speed = float(np.linalg.norm(state.vel_w_mps))
        if math.isfinite(speed) and speed > STATE_MAX_SPEED_MPS:
            raise InputError(
                f"state.velocity: expected at most {STATE_MAX_SPEED_MPS:g} m/s, got {speed:.3g}"
            )
        if self._last_pos is None or not np.all(np.isfinite(state.pos_w_m)):
            return  # a non-finite pose is a broken estimate: the LQR's failsafe answers it
        pos, stamp = self._last_pos
        jump = float(np.linalg.norm(state.pos_w_m - pos))
        allowed = STATE_MAX_SPEED_MPS * max(state.stamp_s - stamp, 0.0) + STATE_JUMP_SLACK_M
        if jump > allowed:
            raise InputError(
                f"state.position: expected within {allowed:.3g} m of the previous state, "
                f"got {jump:.3g} m away"
            )

    def _newest_is_ahead_of_the_clock(self, stamp_s: float, now_s: float) -> bool:
        """True if the newest state leads the clock beyond what delivery explains while
        ``stamp_s`` is at the clock (within the same lead either side)."""
        if self.newest_s is None or now_s <= 0.0 or not math.isfinite(stamp_s):
            return False
        return (
            self.newest_s > now_s + STATE_CLOCK_LEAD_S
            and abs(stamp_s - now_s) <= STATE_CLOCK_LEAD_S
        )

    def _extends_a_candidate(self, stamp_s: float) -> bool:
        """Track a refused stamp; True once its candidate stream spans RESYNC_SPAN_S."""
        if not math.isfinite(stamp_s):
            return False
        for i, cand in enumerate(self._candidates):
            if cand.last_s - WIRE_STAMP_EPS_S <= stamp_s <= cand.last_s + STATE_MAX_GAP_S:
                cand.last_s = stamp_s
                cand.count += 1
                self._candidates.append(self._candidates.pop(i))  # most recently extended last
                return stamp_s - cand.first_s >= RESYNC_SPAN_S and cand.count >= RESYNC_SAMPLES
        self._candidates.append(_Candidate(stamp_s, stamp_s))
        del self._candidates[:-MAX_CANDIDATE_STREAMS]
        return False


def admit_trajectory_bytes(size: int) -> None:
    """Refuse a serialised trajectory too large to be one the LQR can follow."""
    if size > MAX_TRAJECTORY_BYTES:
        raise InputError(
            f"trajectory: expected at most {MAX_TRAJECTORY_BYTES} bytes "
            f"({MAX_TRAJECTORY_POINTS} points), got {size} bytes"
        )


def admit_trajectory_size(points: int) -> None:
    """Refuse a trajectory with too few or too many points before decoding it."""
    if not 2 <= points <= MAX_TRAJECTORY_POINTS:
        raise InputError(
            f"trajectory.points: expected 2..{MAX_TRAJECTORY_POINTS} points, got {points}"
        )


def admit_trajectory(traj: ReferenceTrajectory, now_s: float) -> None:
    """Refuse a non-finite, too long or far-future reference."""
    admit_trajectory_size(traj.num_samples)
    _finite_stamp(traj.start_stamp_s, "trajectory")
    fields: dict[str, Any] = {
        "time_from_start": traj.t_s,
        "position": traj.pos_w_m,
        "velocity": traj.vel_w_mps,
        "acceleration": traj.acc_w_mps2,
        "attitude": traj.euler_rad,
        "angular velocity": traj.euler_rate_rad_s,
        "angular acceleration": traj.euler_acc_rad_s2,
    }
    for name, values in fields.items():
        bad = ~np.isfinite(np.asarray(values, dtype=float))
        if bad.any():
            index = int(np.argwhere(bad)[0][0])
            raise InputError(
                f"trajectory.points[{index}].{name}: expected finite numbers, got "
                f"{np.asarray(values)[index].tolist()}"
            )
    if traj.t_s[0] < 0.0:
        raise InputError(
            f"trajectory.points[0].time_from_start: expected >= 0 s, got {traj.t_s[0]:.6f} s"
        )
    if traj.duration_s > MAX_TRAJECTORY_DURATION_S:
        raise InputError(
            f"trajectory duration: expected at most {MAX_TRAJECTORY_DURATION_S:g} s, "
            f"got {traj.duration_s:.3f} s"
        )
    if traj.start_stamp_s > now_s + MAX_TRAJECTORY_DURATION_S:
        raise InputError(
            f"trajectory.header.stamp: expected at most {MAX_TRAJECTORY_DURATION_S:g} s ahead "
            f"of the clock ({now_s:.3f} s), got {traj.start_stamp_s:.3f} s"
        )


def admit_command(cmd: ActuatorCommand, rotor_speed_max_rad_s: float) -> None:
    """Refuse a command the rotors cannot mean: non-finite, negative or beyond the maximum."""
    _finite_stamp(cmd.stamp_s, "actuator command")
    speeds = np.asarray(cmd.rotor_speed_cmd_rad_s, dtype=float)
    if not (
        np.all(np.isfinite(speeds))
        and np.all(speeds >= 0.0)
        and np.all(speeds <= rotor_speed_max_rad_s * (1.0 + 1e-9))
    ):
        raise InputError(
            f"actuator command.velocity: expected 4 finite rotor speeds in "
            f"[0, {rotor_speed_max_rad_s:g}] rad/s, got {speeds.tolist()}"
        )


# --- message -> admitted record: what the node callbacks run (duck-typed, as decode is) ----


def admitted_trajectory(msg: Any, now_s: float, mission: str = "") -> ReferenceTrajectory:
    """A ``MultiDOFJointTrajectory`` the LQR may follow, or :class:`InputError`/``ValueError``.

    The point count is checked before decoding: a 10-million-point message is refused in
    microseconds instead of holding the control loop while it is converted.
    """
    admit_trajectory_size(len(msg.points))
    traj = trajectory_from_msg(msg, mission=mission)
    admit_trajectory(traj, now_s)
    return traj


def admitted_trajectory_cdr(data: bytes, now_s: float, mission: str = "") -> ReferenceTrajectory:
    """:func:`admitted_trajectory` of the serialised message (``/quad/trajectory``'s bytes,
    read with numpy: :mod:`quad_msgs_py.wire`); the same record, the same checks."""
    traj = trajectory_from_cdr(data, mission=mission)
    admit_trajectory(traj, now_s)
    return traj


def admitted_command(msg: Any, rotor_speed_max_rad_s: float) -> ActuatorCommand:
    """A ``JointState`` command the sim may apply, or :class:`InputError`/``ValueError``."""
    cmd = command_from_msg(msg)
    admit_command(cmd, rotor_speed_max_rad_s)
    return cmd
