"""The controller's configuration (``config/controller.yaml``): one frozen section per mapping.

The file is a :class:`ControllerFile` (top level: default profile, rate, watchdog, the shared
``defaults``, the ``profiles``, the ``stability`` study); each profile body is a
:class:`ProfileSection` with the nested :class:`NominalSection`, :class:`LimitsSection` and
:class:`ErrorLimitsSection`; all are built by :func:`quad_msgs_py.settings.from_mapping`
(unknown keys refused, types and ranges checked, errors naming field, expected and got).
:func:`load_profile` merges ``defaults`` with a profile and flattens the sections into the
:class:`ControllerProfile` the tracking law uses.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quad_lqr.errors import ProfileError
from quad_lqr.model import NU, NX
from quad_msgs_py.errors import ConfigError
from quad_msgs_py.overlay import config_file, default_file
from quad_msgs_py.settings import (
    from_mapping,
    read_yaml,
    require,
    require_one_of,
    require_positive,
    section,
)

__all__ = [
    "CONTROLLER_CONFIG",
    "FEEDFORWARDS",
    "GAIN_KINDS",
    "ControllerFile",
    "ControllerProfile",
    "ErrorLimitsSection",
    "IntegralSection",
    "LimitsSection",
    "LqrNodeParameters",
    "LqrNodeSettings",
    "NominalSection",
    "ProfileSection",
    "StabilitySection",
    "load_controller_config",
    "load_profile",
    "profile_names",
    "read_controller_config",
]

FloatArray = NDArray[np.float64]

CONTROLLER_CONFIG = default_file("controller.yaml")  # the packaged default
GAIN_KINDS = ("discrete", "continuous")
FEEDFORWARDS = ("hold", "naive")
Floats = tuple[float, ...]


@contextmanager
def _as_profile_error() -> Iterator[None]:
    """Configuration errors of the controller are :class:`ProfileError` (a ConfigError)."""
    try:
        yield
    except ProfileError:
        raise
    except ConfigError as exc:
        raise ProfileError(str(exc)) from None


def _frozen(values: Any, shape: tuple[int, ...]) -> FloatArray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    if arr.shape != shape:
        raise ValueError(f"expected shape {shape}, got {arr.shape}")
    return arr


# --- sections of the file ----------------------------------------------------------------------


def _bryson(values: Floats, name: str, size: int) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    ok = arr.shape == (size,) and bool(np.all(arr > 0) and np.all(np.isfinite(arr)))
    require(ok, name, f"{size} positive numbers", values)
    return np.asarray(1.0 / arr**2, dtype=float)


_WEIGHT_KEYS = ("q_diag", "r_diag", "allowed_state_error", "allowed_input")


@dataclass(frozen=True)
class _Weights:
    """``q_diag`` + ``r_diag`` given directly, or Bryson's rule (allowed errors and inputs)."""

    q_diag: Floats | None = None
    r_diag: Floats | None = None
    allowed_state_error: Floats | None = None
    allowed_input: Floats | None = None

    def __post_init__(self) -> None:
        direct = (self.q_diag is not None, self.r_diag is not None)
        bryson = (self.allowed_state_error is not None, self.allowed_input is not None)
        require(
            direct == (True, True) or (direct == (False, False) and bryson == (True, True)),
            "q_diag, r_diag",
            "q_diag + r_diag or allowed_state_error + allowed_input (Bryson)",
            {
                k: getattr(self, k)
                for k in ("q_diag", "r_diag", "allowed_state_error", "allowed_input")
            },
        )

    def weights(self) -> tuple[Any, Any]:
        if self.q_diag is not None and self.r_diag is not None:
            return self.q_diag, self.r_diag
        assert self.allowed_state_error is not None and self.allowed_input is not None
        return (
            _bryson(self.allowed_state_error, "allowed_state_error", NX),
            _bryson(self.allowed_input, "allowed_input", NU),
        )


@dataclass(frozen=True)
class NominalSection(_Weights):
    """``nominal``: the stiff design that generates the hold-consistent feedforward."""

    rotor_drag: bool = True


@dataclass(frozen=True)
class LimitsSection:
    """``limits``: thrust bounds (``u1_max_mps2`` null = the vehicle's) and Euler accelerations."""

    u1_min_mps2: float = 1.0
    u1_max_mps2: float | None = None
    euler_acc_max_rad_s2: tuple[float, float, float] = (60.0, 60.0, 15.0)

    def __post_init__(self) -> None:
        require_positive(self, "u1_min_mps2")
        if self.u1_max_mps2 is not None:
            ok = self.u1_max_mps2 > self.u1_min_mps2
            require(
                ok, "u1_max_mps2", f"null or > u1_min_mps2 ({self.u1_min_mps2})", self.u1_max_mps2
            )
        ok = all(v > 0 and np.isfinite(v) for v in self.euler_acc_max_rad_s2)
        require(ok, "euler_acc_max_rad_s2", "3 numbers > 0", self.euler_acc_max_rad_s2)


