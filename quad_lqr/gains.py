"""LQR gain profiles (``config/controller.yaml``) and their design (eqs. 1-4, 19-20).

A :class:`ControllerProfile` holds the weights and the settings of the tracking law;
:func:`design_gains` turns it into gains with python-control: ``control.lqr`` on the hover
model of eq. 18 (the paper's continuous design) and ``control.dlqr`` on its exact
zero-order-hold discretisation at the control rate (what the 10 Hz hold needs).
"""

from __future__ import annotations

import importlib.metadata
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from quad_lqr.errors import ProfileError
from quad_lqr.model import NU, NX, discretise, hover_model
from quad_msgs_py.cache import array_digest, cached_arrays
from quad_msgs_py.vehicle import CONFIG_DIR, GRAVITY_MPS2

FloatArray = NDArray[np.float64]

CONTROLLER_CONFIG = CONFIG_DIR / "controller.yaml"
GAIN_KINDS = ("discrete", "continuous")
FEEDFORWARDS = ("hold", "naive")


def _frozen(values: Any, shape: tuple[int, ...]) -> FloatArray:
    arr = np.array(values, dtype=float)
    arr.setflags(write=False)
    if arr.shape != shape:
        raise ValueError(f"expected shape {shape}, got {arr.shape}")
    return arr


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
    max_horizontal_error_m: float = 0.5
    max_vertical_error_m: float = 0.3
    max_velocity_error_mps: float = 1.0
    switch_blend_s: float = 0.3
    failsafe_descent_mps: float = 0.3
    description: str = ""

    def __post_init__(self) -> None:
        for name, shape in (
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
        if np.any(self.q_diag < 0) or not np.all(np.isfinite(self.q_diag)):
            raise ProfileError(f"profile {self.name!r}: q_diag: expected finite values >= 0")
        for name in (
            "max_horizontal_error_m",
            "max_vertical_error_m",
            "max_velocity_error_mps",
        ):
            value = getattr(self, name)
            if not (isinstance(value, float | int) and value > 0):
                raise ProfileError(f"profile {self.name!r}: {name}: expected a number > 0")
        for name in ("r_diag", "nominal_r_diag", "euler_acc_max_rad_s2"):
            values = getattr(self, name)
            if np.any(values <= 0) or not np.all(np.isfinite(values)):
                raise ProfileError(f"profile {self.name!r}: {name}: expected finite values > 0")
        if self.gain not in GAIN_KINDS:
            raise ProfileError(f"profile {self.name!r}: gain: expected one of {GAIN_KINDS}")
        if self.feedforward not in FEEDFORWARDS:
            raise ProfileError(
                f"profile {self.name!r}: feedforward: expected one of {FEEDFORWARDS}, "
                f"got {self.feedforward!r}"
            )

    @property
    def Q(self) -> FloatArray:
        return np.diag(self.q_diag)

    @property
    def R(self) -> FloatArray:
        return np.diag(self.r_diag)


@dataclass(frozen=True)
class GainDesign:
    """The gains of one profile at one control rate, with the models they came from.

    ``K_c`` = ``control.lqr(A, B, Q, R)``, ``K_d`` = ``control.dlqr(Ad, Bd, Q, R)`` on the
    zero-order hold at ``dt_s``; ``K`` is the one the tracking law uses (``profile.gain``).
    ``eig_c`` are the continuous closed-loop eigenvalues of ``A - B K_c``, ``eig_d`` the
    discrete ones of ``Ad - Bd K_d``.
    """

    profile: ControllerProfile
    dt_s: float
    A: FloatArray
    B: FloatArray
    Ad: FloatArray
    Bd: FloatArray
    K_c: FloatArray
    K_d: FloatArray
    P_c: FloatArray
    P_d: FloatArray
    eig_c: NDArray[np.complex128]
    eig_d: NDArray[np.complex128]

    @property
    def K(self) -> FloatArray:
        return self.K_d if self.profile.gain == "discrete" else self.K_c


def _bryson(values: Any, where: str, size: int) -> FloatArray:
    arr = np.asarray(values, dtype=float)
    if arr.shape != (size,) or np.any(arr <= 0) or not np.all(np.isfinite(arr)):
        raise ProfileError(f"{where}: expected {size} positive numbers, got {values!r}")
    return np.asarray(1.0 / arr**2, dtype=float)


def _weights(body: Mapping[str, Any], where: str, prefix: str = "") -> tuple[Any, Any]:
    """``q_diag``/``r_diag`` given directly, or from Bryson's rule (allowed errors)."""
    if "q_diag" in body or "r_diag" in body:
        if "q_diag" not in body or "r_diag" not in body:
            raise ProfileError(f"{where}: expected both q_diag and r_diag")
        return body["q_diag"], body["r_diag"]
    if "allowed_state_error" in body and "allowed_input" in body:
        return (
            _bryson(body["allowed_state_error"], f"{where}.{prefix}allowed_state_error", NX),
            _bryson(body["allowed_input"], f"{where}.{prefix}allowed_input", NU),
        )
    raise ProfileError(
        f"{where}: expected q_diag + r_diag or allowed_state_error + allowed_input (Bryson)"
    )


def read_controller_config(path: Path | str | None = None) -> dict[str, Any]:
    """The raw mapping of ``config/controller.yaml`` (or ``path``)."""
    path = Path(path) if path is not None else CONTROLLER_CONFIG
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ProfileError(f"{path}: cannot read the controller config: {exc}") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("profiles"), dict):
        raise ProfileError(f"{path}: expected a mapping with a 'profiles' mapping")
    return raw


