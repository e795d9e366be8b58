"""Recorded runs as arrays: read a rosbag2 MCAP bag, convert its messages, compute metrics.

The bag is read through :mod:`quad_bag` (the ``mcap`` reader and
mcap-ros2-support's CDR decoder, both runtime dependencies): a bag from a killed run (an
``.mcap`` without its summary and footer, possibly cut in the middle of a chunk, no
``metadata.yaml``) yields every message of its complete chunks; the run is then marked
partial and the report says why (bagio's reason, and the recorder's own summary when it
says it did not finalise or wrote more than is readable).

Decoded messages are duck-typed objects with the ROS field names. The ``*_from_decoded``
adapters below mirror :mod:`quad_msgs_py.convert` exactly (same formulas, same attitude
helpers) without importing rclpy; ``tests/analysis/test_report.py`` checks that they agree
with ``convert`` on the same messages.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

import quad_bag
from quad_analysis import metrics as m
from quad_analysis.flight import Flight, event_facts
from quad_msgs_py import bulk, decode, topics, wire
from quad_msgs_py.ending import End, Outcome, ending_event, ending_outcome
from quad_msgs_py.errors import MissionError
from quad_msgs_py.mission import (
    Cylinder,
    MissionSpec,
    Obstacle,
    Shaft,
    Sphere,
    load_catalog,
    parse_mission,
)
from quad_msgs_py.types import ReferenceTrajectory, StatusEvent
from quad_msgs_py.vehicle import (
    BAG_VEHICLE_KEY,
    VehicleParams,
    load_vehicle,
    vehicle_from_text,
)

__all__ = [
    "INPUT_NAMES",
    "RunData",
    "RunMetrics",
    "Series",
    "analyse",
    "command_from_decoded",
    "compute_metrics",
    "contract_topics",
    "derive_series",
    "describe_obstacle",
    "load_run",
    "obstacles_of",
    "shaft_top_tolerance_m",
    "state_from_decoded",
    "time_from_decoded",
    "trajectory_from_decoded",
]


FloatArray = NDArray[np.float64]


# --- adapters: decoded CDR message -> quad records (mirror quad_msgs_py.convert) ---------


# The conventions of quad_msgs_py.convert, on bag-decoded messages (one implementation).
time_from_decoded = decode.time_from_msg
state_from_decoded = decode.state_from_msg
trajectory_from_decoded = decode.trajectory_from_msg
command_from_decoded = decode.command_from_msg


# --- reading a bag (quad_bag) -------------------------------------------------


@dataclass(frozen=True)
class RunData:
    """The arrays of one recorded run (sorted by stamp, duplicate stamps dropped).

    States, commands and wind end at the first run-ending status event (reached, rejected,
    failed, collision), as the orchestrator's own summary does.
    """

    bag: Path
    partial: bool
    partial_reasons: tuple[str, ...]
    notes: tuple[str, ...]  # data-quality remarks that do not make the run partial
    topic_types: dict[str, str]
    read_counts: dict[str, int]
    recorded_counts: dict[str, int] | None
    mission_texts: tuple[str, ...]
    mission: MissionSpec | None
    mission_error: str | None
    state_stamp_s: FloatArray
    states: FloatArray  # (N, 12), eq. 10
    trajectories: tuple[ReferenceTrajectory, ...]
    command_stamp_s: FloatArray
    rotor_speed_cmd_rad_s: FloatArray  # (M, 4)
    events: tuple[StatusEvent, ...]
    wind_stamp_s: FloatArray
    wind_w_mps: FloatArray  # (K, 3)
    collision_stamp_s: FloatArray
    collision_pos_w_m: FloatArray  # (C, 3)
    end_stamp_s: float = math.inf  # sim time of the event that ended the run (inf: none)
    display_name: str = ""  # legend label; the bag's name when empty
    collision_radius_m: float = math.nan  # the vehicle's, that the clearances count from

    @property
    def label(self) -> str:
        if self.display_name:
            return self.display_name
        return self.bag.name if self.bag.is_dir() else self.bag.stem

    @property
    def pos_w_m(self) -> FloatArray:
        return self.states[:, 0:3]

    @cached_property
    def flight(self) -> Flight:
        """The recorded mission as the one flight record (:class:`~quad_analysis.flight.
        Flight`), as the graph's in-process flight and the campaign's run hand it back: it
        ends at the bag's run-ending event, or where the recording ends if none came."""
        ending = ending_outcome(self.events)
        if ending is None:
            last = float(self.state_stamp_s[-1]) if self.state_stamp_s.size else math.inf
            ending = Outcome(End.STOPPED, "the recording ended before the flight did", last)
        return Flight(
            mission=self.mission,
            ending=ending,
            stamps_s=self.state_stamp_s,
            states=self.states,
            references=self.trajectories,
            collision_radius_m=self.collision_radius_m,
            shaft_top_tolerance_m=shaft_top_tolerance_m(),
            events=self.events,
            command_stamps_s=self.command_stamp_s,
            commands=self.rotor_speed_cmd_rad_s,
            **event_facts(self.events, ending.stamp_s),
        )

    @property
    def flight_start_s(self) -> float:
        """Start stamp of the first trajectory (NaN without one)."""
        if not self.trajectories:
            return math.nan
        return min(t.start_stamp_s for t in self.trajectories)


