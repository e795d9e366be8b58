"""config/sim.yaml and SimConfig validation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from quad_msgs_py.errors import ConfigError, QuadError
from quad_msgs_py.vehicle import VehicleParams
from quad_sim.config import SimError, config_from_mapping
from quad_sim.core import SimConfig, Simulation, load_sim_config


def test_default_file_loads_with_documented_values() -> None:
    cfg = load_sim_config()
    assert cfg.integrator == "rk4"
    assert cfg.control_rate_hz == 10.0
    assert cfg.state_rate_hz >= cfg.control_rate_hz
    assert cfg.clock_mode == "lockstep"
    assert cfg.wind_drift and cfg.gusts and cfg.voltage_noise
    assert cfg.voltage_noise_sigma_V > 0.0
    assert cfg == config_from_mapping({})  # the file states the code defaults


def test_without_disturbances() -> None:
    calm = load_sim_config().without_disturbances()
    assert not (calm.wind_drift or calm.gusts or calm.voltage_noise)


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"integrator": "euler"}, "integrator"),
        ({"clock_mode": "fast"}, "clock_mode"),
        ({"max_step_s": 0.0}, "max_step_s"),
        ({"state_rate_hz": 5.0}, "state_rate_hz"),
        ({"voltage_noise_sigma_V": -1.0}, "voltage_noise_sigma_V"),
        ({"gusts": "yes"}, "gusts"),
        ({"seed": 1.5}, "seed"),
        ({"bogus": 1}, "unknown keys"),
    ],
)
def test_bad_settings_are_rejected_with_the_key(raw: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        config_from_mapping(raw)


def test_bad_file(tmp_path: Path) -> None:
    path = tmp_path / "sim.yaml"
    path.write_text("- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_sim_config(path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_sim_config(tmp_path / "missing.yaml")


def test_bad_commands_raise_sim_error(vehicle: VehicleParams, calm: SimConfig) -> None:
    sim = Simulation(vehicle, calm)
    with pytest.raises(SimError, match="4 finite speeds"):
        sim.advance(np.zeros(3), 0.1)
    with pytest.raises(SimError, match="4 finite speeds"):
        sim.advance(np.array([1.0, np.nan, 1.0, 1.0]), 0.1)
    with pytest.raises(SimError, match="duration"):
        sim.advance(np.zeros(4), -0.1)
    assert issubclass(SimError, QuadError)
    assert sim.time_s == 0.0
