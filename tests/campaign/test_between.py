"""The runner's undecoded states between ticks: guards, and the flights they leave unchanged."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from quad_campaign import runner
from quad_campaign.between import (
    MAX_SPEED_MPS,
    round_trip_keeps_finite,
    undecoded,
)
from quad_campaign.plans import SharedPlan
from quad_lqr.gains import load_profile
from quad_msgs_py.admit import STATE_MAX_SPEED_MPS
from quad_msgs_py.encode import state_as_received
from quad_msgs_py.mission import MissionSpec
from quad_msgs_py.types import VehicleState
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.config import load_sim_config
from quad_sim.disturbances import load_presets


def test_what_the_readers_see_of_a_guarded_state_survives_the_round_trip() -> None:
    """Over many random states the guard admits: the decoded state has the same stamp and
    position, is finite, and is below the stream's speed limit exactly when the raw one is."""
    rng = np.random.default_rng(7)
    admitted = 0
    for _ in range(3000):
        state = VehicleState(
            float(rng.uniform(0.0, 600.0)),
            rng.normal(0.0, 500.0, 3),
            rng.normal(0.0, 1.0, 3) * rng.choice([1.0, 100.0, 180.0]),
            rng.uniform([-np.pi, -1.45, -20.0], [np.pi, 1.45, 20.0]),
            rng.normal(0.0, 5.0, 3),
        )
        if not round_trip_keeps_finite(state):
            continue
        admitted += 1
        decoded, short = state_as_received(state), undecoded(state)
        assert decoded.stamp_s == short.stamp_s
        np.testing.assert_array_equal(decoded.pos_w_m, short.pos_w_m)
        assert decoded.is_finite() and short.is_finite()
        assert float(np.linalg.norm(decoded.vel_w_mps)) < STATE_MAX_SPEED_MPS
    assert admitted > 1500


@pytest.mark.parametrize(
    ("field", "value"),
    [("vel_w_mps", [MAX_SPEED_MPS, 0.0, 0.0]), ("euler_rad", [0.0, 1.5, 0.0])],
)
def test_a_fast_or_steep_or_broken_state_takes_the_round_trip(field: str, value: Any) -> None:
    good = VehicleState.hover((1.0, 2.0, 3.0))
    assert round_trip_keeps_finite(good)
    fields = dict(pos_w_m=good.pos_w_m, vel_w_mps=good.vel_w_mps, euler_rad=good.euler_rad)
    fields[field] = np.asarray(value, dtype=float)
    assert not round_trip_keeps_finite(VehicleState(0.1, euler_rate_rad_s=np.zeros(3), **fields))
    fields[field] = np.full(3, np.nan)
    assert not round_trip_keeps_finite(VehicleState(0.1, euler_rate_rad_s=np.zeros(3), **fields))


@pytest.mark.slow
def test_the_shortcut_changes_no_state_command_or_metric(
    monkeypatch: pytest.MonkeyPatch,
    vehicle: VehicleParams,
    vertical: tuple[MissionSpec, SharedPlan],
) -> None:
    mission, plan = vertical
    kwargs: dict[str, Any] = dict(
        trajectory=plan.trajectory,
        received=plan.received,
        profile=load_profile("paper"),
        sim_config=load_presets().get("realistic").sim_config(load_sim_config()),
        seed=4,
    )
    short = runner.fly(vehicle, mission, **kwargs)
    monkeypatch.setattr(runner, "between_ticks", lambda *_a: False)
    full = runner.fly(vehicle, mission, **kwargs)
    ticks = np.isfinite(short.states[:, 3])
    assert 0 < ticks.sum() < ticks.size
    np.testing.assert_array_equal(short.stamps_s, full.stamps_s)
    np.testing.assert_array_equal(short.states[:, 0:3], full.states[:, 0:3])
    np.testing.assert_array_equal(short.states[ticks], full.states[ticks])
    np.testing.assert_array_equal(short.command_stamps_s, full.command_stamps_s)
    np.testing.assert_array_equal(short.commands, full.commands)
    assert (short.outcome, short.end_stamp_s, short.metrics) == (
        full.outcome,
        full.end_stamp_s,
        full.metrics,
    )