def _recorder_notes(
    summary: quad_bag.RecorderSummary | None, read: dict[str, int]
) -> tuple[list[str], list[str]]:
    """(reasons the run is partial, other data-quality notes) from the recorder's summary."""
    if summary is None:
        return [], [f"no {quad_bag.SUMMARY_FILE} (not written by the quad recorder)"]
    partial, notes = [], []
    if not summary.finalized:
        partial.append("the recorder did not finalise the bag (killed or crashed)")
    lost = {t: n - read.get(t, 0) for t, n in summary.written.items() if n > read.get(t, 0)}
    if lost:
        partial.append(
            "fewer messages readable than the recorder wrote: "
            + ", ".join(f"{t} {n}" for t, n in sorted(lost.items()))
        )
    dropped = {t: c.received - c.written for t, c in summary.topics.items()}
    dropped = {t: n for t, n in dropped.items() if n > 0}
    if dropped:
        notes.append(
            "received but not written: " + ", ".join(f"{t} {n}" for t, n in sorted(dropped.items()))
        )
    gaps = {t: c.seq_gaps for t, c in summary.topics.items() if c.seq_gaps}
    if gaps:
        notes.append(
            "publication sequence gaps (messages the recorder never got): "
            + ", ".join(f"{t} {n}" for t, n in sorted(gaps.items()))
        )
    if summary.write_errors:
        notes.append(f"{summary.write_errors} write errors")
    return partial, notes


#: the topics :func:`load_run` converts; every other topic is only counted
_CONVERTED = frozenset(
    {
        topics.STATE,
        topics.ACTUATOR_CMD,
        topics.TRAJECTORY,
        topics.STATUS,
        topics.MISSION_ACCEPTED,
        topics.MISSION,
        topics.WIND,
        topics.COLLISION,
    }
)


def contract_topics(info: quad_bag.BagInfo) -> dict[str, str]:
    """{topic in the bag: contract topic} for a bag recorded under other names.

    The recorder writes the names it heard (a namespace's ``/NAME/quad/state``, a remapped
    ``/cf1/odom``) and their contract names in ``metadata.yaml``; a bag without that map (a
    torn one, or another recorder's) of one namespaced vehicle is read by its topic names:
    ``/NAME/quad/...`` and ``/NAME/clock`` stand for ``/quad/...`` and ``/clock``.
    """
    text = info.custom_data.get(quad_bag.TOPICS_KEY)
    if text:
        try:
            mapping = json.loads(text)
        except ValueError as exc:
            raise quad_bag.BagError(
                f"{info.path}: metadata custom_data {quad_bag.TOPICS_KEY}: expected a JSON "
                f"object of topic names, got {text[:80]!r} ({exc})"
            ) from exc
        return {str(k): str(v) for k, v in mapping.items()}
    spaces = {
        t[: -len(topics.STATE)].strip("/")
        for t in info.types
        if t.endswith(topics.STATE) and t != topics.STATE
    }
    if len(spaces) != 1 or topics.STATE in info.types:
        return {}
    (namespace,) = spaces
    return {topics.namespaced(t, namespace): t for t in topics.TOPIC_TYPES}


