"""One mission as flown, whoever flew it (pure): the one flight record.

The in-process graph (:meth:`quad_bringup.testing.QuadGraph.fly`), the campaign's closed loop
(:func:`quad_campaign.runner.fly`) and a recorded bag (:attr:`quad_analysis.analysis.RunData.
flight`) each hand back a :class:`Flight`: the mission, how it ended
(:class:`~quad_msgs_py.ending.Outcome`), the states up to that end, the plans as the LQR flew
them and the status events; its :attr:`~Flight.metrics` are :func:`~quad_analysis.metrics.
flight_metrics` of those, so the three ways of flying a mission are measured by one rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_analysis.metrics import FlightMetrics, flight_metrics, reference_in_force
from quad_msgs_py.ending import End, Outcome
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent

__all__ = ["Flight", "NoMissionError", "event_facts"]

FloatArray = NDArray[np.float64]


def _no_rows(width: int) -> FloatArray:
    return np.zeros((0, width))


def _no_stamps() -> FloatArray:
    return np.zeros(0)


class NoMissionError(AssertionError):
    """A flight has no valid mission to measure against (the planner rejected its text).

    An AssertionError, so a test that measures a rejected flight fails as an assertion."""


@dataclass(frozen=True, eq=False)
class Flight:
    """One mission as flown: how it ended, its states up to that end, its plans, its events.

    ``stamps_s`` (N,) and ``states`` (N, 12, the paper's eq. 10 order: position, velocity,
    Euler angles, Euler rates) are sorted by sim time, one row per stamp, and end at the
    ``ending``'s stamp. The campaign's closed loop keeps only positions for states between
    control ticks (the velocity and attitude columns are NaN there; no reader of those
    states decodes more). ``references`` are the plans as the LQR flew them (a ground
    start's held clock applied). ``mission`` is None when the text sent is no valid
    mission: the planner rejects it and there is nothing to measure.

    The counters after ``events`` are what the flier knows beyond the states: commands
    (the campaign and a bag have them), collisions, the failsafe, replans, the battery and
    a ground start's lift-off.
    """

    mission: MissionSpec | None
    ending: Outcome
    stamps_s: FloatArray
    states: FloatArray
    references: tuple[ReferenceTrajectory, ...]
    collision_radius_m: float
    shaft_top_tolerance_m: float = 0.0
    events: tuple[StatusEvent, ...] = ()
    command_stamps_s: FloatArray = field(default_factory=_no_stamps)
    commands: FloatArray = field(default_factory=lambda: _no_rows(4))  # (M, 4) [rad/s]
    collisions: int = 0
    failsafe: bool = False
    replans: int = 0  # replan requests (``replanning`` events)
    replans_kept: int = 0  # of them answered ``replan_kept`` (the plan in force stayed)
    battery_charge: float | None = None  # state of charge at the end (battery sag only)
    liftoff_s: float | None = None  # a ground start: when it left its pad (None: never)
    clock_hold_s: float = 0.0  # how long the LQR held the plan's clock on the pad

    @property
    def outcome(self) -> str:
        """The outputs' ``outcome`` text (``reached``, ``collision: ...``)."""
        return self.ending.text()

    @property
    def end_stamp_s(self) -> float:
        """Sim time of the event that ended the flight (inf: none came)."""
        return self.ending.stamp_s

    @property
    def reached(self) -> bool:
        return self.ending.kind is End.REACHED

    @property
    def positions(self) -> FloatArray:
        """(N, 3) positions [m, world]."""
        return self.states[:, 0:3]

    @property
    def reference_states(self) -> FloatArray:
        """(N, 12) the reference in force at each state's time (NaN rows before the plan)."""
        return reference_in_force(self.references, self.stamps_s)[0]

    @cached_property
    def metrics(self) -> FlightMetrics:
        """Terminal and tracking errors and the obstacle clearance, as ``quad run`` prints
        them; :class:`NoMissionError` for a flight without a valid mission."""
        if self.mission is None:
            raise NoMissionError(
                "expected a valid mission to measure the flight against, got none "
                f"(the flight ended {self.outcome!r} at t={self.end_stamp_s:.2f} s)"
            )
        return flight_metrics(
            self.mission,
            self.references,
            self.stamps_s,
            self.positions,
            self.collision_radius_m,
            shaft_top_tolerance_m=self.shaft_top_tolerance_m,
        )

    @property
    def min_clearance_m(self) -> float:
        """Smallest distance from the vehicle's sphere to an obstacle (inf without any)."""
        return self.metrics.min_clearance_m

    @property
    def terminal_error_m(self) -> float:
        return self.metrics.terminal_error_m

    @property
    def terminal_pos_w_m(self) -> list[float] | None:
        """The last position flown (None: no state)."""
        return self.positions[-1].tolist() if len(self.stamps_s) else None

    def kinds(self, info: bool = False) -> list[str]:
        """The events' kinds in order; ``info`` events (protocol chatter: the LQR confirming
        a plan, the planner's arrival checks) only with ``info``."""
        return [e.event for e in self.events if info or e.event != "info"]

    def first(self, kind: str) -> StatusEvent | None:
        """The first event of ``kind`` (None: none)."""
        return next((e for e in self.events if e.event == kind), None)


def event_facts(events: Sequence[StatusEvent], end_stamp_s: float) -> dict[str, Any]:
    """What a flight's status events up to its end say beyond the states: the counters of
    :class:`Flight` after ``events``, for a flier that sees only the events (the graph, a
    bag); the campaign reads the same from its cores."""
    upto = [e for e in events if e.stamp_s <= end_stamp_s]
    lifted = next((e for e in upto if e.event == "lifted_off"), None)
    return {
        "collisions": sum(e.event == "collision" for e in upto),
        "failsafe": any(e.event == "failsafe" for e in upto),
        "replans": sum(e.event == "replanning" for e in upto),
        "replans_kept": sum(e.event == "replan_kept" for e in upto),
        "liftoff_s": None if lifted is None else lifted.stamp_s,
        "clock_hold_s": 0.0 if lifted is None else float(lifted.metrics.get("clock_hold_s", 0.0)),
    }
