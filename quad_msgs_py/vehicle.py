"""Vehicle parameters (``vehicle.yaml`` of the configuration, or ``--vehicle``), shared by
the sim, the LQR and the planner; the rotor geometry and its allocation matrix (eqs. 6-9)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from quad_msgs_py import attitude
from quad_msgs_py.errors import ConfigError
from quad_msgs_py.overlay import packaged_config_dir, vehicle_file
from quad_msgs_py.settings import (
    config_error,
    from_mapping,
    read_yaml,
    require,
    require_one_of,
    require_positive,
    safe_load_text,
)

__all__ = [
    "BAG_VEHICLE_KEY",
    "CONFIG_DIR",
    "GRAVITY_MPS2",
    "LAYOUTS",
    "MIN_THRUST_TO_WEIGHT",
    "VehicleParams",
    "allocation_matrix",
    "find_config_dir",
    "input_from_squared_speeds",
    "inputs_from_squared_speeds_rows",
    "layout_rotors",
    "load_vehicle",
    "vehicle_from_text",
]


GRAVITY_MPS2 = 9.81
#: the bag's ``custom_data`` key under which the recorder keeps the vehicle file it flew
BAG_VEHICLE_KEY = "quad.vehicle_yaml"
#: named layouts; ``custom`` takes explicit ``rotors``
LAYOUTS = ("plus", "x", "custom")
#: smallest ratio of full thrust to weight the vehicle must have: hover at 1/1.3 = 77 % of
#: full thrust leaves 30 % of the weight for climbing and for the attitude loop's torques
MIN_THRUST_TO_WEIGHT = 1.3
#: spin names: ``ccw`` = anticlockwise seen from above (angular velocity along body +z),
#: whose drag torque on the body is -k_Q w^2 about z; ``cw`` the opposite
SPINS = {"ccw": 1.0, "cw": -1.0}

#: the packaged defaults (kept for callers that read a default file's raw text); the
#: effective file of a run is :func:`quad_msgs_py.overlay.config_file`
find_config_dir = packaged_config_dir
CONFIG_DIR = packaged_config_dir()


def layout_rotors(layout: str, arm_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Rotor positions (4, 3) in body FLU [m] and spins (4,) (+1 ccw) of a named layout.

    ``plus`` (paper Fig. 1): rotor 1 front, 2 back (ccw), 3 left, 4 right (cw).
    ``x``: the '+' turned 45 deg clockwise seen from above, which is PX4's quad-x order:
    rotor 1 front-right, 2 back-left (ccw), 3 front-left, 4 back-right (cw), each at
    ``arm_m / sqrt(2)`` along x and y.
    """
    if layout == "plus":
        pos = [[arm_m, 0.0, 0.0], [-arm_m, 0.0, 0.0], [0.0, arm_m, 0.0], [0.0, -arm_m, 0.0]]
    elif layout == "x":
        d = arm_m / math.sqrt(2.0)
        pos = [[d, -d, 0.0], [-d, d, 0.0], [d, d, 0.0], [-d, -d, 0.0]]
    else:
        raise config_error("layout", "plus or x (or custom with rotors)", layout)
    return np.array(pos), np.array([1.0, 1.0, -1.0, -1.0])


def allocation_matrix(
    positions_m: ArrayLike, spins: ArrayLike, thrust_coeff: float, torque_coeff: float
) -> NDArray[np.float64]:
    """4xN matrix from squared rotor speeds to ``[T N, tau_x, tau_y, tau_z N m]`` (eqs. 6-9).

    Rotor i at ``r_i`` gives ``F_i = k_T w_i^2`` along body +z (FLU, z up), so the torque
    ``r_i x F_i = k_T w_i^2 (y_i, -x_i, 0)``, plus its drag torque ``-s_i k_Q w_i^2`` about
    z (``s_i = +1`` for a ccw rotor). For '+' this is the paper's eqs. 7-9 with ``l k_T``
    (eq. 8's sign flipped because its z axis points down).
    """
    r = np.asarray(positions_m, dtype=float)
    s = np.asarray(spins, dtype=float)
    kt, kq = thrust_coeff, torque_coeff
    matrix = np.array(
        [
            [kt for _ in s],
            [y * kt for y in r[:, 1]],
            [-(x * kt) for x in r[:, 0]],
            [-(si * kq) for si in s],
        ]
    )
    return matrix + 0.0  # -0.0 -> 0.0: the '+' matrix is bit for bit the one of eqs. 7-9


