"""A trajectory that takes over from the one being flown switches without a bump."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from quad_lqr.controller import TrackingController
from quad_lqr.gains import load_profile
from quad_msgs_py.types import ReferenceTrajectory, VehicleState
from quad_sim.config import load_sim_config
from quad_sim.core import Simulation
from tests.lqr.test_missions import VEHICLE, planned


def _rest(traj: ReferenceTrajectory, stamp_s: float) -> ReferenceTrajectory:
    """The same reference from ``stamp_s`` on, as a new trajectory starting there."""
    i = round((stamp_s - traj.start_stamp_s) / float(traj.t_s[1] - traj.t_s[0]))
    cut = {
        name: getattr(traj, name)[i:]
        for name in (
            "pos_w_m",
            "vel_w_mps",
            "acc_w_mps2",
            "euler_rad",
            "euler_rate_rad_s",
            "euler_acc_rad_s2",
        )
    }
    return replace(traj, start_stamp_s=stamp_s, t_s=traj.t_s[i:] - traj.t_s[i], **cut)


def _fly(switches: tuple[float, ...]) -> np.ndarray:
    mission, traj = planned("well")
    sim_cfg = replace(load_sim_config(), voltage_noise=False)
    ctrl = TrackingController(VEHICLE, load_profile("paper"))
    sim = Simulation(VEHICLE, sim_cfg, mission=mission, seed=0)
    ctrl.set_trajectory(traj)
    out = []
    for k in range(90):
        t = round(k * ctrl.dt_s, 9)
        if t in switches:
            ctrl.set_trajectory(_rest(traj, t))
        s = sim.state
        cmd = ctrl.step(VehicleState(t, s.pos_w_m, s.vel_w_mps, s.euler_rad, s.euler_rate_rad_s))
        out.append(s.as_vector())
        sim.advance(cmd.rotor_speed_cmd_rad_s, ctrl.dt_s)
    return np.array(out)


def test_switch_to_the_same_reference_changes_nothing() -> None:
    """The paper's gains barely correct attitude: a feedforward restarted on the reference
    (not continued from the held model) left an attitude offset that flew the well 87 m
    off. Continued, three switches to the same reference leave the flight as it was."""
    plain = _fly(())
    switched = _fly((1.4, 2.7, 4.0))
    np.testing.assert_allclose(switched, plain, atol=1e-6)
