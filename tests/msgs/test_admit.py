"""The input handlers of the nodes on hostile messages (property-based, real ROS messages).

Each handler the node callbacks run -- state admission (LQR, planner), trajectory admission
(LQR), command admission (sim), status decoding (every node) -- either returns a record that
is safe to act on or refuses with a reason (``ValueError``/``QuadError``, which the guard
reports as ``rejected``). Any other exception would be a bug: the guard would still catch
it, but as an ``error``.
"""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Transform, Twist
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from quad_msgs_py import convert, topics
from quad_msgs_py.admit import (
    MAX_COMMAND_TICKS_AHEAD,
    MAX_TRAJECTORY_POINTS,
    RESYNC_SPAN_S,
    STATE_FUTURE_TOLERANCE_S,
    StateStream,
    admit_state,
    admitted_command,
    admitted_trajectory,
)
from quad_msgs_py.errors import QuadError
from quad_msgs_py.guard import InputError
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, VehicleState
from quad_msgs_py.vehicle import load_vehicle
from tests.tiers import examples

REFUSALS = (ValueError, QuadError)
EXAMPLES = examples(600)

# Floats as hostile publishers send them: normal, huge, tiny, NaN, +-inf.
wild = st.one_of(
    st.floats(-10.0, 10.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf]),
)
secs = st.integers(-(2**31), 2**31 - 1)
nanos = st.integers(0, 2**32 - 1)


def _time(sec: int, nsec: int) -> Time:
    return Time(sec=sec, nanosec=nsec)


def _set_vec(vec: Any, values: tuple[float, float, float]) -> None:
    vec.x, vec.y, vec.z = values


vec3 = st.tuples(wild, wild, wild)
quat = st.tuples(wild, wild, wild, wild)


@st.composite
def odometries(draw: st.DrawFn) -> Odometry:
    msg = Odometry()
    msg.header.stamp = _time(draw(st.integers(0, 2**31 - 1)), draw(st.integers(0, 999_999_999)))
    msg.header.frame_id = draw(st.sampled_from(["world", "", "map", "x" * 300]))
    _set_vec(msg.pose.pose.position, draw(vec3))
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = draw(quat)
    _set_vec(msg.twist.twist.linear, draw(vec3))
    _set_vec(msg.twist.twist.angular, draw(vec3))
    return msg


@st.composite
def trajectories(draw: st.DrawFn) -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = _time(draw(st.integers(0, 2**31 - 1)), draw(st.integers(0, 999_999_999)))
    msg.joint_names = draw(st.sampled_from([["base_link"], [], ["a", "b"]]))
    for _ in range(draw(st.integers(0, 6))):
        point = MultiDOFJointTrajectoryPoint()
        point.time_from_start = Duration(sec=draw(secs), nanosec=draw(st.integers(0, 999_999_999)))
        for attr in ("transforms", "velocities", "accelerations"):
            count = draw(st.integers(0, 2))
            items = []
            for _ in range(count):
                if attr == "transforms":
                    item = Transform()
                    _set_vec(item.translation, draw(vec3))
                    q = item.rotation
                    q.x, q.y, q.z, q.w = draw(quat)
                else:
                    item = Twist()
                    _set_vec(item.linear, draw(vec3))
                    _set_vec(item.angular, draw(vec3))
                items.append(item)
            setattr(point, attr, items)
        msg.points.append(point)
    return msg


@st.composite
def joint_states(draw: st.DrawFn) -> JointState:
    msg = JointState()
    msg.header.stamp = _time(draw(st.integers(0, 2**31 - 1)), draw(st.integers(0, 999_999_999)))
    msg.name = draw(
        st.one_of(
            st.just(list(topics.ROTOR_NAMES)),
            st.lists(st.sampled_from([*topics.ROTOR_NAMES, "", "rotor_5"]), max_size=6),
        )
    )
    msg.velocity = draw(st.lists(wild, max_size=6))
    return msg


@settings(max_examples=EXAMPLES, deadline=None)
@given(odometries(), st.one_of(st.none(), st.floats(0.0, 1e4)), st.floats(0.0, 1e4))
def test_states_are_admitted_or_refused(msg: Odometry, newest: float | None, now: float) -> None:
    try:
        state = convert.state_from_msg(msg)
    except REFUSALS:
        return  # the LQR treats an undecodable pose as a non-finite state: its failsafe
    try:
        admit_state(state, newest, now)
    except REFUSALS:
        return
    if newest is not None:
        assert state.stamp_s >= newest - 1e-9
    if now > 0.0:
        assert state.stamp_s <= now + STATE_FUTURE_TOLERANCE_S