def _rotors(value: tuple[dict[str, Any], ...]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Explicit ``rotors:`` entries ``{position_m: [x, y, z], spin: ccw|cw}`` as arrays."""
    require(len(value) == 4, "rotors", "4 rotors (the graph has 4 rotor commands)", len(value))
    positions, spins = [], []
    for i, rotor in enumerate(value):
        where = f"rotors[{i}]"
        unknown = sorted(set(rotor) - {"position_m", "spin"})
        require(not unknown, where, "only the keys position_m and spin", unknown)
        pos = _matrix(rotor.get("position_m"), f"{where}.position_m")
        ok = pos.shape in ((2,), (3,)) and bool(np.all(np.isfinite(pos)))
        require(ok, f"{where}.position_m", "[x, y] or [x, y, z] in body FLU metres", pos)
        positions.append([pos[0], pos[1], pos[2] if pos.shape == (3,) else 0.0])
        spin = rotor.get("spin")
        require(spin in SPINS, f"{where}.spin", f"one of {sorted(SPINS)}", spin)
        spins.append(SPINS[str(spin)])
    return np.array(positions), np.array(spins)


def _matrix(value: object, field: str) -> NDArray[np.float64]:
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise config_error(field, "numbers", value) from None


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of a quadrotor (paper Fig. 1, eqs. 6-9) and its rotor geometry.

    Rotor ``i`` produces thrust ``k_T w_i^2`` along body +z and drag torque ``k_Q w_i^2``
    about body z. ``layout``: ``plus`` (rotor 1 front, 2 back anticlockwise seen from above,
    3 left, 4 right clockwise; the paper's), ``x`` (1 front-right, 2 back-left ccw, 3
    front-left, 4 back-right cw; see :func:`layout_rotors`), both at ``arm_length_m``; or
    ``custom`` with four explicit ``rotors``. Checked: inertia symmetric positive definite,
    full thrust >= 1.3 x weight, allocation matrix of full rank, speed limits ordered
    around hover.
    """

    name: str
    mass_kg: float
    inertia_kg_m2: np.ndarray = field(repr=False)
    thrust_coeff_N_s2_per_rad2: float
    torque_coeff_Nm_s2_per_rad2: float
    rotor_speed_max_rad_s: float
    rotor_speed_min_rad_s: float
    motor_time_constant_s: float
    battery_voltage_V: float
    motor_speed_per_volt_rad_s_per_V: float
    drag_coeff_N_s_per_m: np.ndarray = field(repr=False)
    collision_radius_m: float
    gravity_mps2: float = GRAVITY_MPS2
    arm_length_m: float | None = None
    layout: str = "plus"
    rotors: tuple[dict[str, Any], ...] | None = field(default=None, repr=False)
    #: (4, 3) body FLU [m] and (4,) spins (+1 ccw), from ``layout`` or ``rotors``
    rotor_positions_m: np.ndarray = field(init=False, repr=False, compare=False)
    rotor_spins: np.ndarray = field(init=False, repr=False, compare=False)
    _mixer: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        inertia = _matrix(self.inertia_kg_m2, "inertia_kg_m2")
        symmetric = inertia.shape == (3, 3) and bool(np.allclose(inertia, inertia.T))
        definite = symmetric and bool(np.all(np.linalg.eigvalsh(inertia) > 0.0))
        require(definite, "inertia_kg_m2", "a symmetric positive definite 3x3 matrix", inertia)
        drag = _matrix(self.drag_coeff_N_s_per_m, "drag_coeff_N_s_per_m")
        ok = drag.shape == (3,) and bool(np.all(np.isfinite(drag)) and np.all(drag >= 0.0))
        require(ok, "drag_coeff_N_s_per_m", "3 finite numbers >= 0", drag)
        inertia.setflags(write=False)
        drag.setflags(write=False)
        object.__setattr__(self, "inertia_kg_m2", inertia)
        object.__setattr__(self, "drag_coeff_N_s_per_m", drag)
        require_positive(
            self,
            "mass_kg",
            "thrust_coeff_N_s2_per_rad2",
            "torque_coeff_Nm_s2_per_rad2",
            "rotor_speed_max_rad_s",
            "battery_voltage_V",
            "motor_speed_per_volt_rad_s_per_V",
            "gravity_mps2",
        )
        require_positive(
            self,
            "rotor_speed_min_rad_s",
            "motor_time_constant_s",
            "collision_radius_m",
            allow_zero=True,
        )
        require(
            self.rotor_speed_min_rad_s < self.rotor_speed_max_rad_s,
            "rotor_speed_min_rad_s",
            f"less than rotor_speed_max_rad_s ({self.rotor_speed_max_rad_s})",
            self.rotor_speed_min_rad_s,
        )
        self._geometry()
        ratio = self.thrust_to_weight
        require(
            ratio >= MIN_THRUST_TO_WEIGHT,
            "thrust_coeff_N_s2_per_rad2, rotor_speed_max_rad_s",
            f"full thrust 4 k_T w_max^2 >= {MIN_THRUST_TO_WEIGHT} x weight m g "
            f"({self.mass_kg * self.gravity_mps2:.4g} N) so the vehicle can climb and steer",
            f"{self.max_thrust_N:.4g} N, thrust-to-weight {ratio:.3f}",
        )
        require(
            self.rotor_speed_min_rad_s < self.hover_rotor_speed_rad_s,
            "rotor_speed_min_rad_s",
            f"below the hover rotor speed ({self.hover_rotor_speed_rad_s:.1f} rad/s), or the "
            "vehicle cannot descend",
            self.rotor_speed_min_rad_s,
        )

    def _geometry(self) -> None:
        """Rotor positions and spins from ``layout``/``rotors``; the allocation matrix,
        checked invertible (a singular one cannot give every thrust and torque)."""
        require_one_of(self, "layout", LAYOUTS)
        if self.layout == "custom":
            require(self.rotors is not None, "rotors", "4 rotors for layout custom", None)
            require(
                self.arm_length_m is None,
                "arm_length_m",
                "no value for layout custom (the rotors' positions give the geometry)",
                self.arm_length_m,
            )
            positions, spins = _rotors(self.rotors or ())
        else:
            require(
                self.rotors is None,
                "rotors",
                "no rotors for a named layout (use layout: custom)",
                self.rotors,
            )
            arm = self.arm_length_m
            ok = arm is not None and math.isfinite(arm) and arm > 0.0
            require(ok, "arm_length_m", f"a number > 0 for layout {self.layout}", arm)
            positions, spins = layout_rotors(self.layout, float(arm or 0.0))
        mixer = allocation_matrix(
            positions, spins, self.thrust_coeff_N_s2_per_rad2, self.torque_coeff_Nm_s2_per_rad2
        )
        rank = int(np.linalg.matrix_rank(mixer))
        require(
            rank == 4,
            "rotors" if self.layout == "custom" else "layout",
            "a rotor geometry whose allocation matrix (thrust, 3 torques) has full rank 4",
            f"rank {rank}",
        )
        for name, value in (("rotor_positions_m", positions), ("rotor_spins", spins)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        mixer.setflags(write=False)
        object.__setattr__(self, "_mixer", mixer)

    @property
    def thrust_to_weight(self) -> float:
        """Full thrust over weight, ``4 k_T w_max^2 / (m g)``."""
        return self.max_thrust_N / (self.mass_kg * self.gravity_mps2)

    @property
    def max_thrust_N(self) -> float:
        """Total thrust with every rotor at its maximum speed."""
        return 4.0 * self.thrust_coeff_N_s2_per_rad2 * self.rotor_speed_max_rad_s**2

    @property
    def u1_max_mps2(self) -> float:
        """Largest collective thrust per unit mass (eq. 12's u1) the rotors can give."""
        return self.max_thrust_N / self.mass_kg

    @property
    def hover_rotor_speed_rad_s(self) -> float:
        """Rotor speed at which the four rotors together carry the weight."""
        return math.sqrt(self.mass_kg * self.gravity_mps2 / (4.0 * self.thrust_coeff_N_s2_per_rad2))

    @property
    def mixer(self) -> np.ndarray:
        """4x4 matrix from squared rotor speeds to [thrust N, tau_x, tau_y, tau_z Nm] (eqs. 6-9)
        built from the rotor geometry (:func:`allocation_matrix`); read-only.

        For '+', body FLU axes with z up: ``tau_x = l k_T (w3^2 - w4^2)`` (eq. 7),
        ``tau_y = l k_T (w2^2 - w1^2)`` (eq. 8; the sign differs from the paper's because its z
        axis points down), ``tau_z = k_Q (w3^2 + w4^2 - w1^2 - w2^2)`` (eq. 9, the anticlockwise
        pair 1,2 against the clockwise pair 3,4).
        """
        return self._mixer


def load_vehicle(path: Path | str | None = None) -> VehicleParams:
    """Load :class:`VehicleParams` from YAML (default: the vehicle in effect,
    :func:`quad_msgs_py.overlay.vehicle_file`); ``name`` defaults to the file's stem."""
    path = Path(path) if path is not None else vehicle_file()
    raw = read_yaml(path, "vehicle parameters")
    return from_mapping(VehicleParams, {"name": path.stem, **raw}, path)


def vehicle_from_text(text: str, source: str) -> VehicleParams:
    """:class:`VehicleParams` from a vehicle file's text (e.g. the copy a bag carries)."""
    try:
        raw = safe_load_text(text)  # parsed once per text (a bag keeps the file it flew)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{source}: cannot read vehicle parameters: {exc}") from exc
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping of vehicle parameters, got {raw!r}")
    return from_mapping(VehicleParams, {"name": "vehicle", **raw}, source)


def input_from_squared_speeds(
    vehicle: VehicleParams,
    squared_speed_rad2_s2: ArrayLike,
    euler_rad: ArrayLike,
    euler_rate_rad_s: ArrayLike,
) -> NDArray[np.float64]:
    """The eq. 12 input ``[u1, phi_dd, theta_dd, psi_dd]`` that squared rotor speeds give at
    one attitude and Euler rate: the forward model of the rigid body.

    The mixer (eqs. 6-9) gives thrust and body torques, ``u1 = T / m``; Euler's equation
    gives ``omega_dot = J^-1 (tau - omega x J omega)`` and the kinematics of eq. 14 turn it
    into Euler-angle accelerations. Drag and voltage noise are left out (nominal model).
    The LQR uses it for what saturation left of a request, the analysis for the inputs a
    run's rotor speeds delivered.
    """
    wrench = np.asarray(vehicle.mixer, dtype=float) @ np.asarray(squared_speed_rad2_s2, float)
    inertia = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    omega = attitude.body_rates_from_euler_rates(euler_rad, euler_rate_rad_s)
    omega_dot = np.linalg.solve(inertia, wrench[1:4] - np.cross(omega, inertia @ omega))
    out = np.empty(4)
    out[0] = wrench[0] / vehicle.mass_kg
    out[1:] = attitude.euler_acc_from_body_acc(euler_rad, euler_rate_rad_s, omega_dot)
    return out


def inputs_from_squared_speeds_rows(
    vehicle: VehicleParams,
    squared_speed_rad2_s2: ArrayLike,
    euler_rad: ArrayLike,
    euler_rate_rad_s: ArrayLike,
) -> NDArray[np.float64]:
    """:func:`input_from_squared_speeds` of every row of ``(N, 4)`` squared speeds at
    ``(N, 3)`` attitudes and Euler rates, bit for bit: each row's matrix products are the
    same BLAS calls (numpy's stacked matmul does one per row) and its solves the same LAPACK
    call, the rest the same elementwise operations (a run's analysis takes 500 rows)."""
    w2 = np.asarray(squared_speed_rad2_s2, dtype=float).reshape(-1, 4)
    euler = np.asarray(euler_rad, dtype=float).reshape(-1, 3)
    rate = np.asarray(euler_rate_rad_s, dtype=float).reshape(-1, 3)
    out = np.empty((w2.shape[0], 4))
    if w2.shape[0] == 0:
        return out

    def matvec(m: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray((m @ v[:, :, None])[:, :, 0], dtype=float)

    def solve(m: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(np.linalg.solve(m, v[:, :, None])[:, :, 0], dtype=float)

    wrench = matvec(np.asarray(vehicle.mixer, dtype=float), w2)
    inertia = np.asarray(vehicle.inertia_kg_m2, dtype=float)
    w = attitude.euler_rate_matrix(euler)
    omega = matvec(w, rate)
    omega_dot = solve(inertia, wrench[:, 1:4] - np.cross(omega, matvec(inertia, omega)))
    out[:, 0] = wrench[:, 0] / vehicle.mass_kg
    rhs = omega_dot - matvec(attitude.euler_rate_matrix_dot(euler, rate), rate)
    out[:, 1:] = solve(w, rhs)
    return out