def bag_vehicle(bag: Path | str) -> VehicleParams:
    """The vehicle a bag was flown with (the recorder keeps its file in the bag's
    ``custom_data``), else the vehicle in effect (a bag recorded before that, or one whose
    recorder did not finish)."""
    text = quad_bag.bag_info(bag).custom_data.get(BAG_VEHICLE_KEY)
    if text is None:
        return load_vehicle()
    return vehicle_from_text(text, f"{bag}: {BAG_VEHICLE_KEY}")


#: the streams :func:`load_run` converts all at once (quad_msgs_py.bulk): the numbers of a
#: message and the rows of many; states are read from their bytes, the others decoded first
_BULK: dict[str, tuple[bulk.Numbers, Callable[[Sequence[tuple[float, ...]]], bulk.Rows]]] = {
    topics.STATE: (bulk.odometry_numbers, bulk.states_from_numbers),
    topics.ACTUATOR_CMD: (bulk.joint_state_numbers, bulk.commands_from_numbers),
    topics.WIND: (bulk.stamped_vector_numbers, bulk.vectors_from_numbers),
}


def _plain_odometry(record: quad_bag.BagRecord) -> bool:
    """A state payload of the layout quad_msgs_py.bulk reads from the bytes."""
    return (
        record.message_encoding == "cdr"
        and record.schema is not None
        and record.schema.encoding == "ros2msg"
        and record.msgtype == topics.TOPIC_TYPES[topics.STATE]
        and bulk.odometry_layout(bytes(record.schema.data))
    )


def _wire_trajectory(record: quad_bag.BagRecord) -> ReferenceTrajectory | None:
    """A recorded plan read from its bytes by the LQR's numpy codec (quad_msgs_py.wire: the
    record decode.trajectory_from_msg makes of the decoded message, bit for bit; 2 ms for the
    well's 2501 points where mcap-ros2-support's decoding and the conversion took 0.1 s).
    None for a payload it does not read as one (the general path decodes that one and
    converts it or says what is wrong, as before)."""
    if not (
        record.message_encoding == "cdr"
        and record.schema is not None
        and record.schema.encoding == "ros2msg"
        and record.msgtype == topics.TOPIC_TYPES[topics.TRAJECTORY]
    ):
        return None
    try:
        return wire.trajectory_from_cdr(record.data)
    except (ValueError, struct.error):
        return None


class _Streams:
    """What :func:`load_run` collects, in the bag's order; ``bad`` tagged with the index of
    the message, so messages converted in bulk and one by one are reported in that order."""

    def __init__(self) -> None:
        self.stamps: dict[str, list[float]] = {t: [] for t in (*_BULK, topics.COLLISION)}
        self.rows: dict[str, list[FloatArray]] = {t: [] for t in (*_BULK, topics.COLLISION)}
        self.trajs: dict[float, ReferenceTrajectory] = {}
        self.events: list[StatusEvent] = []
        self.missions: list[str] = []
        self.bad: list[tuple[int, str]] = []

    def convert(self, k: int, wire_topic: str, topic: str, msg: Any) -> None:
        """One decoded message, converted as quad_msgs_py.decode does (the general path)."""
        try:
            if topic == topics.STATE:
                s = state_from_decoded(msg)
                self.stamps[topic].append(s.stamp_s)
                self.rows[topic].append(s.as_vector())
            elif topic == topics.ACTUATOR_CMD:
                c = command_from_decoded(msg)
                self.stamps[topic].append(c.stamp_s)
                self.rows[topic].append(np.asarray(c.rotor_speed_cmd_rad_s))
            elif topic == topics.TRAJECTORY:
                traj = trajectory_from_decoded(msg)
                self.trajs[traj.start_stamp_s] = traj
            elif topic == topics.STATUS:
                self.events.append(StatusEvent.from_json(msg.data))
            elif topic in (topics.MISSION_ACCEPTED, topics.MISSION):  # older bags: raw
                self.missions.append(str(msg.data))
            elif topic == topics.WIND:
                self.stamps[topic].append(time_from_decoded(msg.header.stamp))
                self.rows[topic].append(decode.vector3(msg.vector))
            elif topic == topics.COLLISION:
                self.stamps[topic].append(time_from_decoded(msg.header.stamp))
                self.rows[topic].append(decode.vector3(msg.point))
        except (ValueError, AttributeError, TypeError) as exc:
            self.bad.append((k, f"{wire_topic}: {exc}"))

    def convert_in_bulk(self, topic: str, held: Sequence[_Held]) -> None:
        """A stream's messages at once (quad_msgs_py.bulk: the same numbers); those it does
        not take converted one by one, each in its place in the stream."""
        plain = [i for i, h in enumerate(held) if h.numbers is not None]
        stamp, values, ok = _BULK[topic][1]([held[i].numbers or () for i in plain])
        rows = dict(zip(plain, zip(stamp, values, ok, strict=True), strict=True))
        for i, h in enumerate(held):
            row = rows.get(i)
            if row is not None and row[2]:
                self.stamps[topic].append(float(row[0]))
                self.rows[topic].append(row[1])
            else:  # decoded now if read from its bytes (so mcap-ros2-support decodes it too)
                msg = h.msg if h.msg is not None else h.decode(h.record)
                self.convert(h.k, h.record.topic, topic, msg)


