"""``quad bench run``'s three speeds: the bare core loop and the campaign runner fly the same
stretch of the mission, each timed as a real-time factor."""

from __future__ import annotations

import math

import pytest

from quad_bringup.bench_run import loop_speeds


@pytest.mark.slow
def test_the_core_loop_and_the_runner_fly_the_same_stretch_as_real_time_factors() -> None:
    speeds = loop_speeds("vertical", "tuned", "realistic", repeats=1)
    assert set(speeds) == {"sim_time_s", "core_rtf", "runner_rtf"}
    assert 5.0 < speeds["sim_time_s"] < 60.0  # the vertical mission, flown to its arrival
    assert all(math.isfinite(v) and v > 0.0 for v in speeds.values())