@dataclass(frozen=True)
class ErrorLimitsSection:
    """``error_limits``: saturation of large errors before the gain."""

    horizontal_m: float = 0.5
    vertical_m: float = 0.3
    velocity_mps: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, "horizontal_m", "vertical_m", "velocity_mps")


@dataclass(frozen=True)
class IntegralSection:
    """``integral_action``: the LQI's weights and anti-windup bounds (:mod:`quad_lqr.integral`).

    ``allowed_integral_m_s`` is Bryson's rule on the integrated position error (world x, y,
    z, in m s); ``max_thrust_mps2`` bounds the thrust the integrator may add or remove and
    ``max_tilt_rad`` the steady tilt it may hold (the clamp of the integrator state);
    below a reference thrust of ``min_thrust_mps2`` the integrator is held (at low thrust
    the tilt moves the vehicle so little that the augmented loop of eq. 21 is unstable).
    """

    allowed_integral_m_s: tuple[float, float, float] = (0.1, 0.1, 0.05)
    max_thrust_mps2: float = 5.0
    max_tilt_rad: float = 0.15
    min_thrust_mps2: float = 4.0

    def __post_init__(self) -> None:
        ok = all(v > 0 and np.isfinite(v) for v in self.allowed_integral_m_s)
        require(ok, "allowed_integral_m_s", "3 numbers > 0", self.allowed_integral_m_s)
        require_positive(self, "max_thrust_mps2", "max_tilt_rad", "min_thrust_mps2")


@dataclass(frozen=True)
class ProfileSection(_Weights):
    """One profile's body (after ``defaults`` are merged in); nested sections as mappings."""

    description: str = ""
    gain: str = "discrete"
    feedforward: str = "hold"
    nominal: dict[str, Any] = field(default_factory=dict)
    limits: dict[str, Any] = field(default_factory=dict)
    error_limits: dict[str, Any] = field(default_factory=dict)
    motor_lag_compensation: bool = True
    motor_lag_lead_scale: float = 1.0
    switch_blend_s: float = 0.3
    failsafe_descent_mps: float = 0.3
    integral: bool = False
    integral_action: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        require_one_of(self, "gain", GAIN_KINDS)
        require_one_of(self, "feedforward", FEEDFORWARDS)
        require_positive(self, "switch_blend_s", "failsafe_descent_mps", allow_zero=True)
        require_positive(self, "motor_lag_lead_scale")


@dataclass(frozen=True)
class StabilitySection:
    """``stability``: the grid of ``quad stability`` (eqs. 21-22)."""

    u1_max_fraction: float = 0.8
    u1_max_cap_mps2: float | None = None
    grid_step_deg: float = 2.0
    u1_samples: int = 25
    u1_max_table_mps2: Floats = ()

    def __post_init__(self) -> None:
        ok = 0.0 < self.u1_max_fraction <= 1.0
        require(ok, "u1_max_fraction", "a number in (0, 1]", self.u1_max_fraction)
        cap = self.u1_max_cap_mps2
        ok = cap is None or (math.isfinite(cap) and cap > 0.5)
        require(ok, "u1_max_cap_mps2", "null or a number > 0.5 (eq. 21's lower bound)", cap)
        require_positive(self, "grid_step_deg")
        require(self.u1_samples >= 2, "u1_samples", "an integer >= 2", self.u1_samples)
        ok = all(v > 0 for v in self.u1_max_table_mps2)
        require(ok, "u1_max_table_mps2", "numbers > 0", self.u1_max_table_mps2)

    def u1_max_mps2(self, vehicle_u1_max_mps2: float) -> float:
        """The upper thrust bound of S (eq. 21) and of the planned reference: the fraction of
        the vehicle's full thrust per mass, capped where the gains stay stable."""
        u1 = self.u1_max_fraction * vehicle_u1_max_mps2
        return u1 if self.u1_max_cap_mps2 is None else min(u1, self.u1_max_cap_mps2)


@dataclass(frozen=True)
class LqrNodeSettings:
    """The top-level settings that are also the LQR node's ROS parameters."""

    profile: str = "tuned"
    rate_hz: float = 10.0
    watchdog_periods: float = 3.0

    def __post_init__(self) -> None:
        require_positive(self, "rate_hz", "watchdog_periods")