class _Held(NamedTuple):
    """A stream's message kept for :meth:`_Streams.convert_in_bulk`: its numbers (None: not
    plain), and the decoded message or how to decode it."""

    k: int
    record: quad_bag.BagRecord
    numbers: tuple[float, ...] | None
    msg: Any
    decode: Callable[[quad_bag.BagRecord], Any]


def load_run(
    bag: Path | str, vehicle: VehicleParams | None = None, *, in_bulk: bool = True
) -> RunData:
    """Read a bag into :class:`RunData`; never fails on a truncated file (marks it partial).
    ``vehicle`` defaults to the bag's own (:func:`bag_vehicle`).

    The messages are read in the bag's order (mcap); the streams are converted all at once
    (quad_msgs_py.bulk): commands and wind decoded by mcap-ros2-support first, as
    :func:`quad_bag.read_bag` does, states read from their bytes; the recorded plan is read
    by the LQR's numpy codec (quad_msgs_py.wire). The same numbers, bit for bit, in an
    eighth of the time (the well: 0.07 s instead of 0.52 s) of the message-by-message
    decoding and conversion that ``in_bulk=False`` keeps, the reference the fast path is
    tested against (tests/analysis/test_bulk_read.py). A message the fast path does not read
    plainly goes that way, in its place, and is reported as before.

    Raises :class:`quad_bag.BagError` when ``bag`` is not a bag at all.
    """
    bag = Path(bag)
    vehicle = vehicle or bag_vehicle(bag)
    info = quad_bag.bag_info(bag)
    counts: dict[str, int] = {}
    streams = _Streams()
    held: dict[str, list[_Held]] = {t: [] for t in _BULK}
    contract = contract_topics(info)
    converted = {wire for wire, name in contract.items() if name in _CONVERTED} | _CONVERTED
    decode_message = quad_bag.RecordDecoder(bag)
    for k, item in enumerate(quad_bag.read_bag_records(bag)):
        counts[item.topic] = counts.get(item.topic, 0) + 1
        if item.topic not in converted:
            continue  # counted only (/clock, /tf, path, markers)
        topic = contract.get(item.topic, item.topic)
        if in_bulk and topic == topics.TRAJECTORY:
            traj = _wire_trajectory(item)
            if traj is not None:
                streams.trajs[traj.start_stamp_s] = traj
                continue
        if in_bulk and topic == topics.STATE and _plain_odometry(item):
            numbers = bulk.odometry_numbers(item.data)
            if numbers is not None:  # read from the bytes: decoded only if bulk refuses it
                held[topic].append(_Held(k, item, numbers, None, decode_message))
                continue
        msg = decode_message(item)  # in the bag's order: a payload it refuses fails as before
        if in_bulk and topic in held:
            # a state here is one its bytes did not give: converted one by one
            numbers = None if topic == topics.STATE else _BULK[topic][0](msg)
            held[topic].append(_Held(k, item, numbers, msg, decode_message))
        else:
            streams.convert(k, item.topic, topic, msg)
    for topic, messages in held.items():
        if messages:
            streams.convert_in_bulk(topic, messages)
    st_stamp, st_rows = streams.stamps[topics.STATE], streams.rows[topics.STATE]
    cmd_stamp, cmd_rows = streams.stamps[topics.ACTUATOR_CMD], streams.rows[topics.ACTUATOR_CMD]
    wind_stamp, wind_rows = streams.stamps[topics.WIND], streams.rows[topics.WIND]
    col_stamp, col_rows = streams.stamps[topics.COLLISION], streams.rows[topics.COLLISION]
    trajs, events, missions = streams.trajs, streams.events, streams.missions
    bad = [text for _, text in sorted(streams.bad, key=lambda item: item[0])]
    mission, mission_error = None, None
    # the first valid mission: the flight is cut at the first run-ending event below
    for text in missions:
        try:
            mission = parse_mission(text, load_catalog(), clearance_m=vehicle.collision_radius_m)
            break
        except MissionError as exc:
            mission_error = f"mission {text[:60]!r}: {exc}"
    summary = info.recorder
    reasons = [info.partial_reason or "bag not finalised"] if info.partial else []
    more, notes = _recorder_notes(summary, counts)
    if len(missions) > 1:
        notes.append(
            f"{len(missions)} missions in the bag (quad serve): this report covers the first "
            "one, up to its run-ending event"
        )
    reasons += more
    if bad:
        notes.append(f"{len(bad)} messages could not be converted (first: {bad[0]})")
    if mission_error and mission is None:
        notes.append(mission_error)
    s_stamp, s_rows = m.unique_stamps(st_stamp, st_rows, 12)
    c_stamp, c_rows = m.unique_stamps(cmd_stamp, cmd_rows, 4)
    w_stamp, w_rows = m.unique_stamps(wind_stamp, wind_rows, 3)
    ordered_events = sorted(events, key=lambda e: e.stamp_s)
    # as quad run decides (quad_msgs_py.ending): the first event that ends the flight
    end = ending_event(ordered_events)
    end_s = end.stamp_s if end is not None else math.inf
    if end is None and mission is not None and s_stamp.size:
        notes.append(
            "no run-ending event (reached, rejected, failed, collision) in the bag: the "
            "whole recording counts as the flight"
        )
    if end is not None and s_stamp.size and s_stamp[-1] > end_s:
        # as `quad run` does: the flight ends at that event; the sim keeps stepping while
        # the children stop, and those recorded states are not part of the flight
        notes.append(
            f"the run ended at the {end.event!r} event at {end_s:.2f} s; the "
            f"{s_stamp[-1] - end_s:.2f} s recorded after it are not counted"
        )
        s_keep, c_keep, w_keep = s_stamp <= end_s, c_stamp <= end_s, w_stamp <= end_s
        s_stamp, s_rows = s_stamp[s_keep], s_rows[s_keep]
        c_stamp, c_rows = c_stamp[c_keep], c_rows[c_keep]
        w_stamp, w_rows = w_stamp[w_keep], w_rows[w_keep]
    return RunData(
        bag=bag,
        partial=bool(reasons),
        partial_reasons=tuple(reasons),
        notes=tuple(notes),
        topic_types=info.types,
        read_counts=counts,
        recorded_counts=summary.written if summary is not None else None,
        mission_texts=tuple(missions),
        mission=mission,
        mission_error=mission_error,
        state_stamp_s=s_stamp,
        states=s_rows,
        # a ground start's references as the LQR flew them (its held clock on the pad)
        trajectories=m.flown_references([trajs[k] for k in sorted(trajs)], ordered_events),
        command_stamp_s=c_stamp,
        rotor_speed_cmd_rad_s=c_rows,
        events=tuple(ordered_events),
        wind_stamp_s=w_stamp,
        wind_w_mps=w_rows,
        collision_stamp_s=np.asarray(col_stamp, dtype=float),
        collision_pos_w_m=np.asarray(col_rows, dtype=float).reshape(-1, 3),
        end_stamp_s=end_s,
        collision_radius_m=vehicle.collision_radius_m,
    )


