"""The tracking law core: hold, trajectories, yaw, limits, mixing, lag lead, failsafe.

Closed loops fly the real sim core (quad_sim.core.Simulation) at the controller's rate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from quad_lqr.controller import TrackingController
from quad_lqr.feedforward import HeldModel, HoldFeedforward, NaiveFeedforward
from quad_lqr.gains import load_profile
from quad_lqr.law import tracking_error
from quad_lqr.mixing import MotorLagCompensator, RotorMixer
from quad_lqr.sampling import ReferenceSampler
from quad_msgs_py import attitude
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import load_vehicle
from quad_planner.flatness import rest_to_rest_reference
from quad_sim.core import Simulation, load_sim_config
from tests.lqr.flight import fly

VEHICLE = load_vehicle()
TUNED = load_profile("tuned")
CALM = load_sim_config().without_disturbances()

EPS = float(np.finfo(float).eps)


def _state(
    t: float, pos=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0)
) -> VehicleState:
    return VehicleState(
        t, np.array(pos, float), np.array(vel, float), np.array(euler, float), np.zeros(3)
    )


def test_first_state_is_held_with_hover_speeds() -> None:
    ctrl = TrackingController(VEHICLE, TUNED)
    assert ctrl.hold_target is None and ctrl.mode == "idle"
    cmd = ctrl.step(_state(0.0, pos=(1.0, 2.0, 3.0), euler=(0.0, 0.0, 0.5)))
    assert ctrl.hold_target is not None
    assert ctrl.hold_target.pos_w_m == (1.0, 2.0, 3.0) and ctrl.hold_target.yaw_rad == 0.5
    assert ctrl.hold_target.reason == "first_state" and ctrl.mode == "hold"
    np.testing.assert_allclose(
        cmd.rotor_speed_cmd_rad_s, VEHICLE.hover_rotor_speed_rad_s, rtol=1e-12
    )
    assert cmd.stamp_s == 0.0


def test_hold_position_in_the_sim_from_a_disturbed_start() -> None:
    ctrl = TrackingController(VEHICLE, TUNED)
    ctrl.step(_state(0.0, pos=(1.0, -1.0, 2.0)))  # hold target
    start = _state(0.1, pos=(1.3, -1.2, 2.1), euler=(0.1, -0.05, 0.2), vel=(0.2, 0.0, -0.1))
    sim = Simulation(VEHICLE, CALM, initial=start)
    flight = fly(ctrl, sim, 6.0)
    np.testing.assert_allclose(flight.states[-1, 0:3], [1.0, -1.0, 2.0], atol=0.01)
    assert abs(flight.states[-1, 8]) < 0.01  # yaw back to the held heading 0


def test_reference_sampler_interpolates_the_flat_trajectory() -> None:
    fine = rest_to_rest_reference([0, 0, 0], [4.0, -1.0, 2.0], 5.0, sample_dt_s=0.001)
    coarse = rest_to_rest_reference([0, 0, 0], [4.0, -1.0, 2.0], 5.0, sample_dt_s=0.05)
    states, inputs = ReferenceSampler(coarse).sample(fine.t_s)
    np.testing.assert_allclose(states, fine.states, atol=2e-5)
    np.testing.assert_allclose(inputs, fine.inputs, atol=5e-3)
    # Held at the ends; the scalar per-tick path agrees with the vectorised one.
    sampler = ReferenceSampler(coarse)
    end_state, _ = sampler.at(99.0)
    np.testing.assert_allclose(end_state, coarse.states[-1])
    # Two orders of operations for the same cubic Hermite (Python floats against numpy
    # rows): they agree to a few dozen roundings of numbers no larger than the trajectory's.
    scale = float(np.abs(coarse.states).max() + np.abs(coarse.inputs).max())
    for t in (-1.0, 0.0, 0.013, 2.5, 3.333, 4.99, 5.0):
        x_one, u_one = sampler.at(t)
        x_vec, u_vec = sampler.sample([t])
        np.testing.assert_allclose(x_one, x_vec[0], rtol=0, atol=32 * EPS * scale)
        np.testing.assert_allclose(u_one, u_vec[0], rtol=0, atol=32 * EPS * scale)


def test_hold_feedforward_is_an_exact_held_trajectory_near_the_reference() -> None:
    traj = rest_to_rest_reference([0, 0, 0], [6.0, 0.0, 0.0], 15.0, start_stamp_s=0.1)
    ctrl = TrackingController(VEHICLE, TUNED)
    ff = HoldFeedforward(traj, VEHICLE, 0.1, ctrl.K_nominal)
    model = HeldModel(VEHICLE)
    for k in range(ff.num_intervals):
        np.testing.assert_allclose(
            ff.states[k + 1], model.step(ff.states[k], ff.inputs[k], 0.1), atol=1e-12
        )
    dev = np.abs(ff.states - ff.reference_states).max(axis=0)
    assert dev[0] < 0.05 and dev[7] < 0.03  # the tilt that carries the rotor drag
    assert ff.t0_s == pytest.approx(0.1) and ff.stamps_s[-1] >= traj.end_stamp_s - 1e-9
    # Inside a hold the held command is returned and the state interpolated.
    x_mid, u_mid = ff.at(0.1 + 5.05)
    np.testing.assert_array_equal(u_mid, ff.inputs[50])
    assert ff.states[50, 0] < x_mid[0] < ff.states[51, 0]
    naive = NaiveFeedforward(traj)
    x_n, u_n = naive.at(3.0)
    x_r, u_r = ReferenceSampler(traj).at(2.9)
    np.testing.assert_array_equal(x_n, x_r)
    np.testing.assert_array_equal(u_n, u_r)


def test_trajectory_starts_at_its_stamp_and_ends_in_a_hold() -> None:
    traj = rest_to_rest_reference([0, 0, 0], [0.0, 0.0, 1.0], 2.0, start_stamp_s=0.5)
    with_traj = TrackingController(VEHICLE, TUNED)
    without = TrackingController(VEHICLE, TUNED)
    with_traj.step(_state(0.0))
    without.step(_state(0.0))
    with_traj.set_trajectory(traj)
    for k in range(1, 5):  # before the start: nothing changes
        s = _state(0.1 * k)
        np.testing.assert_array_equal(
            with_traj.step(s).rotor_speed_cmd_rad_s, without.step(s).rotor_speed_cmd_rad_s
        )
        assert with_traj.mode == "hold"
    with_traj.step(_state(0.5))
    assert with_traj.mode == "track" and with_traj.active_feedforward is not None
    sim = Simulation(VEHICLE, CALM, initial=_state(0.6))
    fly(with_traj, sim, 3.0)
    assert with_traj.mode == "hold" and with_traj.hold_target is not None
    assert with_traj.hold_target.reason == "trajectory_end"
    assert with_traj.hold_target.pos_w_m == pytest.approx((0.0, 0.0, 1.0))
    np.testing.assert_allclose(sim.state.pos_w_m, [0.0, 0.0, 1.0], atol=0.01)


def test_yaw_error_is_wrapped_and_errors_use_the_heading_frame() -> None:
    x = np.zeros(12)
    x_ref = np.zeros(12)
    x[8], x_ref[8] = -math.pi + 0.05, math.pi - 0.05
    assert tracking_error(x, x_ref)[8] == pytest.approx(0.1)
    # Heading 90 deg: a world +x position error is a -y error in the heading frame.
    x = np.zeros(12)
    x_ref = np.zeros(12)
    x[0], x[8], x_ref[8] = 1.0, math.pi / 2, math.pi / 2
    e = tracking_error(x, x_ref)
    np.testing.assert_allclose(e[0:2], [0.0, -1.0], atol=1e-12)


def test_heading_90_deg_flight_converges() -> None:
    """At psi = 90 deg the hover gain (designed at psi = 0) still brings the vehicle back."""
    ctrl = TrackingController(VEHICLE, TUNED)
    ctrl.step(_state(0.0, euler=(0.0, 0.0, math.pi / 2)))
    sim = Simulation(
        VEHICLE, CALM, initial=_state(0.1, pos=(0.4, -0.3, 0.0), euler=(0, 0, math.pi / 2))
    )
    flight = fly(ctrl, sim, 6.0)
    np.testing.assert_allclose(flight.states[-1, 0:3], 0.0, atol=0.01)
    assert np.abs(flight.states[:, 0:2]).max() < 0.5  # no wrong-way excursion


def test_mixer_inverts_eqs_6_9_and_14() -> None:
    mixer = RotorMixer(VEHICLE)
    euler, rate = np.array([0.1, -0.2, 0.3]), np.array([0.5, -0.4, 0.2])
    u = np.array([10.5, 3.0, -2.0, 0.5])
    w = mixer.rotor_speeds(u, euler, rate)
    wrench = VEHICLE.mixer @ (w * w)
    assert wrench[0] == pytest.approx(VEHICLE.mass_kg * u[0], rel=1e-12)
    omega = attitude.body_rates_from_euler_rates(euler, rate)
    omega_dot = np.linalg.solve(
        VEHICLE.inertia_kg_m2, wrench[1:] - np.cross(omega, VEHICLE.inertia_kg_m2 @ omega)
    )
    np.testing.assert_allclose(
        attitude.euler_acc_from_body_acc(euler, rate, omega_dot), u[1:], rtol=1e-9, atol=1e-9
    )


def test_mixer_saturation_gives_up_yaw_first() -> None:
    mixer = RotorMixer(VEHICLE)
    thrust = VEHICLE.mass_kg * 9.81
    tau = np.array([2e-4, 0.0, 2e-2])  # an impossible yaw torque with a feasible roll torque
    w2 = mixer.squared_speeds(thrust, tau)
    wrench = VEHICLE.mixer @ w2
    assert np.all(w2 <= VEHICLE.rotor_speed_max_rad_s**2 + 1e-6) and np.all(w2 >= 0)
    assert wrench[0] == pytest.approx(thrust, rel=1e-9)
    assert wrench[1] == pytest.approx(2e-4, rel=1e-9)
    assert 0 < wrench[3] < 2e-2


def test_lag_lead_gives_the_desired_mean_squared_rotor_speed() -> None:
    """Exact first-order motor over a hold: the mean of w^2 (thrust and torques are linear
    in it) is the one asked for; without the lead it falls short."""
    tau, dt = VEHICLE.motor_time_constant_s, 0.1
    t = np.linspace(0.0, dt, 20001)

    def mean_sq(w0: float, c: float) -> float:
        w = c + (w0 - c) * np.exp(-t / tau)
        return float(np.trapezoid(w * w, t) / dt)

    comp = MotorLagCompensator(VEHICLE)
    plain = MotorLagCompensator(VEHICLE, enabled=False)
    w = 1500.0
    comp.command(0.0, np.full(4, w), dt)  # first command: rotors assumed there
    plain.command(0.0, np.full(4, w), dt)
    for k, w_des in enumerate((1550.0, 1480.0, 1600.0), start=1):
        c = float(comp.command(k * dt, np.full(4, w_des), dt)[0])
        assert mean_sq(w, c) == pytest.approx(w_des**2, rel=1e-6)
        assert comp.last_mean_sq is not None
        assert comp.last_mean_sq[0] == pytest.approx(w_des**2, rel=1e-9)
        c_plain = float(plain.command(k * dt, np.full(4, w_des), dt)[0])
        assert c_plain == w_des
        w = c + (w - c) * math.exp(-dt / tau)
    assert abs(mean_sq(1500.0, 1550.0) - 1550.0**2) > 0.01 * 1550.0**2  # lag: ~1.6 % short


def test_failsafe_levels_and_descends_blind() -> None:
    """No state reaches the controller after t = 0.2: the dead-reckoned failsafe commands
    alone bring the tilted, moving vehicle level and into a slow descent."""
    ctrl = TrackingController(VEHICLE, TUNED)
    tilted = _state(0.0, euler=(0.25, -0.2, 0.0), vel=(0.3, -0.2, 0.0))
    sim = Simulation(VEHICLE, CALM, initial=tilted)
    for k in range(3):
        s = sim.state
        cmd = ctrl.step(
            VehicleState(0.1 * k, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s)
        )
        sim.advance(cmd.rotor_speed_cmd_rad_s, 0.1)
    for k in range(3, 33):
        cmd = ctrl.failsafe_step(0.1 * k)
        assert ctrl.mode == "failsafe"
        sim.advance(cmd.rotor_speed_cmd_rad_s, 0.1)
    s = sim.state
    assert np.abs(s.euler_rad[:2]).max() < math.radians(3.0)
    # The integrator (held in the failsafe) keeps adding the thrust it had found, taken for
    # a thrust offset of the plant; this plant has none, so the descent differs by that
    # thrust over the 3 s blind (quad_lqr/integral.py).
    held_thrust_mps2 = ctrl.integrator.thrust_term()[0]
    expected = -TUNED.failsafe_descent_mps + held_thrust_mps2 * 3.0
    assert s.vel_w_mps[2] == pytest.approx(expected, abs=0.05)
    # Horizontal speed is not measured blind; it must at least not grow (drag damps it).
    assert np.linalg.norm(s.vel_w_mps[:2]) < np.hypot(0.3, 0.2)
    # A non-finite state is answered by the failsafe too; a good one recovers, no jump.
    nan = VehicleState(3.3, np.full(3, np.nan), np.zeros(3), np.zeros(3), np.zeros(3))
    last = ctrl.step(nan)
    assert ctrl.mode == "failsafe"
    back = ctrl.step(VehicleState(3.4, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s))
    assert ctrl.mode == "hold"
    assert np.abs(back.rotor_speed_cmd_rad_s - last.rotor_speed_cmd_rad_s).max() < 60.0


def test_switch_to_an_offset_trajectory_is_bumpless() -> None:
    """A new trajectory starting 0.3 m away from the current reference: with the bumpless
    transfer the command moves no more than a normal tick; without it, it jumps."""
    from dataclasses import replace

    def steps(blend_s: float) -> tuple[float, float]:
        ctrl = TrackingController(VEHICLE, replace(TUNED, switch_blend_s=blend_s))
        sim = Simulation(VEHICLE, CALM)
        a = rest_to_rest_reference([0, 0, 0], [2.0, 0, 0], 4.0, start_stamp_s=0.0)
        b = rest_to_rest_reference([0.3, 0.3, 0.0], [0.3, 0.3, 0.0], 2.0, start_stamp_s=1.0)
        ctrl.set_trajectory(a)
        ctrl.set_trajectory(b)  # scheduled: replaces a at t = 1.0
        flight = fly(ctrl, sim, 3.0)
        d = np.abs(np.diff(flight.commands, axis=0)).max(axis=1)
        return float(d[9]), float(np.delete(d, 9)[:9].max())  # step into t = 1.0; before

    jump_blend, before_blend = steps(0.3)
    jump_raw, _ = steps(0.0)
    assert jump_raw > 5.0 * jump_blend
    assert jump_blend < before_blend + 10.0


def test_late_trajectory_while_holding_starts_at_the_next_tick() -> None:
    """A plan that arrives after its start (the sim resumed before the plan reached the
    LQR) is flown from the next tick instead of being joined part-way."""
    ctrl = TrackingController(VEHICLE, TUNED)
    for k in range(6):
        ctrl.step(_state(0.1 * k))
    late = rest_to_rest_reference([0, 0, 0], [1.0, 0, 0], 3.0, start_stamp_s=0.1)
    assert ctrl.set_trajectory(late) == pytest.approx(0.5)
    ff = ctrl._pending[0][0]
    assert ff.start_stamp_s == pytest.approx(0.6) and ff.end_stamp_s == pytest.approx(3.6)
    ctrl.step(_state(0.6))
    assert ctrl.mode == "track"
    # While tracking, a late replacement keeps its times (it continues that flight).
    again = rest_to_rest_reference([0, 0, 0], [1.0, 0, 0], 3.0, start_stamp_s=0.5)
    assert ctrl.set_trajectory(again) == 0.0
    assert ctrl._pending[-1][0].start_stamp_s == pytest.approx(0.5)


def test_failsafe_after_a_clock_jump_answers_at_once() -> None:
    """A failsafe tick 1e9 s after the last state (a foreign /clock publisher) is one bounded
    prediction, not 1e11 model substeps: it returns a finite command immediately."""
    import time

    ctrl = TrackingController(VEHICLE, TUNED)
    ctrl.step(_state(0.0))
    started = time.perf_counter()
    cmd = ctrl.failsafe_step(1e9)
    assert time.perf_counter() - started < 1.0  # unbounded, this took hours
    assert np.all(np.isfinite(cmd.rotor_speed_cmd_rad_s)) and ctrl.mode == "failsafe"


def test_a_restarted_controller_joins_the_latched_plan_part_way() -> None:
    """A plan received late while holding is shifted only if the vehicle waits at its start.
    A restarted LQR gets the latched plan mid-flight, with the vehicle already part-way
    along it: it joins at the current time instead of flying the mission again."""
    traj = rest_to_rest_reference(np.zeros(3), np.array([0.0, 0.0, 5.0]), 7.0)
    waiting = TrackingController(VEHICLE, TUNED)
    waiting.step(_state(2.0))  # at the start, 2 s after the plan began: shifted
    assert waiting.set_trajectory(traj) == pytest.approx(2.1)
    restarted = TrackingController(VEHICLE, TUNED)
    mid = traj.pos_w_m[np.searchsorted(traj.t_s, 2.0)]
    restarted.step(_state(2.0, pos=tuple(mid)))  # where the plan is at t = 2 s: joined
    assert restarted.set_trajectory(traj) == 0.0
