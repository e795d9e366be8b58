"""The sim node's gate: when sim time may advance, with which command (pure, clock-injected).

:class:`LockstepGate` holds what the ``quad_sim`` node used to keep in loose attributes: the
commands received per control tick, whether the first command and mission have come, the
accepted mission waiting for its plan, and the newest command (realtime). The node converts
messages, calls the gate and integrates / publishes; the gate says why a tick cannot run
(:class:`Blocked`, an enum: no more ``reason.startswith("paused")``). No rclpy: an in-process
closed loop drives the same gate as the graph's sim node.

**API**::

    gate = LockstepGate(control_rate_hz, lockstep=True, start_paused=True, start_time_s=0.0)
    gate.on_command(cmd)              -> CommandUse     # InputError: refused
    gate.on_mission(spec, now_s)                        # an accepted mission arrived
    gate.on_trajectory(start_s)       -> MissionSpec | None  # the mission to fly from now on
    gate.on_status(event)             -> bool           # True: the planner failed it, go on
                                                        # (or a replan's pause began / ended)
    gate.blocked()                    -> Blocked | None # None: the next tick can run
    gate.take_tick()                  -> LockstepTick | Blocked  # pops the tick's command
    gate.wait_text(blocked, time_s)   -> str            # the log line for a wait
    integrate_tick(sim, step, chunks) -> Iterator[int]  # chunk by chunk, as the node does

A lockstep run is: while ``take_tick()`` returns a :class:`LockstepTick`, integrate it with
:func:`integrate_tick`, publishing ``/clock(t)`` then ``state(t)`` after every chunk; a
:class:`Blocked` result means wait for the input it names (a command for
:attr:`Blocked.COMMAND`, a plan or a ``failed`` status for :attr:`Blocked.PLANNING`, ...).

**Replans.** The planner announces a replan of the mission in force with a ``replanning``
status event (its ``takeover_stamp_s`` fixed in sim time, ahead of the request); lockstep
pauses on it as for a first plan, until a trajectory starting at the takeover or the
planner's ``replan_kept`` / ``failed``. So a replan is made and switched in at the same sim
time whatever the wall time it takes, and a lockstep run stays deterministic (provided the
announcement arrives before the sim reaches the takeover: the lead is several ticks, each a
round trip with the LQR; a later one pauses the sim all the same, see the node's warning).
A new mission's replan needs no extra pause: the accepted mission already pauses the sim.

Also here: :class:`WaitLog` (when to log a wait, on the wall clock),
:class:`RealtimePacer` (realtime: how far sim time may run, waiting briefly at each tick for
its command) and :class:`CommandWatchdog` (realtime: hold sim time while the controller is
silent).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py import topics
from quad_msgs_py.admit import MAX_COMMAND_TICKS_AHEAD
from quad_msgs_py.guard import InputError
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ActuatorCommand, StatusEvent
from quad_sim.core import Simulation

__all__ = [
    "COMMAND_TIMEOUT_PERIODS",
    "COMMAND_TIMEOUT_PERIODS_WITH_WAIT",
    "PLAN_START_SLACK_TICKS",
    "STAMP_TOLERANCE_S",
    "Blocked",
    "CommandUse",
    "CommandWatchdog",
    "HoldChange",
    "LockstepGate",
    "LockstepTick",
    "LogLevel",
    "RealtimePacer",
    "WaitLog",
    "WaitNote",
    "integrate_tick",
]

FloatArray = NDArray[np.float64]

#: Commands whose stamp is this far from the tick grid are rejected in lockstep [s].
STAMP_TOLERANCE_S: Final = 1e-6
#: A plan counts for a mission if it starts no earlier than this before the mission arrived.
PLAN_START_SLACK_TICKS: Final = 1.5
#: Realtime: with no command newer than this many control periods of sim time (the LQR
#: process died or hangs), sim time holds instead of flying the last command open loop.
COMMAND_TIMEOUT_PERIODS: Final = 5
#: The same when each tick first waits for its command (:class:`RealtimePacer`): lateness
#: no longer needs the long allowance, and flying the last command open loop for five
#: periods tumbled the vehicle after a SIGKILL of the LQR (roll 0.02 -> 1.33 rad in the
#: 0.6 s before the hold, a loaded run of tests/bringup/test_supervision.py). Two periods
#: are at most ~0.2 s of sim time open loop, and a slow controller must miss two ticks in a
#: row by the whole wait before the sim holds.
COMMAND_TIMEOUT_PERIODS_WITH_WAIT: Final = 2


class Blocked(enum.Enum):
    """Why sim time cannot advance."""

    FIRST_INPUTS = "first_inputs"  # start_paused: the first command or mission is missing
    PLANNING = "planning"  # an accepted mission waits for its plan or a failed status
    COMMAND = "command"  # the command stamped with the tick has not come
    ON_THE_PAD = "on_the_pad"  # realtime: no command ever

    @property
    def is_pause(self) -> bool:
        """A pause by design (logged at once), not a wait for a late input (warned later)."""
        return self in (Blocked.FIRST_INPUTS, Blocked.PLANNING)


class CommandUse(enum.Enum):
    """What an admitted command is used for."""

    HELD = "held"  # realtime: the newest command, held (ZOH)
    TICK = "tick"  # lockstep: stored for its tick
    STALE = "stale"  # lockstep: for a tick already flown (kept as the newest only)


@dataclass(frozen=True)
class LockstepTick:
    """Integrate ``command`` from ``tick``'s time to ``t_next_s`` (the next tick)."""

    tick: int
    command: FloatArray
    t_next_s: float