# --- derived series -----------------------------------------------------------------------


@dataclass(frozen=True)
class Series:
    """Time series derived from a run, shared by the metrics and the figures."""

    ref_states: FloatArray  # (N, 12) reference in force at the state stamps (NaN before)
    pos_error_m: FloatArray  # (N,)
    att_error_rad: FloatArray  # (N,)
    goal_distance_m: FloatArray  # (N,)
    clearance_m: FloatArray  # (N, n_obstacles), vehicle radius counted
    cmd_states: FloatArray  # (M, 12) state interpolated at the command stamps
    inputs: FloatArray  # (M, 4) [u1, phi_dd, theta_dd, psi_dd] delivered, hold mean (motor lag)
    inputs_cmd: FloatArray  # (M, 4) the same from the raw commands (no motor lag)
    ref_inputs: FloatArray  # (M, 4) reference inputs at the command stamps


def _interp_rows(t: FloatArray, ts: FloatArray, rows: FloatArray) -> FloatArray:
    if ts.size == 0:
        return np.full((t.size, rows.shape[1]), np.nan)
    return np.column_stack([np.interp(t, ts, rows[:, i]) for i in range(rows.shape[1])])


def shaft_top_tolerance_m() -> float:
    """The sim's rim tolerance (config/sim.yaml), so report and sim agree on a wall hit."""
    from quad_sim.config import load_sim_config

    return float(load_sim_config().shaft_top_tolerance_m)