@settings(max_examples=EXAMPLES, deadline=None)
@given(trajectories(), st.floats(0.0, 1e4))
def test_trajectories_are_admitted_or_refused(msg: MultiDOFJointTrajectory, now: float) -> None:
    try:
        traj = admitted_trajectory(msg, now)
    except REFUSALS:
        return
    assert isinstance(traj, ReferenceTrajectory)
    assert np.all(np.isfinite(traj.states())) and np.all(np.diff(traj.t_s) > 0)
    assert traj.duration_s <= 600.0 and traj.start_stamp_s <= now + 600.0


@settings(max_examples=EXAMPLES, deadline=None)
@given(joint_states())
def test_commands_are_admitted_or_refused(msg: JointState) -> None:
    w_max = load_vehicle().rotor_speed_max_rad_s
    try:
        cmd = admitted_command(msg, w_max)
    except REFUSALS:
        return
    speeds = cmd.rotor_speed_cmd_rad_s
    assert list(msg.name) == list(topics.ROTOR_NAMES)
    assert np.all(np.isfinite(speeds)) and np.all((speeds >= 0) & (speeds <= w_max))


@settings(max_examples=EXAMPLES, deadline=None)
@given(
    st.one_of(
        st.text(max_size=200),
        st.sampled_from(["[" * 5000 + "]" * 5000, '{"event": "x"}', '{"event": []}', "null"]),
        st.builds(lambda n: "[" * n, st.integers(0, 100_000)),
    )
)
def test_status_text_is_decoded_or_refused(text: str) -> None:
    try:
        convert.status_from_msg(String(data=text))
    except REFUSALS:
        return


def test_an_oversized_trajectory_is_refused_before_decoding() -> None:
    class Huge:  # stands for a 10-million-point message without building one
        points = range(10_000_000)

    with pytest.raises(InputError, match=f"2..{MAX_TRAJECTORY_POINTS} points"):
        admitted_trajectory(Huge(), 0.0)


def test_trajectory_decisions_name_field_expected_and_got() -> None:
    t = np.linspace(0.0, 1.0, 5)
    zeros = np.zeros((5, 3))
    good = ReferenceTrajectory(10.0, t, zeros, zeros, zeros, zeros, zeros, zeros)
    assert admitted_trajectory(convert.trajectory_to_msg(good), 10.5).num_samples == 5
    bad_pos = zeros.copy()
    bad_pos[3, 1] = math.nan
    nan_traj = ReferenceTrajectory(10.0, t, bad_pos, zeros, zeros, zeros, zeros, zeros)
    with pytest.raises(InputError, match=r"points\[3\]\.position: expected finite"):
        admitted_trajectory(convert.trajectory_to_msg(nan_traj), 10.5)
    far = ReferenceTrajectory(1000.0, t, zeros, zeros, zeros, zeros, zeros, zeros)
    with pytest.raises(InputError, match="at most 600 s ahead"):
        admitted_trajectory(convert.trajectory_to_msg(far), 0.0)
    # One that is over already is a hold at its end point (what a restarted LQR needs from
    # the latched plan), not a refusal.
    assert admitted_trajectory(convert.trajectory_to_msg(good), 100.0).end_stamp_s == 11.0
    long_t = np.linspace(0.0, 700.0, 5)
    long_traj = ReferenceTrajectory(10.0, long_t, zeros, zeros, zeros, zeros, zeros, zeros)
    with pytest.raises(InputError, match="duration: expected at most 600 s"):
        admitted_trajectory(convert.trajectory_to_msg(long_traj), 10.0)


def test_state_decisions() -> None:
    state = VehicleState.hover()
    admit_state(state, None, 0.0)
    later = VehicleState(5.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    admit_state(later, 4.9, 5.0)
    admit_state(later, 5.0, 5.0)  # the lockstep sim re-sends a tick's state: same stamp is fine
    with pytest.raises(InputError, match=r"expected >= 6.000000 s \(the newest state\)"):
        admit_state(later, 6.0, 6.0)
    with pytest.raises(InputError, match="at most 1 s ahead of the clock"):
        admit_state(later, None, 3.0)
    admit_state(later, None, 0.0)  # no clock yet (a restarted node): nothing to measure against


def test_command_decisions() -> None:
    w_max = load_vehicle().rotor_speed_max_rad_s
    msg = convert.command_to_msg(ActuatorCommand(0.1, np.full(4, 1500.0)))
    assert admitted_command(msg, w_max).stamp_s == pytest.approx(0.1)
    msg.velocity = [1500.0, -1.0, 1500.0, 1500.0]
    with pytest.raises(InputError, match="4 finite rotor speeds in"):
        admitted_command(msg, w_max)
    msg.velocity = [1500.0] * 3
    with pytest.raises(ValueError, match="with 4 velocities"):
        admitted_command(msg, w_max)
    assert MAX_COMMAND_TICKS_AHEAD >= 10


def _at(stamp: float) -> VehicleState:
    return VehicleState(stamp, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))


