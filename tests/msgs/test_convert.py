"""Round trips of every record <-> standard ROS message conversion (property-based)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from quad_msgs_py import attitude, convert, topics
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, StatusEvent, VehicleState

finite = st.floats(-100.0, 100.0)
vec3 = st.tuples(finite, finite, finite).map(np.array)
angle = st.floats(-np.pi + 1e-6, np.pi - 1e-6)
euler = st.tuples(angle, st.floats(-1.3, 1.3), angle).map(np.array)
rates = st.tuples(*[st.floats(-10.0, 10.0)] * 3).map(np.array)
stamps = st.floats(0.0, 1e6)


def _wire(msg: object) -> object:
    """Through CDR and back, as over DDS."""
    return deserialize_message(serialize_message(msg), type(msg))


@given(stamps, vec3, vec3, euler, rates)
def test_state_round_trip(
    stamp: float, pos: np.ndarray, vel: np.ndarray, eul: np.ndarray, eta_dot: np.ndarray
) -> None:
    state = VehicleState(stamp, pos, vel, eul, eta_dot)
    msg = convert.state_to_msg(state)
    back = convert.state_from_msg(_wire(msg))
    np.testing.assert_allclose(back.as_vector(), state.as_vector(), atol=1e-9, rtol=1e-9)
    assert abs(back.stamp_s - stamp) < 1e-9 * max(1.0, stamp) + 1e-9


def test_odometry_twist_is_in_body_frame() -> None:
    # REP 105/147: yawed 90 deg and flying north (+y world) is forward (+x body)
    state = VehicleState(
        0.0,
        np.zeros(3),
        np.array([0.0, 2.0, 0.0]),
        np.array([0.0, 0.0, np.pi / 2]),
        np.array([0.0, 0.0, 0.5]),
    )
    msg = convert.state_to_msg(state)
    assert msg.header.frame_id == topics.WORLD_FRAME and msg.child_frame_id == topics.BODY_FRAME
    assert abs(msg.twist.twist.linear.x - 2.0) < 1e-12 and abs(msg.twist.twist.linear.y) < 1e-12
    assert abs(msg.twist.twist.angular.z - 0.5) < 1e-12


@settings(max_examples=30, deadline=None)
@given(
    stamps,
    st.integers(2, 20),
    st.floats(-np.pi + 0.01, np.pi - 0.01),
    st.floats(-2.0, 2.0),
)
def test_trajectory_round_trip(start: float, n: int, yaw0: float, yaw_rate: float) -> None:
    t = 0.1 * np.arange(n)  # samples close enough that yaw steps are below pi (unwrap)
    rng = np.random.default_rng(n)
    eul = np.column_stack(
        [0.4 * np.sin(t), -0.3 * np.cos(t), yaw0 + yaw_rate * t]
    )  # yaw may pass +-pi
    traj = ReferenceTrajectory(
        start_stamp_s=start,
        t_s=t,
        pos_w_m=rng.normal(size=(n, 3)),
        vel_w_mps=rng.normal(size=(n, 3)),
        acc_w_mps2=rng.normal(size=(n, 3)),
        euler_rad=eul,
        euler_rate_rad_s=rng.normal(size=(n, 3)),
        euler_acc_rad_s2=rng.normal(size=(n, 3)),
    )
    back = convert.trajectory_from_msg(_wire(convert.trajectory_to_msg(traj)))
    assert abs(back.start_stamp_s - start) < 1e-9 * max(1.0, start) + 1e-9
    np.testing.assert_allclose(back.t_s, t, atol=1e-9)
    for name in ("pos_w_m", "vel_w_mps", "acc_w_mps2", "euler_rate_rad_s", "euler_acc_rad_s2"):
        np.testing.assert_allclose(
            getattr(back, name), getattr(traj, name), atol=1e-8, err_msg=name
        )
    # yaw comes back unwrapped relative to the first sample, which is wrapped to (-pi, pi]
    np.testing.assert_allclose(back.euler_rad[:, :2], eul[:, :2], atol=1e-9)
    np.testing.assert_allclose(
        attitude.wrap_angle(back.euler_rad[:, 2] - eul[:, 2]), np.zeros(n), atol=1e-9
    )
    np.testing.assert_allclose(np.diff(back.euler_rad[:, 2]), np.diff(eul[:, 2]), atol=1e-9)
    np.testing.assert_allclose(back.inputs, traj.inputs, atol=1e-8)


@given(stamps, st.tuples(*[st.floats(0.0, 3000.0)] * 4).map(np.array))
def test_command_round_trip(stamp: float, speeds: np.ndarray) -> None:
    cmd = ActuatorCommand(stamp, speeds)
    msg = _wire(convert.command_to_msg(cmd))
    assert list(msg.name) == list(topics.ROTOR_NAMES)
    back = convert.command_from_msg(msg)
    np.testing.assert_array_equal(back.rotor_speed_cmd_rad_s, speeds)
    assert abs(back.stamp_s - stamp) < 1e-9 * max(1.0, stamp) + 1e-9


def test_command_from_msg_rejects_wrong_layout() -> None:
    msg = convert.command_to_msg(ActuatorCommand(0.0, np.ones(4)))
    msg.name = ["a", "b", "c", "d"]
    try:
        convert.command_from_msg(msg)
    except ValueError as exc:
        assert "rotor_1_front" in str(exc)
    else:
        raise AssertionError("a command with unknown rotor names was accepted")


@given(stamps)
def test_clock_and_time_round_trip(stamp: float) -> None:
    back = convert.clock_from_msg(_wire(convert.clock_to_msg(stamp)))
    assert abs(back - stamp) <= 0.5e-9 * max(1.0, stamp) + 1e-9


@given(
    st.sampled_from(
        ["accepted", "rejected", "planned", "failed", "reached", "collision", "failsafe"]
    ),
    st.text(max_size=20),
    st.dictionaries(st.sampled_from(["cost", "iterations", "solve_time_s"]), st.floats(-1e6, 1e6)),
)
def test_status_round_trip(event: str, mission: str, metrics: dict[str, float]) -> None:
    status = StatusEvent(
        event, mission, stamp_s=1.5, source="planner", reason="why", metrics=metrics
    )
    back = convert.status_from_msg(_wire(convert.status_to_msg(status)))
    assert back == status


def test_status_json_has_no_nan() -> None:
    text = StatusEvent(
        "planned", "well", metrics={"cost": float("nan"), "v": np.array([1.0, np.inf])}
    ).to_json()
    assert "NaN" not in text and "Infinity" not in text
    assert StatusEvent.from_json(text).metrics == {"cost": None, "v": [1.0, None]}


def test_qos_contract() -> None:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    traj = convert.TOPIC_QOS[topics.TRAJECTORY]
    assert traj.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert traj.reliability == ReliabilityPolicy.RELIABLE
    assert set(convert.TOPIC_QOS) == set(topics.TOPIC_TYPES)