def derive_series(run: RunData, vehicle: VehicleParams) -> Series:
    """Reference, errors, clearance and commanded inputs along the run."""
    pos = run.pos_w_m
    ref_x, _ = m.reference_in_force(run.trajectories, run.state_stamp_s)
    pos_err = m.tracking_errors_m(run.trajectories, run.state_stamp_s, pos)
    att_err = m.attitude_errors_rad(run.states[:, 6:9], ref_x[:, 6:9])
    if run.mission is not None:
        goal_dist = np.linalg.norm(pos - np.asarray(run.mission.goal_w_m), axis=1)
        clear = m.clearance_m(
            run.mission.obstacles, pos, vehicle.collision_radius_m, shaft_top_tolerance_m()
        )
    else:
        goal_dist = np.full(pos.shape[0], np.nan)
        clear = np.zeros((pos.shape[0], 0))
    cmd_x = _interp_rows(run.command_stamp_s, run.state_stamp_s, run.states)
    inputs_cmd = m.inputs_from_rotor_speeds(vehicle, run.rotor_speed_cmd_rad_s, cmd_x)
    w2_mean = m.hold_mean_squared_speeds(
        run.command_stamp_s, run.rotor_speed_cmd_rad_s, vehicle.motor_time_constant_s
    )
    inputs = m.inputs_from_squared_speeds(vehicle, w2_mean, cmd_x)
    _, ref_u = m.reference_in_force(run.trajectories, run.command_stamp_s)
    return Series(ref_x, pos_err, att_err, goal_dist, clear, cmd_x, inputs, inputs_cmd, ref_u)


# --- metrics --------------------------------------------------------------------------------


def describe_obstacle(obstacle: Obstacle) -> str:
    """Short human name of an obstacle (used in tables and legends)."""
    if isinstance(obstacle, Sphere):
        c = obstacle.center_w_m
        return f"sphere ({c[0]:g}, {c[1]:g}, {c[2]:g}) r {obstacle.radius_m:g} m"
    if isinstance(obstacle, Shaft):
        c2 = obstacle.center_xy_w_m
        return f"shaft wall ({c2[0]:g}, {c2[1]:g}) r {obstacle.radius_m:g} m"
    if isinstance(obstacle, Cylinder):
        c2 = obstacle.center_xy_w_m
        return f"cylinder ({c2[0]:g}, {c2[1]:g}) r {obstacle.radius_m:g} m"
    return type(obstacle).__name__