def profile_names(path: Path | str | None = None) -> tuple[str, ...]:
    return tuple(read_controller_config(path)["profiles"])


def load_profile(name: str | None = None, path: Path | str | None = None) -> ControllerProfile:
    """Profile ``name`` (default: the file's ``profile``) of ``config/controller.yaml``.

    A profile inherits every setting of ``defaults`` and may override any of them.
    """
    raw = read_controller_config(path)
    name = str(raw.get("profile", "tuned")) if name is None else name
    profiles = raw["profiles"]
    if name not in profiles:
        raise ProfileError(f"profile: expected one of {sorted(profiles)}, got {name!r}")
    defaults = raw.get("defaults", {}) or {}
    body = {**defaults, **(profiles[name] or {})}
    where = f"profiles.{name}"
    q_diag, r_diag = _weights(body, where)
    nominal = body.get("nominal", {}) or {}
    nq, nr = _weights(nominal, f"{where}.nominal")
    limits = {**(defaults.get("limits", {}) or {}), **(body.get("limits", {}) or {})}
    known = {
        "description",
        "q_diag",
        "r_diag",
        "allowed_state_error",
        "allowed_input",
        "gain",
        "feedforward",
        "nominal",
        "limits",
        "motor_lag_compensation",
        "error_limits",
        "switch_blend_s",
        "failsafe_descent_mps",
    }
    unknown = set(body) - known
    if unknown:
        raise ProfileError(f"{where}: unknown keys {sorted(unknown)}")
    u1_max = limits.get("u1_max_mps2")
    err = {**(defaults.get("error_limits", {}) or {}), **(body.get("error_limits", {}) or {})}
    try:
        return ControllerProfile(
            name=name,
            q_diag=q_diag,
            r_diag=r_diag,
            gain=str(body.get("gain", "discrete")),
            feedforward=str(body.get("feedforward", "hold")),
            nominal_q_diag=nq,
            nominal_r_diag=nr,
            nominal_rotor_drag=bool(nominal.get("rotor_drag", True)),
            u1_min_mps2=float(limits.get("u1_min_mps2", 1.0)),
            u1_max_mps2=None if u1_max is None else float(u1_max),
            euler_acc_max_rad_s2=limits.get("euler_acc_max_rad_s2", [60.0, 60.0, 15.0]),
            motor_lag_compensation=bool(body.get("motor_lag_compensation", True)),
            max_horizontal_error_m=float(err.get("horizontal_m", 0.5)),
            max_vertical_error_m=float(err.get("vertical_m", 0.3)),
            max_velocity_error_mps=float(err.get("velocity_mps", 1.0)),
            switch_blend_s=float(body.get("switch_blend_s", 0.3)),
            failsafe_descent_mps=float(body.get("failsafe_descent_mps", 0.3)),
            description=str(body.get("description", "")).strip(),
        )
    except (TypeError, ValueError) as exc:
        raise ProfileError(f"{where}: {exc}") from None