@dataclass(frozen=True)
class LqrNodeParameters(LqrNodeSettings):
    """Every ROS parameter of the LQR node but ``controller_config`` (the file the first
    three default from: :meth:`ControllerFile.node_parameters`)."""

    vehicle_file: str = ""  # empty: the configuration's vehicle
    # An external plant's stream is checked (quad_msgs_py.stream_check): frames, rate, NaN,
    # clock; our sim's is the contract by construction and is not (its cost per state)
    check_state_stream: bool = False
    state_rate_hz: float = 50.0  # the checked stream's nominal rate
    # A paced plant that is not ours does not wait for the node: after a stall (a loaded
    # machine), the executor runs the due timer before the states queued meanwhile, and the
    # tick saw a state 0.33 s old (failsafe) with fresh ones waiting
    take_states_at_tick: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "state_rate_hz")


@dataclass(frozen=True)
class ControllerFile(LqrNodeSettings):
    """The top level of ``config/controller.yaml``."""

    profiles: dict[str, Any] = field(default_factory=dict)
    defaults: dict[str, Any] = field(default_factory=dict)
    stability: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        super().__post_init__()
        require(bool(self.profiles), "profiles", "a mapping of at least one profile", self.profiles)

    def node_settings(self) -> LqrNodeSettings:
        return LqrNodeSettings(self.profile, self.rate_hz, self.watchdog_periods)

    def node_parameters(self) -> LqrNodeParameters:
        """The node's parameter defaults: this file's, the node-only ones their own."""
        return LqrNodeParameters(self.profile, self.rate_hz, self.watchdog_periods)

    def stability_section(self) -> StabilitySection:
        return from_mapping(StabilitySection, self.stability, "stability")


# --- the profile the tracking law uses -----------------------------------------------------


@dataclass(frozen=True)
class ControllerProfile:
    """Weights and tracking-law settings of one profile.

    ``q_diag`` (12, eq. 10 order) and ``r_diag`` (4, eq. 12 order) are the diagonals of the
    LQR weights of eq. 4; ``nominal_q_diag``/``nominal_r_diag`` weigh the stiff design that
    generates the hold-consistent feedforward (:mod:`quad_lqr.feedforward`). ``u1_max_mps2``
    ``None`` means the vehicle's limit.
    """

    name: str
    q_diag: FloatArray
    r_diag: FloatArray
    gain: str = "discrete"
    feedforward: str = "hold"
    nominal_q_diag: FloatArray = field(default_factory=lambda: _frozen(np.ones(NX) * 1e4, (NX,)))
    nominal_r_diag: FloatArray = field(default_factory=lambda: _frozen(np.ones(NU) * 1e-2, (NU,)))
    nominal_rotor_drag: bool = True
    u1_min_mps2: float = 1.0
    u1_max_mps2: float | None = None
    euler_acc_max_rad_s2: FloatArray = field(
        default_factory=lambda: _frozen([60.0, 60.0, 15.0], (3,))
    )
    motor_lag_compensation: bool = True
    #: the lead inverts a motor lag this many times the vehicle's (controller.yaml says why)
    motor_lag_lead_scale: float = 1.0
    max_horizontal_error_m: float = 0.5
    max_vertical_error_m: float = 0.3
    max_velocity_error_mps: float = 1.0
    switch_blend_s: float = 0.3
    failsafe_descent_mps: float = 0.3
    description: str = ""
    #: LQI: integral action on the position error (quad_lqr/integral.py)
    integral: bool = False
    integral_q_diag: FloatArray = field(default_factory=lambda: _frozen(np.ones(3), (3,)))
    integral_max_thrust_mps2: float = 5.0
    integral_max_tilt_rad: float = 0.15
    integral_min_thrust_mps2: float = 4.0

    def __post_init__(self) -> None:
        for name, shape in (
            ("integral_q_diag", (3,)),
            ("q_diag", (NX,)),
            ("r_diag", (NU,)),
            ("nominal_q_diag", (NX,)),
            ("nominal_r_diag", (NU,)),
            ("euler_acc_max_rad_s2", (3,)),
        ):
            try:
                object.__setattr__(self, name, _frozen(getattr(self, name), shape))
            except ValueError as exc:
                raise ProfileError(f"profile {self.name!r}: {name}: {exc}") from None
        with _as_profile_error():
            ok = bool(np.all(self.q_diag >= 0) and np.all(np.isfinite(self.q_diag)))
            require(ok, f"profile {self.name!r}: q_diag", "finite values >= 0", self.q_diag)
            for name in ("r_diag", "nominal_r_diag", "euler_acc_max_rad_s2"):
                values = getattr(self, name)
                ok = bool(np.all(values > 0) and np.all(np.isfinite(values)))
                require(ok, f"profile {self.name!r}: {name}", "finite values > 0", values)
            for name in (
                "max_horizontal_error_m",
                "max_vertical_error_m",
                "max_velocity_error_mps",
            ):
                value = getattr(self, name)
                ok = isinstance(value, float | int) and value > 0
                require(ok, f"profile {self.name!r}: {name}", "a number > 0", value)
            require_one_of(self, "gain", GAIN_KINDS)
            require_one_of(self, "feedforward", FEEDFORWARDS)

    @property
    def Q(self) -> FloatArray:
        return np.diag(self.q_diag)

    @property
    def R(self) -> FloatArray:
        return np.diag(self.r_diag)


