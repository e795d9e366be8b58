"""The design search's cost (quad_lqr/design_search.py): it accepts `tuned` at its noise price
and penalises the lead design most for the lighter frame that tumbled with it."""

from __future__ import annotations

import numpy as np
import pytest

from quad_lqr.design_search import Constraints, design_cost, profile_of
from quad_lqr.gains import design_gains, load_profile
from quad_msgs_py.vehicle import load_vehicle

VEHICLE = load_vehicle()
TUNED = load_profile("tuned")
#: `tuned`'s own numbers, in the search's order, and the lead design's
TUNED_NUMBERS = (0.05, 0.3, 0.1, 0.25, 15.0, 0.08, 1.0)
LEAD_NUMBERS = (0.045, 0.24, 0.055, 0.4, 12.0, 0.095, 1.4)


def test_the_numbers_are_tuneds_weights() -> None:
    again = profile_of(TUNED_NUMBERS, TUNED)
    np.testing.assert_allclose(again.q_diag, TUNED.q_diag, rtol=1e-12)
    np.testing.assert_allclose(again.r_diag, TUNED.r_diag, rtol=1e-12)
    np.testing.assert_allclose(again.integral_q_diag, TUNED.integral_q_diag, rtol=1e-12)
    np.testing.assert_allclose(design_gains(again).K, design_gains(TUNED).K, rtol=1e-12)


def test_tuned_meets_every_constraint_at_its_noise_price() -> None:
    """No penalty: the cost is its noise RMS, 64.9 mm, in units of 47 mm."""
    assert design_cost(TUNED_NUMBERS, VEHICLE, TUNED) == pytest.approx(64.9 / 47.0, abs=0.005)


def test_the_lead_design_is_penalised_most_for_the_lighter_frame() -> None:
    """46.4 mm of noise; motors at 0.75x the lag at radius 0.9986 (the search's 0.979 before
    its numbers were rounded for the config: 100 per unit over 0.98), and a 0.7x-inertia
    frame at 1.305, the penalty that decides."""
    noise = 46.4 / 47.0
    fast = 100.0 * (0.9986 - 0.98)
    without = Constraints(min_inertia_scale=1.0)
    assert design_cost(LEAD_NUMBERS, VEHICLE, TUNED, without) == pytest.approx(
        noise + fast, abs=0.01
    )
    assert design_cost(LEAD_NUMBERS, VEHICLE, TUNED) == pytest.approx(
        noise + fast + 100.0 * (1.3049 - 0.98), abs=0.01
    )


def test_outside_the_leads_range_or_unstable_costs_the_most() -> None:
    assert design_cost((*TUNED_NUMBERS[:6], 2.0), VEHICLE, TUNED) == 10.0
    unstable = (0.05, 0.3, 0.1, 0.25, 15.0, 0.08, 1.6)  # over-led: radius > 1 matched
    assert design_cost(unstable, VEHICLE, TUNED) > 1.5