@dataclass(frozen=True)
class RunMetrics:
    """Everything ``quad report`` states about one run (JSON via :meth:`to_dict`).

    Times called ``*_since_start_s`` count from the start stamp of the first trajectory (the
    paper's t = 0); ``*_at_s`` are absolute sim times.
    """

    bag: str
    mission: str | None
    partial: bool
    partial_reasons: list[str]
    notes: list[str]
    goal_w_m: list[float] | None
    tolerance_m: float | None
    horizon_s: float | None
    basis: str | None
    sim_time_s: float
    flight_start_s: float
    num_states: int
    num_commands: int
    num_trajectories: int
    terminal_pos_w_m: list[float] | None
    terminal_error_m: float
    time_to_tolerance_since_start_s: float
    settled_since_start_s: float
    reached_since_start_s: float
    rms_tracking_error_m: float
    max_tracking_error_m: float
    max_tracking_error_at_s: float
    rms_attitude_error_deg: float
    max_attitude_error_deg: float
    min_clearance_m: float
    clearances: list[dict[str, Any]]
    rotor_speed_dev_rms_rad_s: float
    input_rms: dict[str, float]
    feedback_rms: dict[str, float]
    time_at_limits_s: float
    time_at_limits_per_rotor_s: list[float]
    plans: list[dict[str, Any]]
    plan_time_s: float | None
    plan_iterations: int | None
    plan_cost: float | None
    wind_samples: int
    wind_mean_w_mps: list[float] | None
    wind_std_w_mps: list[float] | None
    wind_max_speed_mps: float | None
    event_counts: dict[str, int]
    collisions: list[dict[str, Any]]
    criteria: dict[str, bool | None]
    passed: bool | None
    messages: dict[str, dict[str, int | None]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: NaN and inf become None."""
        return dict(_finite(asdict(self)))


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


INPUT_NAMES = ("u1", "phi_dd", "theta_dd", "psi_dd")


def _maybe_float(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def _maybe_int(value: Any) -> int | None:
    return int(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def compute_metrics(
    run: RunData, vehicle: VehicleParams | None = None, series: Series | None = None
) -> RunMetrics:
    """Every number of the report, from the run's arrays."""
    vehicle = vehicle or load_vehicle()
    ser = series or derive_series(run, vehicle)
    spec = run.mission
    n = run.state_stamp_s.size
    pos = run.pos_w_m
    start = run.flight_start_s
    valid_err = np.isfinite(ser.pos_error_m)
    if np.any(valid_err):
        k_max = int(np.nanargmax(np.where(valid_err, ser.pos_error_m, -np.inf)))
        max_err, max_err_at = float(ser.pos_error_m[k_max]), float(run.state_stamp_s[k_max])
    else:
        max_err, max_err_at = math.nan, math.nan
    terminal_error = math.nan
    first_in, settled = math.nan, math.nan
    if spec is not None and n:
        terminal_error = float(ser.goal_distance_m[-1])
        flying = run.state_stamp_s >= (start if math.isfinite(start) else -math.inf)
        if np.any(flying):
            first_in, settled = m.tolerance_times_s(
                run.state_stamp_s[flying], ser.goal_distance_m[flying], spec.tolerance_m
            )
            first_in -= start if math.isfinite(start) else 0.0
            settled -= start if math.isfinite(start) else 0.0
    clearances: list[dict[str, Any]] = []
    if spec is not None:
        for j, obstacle in enumerate(spec.obstacles):
            col = ser.clearance_m[:, j] if n else np.zeros(0)
            finite = np.isfinite(col)
            k = int(np.argmin(np.where(finite, col, np.inf))) if np.any(finite) else -1
            clearances.append(
                {
                    "obstacle": describe_obstacle(obstacle),
                    "min_clearance_m": float(col[k]) if k >= 0 else math.inf,
                    "at_s": float(run.state_stamp_s[k]) if k >= 0 else math.nan,
                }
            )
    min_clear = min((c["min_clearance_m"] for c in clearances), default=math.inf)
    hover = vehicle.hover_rotor_speed_rad_s
    cmd = run.rotor_speed_cmd_rad_s
    lim_total, lim_rotor = m.time_at_limits_s(
        run.command_stamp_s, cmd, vehicle.rotor_speed_min_rad_s, vehicle.rotor_speed_max_rad_s
    )
    hover_u = np.array([vehicle.gravity_mps2, 0.0, 0.0, 0.0])
    input_rms = m.rms(ser.inputs - hover_u, axis=0) if cmd.size else np.full(4, np.nan)
    fb_rms = m.rms(ser.inputs - ser.ref_inputs, axis=0) if cmd.size else np.full(4, np.nan)
    plans = [
        {
            "stamp_s": e.stamp_s,
            "solve_time_s": _maybe_float(e.metrics.get("solve_time_s")),
            "iterations": _maybe_int(e.metrics.get("iterations")),
            "cost": _maybe_float(e.metrics.get("cost")),
            "cost_bound": _maybe_float(e.metrics.get("cost_bound")),
            "basis": e.metrics.get("basis"),
        }
        for e in run.events
        if e.event == "planned"
    ]
    event_counts: dict[str, int] = {}
    for e in run.events:
        event_counts[e.event] = event_counts.get(e.event, 0) + 1
    collisions = [
        {"stamp_s": e.stamp_s, "reason": e.reason, **e.metrics}
        for e in run.events
        if e.event == "collision"
    ]
    collisions += [
        {"stamp_s": float(t), "pos_w_m": p.tolist(), "reason": "/quad/collision"}
        for t, p in zip(run.collision_stamp_s, run.collision_pos_w_m, strict=True)
        if not any(abs(c["stamp_s"] - t) < 1e-6 for c in collisions)
    ]
    wind = run.wind_w_mps
    criteria: dict[str, bool | None] = {"no_collision": None, "within_tolerance": None}
    criteria["reached"] = None
    passed: bool | None = None
    if spec is not None:
        # the criteria of quad run and quad campaign (quad_analysis.metrics), the default set
        facts = m.criteria_facts(
            spec,
            collided=bool(collisions),
            min_clearance_m=min_clear,
            terminal_error_m=terminal_error,
            reached=event_counts.get("reached", 0) > 0,
            terminal_pos_w_m=pos[-1].tolist() if n else None,
        )
        judge = m.load_criteria()
        held, passed = judge.judge(judge.default, spec.name, facts)
        criteria = dict(held)
    topics_seen = sorted(set(run.read_counts) | set(run.recorded_counts or {}))
    messages: dict[str, dict[str, int | None]] = {
        t: {
            "read": run.read_counts.get(t, 0),
            "recorded": None if run.recorded_counts is None else run.recorded_counts.get(t),
        }
        for t in topics_seen
    }
    return RunMetrics(
        bag=str(run.bag),
        mission=spec.name if spec else None,
        partial=run.partial,
        partial_reasons=list(run.partial_reasons),
        notes=list(run.notes),
        goal_w_m=list(spec.goal_w_m) if spec else None,
        tolerance_m=spec.tolerance_m if spec else None,
        horizon_s=spec.horizon_s if spec else None,
        basis=spec.basis if spec else None,
        sim_time_s=float(run.state_stamp_s[-1]) if n else math.nan,
        flight_start_s=start,
        num_states=n,
        num_commands=int(run.command_stamp_s.size),
        num_trajectories=len(run.trajectories),
        terminal_pos_w_m=pos[-1].tolist() if n else None,
        terminal_error_m=terminal_error,
        time_to_tolerance_since_start_s=first_in,
        settled_since_start_s=settled,
        reached_since_start_s=next(
            (e.stamp_s - start for e in run.events if e.event == "reached"), math.nan
        ),
        rms_tracking_error_m=float(m.rms(ser.pos_error_m)),
        max_tracking_error_m=max_err,
        max_tracking_error_at_s=max_err_at,
        rms_attitude_error_deg=float(np.degrees(m.rms(ser.att_error_rad))),
        max_attitude_error_deg=float(np.degrees(np.nanmax(ser.att_error_rad)))
        if np.any(np.isfinite(ser.att_error_rad))
        else math.nan,
        min_clearance_m=float(min_clear),
        clearances=clearances,
        rotor_speed_dev_rms_rad_s=float(m.rms(cmd - hover)) if cmd.size else math.nan,
        input_rms=dict(zip(INPUT_NAMES, map(float, input_rms), strict=True)),
        feedback_rms=dict(zip(INPUT_NAMES, map(float, fb_rms), strict=True)),
        time_at_limits_s=lim_total,
        time_at_limits_per_rotor_s=[float(v) for v in lim_rotor],
        plans=plans,
        plan_time_s=plans[0]["solve_time_s"] if plans else None,
        plan_iterations=_maybe_int(plans[0]["iterations"]) if plans else None,
        plan_cost=plans[0]["cost"] if plans else None,
        wind_samples=int(wind.shape[0]),
        wind_mean_w_mps=wind.mean(axis=0).tolist() if wind.size else None,
        wind_std_w_mps=wind.std(axis=0).tolist() if wind.size else None,
        wind_max_speed_mps=float(np.linalg.norm(wind, axis=1).max()) if wind.size else None,
        event_counts=event_counts,
        collisions=collisions,
        criteria=criteria,
        passed=passed,
        messages=messages,
    )


def analyse(
    bag: Path | str, vehicle: VehicleParams | None = None
) -> tuple[RunData, Series, RunMetrics]:
    """Load a bag and compute its series and metrics in one call (``vehicle``: the bag's)."""
    vehicle = vehicle or bag_vehicle(bag)
    run = load_run(bag, vehicle)
    series = derive_series(run, vehicle)
    return run, series, compute_metrics(run, vehicle, series)


def obstacles_of(run: RunData) -> Sequence[Obstacle]:
    return run.mission.obstacles if run.mission else ()
