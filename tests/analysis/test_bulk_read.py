"""The analysis' bulk reading (quad_msgs_py.bulk, the plan through quad_msgs_py.wire) gives
what the message-by-message path gives, bit for bit, and leaves every message it does not
read plainly to that path, which reports it as before.

``load_run(bag, in_bulk=False)`` is the reference: every converted message decoded by
mcap-ros2-support and converted by quad_msgs_py.decode, one at a time, in the bag's order.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import quad_bag
from quad_analysis import analysis
from quad_msgs_py import bulk, cdr, topics, wire
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState
from tests.analysis.by_rows import assert_identical, assert_metrics_by_rows

# --- comparing every field ---------------------------------------------------------------------


def assert_same_analysis(bag: Path) -> analysis.RunData:
    """RunData, its Flight's metrics, the series and the run metrics: old path == new."""
    vehicle = analysis.bag_vehicle(bag)
    reference = analysis.load_run(bag, vehicle, in_bulk=False)
    fast = analysis.load_run(bag, vehicle)
    assert_identical(reference, fast, "run")
    assert_identical(reference.flight.metrics, fast.flight.metrics, "flight.metrics")
    series = analysis.derive_series(reference, vehicle), analysis.derive_series(fast, vehicle)
    assert_identical(*series, "series")
    assert_identical(
        analysis.compute_metrics(reference, vehicle, series[0]),
        analysis.compute_metrics(fast, vehicle, series[1]),
        "metrics",
    )
    return fast


class BulkSpy:
    """How many rows the bulk converters took, per stream."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.rows: dict[str, int] = {}
        for topic, (numbers, rows) in list(analysis._BULK.items()):
            monkeypatch.setitem(analysis._BULK, topic, (numbers, self._counting(topic, rows)))

    def _counting(self, topic: str, rows: Any) -> Any:
        def counted(numbers: Any) -> bulk.Rows:
            out = rows(numbers)
            self.rows[topic] = self.rows.get(topic, 0) + int(np.count_nonzero(out.ok))
            return out

        return counted


# --- a synthetic flight with bad messages among good ones ------------------------------------


def _trajectory(n: int = 50) -> ReferenceTrajectory:
    t = np.linspace(0.0, 4.9, n)
    z = np.column_stack([0.1 * t, 0.02 * t**2, -0.5 * t])
    euler = np.column_stack([0.01 * np.sin(t), 0.02 * np.cos(t), 0.3 * t])
    return ReferenceTrajectory(
        start_stamp_s=0.1,
        t_s=np.round(t * 1e9) * 1e-9,
        pos_w_m=z,
        vel_w_mps=np.gradient(z, t, axis=0),
        acc_w_mps2=np.zeros_like(z),
        euler_rad=euler,
        euler_rate_rad_s=np.gradient(euler, t, axis=0),
        euler_acc_rad_s2=np.zeros_like(euler),
    )


def _state(k: int) -> VehicleState:
    t = 0.1 + 0.02 * k
    return VehicleState(
        stamp_s=t,
        pos_w_m=np.array([0.1 * t, 0.02 * t * t, -0.5 * t]),
        vel_w_mps=np.array([0.1, 0.04 * t, -0.5]),
        euler_rad=np.array([0.01 * math.sin(t), -0.02 * math.cos(t), 0.3 * t - 1.0]),
        euler_rate_rad_s=np.array([0.01 * math.cos(t), 0.02 * math.sin(t), 0.3]),
    )


def _zero_quaternion(data: bytes) -> bytes:
    """The state's payload with its orientation zeroed (the message path refuses it)."""
    at = len(data) - (36 + 6 + 36 + 4) * 8  # pose.orientation: 4 doubles before the covariance
    return data[:at] + bytes(32) + data[at + 32 :]


