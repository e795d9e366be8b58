"""The whole quad graph in your own tests: one process, real DDS, lockstep sim time.

``QuadGraph`` builds the sim, LQR and planner (and the recorder, when asked) from their
public constructors in a private ``rclpy.Context`` on a private ROS domain, spins them in one
executor in the calling thread, and talks to them as a user does: missions on
``/quad/mission``, outcomes on ``/quad/status``, the vehicle on ``/quad/state``. The node
parameters are those of ``quad run`` (:func:`quad_bringup.parameters.node_parameters`), so a
seed flies the same flight here as across processes. With pytest, the ``quad_graph``
fixture (:mod:`quad_bringup.pytest_plugin`, registered by entry point) gives one per test::

    def test_climbs(quad_graph):
        flight = quad_graph.fly("name: vertical")
        assert flight.terminal_error_m < 0.25

    with QuadGraph(seed=3, profile="paper", record=True) as graph:
        graph.send_mission({"goal": [1, 0, 1], "horizon": 4})
        graph.wait_for("planned", sim_timeout_s=1.0)

A wait that does not end as expected raises :class:`GraphExpectationError` (an
``AssertionError``) saying what was expected, what came instead, the sim time reached and
the last status events.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quad_analysis.flight import Flight, event_facts
from quad_analysis.metrics import flown_references, unique_stamps
from quad_bringup.flights import GraphExpectationError, describe, mission_yaml
from quad_bringup.parameters import node_parameters
from quad_msgs_py.ending import ENDING_EVENTS, backstop_s, ends_a_flight, event_outcome
from quad_msgs_py.errors import MissionError
from quad_msgs_py.mission import MissionSpec, load_catalog, parse_mission
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent
from quad_msgs_py.vehicle import load_vehicle

if TYPE_CHECKING:
    from quad_bringup.domain import DomainLock
    from quad_bringup.inprocess_node import InProcessNodes

__all__ = [
    "ENDING_EVENTS",
    "Flight",
    "GraphExpectationError",
    "QuadGraph",
    "mission_yaml",
]

FloatArray = NDArray[np.float64]
#: events quoted in a failure message
LAST_EVENTS = 8
SPIN_STEP_S = 0.01


# --- the graph -----------------------------------------------------------------------------


class QuadGraph:
    """The quad graph in this process (see the module docstring); a context manager.

    Options: ``seed`` (gusts and voltage noise), ``profile`` (LQR gains: ``tuned`` or
    ``paper``), ``disturbances`` (a preset of config/disturbances.yaml, as ``quad run
    --disturbances``: ``realistic``, ``paper``, ...), ``state_rate_hz``, ``parameters`` (role ->
    ROS parameter -> value for ``sim``, ``lqr``, ``planner``, ``recorder``: applied last; a name
    the node does not declare is an error), ``record`` (a bag of every topic in ``bag_dir``, or
    in a temporary directory removed on close), ``domain_id`` (default: a free private one,
    locked like ``quad run``'s; discovery on localhost unless ``ROS_AUTOMATIC_DISCOVERY_RANGE``
    is set), ``ready_timeout_s`` (wall seconds for the nodes to find each other).
    """

    def __init__(
        self,
        *,
        seed: int = 0,
        profile: str = "tuned",
        disturbances: str = "realistic",
        state_rate_hz: float = 50.0,
        parameters: Mapping[str, Mapping[str, Any]] | None = None,
        record: bool = False,
        bag_dir: Path | str | None = None,
        domain_id: int | None = None,
        ready_timeout_s: float = 60.0,
    ) -> None:
        self.seed = seed
        self.profile = profile
        self._record = record or bag_dir is not None
        self._bag_dir = Path(bag_dir) if bag_dir is not None else None
        self._temp_dir: Path | None = None
        params = node_parameters(
            profile=profile, seed=seed, disturbances=disturbances, state_rate_hz=state_rate_hz
        )
        for role, values in (parameters or {}).items():
            if role not in ("sim", "lqr", "planner", "recorder"):
                raise ValueError(
                    f"parameters: expected roles among sim, lqr, planner, recorder, got {role!r}"
                )
            params.setdefault(role, {}).update(values)
        if "recorder" in params and not self._record:
            raise ValueError("parameters for the recorder: expected record=True or a bag_dir")
        self._params = params
        self._domain_id = domain_id
        self._ready_timeout_s = ready_timeout_s
        self._nodes: InProcessNodes | None = None
        self._lock: DomainLock | None = None
        self._running_domain = -1
        self.catalog = load_catalog()
        self.vehicle = load_vehicle()
        from quad_sim.config import load_sim_config

        self._shaft_tolerance_m = load_sim_config().shaft_top_tolerance_m
        self._sent_index = 0
        self._sent_at_s = 0.0
        self._sent_text = ""

    # --- life cycle ----------------------------------------------------------------------

    def __enter__(self) -> QuadGraph:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(self) -> None:
        """Build the nodes and wait until the witness and the recorder matched them all."""
        from quad_bringup.domain import acquire_domain
        from quad_bringup.inprocess_node import InProcessNodes

        if self._record:
            if self._bag_dir is None:
                self._temp_dir = Path(tempfile.mkdtemp(prefix="quad-graph-"))
                self._bag_dir = self._temp_dir / "bag"
            self._params.setdefault("recorder", {}).update(
                use_sim_time=True, bag_dir=str(self._bag_dir)
            )
        domain = self._domain_id
        if domain is None:
            self._lock = acquire_domain()
            domain = self._lock.domain_id
        self._running_domain = domain
        try:
            nodes = self._nodes = InProcessNodes(self._params, domain)
            if not self.spin_until(lambda: not nodes.not_ready(), self._ready_timeout_s):
                missing = ", ".join(nodes.not_ready())
                raise GraphExpectationError(
                    f"expected the graph ready within {self._ready_timeout_s:g} s of wall time; "
                    f"still missing: {missing}"
                )
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop every node (the bag is finalised), the context, free the domain."""
        try:
            if self._nodes is not None:
                self._nodes.close()
        finally:
            self._nodes = None
            if self._lock is not None:
                self._lock.release()
                self._lock = None
            if self._temp_dir is not None:
                shutil.rmtree(self._temp_dir, ignore_errors=True)
                self._temp_dir = None

    # --- plumbing for tests that add their own nodes ---------------------------------------

    @property
    def domain_id(self) -> int:
        """The ROS domain the running graph is in. Another process reaches it there (for
        ``ros2 topic pub`` or ``quad send --domain N``) with the graph's discovery range:
        ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless you set one."""
        self._running()
        return self._running_domain

    @property
    def context(self) -> Any:
        """The graph's ``rclpy.Context``: build your own nodes in it and :meth:`add_node`."""
        return self._running().context

    def node(self, role: str) -> Any:
        """The graph's ``sim``, ``lqr``, ``planner`` or ``recorder`` node object."""
        nodes = self._running().nodes
        if role not in nodes:
            raise KeyError(f"role: expected one of {sorted(nodes)}, got {role!r}")
        return nodes[role]

    def add_node(self, node: Any) -> None:
        """Spin ``node`` (built in :attr:`context`) with the graph; destroyed on close."""
        self._running().add_node(node)

    def spin_until(self, done: Callable[[], bool], wall_timeout_s: float) -> bool:
        """Spin the graph until ``done()`` or the wall timeout; whether ``done()`` holds."""
        nodes = self._running()
        deadline = time.monotonic() + wall_timeout_s
        while not done():
            if time.monotonic() >= deadline:
                return False
            nodes.spin_once(SPIN_STEP_S)  # a callback's exception (a bug) is raised here
        return True

    def spin_for(self, wall_s: float) -> None:
        self.spin_until(lambda: False, wall_s)

    def spin_once(self, timeout_s: float = SPIN_STEP_S) -> None:
        """Run at most one ready callback, waiting up to ``timeout_s`` for one."""
        self._running().spin_once(timeout_s)

    def _running(self) -> InProcessNodes:
        if self._nodes is None:
            raise RuntimeError("the graph is not running: use `with QuadGraph() as graph:`")
        return self._nodes

    # --- what the user sees ----------------------------------------------------------------

    @property
    def sim_time_s(self) -> float:
        """The newest state's stamp [s of sim time]."""
        return float(self._running().witness.latest_stamp_s())

    @property
    def events(self) -> list[StatusEvent]:
        """Every status event seen, oldest first."""
        return self._running().witness.events_since(0)

    @property
    def references(self) -> list[ReferenceTrajectory]:
        """Every trajectory the planner published, oldest first."""
        return self._running().witness.snapshot()[3]

    def states(self, since_s: float = -math.inf) -> tuple[FloatArray, FloatArray]:
        """``(stamps (N,), states (N, 12))`` seen since ``since_s``, one row per stamp."""
        _, stamps, rows, _ = self._running().witness.snapshot()
        s, x = unique_stamps(stamps, rows)
        keep = s >= since_s
        return s[keep], x[keep]

    @property
    def bag_path(self) -> Path | None:
        """The bag directory (None without ``record``); complete after :meth:`finish_recording`."""
        return self._bag_dir

    def finish_recording(self) -> Path:
        """Close the bag now (MCAP footer, metadata.yaml) and return its directory."""
        path = self._running().finalize_recording()
        if path is None:
            raise RuntimeError("finish_recording: this graph records nothing (record=False)")
        return Path(path)

    # --- missions ----------------------------------------------------------------------------

    def send_mission(self, mission: str | MissionSpec | Mapping[str, Any]) -> str:
        """Publish a mission (YAML text, a record or a mapping); returns the text sent.

        Later waits look at the events from here on.
        """
        text = mission_yaml(mission)
        nodes = self._running()
        self._sent_index = nodes.witness.event_count()
        self._sent_at_s = self.sim_time_s
        self._sent_text = text
        nodes.witness.send_mission(text)
        return text

    def wait_for(
        self,
        event: str | Collection[str],
        *,
        sim_timeout_s: float,
        wall_timeout_s: float = 120.0,
        source: str | None = None,
        fail_on: Collection[str] = ENDING_EVENTS,
    ) -> StatusEvent:
        """The first ``event`` (one kind or several) since the last mission was sent.

        Raises :class:`GraphExpectationError` when ``sim_timeout_s`` of sim time pass (from
        the mission; from now if none was sent), the wall timeout passes (the sim waiting
        for something that never comes), or a ``fail_on`` event that is not awaited comes
        first (by default a mission's other endings: waiting for ``reached``, a
        ``collision`` fails at once; a node's refusal of a stream message is no ending).
        """
        kinds = {event} if isinstance(event, str) else set(event)
        unwanted = set(fail_on) - kinds
        witness = self._running().witness
        since = self._sent_index
        start_s = self._sent_at_s if self._sent_text else self.sim_time_s
        wall0 = time.monotonic()
        found: list[StatusEvent] = []

        def done() -> bool:
            for e in witness.events_since(since):
                if source is not None and e.source != source:
                    continue
                if e.event in kinds or (e.event in unwanted and ends_a_flight(e)):
                    found.append(e)
                    return True
            return self.sim_time_s > start_s + sim_timeout_s

        finished = self.spin_until(done, wall_timeout_s)
        wanted = " or ".join(repr(k) for k in sorted(kinds))
        after = (
            f"after the mission {self._sent_text.strip()[:80]!r} was sent at t={start_s:.2f} s"
            if self._sent_text
            else f"from t={start_s:.2f} s"
        )
        if found and found[0].event in kinds:
            return found[0]
        if found:
            got = f"got {describe(found[0])}"
        elif finished:
            got = f"got none by t={self.sim_time_s:.2f} s"
        else:
            got = f"got none within {wall_timeout_s:g} s of wall time (is the sim waiting?)"
        raise GraphExpectationError(
            f"expected {wanted} within {sim_timeout_s:g} s of sim time {after}; {got}\n"
            + self._situation(wall0)
        )

    def _situation(self, wall0: float) -> str:
        events = self.events
        tail = "\n".join(f"  {describe(e)}" for e in events[-LAST_EVENTS:]) or "  (none)"
        wall = time.monotonic() - wall0
        return (
            f"sim time reached {self.sim_time_s:.2f} s after {wall:.1f} s of wall time; "
            f"last {min(len(events), LAST_EVENTS)} of {len(events)} status events:\n{tail}"
        )

    def fly(
        self,
        mission: str | MissionSpec | Mapping[str, Any],
        *,
        expect: str | None = "reached",
        sim_timeout_s: float | None = None,
        wall_timeout_s: float = 120.0,
    ) -> Flight:
        """Send a mission and spin until it ends; the :class:`Flight`.

        ``expect`` is the ending it must have (``reached``, ``failed``, ``rejected``,
        ``collision``; None: any), else :class:`GraphExpectationError`. The sim timeout
        defaults to ``quad run``'s backstop (:func:`quad_msgs_py.ending.backstop_s`: the
        horizon, the settle margin and its slack).
        """
        text = self.send_mission(mission)
        try:
            spec: MissionSpec | None = parse_mission(
                text, self.catalog, clearance_m=self.vehicle.collision_radius_m
            )
        except MissionError:
            spec = None  # the planner rejects it; that may be what the test is about
        if sim_timeout_s is None:
            sim_timeout_s = backstop_s(spec.horizon_s if spec else 0.0)
        start_s = self._sent_at_s
        if expect is None:
            end = self.wait_for(
                ENDING_EVENTS, sim_timeout_s=sim_timeout_s, wall_timeout_s=wall_timeout_s
            )
        else:
            end = self.wait_for(expect, sim_timeout_s=sim_timeout_s, wall_timeout_s=wall_timeout_s)
        witness = self._running().witness
        # the witness may lag the stream (a burst of states queued when the event came)
        self.spin_until(lambda: witness.latest_stamp_s() >= end.stamp_s, 10.0)
        events, stamps, rows, trajs = witness.snapshot()
        s, x = unique_stamps(stamps, rows)
        keep = (s >= start_s) & (s <= end.stamp_s)
        flown = tuple(events[self._sent_index :])
        return Flight(
            mission=spec,
            ending=event_outcome(end),
            events=flown,
            stamps_s=s[keep],
            states=x[keep],
            # as the LQR flew them (a ground start's clock held on the pad)
            references=flown_references([t for t in trajs if t.start_stamp_s >= start_s], flown),
            collision_radius_m=self.vehicle.collision_radius_m,
            shaft_top_tolerance_m=self._shaft_tolerance_m,
            **event_facts(flown, end.stamp_s),
        )
