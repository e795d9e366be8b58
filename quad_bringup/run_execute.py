"""Running the plan of a ``quad run`` or ``quad serve``: probe the domain, start the
processes (the nodes wait for the recorder), wait for the graph, fly (or serve), stop the
children in order, then judge (:mod:`quad_bringup.run_judge`).

In lockstep the LQR is interrupted at the run-ending event (the sim steps only on its
commands, so the flight stops there); then the planner, LQR and sim are stopped together,
and the recorder last, so it sees everything, each with SIGINT -> SIGTERM -> SIGKILL.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from quad_analysis.flight import Flight
from quad_analysis.metrics import flown_references
from quad_bag import read_recorder_summary, recover_bag
from quad_bringup.domain import (
    DomainLock,
    acquire_domain,
    check_domain_id,
    domain_from_env,
    graph_env,
    try_lock_domain,
)
from quad_bringup.phases import PhaseClock
from quad_bringup.processes import ChildDiedError, RestartBudget, stop_together
from quad_bringup.run_judge import (
    RunResult,
    compare_counts,
    flight_fields,
    judge,
    metrics_from_bag,
)
from quad_bringup.run_plan import (
    RESPAWN_LIMIT,
    RESPAWN_WINDOW_S,
    RESPAWNED,
    STOP_ORDER,
    RunOptions,
    graph_expectations,
    plan_children,
)
from quad_msgs_py import topics
from quad_msgs_py.ending import NOT_REACHED, End, Outcome, backstop_s, ending_outcome
from quad_msgs_py.errors import QuadError
from quad_msgs_py.lifecycle import (
    START_GATE_ENV,
    StopSignals,
    parse_node_timing,
    stop_requested,
)
from quad_msgs_py.mission import MissionSpec, load_catalog, parse_mission
from quad_msgs_py.overlay import config_file
from quad_msgs_py.types import StatusEvent
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.config import load_planner_config

__all__ = [
    "BAGS_DIR",
    "GRAPH_PROBE_S",
    "GRAPH_SETTLE_S",
    "READY_TIMEOUT_S",
    "REPO_DIR",
    "VERDICT_WAIT_S",
    "WITNESS_CATCH_UP_S",
    "DomainBusyError",
    "choose_domain",
    "execute",
]

if TYPE_CHECKING:
    from quad_bringup.monitor_node import MonitorNode, MonitorSession

REPO_DIR = Path(__file__).resolve().parent.parent
#: bags/ of the checkout; an installed quad (no checkout around it) writes ./bags
BAGS_DIR = REPO_DIR / "bags" if (REPO_DIR / "pyproject.toml").is_file() else Path("bags")
READY_TIMEOUT_S = 60.0
#: how long a run in a shared domain listens for another quad graph before starting its own
#: (DDS discovery on one machine takes well under a second)
GRAPH_PROBE_S = 2.0
GRAPH_SETTLE_S = 0.2
#: wall seconds the witness gets to catch up with the event that ended the run
WITNESS_CATCH_UP_S = 5.0
#: wall seconds a flight past its sim-time backstop waits for the planner's verdict
VERDICT_WAIT_S = 5.0


class DomainBusyError(QuadError):
    """The domain chosen for a run already has quad nodes in it."""


def choose_domain(opts: RunOptions) -> tuple[int, DomainLock | None, str | None]:
    """(domain id, its lock if we hold one, discovery range to force or None = the caller's)."""
    # a run against an external plant joins the plant's domain (the caller's), as serve does
    if opts.domain is None and not (opts.serve or opts.external):
        lock = acquire_domain(avoid=_callers_domain())
        return lock.domain_id, lock, "LOCALHOST"
    if opts.domain is not None:
        domain_id = check_domain_id(opts.domain, "--domain")
    else:
        domain_id = domain_from_env(os.environ)
    return domain_id, try_lock_domain(domain_id), None


def _callers_domain() -> tuple[int, ...]:
    """The caller's domain, if its environment names a valid one (a private run avoids it)."""
    try:
        return (domain_from_env(os.environ),)
    except QuadError:
        return ()  # not ours to judge here: a private run does not join it


@contextlib.contextmanager
def _domain(opts: RunOptions) -> Iterator[tuple[int, DomainLock | None, str | None]]:
    """:func:`choose_domain`, its lock released at the end."""
    domain_id, lock, discovery = choose_domain(opts)
    try:
        yield domain_id, lock, discovery
    finally:
        if lock is not None:
            lock.release()


@contextlib.contextmanager
def _stop_signals() -> Iterator[StopSignals]:
    stop = StopSignals().install()
    try:
        yield stop
    finally:
        stop.restore()


@contextlib.contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` with ``values`` set, as it was again at the end."""
    before = {key: os.environ.get(key) for key in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in before.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


class _StopRunError(Exception):
    """Ends the run's steps early (signal, graph never ready, serve interrupted)."""

    def __init__(self, outcome: Outcome | None = None) -> None:
        super().__init__(outcome.text() if outcome else "stopped")
        self.outcome = outcome


Log = Callable[..., None]


class _Run:
    """One ``quad run`` or ``quad serve``: its steps in order, and what they leave behind.

    :meth:`execute` is the sequence: probe the domain, start the processes (the nodes wait
    for the recorder), wait for the graph, then fly (or serve); whatever happened, tear
    down; then analyse.
    Each step marks the :class:`PhaseClock`, so ``--json`` carries the wall time of each.
    """

    def __init__(self, opts: RunOptions, log: Log) -> None:
        self.opts, self.log = opts, log
        self.clock = PhaseClock()
        self.started_epoch_s = time.time()
        catalog = load_catalog()
        self.vehicle = load_vehicle()
        self.spec: MissionSpec | None = None
        if not opts.serve:
            self.spec = parse_mission(
                opts.mission, catalog, clearance_m=self.vehicle.collision_radius_m
            )
        label = self.spec.name if self.spec else "serve"
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.bag_dir: Path | None = None
        if opts.record:
            # two vehicles started in the same second must not share a bag directory
            stem = f"{opts.namespace}-{label}" if opts.namespace else label
            self.bag_dir = opts.bag or BAGS_DIR / f"{stem}-{opts.profile}-seed{opts.seed}-{stamp}"
            if self.bag_dir.exists() and any(self.bag_dir.iterdir()):
                raise QuadError(f"bag directory {self.bag_dir} exists and is not empty")
        self.label = label
        self.spawned_s: dict[str, float] = {}  # role -> epoch of its spawn
        self.result = RunResult(
            False,
            "error",
            label,
            opts.profile,
            opts.seed,
            str(self.bag_dir) if self.bag_dir else None,
            0.0,
            disturbances=opts.disturbances,
        )
        self._session: MonitorSession | None = None  # the witness: see _start_processes
        self.budget = RestartBudget(RESPAWN_LIMIT, RESPAWN_WINDOW_S)
        self.flight_started = math.nan
        self.stopping: set[str] = set()  # roles asked to stop: their exit is no death
        self.sim_s_at_end_seen = math.nan
        self.catch_up_to_s = math.nan  # the stamp of the event that ended a flight

    @property
    def session(self) -> MonitorSession:
        """The witness' session, created on first use: a private run creates it just after
        spawning the processes (rclpy and a DDS participant in this process, 0.2-0.4 s, then
        overlap the nodes' imports instead of delaying them); a shared domain's probe, first."""
        self._join_witness()
        assert self._session is not None
        return self._session

    def _join_witness(self) -> None:
        if self._session is None:
            from quad_bringup.monitor_node import MonitorSession

            self._session = MonitorSession(self.domain_id, self.opts.ros_args())

    @property
    def monitor(self) -> MonitorNode:
        return self.session.node

    # --- the sequence ------------------------------------------------------------------------

    def execute(self) -> RunResult:
        outcome = Outcome(End.ERROR)
        with contextlib.ExitStack() as held:  # the domain, signal handlers, environment
            self._take_resources(held)
            try:
                self._probe_domain()
                self._start_processes()
                self._await_graph()
                outcome = self._serve() if self.opts.serve else self._fly()
            except ChildDiedError as died:
                outcome = Outcome(End.CHILD_DIED, str(died))
                self.log(f"[quad] {died}\n{self.children[died.name].log_tail()}")
            except _StopRunError as stopped:
                if self.stop.requested:
                    outcome = Outcome(End.INTERRUPTED, f"interrupted by {self.stop.reason}")
                elif stopped.outcome is not None:
                    outcome = stopped.outcome
            finally:
                self._teardown()
        self.result.ending = outcome
        self.result.outcome = outcome.text()
        self.result.success = outcome.success(self.opts.serve)
        self.result.end_stamp_s = outcome.stamp_s
        with self.clock.phase("analysis"):
            self._analyse()
        self._node_phases()
        self.result.wall_time_s = self.clock.now_s() - self.clock.mark("start")
        self.result.phases = self.clock.as_json()
        self.result.started_epoch_s = self.started_epoch_s
        return self.result

    # --- steps -------------------------------------------------------------------------------

    def _take_resources(self, held: contextlib.ExitStack) -> None:
        """The run's domain (locked), its processes' plan, the stop-signal handlers and the
        witness' environment, each given back when ``held`` closes."""
        opts = self.opts
        # the children's logs and parameter files: kept after the run (``run_dir``)
        self.run_dir = Path(tempfile.mkdtemp(prefix=f"quad-{self.label}-"))
        self.domain_id, _, self.discovery = held.enter_context(_domain(opts))
        env = graph_env(self.domain_id, self.discovery)
        # a new one-shot process (`ros2 topic pub --once`) finds the graph fast and is not lost
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(config_file("fastdds_profiles.xml")))
        self.children = plan_children(opts, opts.mission, self.run_dir, self.bag_dir, env)
        if self.bag_dir is not None:
            gate = {START_GATE_ENV: str(self.bag_dir / "recorder_summary.json")}
            # Not the planner of a run: it publishes only in answer to a mission, which this
            # run sends once the recorder has matched everything, and its start (imports, the
            # NLP structure) is the longest path to `planned` (measured: gated, it waited
            # 0.33-0.39 s for the recorder). A serve's planner takes missions from anyone at
            # any time, so it waits like the others.
            ungated = ("recorder",) if opts.serve else ("recorder", "planner")
            for role, child in self.children.items():
                if role not in ungated:
                    child.env = {**env, **gate}
        # SIGINT/SIGTERM only set a flag; the steps end on it and the children are stopped in
        # order (quad_msgs_py.lifecycle says why not rclpy's handlers)
        self.stop = held.enter_context(_stop_signals())
        if stop_requested():  # a signal that came before (main_run's handlers took it)
            self.stop.request("a stop signal before the run")
        # The witness joins the graph as its nodes do (same discovery range, same Fast DDS
        # profile: announcements every 0.25 s): with the defaults it saw the nodes' endpoints
        # 1-2 s after they existed (measured), and the flight waited for that.
        keys = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE")
        held.enter_context(_environ({key: env[key] for key in keys if key in env}))

    def _probe_domain(self) -> None:
        """A shared domain: refuse to start where a quad graph already runs."""
        if self.discovery is not None:
            return
        if self._spin_until(lambda: bool(self.monitor.other_quad_nodes()), GRAPH_PROBE_S):
            self._spin_until(lambda: False, 0.5)  # discovery goes on: name them all
        others = self.monitor.other_quad_nodes()
        if others:
            where = f"namespace /{self.opts.namespace}" if self.opts.namespace else "no namespace"
            raise DomainBusyError(
                f"ROS domain {self.domain_id} already runs a quad graph ({', '.join(others)}) "
                f"in {where}: stop it, or start this one in another domain with --domain N "
                "or another namespace with --namespace NAME"
            )

    def _start_processes(self) -> None:
        """Every process at once, so their imports overlap; the nodes join the graph only
        once the recorder's subscriptions exist (it writes its summary file then: their start
        gate, quad_msgs_py.node), so nothing early goes unrecorded."""
        self.clock.mark("setup_done")
        self.clock.span("setup", "start", "setup_done")
        recording = "recorder" in self.children and self.bag_dir is not None
        if recording:
            self._spawn("recorder")
        for role in ("sim", "lqr", "planner", "foxglove"):  # no sim: an external plant
            if role in self.children:
                self._spawn(role)
        self.clock.mark("nodes_spawned")
        # The witness joins now, while the nodes import: it counts from graph ready and the
        # nodes join only once the recorder is ready, so it misses nothing it must see
        with self.clock.phase("witness_start"):
            self._join_witness()
        if recording:
            assert self.bag_dir is not None
            summary_file = self.bag_dir / "recorder_summary.json"
            if not self._spin_until(summary_file.exists, READY_TIMEOUT_S):
                raise _StopRunError(Outcome(End.NOT_READY, "recorder not ready"))
            self.clock.mark("recorder_ready")
            self.clock.span("recorder_wait", "setup_done", "recorder_ready")
        pids = ", ".join(f"{role} {child.pid}" for role, child in self.children.items())
        self.log(f"[quad] started: {pids}", flush=True)
        where = "private, localhost only" if self.discovery else "shared"
        self.log(f"[quad] domain {self.domain_id} ({where}); logs in {self.run_dir}", flush=True)

    def _await_graph(self) -> None:
        """Every node up, every endpoint matched, the recorder matched to every publisher."""
        names, exps = graph_expectations(
            self.opts.record, self.opts.external, self.opts.use_sim_time
        )
        monitor = self.monitor
        if not self._spin_until(lambda: not monitor.missing(names, exps), READY_TIMEOUT_S):
            missing = ", ".join(monitor.missing(names, exps))
            raise _StopRunError(Outcome(End.NOT_READY, "graph not ready: " + missing))
        self.clock.mark("endpoints")
        self.clock.span("endpoints_in_graph", "nodes_spawned", "endpoints")
        # Every endpoint is in the graph, but the graph does not show DDS endpoint matching,
        # which can lag it: wait until the recorder's subscriptions have matched every
        # publisher the graph lists, so that nothing (the first status event) goes unrecorded.
        bag_dir = self.bag_dir
        with self.clock.phase("recorder_matching"):
            if bag_dir is not None and not self._spin_until(
                lambda: not _unmatched_by_recorder(monitor, bag_dir), READY_TIMEOUT_S
            ):
                unmatched = _unmatched_by_recorder(monitor, bag_dir)
                self.log(f"[quad] warning: recorder unmatched: {unmatched}")
        self._spin_until(lambda: False, GRAPH_SETTLE_S)
        # What a node published before a subscriber matched it (the paused sim's state(0)
        # and /clock(0), the LQR's first command) reached whoever matched first: the witness
        # compares with the recorder what was published once both had matched every writer.
        monitor.restart_counts()
        self.clock.mark("graph_ready")
        self.clock.span("graph_ready", "start", "graph_ready")
        self.log("[quad] graph ready: " + ", ".join(names), flush=True)

    def _serve(self) -> Outcome:
        mission = self.monitor.wire(topics.MISSION)
        self.log(f"[quad] serving: publish missions on {mission}; Ctrl-C to stop", flush=True)
        self._spin_until(lambda: False, math.inf)
        return Outcome(End.ERROR)  # not reached: only a signal or a dead child ends a serve

    def _fly(self) -> Outcome:
        """Send the mission; the outcome is the first event that ends the flight."""
        spec, monitor = self.spec, self.monitor
        assert spec is not None
        # An external plant's clock did not start at the mission (wall time: the epoch): the
        # backstop counts from the newest state when the mission goes out
        t0_s = monitor.latest_sim_time_s() if self.opts.external else 0.0
        monitor.send_mission(self.opts.mission)
        self.flight_started = self.clock.mark("mission_sent")
        self.log(f"[quad] mission sent: {self.opts.mission!r}")
        # a ground start's take-off comes before the mission's horizon (quad_planner/takeoff.py)
        takeoff_s = load_planner_config().takeoff_time_s if spec.start_on_ground else 0.0
        end_sim_s = backstop_s(spec.horizon_s + takeoff_s, t0_s)
        ended: list[Outcome] = []
        cpu_at_planned: dict[str, float] = {}
        verdict_deadline = math.inf  # wall (monotonic) time the timeout waits for a verdict

        def finished() -> bool:
            nonlocal verdict_deadline
            if not self.clock.has("planned") and any(e.event == "planned" for e in monitor.events):
                self.clock.mark("planned")
                cpu_at_planned.update(self._cpu_by_role())
            outcome = ending_outcome(
                monitor.events, topics.MISSION, failsafe_ends=self.opts.external
            )
            if outcome is None and monitor.latest_sim_time_s() > end_sim_s:
                # The stream is past the backstop, but the planner's verdict on an earlier
                # state (its 'failed' 10 s after the horizon) may still be on its way: the
                # planner can lag a lockstep flight by seconds of sim time (measured up to
                # 47 s on a loaded machine). Stop the flight and give the verdict time.
                if verdict_deadline == math.inf:
                    verdict_deadline = time.monotonic() + VERDICT_WAIT_S
                    self._stop_lockstep_flight()
                elif time.monotonic() > verdict_deadline:
                    detail = f"{NOT_REACHED} {end_sim_s - t0_s:.1f} s after start"
                    outcome = Outcome(End.TIMEOUT, detail, monitor.latest_sim_time_s())
            if outcome is not None:
                ended.append(outcome)
            return outcome is not None

        if not self._spin_until(finished, self.opts.wall_timeout_s):
            wall = self.opts.wall_timeout_s
            ended.append(Outcome(End.WALL_TIMEOUT, f"wall timeout after {wall:.0f} s"))
        self.clock.mark("ended")
        # CPU seconds each process spent on the flight (planned -> the ending event): what
        # bounds the lockstep flight on a machine with fewer cores than busy processes
        for role, cpu in self._cpu_by_role().items():
            if role in cpu_at_planned:
                self.clock.record(f"cpu_flight_{role}", cpu - cpu_at_planned[role])
        # how far the witness' stream was past the ending event when the event was seen
        self.sim_s_at_end_seen = monitor.latest_sim_time_s() - ended[0].stamp_s
        self._stop_lockstep_flight()
        self.clock.span("plan", "mission_sent", "planned")
        self.clock.span("flight", "planned" if self.clock.has("planned") else "mission_sent")
        # The witness may lag the stream it watches (a burst of states is still queued when
        # the ending event arrives): the flight metrics need its states up to that event. It
        # catches up while the nodes stop (_teardown), not before: that wait was 0.3-0.8 s of
        # every run (at most WITNESS_CATCH_UP_S). No grace for in-flight messages either: a
        # stopping node waits until its publications are acknowledged (quad_msgs_py.node).
        self.catch_up_to_s = ended[0].stamp_s
        self.result.flight_wall_time_s = self.clock.now_s() - self.flight_started
        return ended[0]

    def _stop_lockstep_flight(self) -> None:
        """Lockstep: the sim steps only on the LQR's commands, so stopping the LQR stops the
        flight now instead of seconds of sim time later. Realtime: nothing."""
        if not self.opts.paced and "lqr" not in self.stopping:
            self.children["lqr"].interrupt()
            self.stopping.add("lqr")

    def _teardown(self) -> None:
        """Stop the children in order and keep the witness' last view."""
        with self.clock.phase("teardown"):
            self._stop_nodes()
        with self.clock.phase("bag_finalise"):
            self._stop_recorder()
        self.last_sim_s = self.monitor.latest_sim_time_s()
        self.snapshot = self.monitor.snapshot()
        # by the names the recorder gives them (a namespace's, remapped ones)
        self.counts = {self.monitor.wire(k): v for k, v in self.monitor.counts.items()}
        self.session.close()

    def _stop_nodes(self) -> None:
        """The nodes together (the witness spinning meanwhile sees their last messages);
        the witness catches up with the event that ended the flight."""
        for role, child in self.children.items():  # CPU used: a measure the load inflates less
            cpu = child.cpu_seconds()
            if cpu is not None:
                self.clock.record(f"cpu_{role}", cpu)
        self.clock.record("cpu_orchestrator", time.process_time())
        nodes = [self.children[r] for r in STOP_ORDER if r in self.children and r != "recorder"]
        took: dict[str, float] = {}
        codes = stop_together(nodes, lambda: self.session.spin_once(0.02), took)
        self.result.children.update(codes)
        for role, seconds in took.items():
            self.clock.record(f"stop_{role}", seconds)
        end_stamp, monitor = self.catch_up_to_s, self.monitor
        with self.clock.phase("witness_catch_up"):
            if math.isfinite(end_stamp):  # what is still queued for the witness is takeable
                deadline = time.monotonic() + WITNESS_CATCH_UP_S
                while monitor.latest_sim_time_s() < end_stamp and time.monotonic() < deadline:
                    self.session.spin_once(0.02)
        self.session.spin_once(0.05)

    def _stop_recorder(self) -> None:
        """The recorder last, so it has everything; a bag it could not finalise is recovered."""
        recorder = self.children.get("recorder")
        if recorder is not None:
            code = recorder.stop()
            self.result.children["recorder"] = code
            if code == -signal.SIGKILL and self.bag_dir is not None:
                recover_bag(self.bag_dir)  # killed before finalising: make the bag complete
            self.session.spin_once(0.05)

    def _analyse(self) -> None:
        """Flight metrics from the bag, else from the witness; the message counts."""
        result, spec = self.result, self.spec
        if spec is not None:
            events, trajectory_data, stamps, pos = self.snapshot
            # the flight ends at the event that ended the run; the sim keeps stepping while
            # the children stop, and those states are recorded but are not part of the flight
            keep = stamps <= result.end_stamp_s
            planned = [e for e in events if e.event == "planned"]
            result.metrics = {
                "plan_time_s": planned[0].metrics.get("solve_time_s") if planned else None,
                "plan_iterations": planned[0].metrics.get("iterations") if planned else None,
                "plan_cost_mps": planned[0].metrics.get("cost") if planned else None,
                "tolerance_m": spec.tolerance_m,
            }
            if math.isfinite(result.end_stamp_s):
                result.metrics["sim_s_after_end"] = self.last_sim_s - result.end_stamp_s
                result.metrics["sim_s_at_end_seen"] = self.sim_s_at_end_seen
            # The bag's complete record first; the witness' live view (its plans decoded only
            # now: 0.2-0.3 s for the well's) when there is no readable bag
            if self.bag_dir is None or not metrics_from_bag(result, self.bag_dir):
                from quad_bringup.monitor_node import decode_trajectories
                from quad_sim.config import load_sim_config

                # the one flight record (quad_analysis.flight); the witness keeps positions
                flown = pos[keep]
                flight = Flight(
                    mission=spec,
                    ending=result.ending,
                    stamps_s=stamps[keep],
                    states=np.hstack([flown, np.full((len(flown), 9), math.nan)]),
                    references=flown_references(
                        decode_trajectories(trajectory_data, self.log), events
                    ),
                    collision_radius_m=self.vehicle.collision_radius_m,
                    shaft_top_tolerance_m=load_sim_config().shaft_top_tolerance_m,
                    events=tuple(events),
                )
                result.metrics.update(
                    flight_fields(flight.metrics), terminal_pos_w_m=flight.terminal_pos_w_m
                )
            judge(result, spec, self.opts)
        result.message_counts = compare_counts(self.counts, self.bag_dir)
        result.metrics["run_dir"] = str(self.run_dir)

    def _node_phases(self) -> None:
        """Per node: spawn -> main() entered (interpreter and imports), -> node built; then
        the last node built -> graph ready (discovery and matching)."""
        last_ready = 0.0
        for role, spawned in self.spawned_s.items():
            try:
                text = self.children[role].log_path.read_text(errors="replace")
            except OSError:
                continue
            timing = parse_node_timing(text)
            if timing is None:
                continue
            entered, gate, ready = timing
            self.clock.record(f"{role}_imports", entered - spawned)
            if role != "recorder":
                self.clock.record(f"{role}_gate", gate - entered)  # waiting for the recorder
            self.clock.record(f"{role}_build", ready - gate)
            self.clock.record(f"{role}_ready", ready - spawned)
            last_ready = max(last_ready, ready)
        graph_ready = self.started_epoch_s + self.clock.elapsed("graph_ready")
        if math.isfinite(graph_ready) and last_ready > 0.0:
            self.clock.record("discovery", graph_ready - last_ready)

    # --- helpers -----------------------------------------------------------------------------

    def _cpu_by_role(self) -> dict[str, float]:
        """CPU seconds used so far by each running child and by this process."""
        out = {"orchestrator": time.process_time()}
        for role, child in self.children.items():
            cpu = child.cpu_seconds()
            if cpu is not None:
                out[role] = cpu
        return out

    def _spawn(self, role: str) -> None:
        self.spawned_s[role] = time.time()
        self.children[role].start()

    def _supervise(self) -> None:
        """A dead child ends a run; in serve it is restarted, within the budget."""
        for role, child in self.children.items():
            code = child.poll()
            if code is None or role in self.stopping:
                continue
            allowed = self.budget.allow(role, time.monotonic())
            if not (self.opts.serve and role in RESPAWNED and allowed):
                raise ChildDiedError(role, code, child.log_path)
            kept = child.restart()
            how = f"signal {-code}" if code < 0 else f"exit code {code}"
            used = self.budget.used(role)
            reason = (
                f"{role} died with {how}; restarted ({used} of {RESPAWN_LIMIT} "
                f"within {RESPAWN_WINDOW_S:g} s)"
            )
            self.log(f"[quad] {reason}: pid {child.pid}, log of the dead one {kept}", flush=True)
            metrics = {"role": role, "exit_code": code, "restarts": used, "pid": child.pid}
            event = StatusEvent(
                "respawned", "", self.monitor.latest_sim_time_s(), "orchestrator", reason, metrics
            )
            self.monitor.publish_status(event)

    def _spin_until(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.session.spin_once(0.02)
            self._supervise()
            if self.stop.requested:
                raise _StopRunError
            if pred():
                return True
        return False


def execute(opts: RunOptions, log: Log = print) -> RunResult:
    """Run one mission (or serve) end to end; never raises for a failed flight."""
    return _Run(opts, log).execute()


def _unmatched_by_recorder(monitor: MonitorNode, bag_dir: Path) -> dict[str, tuple[int, int]]:
    """Topics whose publishers the recorder has not all matched: topic -> (matched, in graph)."""
    try:
        summary = read_recorder_summary(bag_dir)
    except QuadError:
        summary = None  # being rewritten
    matched = summary.matched_publishers if summary is not None else {}
    out = {}
    for name in topics.TOPIC_TYPES.keys() - topics.REQUEST_TOPICS:  # requests: not recorded
        wire = monitor.wire(name)  # the recorder names topics as it hears them
        graph = monitor.count_publishers(wire)
        if matched.get(wire, 0) < graph:
            out[wire] = (matched.get(wire, 0), graph)
    return out