def _messages() -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time ns, payload): a short flight; some messages bad on purpose."""
    from geometry_msgs.msg import Vector3Stamped
    from rclpy.serialization import serialize_message

    from quad_msgs_py import convert

    yield topics.MISSION_ACCEPTED, 0, serialize_message(convert.mission_to_msg("vertical"))
    traj = _trajectory()
    yield topics.TRAJECTORY, 1, wire.trajectory_to_cdr(traj, topics.WORLD_FRAME, "base_link")
    one_point = convert.trajectory_to_msg(traj)
    one_point.points = one_point.points[:1]  # refused: a note
    yield topics.TRAJECTORY, 2, serialize_message(one_point)
    planned = StatusEvent("planned", "vertical", 0.1, metrics={"solve_time_s": 0.1})
    yield topics.STATUS, 3, serialize_message(convert.status_to_msg(planned))
    for k in range(200):
        t_ns = 100_000_000 + 20_000_000 * k
        state = cdr.state_cdr(_state(k))
        if k == 40:
            state = _zero_quaternion(state)  # refused: a note
        if k == 41:
            state = cdr.state_cdr(dataclasses.replace(_state(k), pos_w_m=np.array([math.nan] * 3)))
        if k == 42:  # rclpy's serialisation of the same state: other padding, the same numbers
            state = serialize_message(convert.state_to_msg(_state(k)))
        yield topics.STATE, t_ns, state
        if k % 5 == 0:
            speeds = np.array([600.0, 601.0, 602.0, 603.0]) + k
            msg = convert.command_to_msg(ActuatorCommand(t_ns * 1e-9, speeds))
            if k == 50:
                msg.name = ["a", "b", "c", "d"]  # refused: a note
            if k == 55:
                msg.velocity = [1.0, 2.0]  # refused: a note
            if k == 60:
                msg.velocity = [math.inf, 1.0, 2.0, 3.0]
            yield topics.ACTUATOR_CMD, t_ns, serialize_message(msg)
            wind = Vector3Stamped()
            wind.header.stamp = convert.time_to_msg(t_ns * 1e-9)
            wind.vector.x, wind.vector.y, wind.vector.z = (
                0.1 * k,
                -0.2,
                math.nan if k == 65 else 0.0,
            )
            yield topics.WIND, t_ns, serialize_message(wind)
    reached = StatusEvent("reached", "vertical", 4.05)
    yield topics.STATUS, 4_050_000_000, serialize_message(convert.status_to_msg(reached))


def _write(bag_dir: Path, messages: Iterator[tuple[str, int, bytes]]) -> Path:
    with quad_bag.BagWriter(bag_dir) as bag:
        for topic, t_ns, data in messages:
            if not bag.has_topic(topic):
                bag.add_topic(topic, topics.TOPIC_TYPES[topic])
            bag.write(topic, data, t_ns)
    return bag_dir


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf on purpose
def test_bad_messages_are_reported_as_by_the_message_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bag = _write(tmp_path / "bulk", _messages())
    spy = BulkSpy(monkeypatch)
    run = assert_same_analysis(bag)
    # the bulk path did the work: all but the refused and odd rows
    assert spy.rows == {topics.STATE: 198, topics.ACTUATOR_CMD: 37, topics.WIND: 39}
    note = next(n for n in run.notes if "could not be converted" in n)
    assert note.startswith("4 messages could not be converted (first: /quad/trajectory:")
    assert "expected at least 2 points" in note
    # the zero quaternion refused, the NaN one kept; the two after `reached` not counted
    assert run.states.shape == (197, 12)
    assert np.isnan(run.states[:, 0]).sum() == 1
    assert run.rotor_speed_cmd_rad_s.shape == (38, 4) and np.isinf(run.rotor_speed_cmd_rad_s).any()
    assert run.wind_w_mps.shape == (40, 3) and np.isnan(run.wind_w_mps).any()
    assert len(run.trajectories) == 1


def test_a_payload_no_decoder_reads_fails_as_before(tmp_path: Path) -> None:
    """A torn state (its bytes end inside the twist) and a frame id that is not UTF-8: the
    bulk reader refuses both and mcap-ros2-support fails on them exactly as before."""
    for name, spoil in (
        ("torn", lambda data: data[:-100]),
        ("latin", lambda data: data[:16] + b"\xe9" + data[17:]),
    ):

        def spoiled(spoil: Any = spoil) -> Iterator[tuple[str, int, bytes]]:
            for topic, t_ns, data in _messages():
                yield (
                    topic,
                    t_ns,
                    spoil(data) if topic == topics.STATE and t_ns == 900_000_000 else data,
                )

        bag = _write(tmp_path / name, spoiled())
        with pytest.raises(Exception) as reference:
            analysis.load_run(bag, in_bulk=False)
        with pytest.raises(Exception) as fast:
            analysis.load_run(bag)
        assert type(fast.value) is type(reference.value)
        assert str(fast.value) == str(reference.value)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf on purpose
def test_a_state_definition_of_another_layout_goes_the_general_way(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The states' stored definition is not the one the bulk reader knows (here: the same
    types, written in another order): it does not read them; mcap-ros2-support does."""
    from quad_bag.msgdefs import message_definition

    separator = "=" * 80 + "\n"
    root, *nested = message_definition("nav_msgs/msg/Odometry").split(separator)
    text = separator.join([root, *reversed(nested)])
    assert not bulk.odometry_layout(text.encode())
    bag_dir = tmp_path / "other"
    with quad_bag.BagWriter(bag_dir) as bag:
        for topic, t_ns, data in _messages():
            if not bag.has_topic(topic):
                msgdef = text if topic == topics.STATE else None
                bag.add_topic(topic, topics.TOPIC_TYPES[topic], msgdef=msgdef)
            bag.write(topic, data, t_ns)
    spy = BulkSpy(monkeypatch)
    assert_same_analysis(bag_dir)
    assert spy.rows.get(topics.STATE, 0) == 0


def test_the_recorders_odometry_definition_is_the_plain_layout() -> None:
    from quad_bag.msgdefs import message_definition

    text = message_definition("nav_msgs/msg/Odometry")
    assert bulk.odometry_layout(text.encode())


# --- a real recorded flight --------------------------------------------------------------------


@pytest.fixture(scope="module")
def well_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`quad run well` across real processes, recorded by the recorder."""
    bag = tmp_path_factory.mktemp("real") / "well"
    quad = Path(sys.executable).with_name("quad")
    proc = subprocess.run(
        [str(quad), "run", "well", "--json", "--bag", str(bag)],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["metrics_source"] == "bag"
    return bag


@pytest.mark.ros
@pytest.mark.slow
def test_a_recorded_well_flight_analyses_bit_for_bit_as_before(
    well_bag: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spy = BulkSpy(monkeypatch)
    run = assert_same_analysis(well_bag)
    counts = quad_bag.bag_info(well_bag).counts
    # every recorded state, command and wind sample went the bulk way
    assert spy.rows == {
        topics.STATE: counts[topics.STATE],
        topics.ACTUATOR_CMD: counts[topics.ACTUATOR_CMD],
        topics.WIND: counts[topics.WIND],
    }
    assert not any("could not be converted" in n for n in run.notes)
    assert run.trajectories and run.states.shape[0] > 1000
    # the metrics on whole arrays, on the flight's own commands at its own states
    series = analysis.derive_series(run, analysis.bag_vehicle(well_bag))
    assert_metrics_by_rows(run.command_stamp_s, run.rotor_speed_cmd_rad_s, series.cmd_states)