# --- loading -----------------------------------------------------------------------------------


def load_controller_config(path: Path | str | None = None) -> ControllerFile:
    """``config/controller.yaml`` (or ``path``), checked at the top level."""
    path = Path(path) if path is not None else config_file("controller.yaml")
    with _as_profile_error():
        return from_mapping(ControllerFile, read_yaml(path, "the controller config"), path)


def read_controller_config(path: Path | str | None = None) -> dict[str, Any]:
    """The checked top-level mapping of ``config/controller.yaml`` (or ``path``)."""
    return dict(vars(load_controller_config(path)))


def profile_names(path: Path | str | None = None) -> tuple[str, ...]:
    return tuple(load_controller_config(path).profiles)


def _merged(defaults: Mapping[str, Any], body: Mapping[str, Any], key: str) -> dict[str, Any]:
    return {**section(defaults, key, "defaults"), **section(body, key, "profile")}


def load_profile(name: str | None = None, path: Path | str | None = None) -> ControllerProfile:
    """Profile ``name`` (default: the file's ``profile``) of ``config/controller.yaml``.

    A profile inherits every setting of ``defaults`` and may override any of them (the
    ``limits`` and ``error_limits`` key by key, ``nominal`` as a whole).
    """
    config = load_controller_config(path)
    name = config.profile if name is None else name
    if name not in config.profiles:
        raise ProfileError(f"profile: expected one of {sorted(config.profiles)}, got {name!r}")
    where = f"profiles.{name}"
    with _as_profile_error():
        defaults = section(vars(config), "defaults", "")
        own = section(config.profiles, name, "profiles")
        body = {
            **defaults,
            **own,
            "limits": _merged(defaults, own, "limits"),
            "error_limits": _merged(defaults, own, "error_limits"),
            "integral_action": _merged(defaults, own, "integral_action"),
        }
        prof = from_mapping(ProfileSection, body, where)
        nominal = from_mapping(NominalSection, prof.nominal, f"{where}.nominal")
        limits = from_mapping(LimitsSection, prof.limits, f"{where}.limits")
        errors = from_mapping(ErrorLimitsSection, prof.error_limits, f"{where}.error_limits")
        integral = from_mapping(IntegralSection, prof.integral_action, f"{where}.integral_action")
        q_diag, r_diag = prof.weights()
        nq, nr = nominal.weights()
        return ControllerProfile(
            name=name,
            q_diag=q_diag,
            r_diag=r_diag,
            gain=prof.gain,
            feedforward=prof.feedforward,
            nominal_q_diag=nq,
            nominal_r_diag=nr,
            nominal_rotor_drag=nominal.rotor_drag,
            u1_min_mps2=limits.u1_min_mps2,
            u1_max_mps2=limits.u1_max_mps2,
            euler_acc_max_rad_s2=np.asarray(limits.euler_acc_max_rad_s2, dtype=float),
            motor_lag_compensation=prof.motor_lag_compensation,
            motor_lag_lead_scale=float(prof.motor_lag_lead_scale),
            max_horizontal_error_m=errors.horizontal_m,
            max_vertical_error_m=errors.vertical_m,
            max_velocity_error_mps=errors.velocity_mps,
            switch_blend_s=prof.switch_blend_s,
            failsafe_descent_mps=prof.failsafe_descent_mps,
            description=prof.description.strip(),
            integral=prof.integral,
            integral_q_diag=_bryson(integral.allowed_integral_m_s, "allowed_integral_m_s", 3),
            integral_max_thrust_mps2=integral.max_thrust_mps2,
            integral_max_tilt_rad=integral.max_tilt_rad,
            integral_min_thrust_mps2=integral.min_thrust_mps2,
        )
