"""Simulation settings (``config/sim.yaml``) and the sim's errors."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import yaml

from quad_msgs_py.errors import ConfigError, QuadError
from quad_msgs_py.vehicle import CONFIG_DIR

INTEGRATORS = ("rk4", "solve_ivp")
CLOCK_MODES = ("lockstep", "realtime")
#: per_motor: an independent sample on each motor's voltage; common: one sample of the supply
#: voltage shared by all four (the paper's "random noise ... added to the voltage input into
#: the model", singular, section 6.1).
NOISE_MODES = ("per_motor", "common")


class SimError(QuadError):
    """A request the simulation cannot carry out (bad command, bad duration)."""


@dataclass(frozen=True)
class SimConfig:
    """Settings of the simulation core and node (see ``config/sim.yaml`` for each key).

    The three disturbance switches (``wind_drift``, ``gusts``, ``voltage_noise``) turn each
    disturbance off for physics tests; :meth:`without_disturbances` turns off all three.
    """

    integrator: str = "rk4"
    max_step_s: float = 0.007
    reference_rtol: float = 1e-10
    reference_atol: float = 1e-12
    control_rate_hz: float = 10.0
    state_rate_hz: float = 50.0
    clock_mode: str = "lockstep"
    rate_factor: float = 1.0
    start_paused: bool = True
    paused_republish_period_s: float = 0.1
    wait_log_period_s: float = 2.0
    seed: int = 0
    wind_drift: bool = True
    gusts: bool = True
    voltage_noise: bool = True
    voltage_noise_sigma_V: float = 0.01
    voltage_noise_mode: str = "per_motor"
    gust_min_airspeed_mps: float = 1.0
    shaft_top_tolerance_m: float = 0.08
    mission: str = ""

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"integrator: expected one of {INTEGRATORS}, got {self.integrator!r}")
        if self.voltage_noise_mode not in NOISE_MODES:
            raise ConfigError(
                f"voltage_noise_mode: expected one of {NOISE_MODES}, "
                f"got {self.voltage_noise_mode!r}"
            )
        if self.clock_mode not in CLOCK_MODES:
            raise ConfigError(f"clock_mode: expected one of {CLOCK_MODES}, got {self.clock_mode!r}")
        for name in (
            "max_step_s",
            "reference_rtol",
            "reference_atol",
            "control_rate_hz",
            "state_rate_hz",
            "rate_factor",
            "paused_republish_period_s",
            "wait_log_period_s",
            "gust_min_airspeed_mps",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name}: expected a positive number, got {value!r}")
        for name in ("voltage_noise_sigma_V", "shaft_top_tolerance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"{name}: expected a non-negative number, got {value!r}")
        if self.state_rate_hz < self.control_rate_hz:
            raise ConfigError(
                f"state_rate_hz: expected at least control_rate_hz ({self.control_rate_hz}), "
                f"got {self.state_rate_hz}"
            )
        if self.seed < 0:
            raise ConfigError(f"seed: expected a non-negative integer, got {self.seed}")

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    def without_disturbances(self) -> SimConfig:
        """The same settings with drift, gusts and voltage noise all off."""
        return replace(self, wind_drift=False, gusts=False, voltage_noise=False)


def _coerce(name: str, default: object, value: object, path: Path | str) -> object:
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: {name}: expected true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: {name}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: {name}: expected a number, got {value!r}")
        return float(value)
    if not isinstance(value, str):
        raise ConfigError(f"{path}: {name}: expected a string, got {value!r}")
    return value


def config_from_mapping(raw: dict[str, Any], source: Path | str = "<mapping>") -> SimConfig:
    """Build a :class:`SimConfig` from a mapping of keys (YAML or ROS parameters)."""
    defaults = SimConfig()
    known = {f.name for f in fields(SimConfig)}
    unknown = set(raw) - known
    if unknown:
        raise ConfigError(f"{source}: unknown keys {sorted(unknown)}; expected {sorted(known)}")
    values: dict[str, Any] = {
        k: _coerce(k, getattr(defaults, k), v, source) for k, v in raw.items()
    }
    try:
        return replace(defaults, **values)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def load_sim_config(path: Path | str | None = None) -> SimConfig:
    """Load ``config/sim.yaml`` (or ``path``)."""
    path = Path(path) if path is not None else CONFIG_DIR / "sim.yaml"
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read sim settings: {exc}") from exc
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping")
    return config_from_mapping(raw, path)
