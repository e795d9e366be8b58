"""Shared plans of the campaign tests (planning once per mission, as a campaign does)."""

from __future__ import annotations

import pytest

from quad_campaign.plans import SharedPlan, make_plan
from quad_msgs_py.mission import MissionSpec, load_catalog, parse_mission
from quad_msgs_py.vehicle import VehicleParams, load_vehicle
from quad_planner.config import load_planner_config
from quad_sim.config import load_sim_config


@pytest.fixture(scope="session")
def vehicle() -> VehicleParams:
    return load_vehicle()


def catalogue_plan(name: str, vehicle: VehicleParams) -> tuple[MissionSpec, SharedPlan]:
    """A catalogue mission and its shared plan, as a campaign makes it (0.1 s start delay)."""
    mission = parse_mission(name, load_catalog(), clearance_m=vehicle.collision_radius_m)
    plan = make_plan(
        vehicle,
        load_planner_config(),
        load_sim_config(),
        mission,
        backend="ipopt",
        start_delay_s=0.1,
    )
    assert plan.ok and plan.flat is not None
    return mission, plan


@pytest.fixture(scope="session")
def vertical(vehicle: VehicleParams) -> tuple[MissionSpec, SharedPlan]:
    return catalogue_plan("vertical", vehicle)


@pytest.fixture(scope="session")
def well(vehicle: VehicleParams) -> tuple[MissionSpec, SharedPlan]:
    return catalogue_plan("well", vehicle)