def test_a_gap_in_the_stream_is_not_refused() -> None:
    # a reader that fell behind a burst lost samples: the next state is seconds later
    admit_state(_at(7.6), 1.96, 7.6)


def test_a_forged_first_state_cannot_lock_the_genuine_stream_out() -> None:
    stream = StateStream()
    stream.admit(_at(1e9), 0.0)  # forged, and first: nothing to measure it against
    refused = 0
    t = 3.0
    while stream.resynced is None:
        try:
            stream.admit(_at(t), 0.0)
        except InputError:
            refused += 1
        t += 0.02  # the sim's 50 Hz stream
    assert stream.resynced == (1e9, pytest.approx(t - 0.02))
    assert refused == round(RESYNC_SPAN_S / 0.02)  # 0.5 s of the genuine stream
    stream.admit(_at(t), 0.0)
    assert stream.resynced is None and stream.newest_s == t


@settings(max_examples=EXAMPLES, deadline=None)
@given(st.lists(st.floats(0.0, 1e9), min_size=1, max_size=5), st.integers(0, 4))
def test_lone_forged_states_never_take_over(forged: list[float], where: int) -> None:
    """Forged states dropped into a genuine 50 Hz stream, one at a time (not a stream of
    their own), may be accepted only where they are plausible, and the genuine stream is
    followed again within RESYNC_SPAN_S."""
    genuine = [10.0 + 0.02 * k for k in range(100)]
    stream = StateStream()
    followed = []
    for k, t in enumerate(genuine):
        if k % 20 == where and forged:
            with contextlib.suppress(InputError):
                stream.admit(_at(forged.pop()), 10.0 + 0.02 * k)
        try:
            stream.admit(_at(t), t)
            followed.append(t)
        except InputError:
            pass
    # The last RESYNC_SPAN_S of the genuine stream is followed whatever was forged.
    assert followed and followed[-1] == genuine[-1]


def test_a_state_that_jumps_further_than_any_flight_is_refused() -> None:
    stream = StateStream()
    stream.admit(_at(1.0), 1.0)
    far = VehicleState(1.02, np.array([1e3, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match=r"state\.position: expected within 7 m"):
        stream.admit(far, 1.02)
    fast = VehicleState(1.02, np.zeros(3), np.array([0.0, 0.0, -1e4]), np.zeros(3), np.zeros(3))
    with pytest.raises(InputError, match=r"state\.velocity: expected at most 300 m/s"):
        stream.admit(fast, 1.02)
    broken = VehicleState(1.02, np.full(3, np.nan), np.zeros(3), np.zeros(3), np.zeros(3))
    stream.admit(broken, 1.02)  # a broken estimate goes through: the failsafe answers it
    stream.admit(_at(1.04), 1.04)


def test_a_lone_state_far_ahead_of_the_clock_gives_way_to_the_stream_at_the_clock() -> None:
    """One forged state stamped 0.9 s ahead (within the future tolerance) is accepted, but
    the genuine stream at the clock takes over again with its very next state: waiting half
    a second for it to re-form would starve the controller into its failsafe."""
    stream = StateStream()
    for k in range(10):
        stream.admit(_at(10.0 + 0.02 * k), 10.0 + 0.02 * k)
    now = 10.18
    stream.admit(_at(now + 0.9), now)  # forged: plausible position, stamp from the future
    stream.admit(_at(now + 0.02), now + 0.02)
    assert stream.resynced == (pytest.approx(now + 0.9), pytest.approx(now + 0.02))
    assert stream.newest_s == pytest.approx(now + 0.02)
    # A state only a little ahead (delivery skew between /clock and the state) is no reason:
    # an older state than it is still refused.
    stream.admit(_at(now + 0.2), now + 0.04)
    with pytest.raises(InputError, match=r"state\.stamp: expected >="):
        stream.admit(_at(now + 0.06), now + 0.06)