class LockstepGate:
    """Commands, first inputs and planning pauses of the sim (module docstring)."""

    def __init__(
        self,
        control_rate_hz: float,
        *,
        lockstep: bool = True,
        start_paused: bool = True,
        start_time_s: float = 0.0,
        source: str = "quad_sim",
    ) -> None:
        if not (math.isfinite(control_rate_hz) and control_rate_hz > 0.0):
            raise ValueError(f"control_rate_hz: expected a positive number, got {control_rate_hz}")
        self.control_rate_hz = float(control_rate_hz)
        self.control_period_s = 1.0 / self.control_rate_hz
        self.lockstep = lockstep
        self.start_paused = start_paused
        self.source = source
        self.tick = round(start_time_s * self.control_rate_hz)
        self.commands: dict[int, FloatArray] = {}
        self.have_command = False
        self.have_mission = not start_paused
        self.awaiting_plan = False
        self.pending_mission: MissionSpec | None = None
        self.mission_arrival_s = 0.0
        self.awaiting_replan_s: float | None = None  # takeover of the replan the sim waits for
        self.latest_command: FloatArray | None = None
        self.latest_command_stamp_s = -math.inf

    # --- inputs ----------------------------------------------------------------------------

    def on_command(self, cmd: ActuatorCommand) -> CommandUse:
        """An admitted actuator command; :class:`InputError` when lockstep refuses it: off
        the tick grid or too far ahead (nothing changed), or a second, different one for a
        tick (the first stays for the tick; the newest-command record, which only realtime
        flies, has taken it, as the node always did).
        """
        if not self.lockstep:
            self._newest(cmd)
            return CommandUse.HELD
        k = round(cmd.stamp_s * self.control_rate_hz)
        if abs(cmd.stamp_s - k * self.control_period_s) > STAMP_TOLERANCE_S:
            raise InputError(
                f"actuator command.stamp: expected a time on the {self.control_rate_hz:g} Hz "
                f"tick grid, got {cmd.stamp_s:.9f} s"
            )
        if k > self.tick + MAX_COMMAND_TICKS_AHEAD:
            raise InputError(
                f"actuator command.stamp: expected at most {MAX_COMMAND_TICKS_AHEAD} ticks "
                f"ahead of t={self.tick * self.control_period_s:.3f} s, got {cmd.stamp_s:.3f} s"
            )
        self._newest(cmd)
        if k < self.tick:
            return CommandUse.STALE
        held = self.commands.get(k)
        if held is not None and not np.array_equal(held, cmd.rotor_speed_cmd_rad_s):
            # The controller re-sends a tick's command unchanged; a different one for the same
            # tick comes from a second publisher. The first stays: it was valid when it came.
            raise InputError(
                f"actuator command for t={cmd.stamp_s:.3f} s: expected one command per tick, got "
                f"a second, different one (kept the first; is another node publishing on "
                f"{topics.ACTUATOR_CMD}?)"
            )
        self.commands[k] = cmd.rotor_speed_cmd_rad_s
        return CommandUse.TICK

    def _newest(self, cmd: ActuatorCommand) -> None:
        self.have_command = True
        if cmd.stamp_s >= self.latest_command_stamp_s:
            self.latest_command = cmd.rotor_speed_cmd_rad_s
            self.latest_command_stamp_s = cmd.stamp_s

    def on_mission(self, spec: MissionSpec, now_s: float) -> None:
        """An accepted mission: in force once its plan arrives; lockstep pauses for planning."""
        self.have_mission = True
        self.pending_mission = spec
        self.mission_arrival_s = now_s
        if self.lockstep:
            self.awaiting_plan = True

    def on_trajectory(self, start_s: float) -> MissionSpec | None:
        """A plan starting at ``start_s``: the pending mission to fly from now on, or None
        for an old (latched) plan that answers no pending mission."""
        slack = PLAN_START_SLACK_TICKS * self.control_period_s
        replan = self.awaiting_replan_s
        if replan is not None and self.pending_mission is None and start_s >= replan - 1e-6:
            self.awaiting_replan_s = None
            self.awaiting_plan = False
            return None  # the same mission, replanned
        if self.pending_mission is None or start_s < self.mission_arrival_s - slack:
            return None
        spec = self.pending_mission
        self.pending_mission = None
        self.awaiting_plan = False
        return spec

    def on_status(self, event: StatusEvent) -> bool:
        """True when ``event`` is the planner's ``failed`` for the pending mission: the
        pause ends and the previous wind and obstacles stay in force."""
        # "rejected" is never about a mission of ours: only accepted requests reach the sim
        if event.source == self.source:
            return False
        if event.event == "replanning":
            return self._on_replanning(event)
        if event.event == "replan_kept" or (
            event.event == "failed" and self.awaiting_replan_s is not None
        ):
            if self.awaiting_replan_s is None:
                return False
            self.awaiting_replan_s = None
            self.awaiting_plan = self.pending_mission is not None and self.lockstep
            return True
        if event.event != "failed":
            return False
        pending = self.pending_mission
        if pending is not None and event.mission and event.mission != pending.name:
            return False  # about another request (e.g. an invalid one the node ignored)
        if pending is None and not self.awaiting_plan:
            return False
        self.pending_mission = None
        self.awaiting_plan = False
        return True

    def _on_replanning(self, event: StatusEvent) -> bool:
        takeover = event.metrics.get("takeover_stamp_s")
        if event.metrics.get("trigger") == "mission" or not isinstance(takeover, (int, float)):
            return False  # a new mission: its acceptance paused the sim already
        self.awaiting_replan_s = float(takeover)
        if self.lockstep:
            self.awaiting_plan = True
        return True

    # --- ticks -----------------------------------------------------------------------------

    def blocked(self) -> Blocked | None:
        """Why the next lockstep tick cannot run yet (None if it can)."""
        if self.start_paused and not (self.have_command and self.have_mission):
            return Blocked.FIRST_INPUTS
        if self.awaiting_plan:
            return Blocked.PLANNING
        if self.tick not in self.commands:
            return Blocked.COMMAND
        return None

    def take_tick(self) -> LockstepTick | Blocked:
        """The next tick to integrate (its command taken, the tick advanced), or why not."""
        blocked = self.blocked()
        if blocked is not None:
            return blocked
        cmd = self.commands.pop(self.tick)
        for k in [k for k in self.commands if k < self.tick]:
            del self.commands[k]
        step = LockstepTick(self.tick, cmd, (self.tick + 1) * self.control_period_s)
        self.tick += 1
        return step

    def wait_text(self, blocked: Blocked, time_s: float) -> str:
        """What the sim logs while ``blocked`` at sim time ``time_s``."""
        if blocked is Blocked.FIRST_INPUTS:
            missing = [
                what
                for what, ok in (("command", self.have_command), ("mission", self.have_mission))
                if not ok
            ]
            waiting = " and the first ".join(missing)
            return f"paused at t={time_s:.3f} s until the first {waiting} arrive"
        if blocked is Blocked.PLANNING:
            return (
                f"paused at t={time_s:.3f} s for planning: waiting for "
                f"{topics.TRAJECTORY} or a failed status"
            )
        if blocked is Blocked.COMMAND:
            t_k = self.tick * self.control_period_s
            return f"waiting for the command stamped t={t_k:.3f} s on {topics.ACTUATOR_CMD}"
        return f"waiting on the pad for the first command on {topics.ACTUATOR_CMD}"


