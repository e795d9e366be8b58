"""Fixtures of the planner tests: the project's vehicle and a planner on its config, built
once per module (a planner caches its NLP structures)."""

from __future__ import annotations

import pytest

from quad_msgs_py.vehicle import VehicleParams, load_vehicle
from quad_planner.planner import Planner, load_planner_config


@pytest.fixture(scope="module")
def vehicle() -> VehicleParams:
    return load_vehicle()


@pytest.fixture(scope="module")
def planner(vehicle: VehicleParams) -> Planner:
    return Planner(vehicle, load_planner_config())
