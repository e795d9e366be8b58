"""The LQR node's tick protocol as a pure, clock-injected core: which command, when, and why.

:class:`TickCore` owns the :class:`~quad_lqr.controller.TrackingController` and every rule the
``quad_lqr`` node applies between its inputs and ``/quad/actuator_cmd``; the node only
converts messages in, calls the core with the time of its clock, and publishes the actions
it gets back, in their order. No rclpy: an in-process closed loop (sim core + this core + the
sim's :class:`~quad_sim.lockstep.LockstepGate`) runs the same arithmetic in the same order as
the graph, so it reproduces a lockstep run bit for bit.

**API** (times of the node's clock in integer nanoseconds, as rclpy gives them; stamps in s)::

    core = TickCore(controller, watchdog_periods=3.0)
    core.on_state(state, now_ns) -> TickActions       # a state arrived (InputError: refused)
    core.on_timer(now_ns)        -> TickActions       # the periodic timer fired
    core.on_trajectory(traj)     -> float             # an admitted plan; the shift applied [s]
    # the same, built off the caller's thread (the node's worker; module docstring):
    token = core.begin_trajectory(start_stamp_s)      # received, not yet decoded or built
    core.end_trajectory(token, prepared, now_ns) -> TickActions  # built (None: refused)
    first_timer_delay_ns(now_ns, period_ns) -> int    # 0: start the periodic timer now

``TickActions.actions`` is an ordered tuple of :class:`TickCommand` (publish
``.command`` on ``/quad/actuator_cmd``) and :class:`TickEvent` (publish on ``/quad/status``
as ``.status`` with ``.reason`` and ``.metrics``, the node adding its mission and source).
Inspection: ``in_failsafe``, ``last_tick``, ``last_sent``, ``latest_state``,
``commands_sent`` (new commands, not repeats), ``period_ns``.

**Rules** (the node's module docstring says why):

* *Ticks* ``t_k = k * period_ns`` ns; ``k = now_ns // period_ns``. The command for tick ``k``
  is computed from a state stamped at or after ``t_k - STAMP_EPS_S``: a timer at ``t_k``
  with an older state marks the tick *due* and waits; the state that fulfils it commands it.
  A state's arrival also marks ``now_ns // period_ns`` due (a timer off the tick phase).
  Exactly one new command per tick, stamped ``t_k``.
* *First command*: the very first state is commanded at once, at the tick of its stamp.
* *Repeat*: a state with the stamp of the previous state and of the last command (the
  lockstep sim re-sending while paused) is answered with the last command again
  (:attr:`CommandKind.REPEAT`).
* *Watchdog*: at a due tick (timer), a non-finite state or one older than
  ``watchdog_periods`` periods (+ ``STAMP_EPS_S``) commands the failsafe at once; a
  ``failsafe`` event is emitted on entry only. The first tracking command after it emits
  ``recovered`` (before the command).
* *Stream*: states go through :class:`~quad_msgs_py.admit.StateStream` first (a refused one
  raises :class:`~quad_msgs_py.guard.InputError` and changes nothing); a resync emits a
  ``warning``.
* *A trajectory being built* (between ``begin_trajectory`` and ``end_trajectory``): a due
  tick at or after its start waits for it (the new plan takes over at its own start, the
  reference continuous there; one whose start had passed when it came makes no tick wait),
  but at most ``build_wait_s`` of the clock past the tick:
  in lockstep the clock does not move while the tick waits, so the build always wins and a
  run does not depend on thread timing; in realtime a slow build is installed after its
  start (the current trajectory flies on until then) rather than the tick go late.
* *Re-arm*: a state arriving while the clock is behind the last commanded tick (another
  ``/clock`` publisher, a restarted sim) re-arms the grid (``last_tick = now_tick - 1``) and
  emits a ``warning``.

**Closed loop without DDS.** Feed what the graph's node sees, in the graph's order: for each
sim output ``(t, state)`` (the sim publishes ``/clock(t)`` then ``state(t)``), with ``now_ns``
= the clock message's nanoseconds (``round(t * 1e9)``) and the state as it comes out of an
``Odometry`` round trip (:func:`quad_msgs_py.convert.state_to_msg` then ``state_from_msg``):
call ``on_timer(now_ns)`` when ``now_ns`` is on the tick grid (after the first state: no timer
fires at t = 0), then ``on_state(state, now_ns)``. The command stamped ``t_k`` comes from the
one of the two calls that sees both the clock at ``t_k`` and ``state(t_k)``; which one does
(the executor's order) does not change it.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np

from quad_lqr.controller import PreparedTrajectory, TrackingController
from quad_lqr.errors import ControllerError
from quad_msgs_py import topics
from quad_msgs_py.admit import StateStream
from quad_msgs_py.ending import STAMP_EPS_S
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, VehicleState

__all__ = [
    "BUILD_WAIT_S",
    "SOURCE",
    "CommandKind",
    "Notice",
    "TickActions",
    "TickCommand",
    "TickCore",
    "TickEvent",
    "first_timer_delay_ns",
    "unusable_state",
]

#: The ``source`` of the LQR's status events (the node's, and the campaign's copies of them).
SOURCE: Final = "quad_lqr"
#: How long past a tick its command may wait for a trajectory being built [s] (realtime).
BUILD_WAIT_S: Final = 0.05
#: A timer created less than this after a grid point counts as on the grid [ns].
ON_GRID_NS: Final = 1_000_000


class CommandKind(enum.Enum):
    """Where a command came from."""

    TRACK = "track"  # TrackingController.step on the tick's state
    FAILSAFE = "failsafe"  # TrackingController.failsafe_step (stale or non-finite state)
    REPEAT = "repeat"  # the last command again, for a re-sent state


class Notice(enum.Enum):
    """A status event of the tick protocol; ``status`` is its ``/quad/status`` event name."""

    FAILSAFE = "failsafe"
    RECOVERED = "recovered"
    STREAM_RESYNCED = "stream_resynced"
    CLOCK_WENT_BACK = "clock_went_back"
    LIFTED_OFF = "lifted_off"

    @property
    def status(self) -> str:
        own = (Notice.FAILSAFE, Notice.RECOVERED, Notice.LIFTED_OFF)
        return self.value if self in own else "warning"


@dataclass(frozen=True)
class TickCommand:
    """Publish ``command`` (stamped ``t_k``) for tick ``tick``."""

    command: ActuatorCommand
    tick: int
    kind: CommandKind


@dataclass(frozen=True)
class TickEvent:
    """Publish a status event ``notice.status`` stamped ``stamp_s``."""

    notice: Notice
    stamp_s: float
    reason: str | None
    metrics: Mapping[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        return self.notice.status


@dataclass(frozen=True)
class TickActions:
    """What to publish, in this order."""

    actions: tuple[TickCommand | TickEvent, ...] = ()

    @property
    def commands(self) -> tuple[TickCommand, ...]:
        return tuple(a for a in self.actions if isinstance(a, TickCommand))

    @property
    def events(self) -> tuple[TickEvent, ...]:
        return tuple(a for a in self.actions if isinstance(a, TickEvent))


def first_timer_delay_ns(now_ns: int, period_ns: int) -> int:
    """How long to wait before the periodic timer, so that its calls fall on ``k / rate``.

    rclpy timers run at creation + n periods: 0 when ``now_ns`` is on the grid or just past
    it (less than :data:`ON_GRID_NS`), else the time to the next grid point.
    """
    delay_ns = (-now_ns) % period_ns
    if delay_ns == 0 or period_ns - delay_ns < ON_GRID_NS:
        return 0
    return delay_ns


def unusable_state(stamp_s: float) -> VehicleState:
    """The state of a message whose pose cannot be read (a zero or NaN quaternion): a
    non-finite state, which the failsafe answers."""
    nan3 = np.full(3, math.nan)
    return VehicleState(stamp_s, nan3, nan3, nan3, nan3)


class TickCore:
    """The tick / due / watchdog / failsafe / re-arm / repeat protocol (module docstring)."""

    def __init__(
        self,
        controller: TrackingController,
        watchdog_periods: float,
        build_wait_s: float = BUILD_WAIT_S,
    ) -> None:
        if not (math.isfinite(watchdog_periods) and watchdog_periods > 0.0):
            raise ControllerError(
                f"watchdog_periods: expected a positive number, got {watchdog_periods}"
            )
        self.controller = controller
        self.watchdog_periods = float(watchdog_periods)
        self.period_ns = round(1e9 / controller.rate_hz)
        self.period_s = self.period_ns * 1e-9
        self.state_stream = StateStream()
        self.latest_state: VehicleState | None = None
        self.last_tick: int | None = None  # index of the last commanded tick
        self.last_sent: ActuatorCommand | None = None  # the last command published
        self.due_tick: int | None = None  # a tick whose command waits for its state
        self.in_failsafe = False
        self.failsafe_since_s = 0.0
        self.commands_sent = 0
        self.build_wait_ns = round(build_wait_s * 1e9)
        #: trajectories received and not yet built: token -> start stamp [s]
        self.building: dict[int, float] = {}
        self._tokens = 0

    # --- ticks --------------------------------------------------------------------------

    def tick_stamp_s(self, k: int) -> float:
        return k * self.period_ns * 1e-9

    def tick_of(self, stamp_s: float) -> int:
        """The tick at or just before ``stamp_s``."""
        return math.floor(stamp_s / self.period_s + 1e-6)

    # --- inputs -------------------------------------------------------------------------

    def on_trajectory(self, traj: ReferenceTrajectory) -> float:
        """Schedule an admitted trajectory; the shift applied to its start [s] (0: on time)."""
        return self.controller.set_trajectory(traj)

    def begin_trajectory(self, start_stamp_s: float | None) -> int:
        """A trajectory starting at ``start_stamp_s`` arrived and is being built elsewhere
        (None: its start cannot be read yet, so every tick waits for it); its token."""
        self._tokens += 1
        start = -math.inf if start_stamp_s is None else start_stamp_s
        last = self.last_tick
        if start_stamp_s is not None and last is not None and start <= self.tick_stamp_s(last):
            start = math.inf  # late already: no tick waits for it (it takes over when built)
        self.building[self._tokens] = start
        return self._tokens

    def end_trajectory(
        self, token: int, prepared: PreparedTrajectory | None, now_ns: int
    ) -> TickActions:
        """The build of ``token`` is over: install ``prepared`` (None: the trajectory was
        refused) and command a tick that waited for it.

        Raises :class:`ControllerError` if ``prepared`` was built on a basis that went stale
        (nothing changes; build it again from a new basis and call again)."""
        if prepared is not None and not self.controller.install_trajectory(prepared):
            raise ControllerError("trajectory basis went stale while building: build again")
        self.building.pop(token, None)
        out: list[TickCommand | TickEvent] = []
        self._try_fulfil(out, now_ns)
        return TickActions(tuple(out))

    def _waits_for_build(self, k: int, now_ns: int) -> bool:
        """Tick ``k`` waits: a trajectory starting at or before it is still being built."""
        if not self.building or now_ns >= k * self.period_ns + self.build_wait_ns:
            return False
        return min(self.building.values()) <= self.tick_stamp_s(k) + STAMP_EPS_S

    def on_state(self, state: VehicleState, now_ns: int) -> TickActions:
        """A state arrived while the clock reads ``now_ns``.

        Raises :class:`~quad_msgs_py.guard.InputError` (nothing changed) when the state
        stream refuses it.
        """
        out: list[TickCommand | TickEvent] = []
        previous = self.latest_state
        self.state_stream.admit(state, now_ns * 1e-9)
        resynced = self.state_stream.resynced
        if resynced is not None:
            out.append(_resync_event(resynced))
        self._rearm_if_clock_went_back(now_ns, out)
        first = previous is None
        last = self.last_sent
        repeat = (
            previous is not None
            and last is not None
            and state.stamp_s == previous.stamp_s == last.stamp_s
        )
        self.latest_state = state
        if repeat and last is not None:
            assert self.last_tick is not None
            out.append(TickCommand(last, self.last_tick, CommandKind.REPEAT))
        elif first and self.last_tick is None:
            self._command(self.tick_of(state.stamp_s), state, out)
        else:
            # The clock may have passed a tick the timer has not reported yet (a timer
            # created off the tick phase): the tick is due all the same.
            self._mark_due(now_ns // self.period_ns)
            self._try_fulfil(out, now_ns)
        return TickActions(tuple(out))

    def on_timer(self, now_ns: int) -> TickActions:
        """The periodic timer fired at ``now_ns``: tick ``now_ns // period_ns`` is due."""
        out: list[TickCommand | TickEvent] = []
        k = now_ns // self.period_ns
        if self.latest_state is None or not self._mark_due(k):
            return TickActions()
        state = self.latest_state
        age = self.tick_stamp_s(k) - state.stamp_s
        if not state.is_finite() or age > self.watchdog_periods * self.period_s + STAMP_EPS_S:
            reason = (
                "non-finite state"
                if not state.is_finite()
                else f"state {age:.3f} s old (> {self.watchdog_periods:g} periods)"
            )
            self._failsafe(k, reason, age, out)
        else:
            self._try_fulfil(out, now_ns)
        return TickActions(tuple(out))

    # --- the protocol -------------------------------------------------------------------

    def _rearm_if_clock_went_back(self, now_ns: int, out: list[TickCommand | TickEvent]) -> None:
        """Without this the core would wait for ticks it believes it has commanded, and a
        lockstep sim would wait for it: a deadlock."""
        now_tick = now_ns // self.period_ns
        if self.last_tick is None or now_tick >= self.last_tick:
            return
        out.append(
            TickEvent(
                Notice.CLOCK_WENT_BACK,
                self.tick_stamp_s(now_tick),
                f"{topics.CLOCK} went back from tick {self.last_tick} to {now_tick} "
                "(another /clock publisher?): ticks re-armed",
                {"from_tick": self.last_tick, "to_tick": now_tick},
            )
        )
        self.last_tick = now_tick - 1
        self.due_tick = None

    def _mark_due(self, k: int) -> bool:
        """Tick ``k`` is due (the clock has reached it) unless it was commanded already."""
        if self.last_tick is not None and k <= self.last_tick:
            return False
        self.due_tick = k if self.due_tick is None else max(self.due_tick, k)
        return True

    def _try_fulfil(self, out: list[TickCommand | TickEvent], now_ns: int) -> None:
        k, state = self.due_tick, self.latest_state
        if k is None or state is None:
            return
        if state.stamp_s < self.tick_stamp_s(k) - STAMP_EPS_S:
            return  # wait for the state of this tick
        if self._waits_for_build(k, now_ns):
            return  # wait for the trajectory that takes over at this tick
        self._command(k, state, out)

    def _command(self, k: int, state: VehicleState, out: list[TickCommand | TickEvent]) -> None:
        t_k = self.tick_stamp_s(k)
        if not state.is_finite():
            self._failsafe(k, "non-finite state", 0.0, out)
            return
        # Reference and feedback at the state's time; in lockstep that is t_k exactly.
        cmd = self.controller.step(state)
        liftoff = self.controller.take_liftoff()
        if liftoff is not None:  # a ground start left its pad at this tick (quad_lqr/takeoff.py)
            out.append(TickEvent(Notice.LIFTED_OFF, t_k, None, {**liftoff, "tick": k}))
        if self.in_failsafe:
            self.in_failsafe = False
            out.append(
                TickEvent(
                    Notice.RECOVERED,
                    t_k,
                    None,
                    {"failsafe_duration_s": t_k - self.failsafe_since_s, "tick": k},
                )
            )
        self._sent(ActuatorCommand(t_k, cmd.rotor_speed_cmd_rad_s), k, CommandKind.TRACK, out)

    def _failsafe(
        self, k: int, reason: str, age_s: float, out: list[TickCommand | TickEvent]
    ) -> None:
        t_k = self.tick_stamp_s(k)
        cmd = self.controller.failsafe_step(t_k)
        if not self.in_failsafe:
            self.in_failsafe = True
            self.failsafe_since_s = t_k
            descent = self.controller.profile.failsafe_descent_mps
            out.append(
                TickEvent(
                    Notice.FAILSAFE,
                    t_k,
                    reason,
                    {
                        "state_age_s": age_s,
                        "action": f"level attitude, slow descent ({descent:g} m/s), dead-reckoned",
                    },
                )
            )
        self._sent(cmd, k, CommandKind.FAILSAFE, out)

    def _sent(
        self,
        cmd: ActuatorCommand,
        k: int,
        kind: CommandKind,
        out: list[TickCommand | TickEvent],
    ) -> None:
        out.append(TickCommand(cmd, k, kind))
        self.last_sent = cmd
        self.last_tick = k
        self.due_tick = None
        self.commands_sent += 1


def _resync_event(stamps: tuple[float, float]) -> TickEvent:
    return TickEvent(
        Notice.STREAM_RESYNCED,
        stamps[1],
        f"{topics.STATE}: following a new state stream at {stamps[1]:.3f} s (the newest "
        f"state before was stamped {stamps[0]:.3f} s: forged, or the sim restarted)",
        {"topic": topics.STATE, "from_s": stamps[0], "to_s": stamps[1]},
    )