def integrate_tick(sim: Simulation, step: LockstepTick, chunks: int) -> Iterator[int]:
    """Fly ``step`` in ``chunks`` equal chunks, the last landing on ``t_next_s``; yields the
    chunk index after each one (publish ``/clock(t)`` then ``state(t)`` there)."""
    chunk_s = sim.config.control_period_s / chunks
    for i in range(chunks):
        if i == chunks - 1:
            sim.advance(step.command, step.t_next_s - sim.time_s)  # land on the grid
        else:
            sim.advance(step.command, chunk_s)
        yield i


# --- logging waits -------------------------------------------------------------------------


class LogLevel(enum.Enum):
    INFO = "info"
    WARNING = "warning"


@dataclass(frozen=True)
class WaitNote:
    level: LogLevel
    message: str


class WaitLog:
    """When a wait is worth a log line: a pause at once (info), any wait again after
    ``period_s`` of wall time (warning, with how long), nothing in between."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.since_s: float | None = None
        self._last_log_s = -math.inf
        self._last_text = ""

    def clear(self) -> None:
        """Time advanced: the next wait is a new one."""
        self.since_s = None

    def note(self, blocked: Blocked, text: str, now_s: float) -> WaitNote | None:
        if self.since_s is None or text != self._last_text:
            self.since_s = now_s
            self._last_text = text
            if blocked.is_pause:
                self._last_log_s = now_s
                return WaitNote(LogLevel.INFO, text)
            return None
        waited = now_s - self.since_s
        if waited >= self.period_s and now_s - self._last_log_s >= self.period_s:
            self._last_log_s = now_s
            return WaitNote(LogLevel.WARNING, f"{text} (for {waited:.1f} s of wall time)")
        return None


# --- realtime pacing ------------------------------------------------------------------------


class RealtimePacer:
    """Realtime: sim time runs at ``rate_factor`` x wall time, but enters a control tick
    only with that tick's command, or once it has waited ``command_wait_s`` of wall time.

    Why wait: the LQR (paper eqs. 19-20 and the tuned weights alike) is designed for a
    command that applies from its tick, as in lockstep. Flown on the newest command (ZOH),
    a command that comes late is a delay the design never saw, and its length is the host's
    CPU load, not anything modelled. Measured (CI, a realtime ``quad serve`` on the pad, two
    commands 80 ms late): the hold grew from 0.04 to 0.75 rad of tilt in 0.5 s before it
    recovered. Waiting makes the flown physics independent of the host's load, as lockstep
    is, while the pacing stays real time: a wait does not move the pace's anchor, so the
    chunks after it catch up and sim time stays with the wall clock (at most
    ``command_wait_s`` behind, for a moment). Re-anchoring after every wait made sim time
    fall behind the wall by every tick's command round trip (the LQR answers the tick's
    state, so every tick waits a few ms): 0.990 sim s per wall s beside two busy loops
    (``python -m tests.bringup.realtime_hold``; 0.9995 without the re-anchor), and more
    under CI's load, where a test timing a publication by the wall clock then missed its
    sim-time window.

    The wait is bounded: a controller that stops (died, hangs) is the watchdog's case
    (:class:`CommandWatchdog`), and a controller of another rate than the tick grid (a
    user's own, in realtime) is never held up for longer than ``command_wait_s`` per tick.
    ``command_wait_s = 0`` flies the newest command at once (the plain ZOH).

    **API**::

        pacer = RealtimePacer(rate_factor, control_period_s, command_wait_s)
        pacer.target_s(now_wall_s, sim_time_s)  -> float  # integrate up to here
        pacer.may_enter(sim_time_s, latest_command_stamp_s, now_wall_s) -> bool
        pacer.reanchor()                # pace from here on, no catch-up (the watchdog's hold)
    """

    def __init__(self, rate_factor: float, control_period_s: float, command_wait_s: float):
        self.rate_factor = float(rate_factor)
        self.control_period_s = float(control_period_s)
        self.command_wait_s = float(command_wait_s)
        self._anchor: tuple[float, float] | None = None  # (wall, sim) the pace counts from
        self._waiting: tuple[int, float] | None = None  # (tick, wall since)
        self.waits = 0  # ticks that had to wait for their command
        self.gave_up = 0  # ticks entered without their command after the full wait

    @property
    def waiting(self) -> bool:
        """Held at a tick for its command."""
        return self._waiting is not None

    def reanchor(self) -> None:
        self._anchor = None

    def target_s(self, now_wall_s: float, sim_time_s: float) -> float:
        """The sim time the pace has reached at wall time ``now_wall_s``."""
        if self._anchor is None:
            self._anchor = (now_wall_s, sim_time_s)
        wall0, sim0 = self._anchor
        return sim0 + (now_wall_s - wall0) * self.rate_factor

    def may_enter(
        self, sim_time_s: float, latest_command_stamp_s: float, now_wall_s: float
    ) -> bool:
        """Whether the chunk starting at ``sim_time_s`` may be integrated now.

        Off the tick grid always; at tick ``t_k`` once a command stamped within half a
        period of ``t_k`` or later has come, or ``command_wait_s`` after the wait began.
        """
        k = round(sim_time_s / self.control_period_s)
        on_tick = abs(sim_time_s - k * self.control_period_s) <= 1e-6 * self.control_period_s
        fresh = latest_command_stamp_s >= (k - 0.5) * self.control_period_s
        if not on_tick or fresh or self.command_wait_s <= 0.0:
            self._waiting = None
            return True
        if self._waiting is None or self._waiting[0] != k:
            self._waiting = (k, now_wall_s)
            self.waits += 1
        if now_wall_s - self._waiting[1] >= self.command_wait_s:
            self._waiting = None
            self.gave_up += 1
            return True
        return False


# --- realtime command watchdog -------------------------------------------------------------


class HoldChange(enum.Enum):
    """A change of the realtime hold: emit ``failsafe`` / ``recovered``."""

    HOLDING = "failsafe"
    RESUMED = "recovered"


class CommandWatchdog:
    """Realtime: hold sim time while the controller is silent.

    The vehicle must not fly its last rotor speeds open loop for ever when the LQR process
    dies (``quad serve`` restarts it). Holding the sim time is the sim's stand-in for the
    vehicle hovering in place: the state is re-published while held, so a restarted
    controller gets one, answers, and the flight goes on from the same state.
    """

    def __init__(self, control_period_s: float, periods: int = COMMAND_TIMEOUT_PERIODS) -> None:
        self.timeout_s = periods * control_period_s + STAMP_TOLERANCE_S
        self.holding = False

    def check(self, time_s: float, latest_command_stamp_s: float) -> HoldChange | None:
        """Update ``holding`` at sim time ``time_s``; the change, if any."""
        stale = time_s - latest_command_stamp_s > self.timeout_s
        if stale == self.holding:
            return None
        self.holding = stale
        return HoldChange.HOLDING if stale else HoldChange.RESUMED