def design_gains(
    profile: ControllerProfile, rate_hz: float = 10.0, gravity_mps2: float = GRAVITY_MPS2
) -> GainDesign:
    """LQR gains of ``profile`` for the hover model (eq. 18 at ``u1 = g``) at ``rate_hz``.

    ``K_c`` from ``control.lqr`` (eqs. 1-4), ``K_d`` from ``control.dlqr`` on the
    zero-order-hold discretisation with period ``1 / rate_hz``; same ``Q`` and ``R``.
    """
    if not math.isfinite(rate_hz) or rate_hz <= 0.0:
        raise ProfileError(f"rate_hz: expected a positive number, got {rate_hz}")
    dt = 1.0 / rate_hz
    a_mat, b_mat = hover_model(gravity_mps2)
    ad, bd = discretise(a_mat, b_mat, dt)
    k_c, p_c, eig_c = _riccati("lqr", a_mat, b_mat, profile.Q, profile.R)
    k_d, p_d, eig_d = _riccati("dlqr", ad, bd, profile.Q, profile.R)
    return GainDesign(
        profile=profile,
        dt_s=dt,
        A=a_mat,
        B=b_mat,
        Ad=ad,
        Bd=bd,
        K_c=np.asarray(k_c, dtype=float),
        K_d=np.asarray(k_d, dtype=float),
        P_c=np.asarray(p_c, dtype=float),
        P_d=np.asarray(p_d, dtype=float),
        eig_c=np.asarray(eig_c, dtype=complex),
        eig_d=np.asarray(eig_d, dtype=complex),
    )


def nominal_gain(
    profile: ControllerProfile, rate_hz: float, gravity_mps2: float = GRAVITY_MPS2
) -> FloatArray:
    """The stiff discrete gain that generates the hold-consistent feedforward."""
    a_mat, b_mat = hover_model(gravity_mps2)
    ad, bd = discretise(a_mat, b_mat, 1.0 / rate_hz)
    k_d, _, _ = _riccati(
        "dlqr", ad, bd, np.diag(profile.nominal_q_diag), np.diag(profile.nominal_r_diag)
    )
    return np.asarray(k_d, dtype=float)


def _riccati(
    kind: str, a: FloatArray, b: FloatArray, q: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.complex128]]:
    """``control.lqr`` or ``control.dlqr`` of these matrices: (K, P, closed-loop eigenvalues).

    Cached on disk by the digest of the matrices' bytes and python-control's version
    (:mod:`quad_msgs_py.cache`): importing python-control (scipy.signal with it) was 2 s of
    the LQR node's start-up on this machine, and a hit returns the bytes it returned.
    """
    version = importlib.metadata.version("control")
    key = array_digest(f"{kind}|control {version}", (a, b, q, r))

    def solve() -> tuple[NDArray[np.generic], ...]:
        import control  # here: a cache hit does not pay for the import

        func = control.lqr if kind == "lqr" else control.dlqr
        k, p, eig = func(a, b, q, r)
        return (
            np.asarray(k, dtype=float),
            np.asarray(p, dtype=float),
            np.asarray(eig, dtype=complex),
        )

    k, p, eig = cached_arrays(f"riccati-{kind}", key, solve)
    return np.asarray(k, dtype=float), np.asarray(p, dtype=float), np.asarray(eig, dtype=complex)
