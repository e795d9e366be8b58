"""Shared fixtures of the sim tests: the vehicle, a drag-free twin, calm settings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quad_msgs_py.mission import MissionCatalog, load_catalog
from quad_msgs_py.vehicle import VehicleParams, load_vehicle
from quad_sim.core import SimConfig, load_sim_config


@pytest.fixture(scope="session")
def vehicle() -> VehicleParams:
    return load_vehicle()


@pytest.fixture(scope="session")
def dragless(vehicle: VehicleParams) -> VehicleParams:
    """The same vehicle without aerodynamic drag (closed-form checks)."""
    return dataclasses.replace(vehicle, drag_coeff_N_s_per_m=np.zeros(3))


@pytest.fixture(scope="session")
def config() -> SimConfig:
    return load_sim_config()


@pytest.fixture(scope="session")
def calm(config: SimConfig) -> SimConfig:
    """No drift, no gusts, no voltage noise."""
    return config.without_disturbances()


@pytest.fixture(scope="session")
def catalog() -> MissionCatalog:
    return load_catalog()
