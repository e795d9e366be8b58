"""The trajectory follower: eq. 5 at the control rate, then four rotor commands.

:class:`TrackingController` is the pure core of the ``quad_lqr`` node. Per tick, from the
state stamped at the tick:

1. the reference source at that time: the trajectory whose start has come (a new one
   replaces the current one at its ``start_stamp_s``), or the hold target (hover where the
   first state was seen, or at the last sample of the last trajectory once it has ended);
2. eq. 5, ``u = u_ff - K (x - x_ref)`` with the hold-consistent feedforward
   (:mod:`quad_lqr.feedforward`), yaw error wrapped, the horizontal errors in the heading
   frame (:mod:`quad_lqr.law`); at every change of source the difference between the old and
   the new law is added and decays with ``switch_blend_s`` (bumpless transfer);
3. thrust and angular-acceleration limits, eq. 14 and the inverse mixer of eqs. 6-9, rotor
   limits, and the lead for the 25 ms motor lag (:mod:`quad_lqr.mixing`).

Ground start (``start_on_ground``, :mod:`quad_lqr.takeoff`): landed until lift-off, the
integrator and the plan's clock held, the thrust ramped; at lift-off the ramp hands over to
the integrator and the blend (bumpless).

Failsafe (:meth:`TrackingController.failsafe_step`, used by the node's watchdog and for a
non-finite state): level attitude, zero rates and a slow descent, flown on the last good
state dead-reckoned with the controller's own held model (there is no measurement to use).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from quad_lqr.errors import ControllerError
from quad_lqr.feedforward import Feedforward, HeldTorqueModel, build_feedforward
from quad_lqr.gains import ControllerProfile, GainDesign, design_gains, nominal_gain
from quad_lqr.integral import PositionIntegrator
from quad_lqr.law import limit_input, saturate_error, tracking_error
from quad_lqr.mixing import MotorLagCompensator, RotorMixer
from quad_lqr.model import NX, PSI
from quad_lqr.takeoff import GroundDetector, TakeoffSettings
from quad_msgs_py.ending import STAMP_EPS_S
from quad_msgs_py.types import ActuatorCommand, ReferenceTrajectory, VehicleState
from quad_msgs_py.vehicle import VehicleParams

__all__ = [
    "MAX_DEAD_RECKONING_S",
    "MODES",
    "HoldTarget",
    "PreparedTrajectory",
    "Source",
    "TrackingController",
    "TrajectoryBasis",
]


FloatArray = NDArray[np.float64]
#: Longest blind prediction of one failsafe step [s] (see :meth:`failsafe_step`).
MAX_DEAD_RECKONING_S = 1.0

MODES = ("idle", "hold", "track", "failsafe")


@dataclass(frozen=True)
class HoldTarget:
    """Hover here (world position and heading) when there is no trajectory to fly."""

    pos_w_m: tuple[float, float, float]
    yaw_rad: float
    reason: str  # "first_state" or "trajectory_end"


class _HoldSource:
    """The reference of hovering at a :class:`HoldTarget`: ``u_ff = [g, 0, 0, 0]``."""

    method = "hold_position"

    def __init__(self, target: HoldTarget, gravity_mps2: float) -> None:
        self.target = target
        self._x = np.zeros(NX)
        self._x[0:3] = target.pos_w_m
        self._x[PSI] = target.yaw_rad
        self._u = np.array([gravity_mps2, 0.0, 0.0, 0.0])

    def at(self, stamp_s: float) -> tuple[FloatArray, FloatArray]:
        del stamp_s
        return self._x.copy(), self._u.copy()


Source = Feedforward | _HoldSource


class ShiftedFeedforward:
    """A trajectory's feedforward flown ``shift_s`` later (the held clock of a ground start,
    :mod:`quad_lqr.takeoff`): the same reference and inputs, at shifted stamps."""

    shift_s: float

    def __init__(self, base: Feedforward, shift_s: float) -> None:
        if isinstance(base, ShiftedFeedforward):
            shift_s = base.shift_s + shift_s
            inner = base.base
        else:
            inner = base
        self.base: Feedforward = inner
        self.shift_s = float(shift_s)
        self.method = base.method
        self.sampler = base.sampler
        self.start_stamp_s = inner.start_stamp_s + self.shift_s
        self.end_stamp_s = inner.end_stamp_s + self.shift_s

    def at(self, stamp_s: float) -> tuple[FloatArray, FloatArray]:
        return self.base.at(stamp_s - self.shift_s)


def _unshifted(source: Source) -> object:
    """The trajectory a (shifted) source flies: a held clock is not a change of source."""
    return source.base if isinstance(source, ShiftedFeedforward) else source


@dataclass(frozen=True)
class TrajectoryBasis:
    """What a trajectory's feedforward is built on (:meth:`TrackingController.trajectory_basis`)."""

    requested: ReferenceTrajectory  # as received
    traj: ReferenceTrajectory  # shifted to the next tick if it came late while holding
    shift_s: float
    grid_anchor_s: float
    continue_from: Feedforward | None
    revision: int


@dataclass(frozen=True)
class PreparedTrajectory:
    """A built trajectory, to install (:meth:`TrackingController.install_trajectory`)."""

    feedforward: Feedforward
    end: HoldTarget
    shift_s: float
    basis: TrajectoryBasis


class TrackingController:
    """LQR trajectory follower at ``rate_hz`` (paper eq. 5) for one vehicle and profile."""

    def __init__(
        self,
        vehicle: VehicleParams,
        profile: ControllerProfile,
        rate_hz: float = 10.0,
        *,
        start_on_ground: bool = False,
        takeoff: TakeoffSettings | None = None,
    ) -> None:
        if not math.isfinite(rate_hz) or rate_hz <= 0.0:
            raise ControllerError(f"rate_hz: expected a positive number, got {rate_hz}")
        self.vehicle = vehicle
        self.profile = profile
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        self.design: GainDesign = design_gains(profile, self.rate_hz, vehicle.gravity_mps2)
        self.K = np.ascontiguousarray(self.design.K_x)
        #: LQI (``integral: true``): xi and its reset/hold/anti-windup rules
        self.integrator = PositionIntegrator(
            self.K,
            self.design.K_xi,
            self.dt_s,
            max_thrust_mps2=profile.integral_max_thrust_mps2,
            max_tilt_rad=profile.integral_max_tilt_rad,
            min_thrust_mps2=profile.integral_min_thrust_mps2,
        )
        self._last_limited: tuple[bool, ...] = (False,) * 4
        self.K_nominal = nominal_gain(profile, self.rate_hz, vehicle.gravity_mps2)
        self.u1_min = profile.u1_min_mps2
        self.u1_max = vehicle.u1_max_mps2 if profile.u1_max_mps2 is None else profile.u1_max_mps2
        self.acc_max = np.asarray(profile.euler_acc_max_rad_s2, dtype=float)
        self.mixer = RotorMixer(vehicle)
        self.lag = MotorLagCompensator(
            vehicle, profile.motor_lag_compensation, profile.motor_lag_lead_scale
        )
        self._model = HeldTorqueModel(vehicle, rotor_drag=profile.nominal_rotor_drag)
        # Scheduled trajectories with the hold target of their end, sorted by start.
        self._pending: list[tuple[Feedforward, HoldTarget]] = []
        #: counts the changes of what a new trajectory continues from (see trajectory_basis)
        self._revision = 0
        self._active: tuple[Feedforward, HoldTarget] | None = None
        self._hold: HoldTarget | None = None
        self._hold_source: _HoldSource | None = None
        self._source: Source | None = None
        self._blend_offset = np.zeros(4)
        self._blend_stamp = 0.0
        self._last_u: FloatArray | None = None
        self._last_mean_sq: FloatArray | None = None
        self._last_attitude: tuple[FloatArray, FloatArray] | None = None
        self._last_x: FloatArray | None = None
        self._last_stamp: float | None = None
        self._mode = "idle"
        #: the landed state of a vehicle armed on its pad (None: it starts in the air)
        self.ground = (
            GroundDetector(takeoff or TakeoffSettings(), vehicle.gravity_mps2)
            if start_on_ground
            else None
        )
        self._held_at: float | None = None  # the last tick the plan's clock was held at
        #: how long the plan's clock was held on the pad [s] (0 in the air)
        self.clock_hold_s = 0.0
        self._liftoff: dict[str, float] | None = None

    # --- inspection ---------------------------------------------------------------------

    @property
    def hold_target(self) -> HoldTarget | None:
        """Where the vehicle hovers before the first and after the last trajectory."""
        return self._hold

    @property
    def mode(self) -> str:
        """``idle`` (no state yet), ``hold``, ``track`` or ``failsafe``."""
        return self._mode

    @property
    def landed(self) -> bool:
        """Whether the vehicle is still on its pad (a ground start before lift-off)."""
        return self.ground is not None and self.ground.landed

    @property
    def last_stamp_s(self) -> float | None:
        """The stamp of the last command (None before the first)."""
        return self._last_stamp

    @property
    def active_feedforward(self) -> Feedforward | None:
        """The feedforward of the trajectory being flown (None while holding)."""
        return None if self._active is None else self._active[0]

    @property
    def last_input(self) -> FloatArray | None:
        """The limited eq. 12 input of the last command (before mixing)."""
        return None if self._last_u is None else self._last_u.copy()

    # --- trajectories -------------------------------------------------------------------

    def _waits_at_start(self, traj: ReferenceTrajectory, now_s: float) -> bool:
        """Whether the vehicle is nearer the plan's start than the plan's point at ``now_s``."""
        if self._last_x is None:
            return True
        pos = np.asarray(self._last_x[0:3], dtype=float)
        t_rel = now_s - traj.start_stamp_s
        there = np.array([np.interp(t_rel, traj.t_s, traj.pos_w_m[:, i]) for i in range(3)])
        return bool(np.linalg.norm(pos - traj.pos_w_m[0]) <= np.linalg.norm(pos - there))

    def set_trajectory(self, traj: ReferenceTrajectory) -> float:
        """Fly ``traj`` from its ``start_stamp_s`` on, replacing the current one then.

        The hold-consistent feedforward is built here, on this controller's tick grid (the
        phase of the last tick seen, else multiples of the period). The same as
        ``install(build_trajectory(trajectory_basis(traj)))``: the node builds off its
        executor with those three (see :meth:`trajectory_basis`).

        A trajectory that arrives late (its start at or before the last tick) while the
        vehicle is *holding* is shifted to start at the next tick: the plan starts where the
        vehicle waits, and joining it part-way would make the vehicle cut across to catch
        up with a reference that has already moved on (next to an obstacle, into it). A
        late trajectory that replaces one being flown keeps its times (it continues that
        flight), and so does one the vehicle is already part-way along (a restarted LQR
        receiving the latched plan mid-flight: shifting it would fly the mission again from
        its start). Returns the shift applied [s] (0 when on time).
        """
        prepared = self.build_trajectory(self.trajectory_basis(traj))
        installed = self.install_trajectory(prepared)
        assert installed
        return prepared.shift_s

    def trajectory_basis(self, traj: ReferenceTrajectory) -> TrajectoryBasis:
        """What the feedforward of ``traj`` is built on, taken from this controller now
        (cheap; the slow part is :meth:`build_trajectory`, which reads nothing mutable).

        Building takes 50-100 ms for the well's 25 s plan (its held model integrated over
        250 holds), time the LQR node must not spend on its executor: it takes the basis,
        builds in a worker thread and installs with :meth:`install_trajectory`, which
        refuses a basis that went stale meanwhile (another trajectory installed or taken
        over, the vehicle moved on while holding) so that the worker builds again.
        """
        shift = self._late_shift_s(traj)
        shifted = replace(traj, start_stamp_s=traj.start_stamp_s + shift) if shift else traj
        return TrajectoryBasis(
            requested=traj,
            traj=shifted,
            shift_s=shift,
            grid_anchor_s=self._grid_phase_s(),
            continue_from=self._in_force_at(shifted.start_stamp_s),
            revision=self._revision,
        )

    def _late_shift_s(self, traj: ReferenceTrajectory) -> float:
        """The shift of a trajectory that came late while holding (:meth:`set_trajectory`)."""
        if (
            self._last_stamp is not None
            and self._mode in ("idle", "hold")
            and traj.start_stamp_s <= self._last_stamp + STAMP_EPS_S
            and self._waits_at_start(traj, self._last_stamp)
        ):
            return self._last_stamp + self.dt_s - traj.start_stamp_s
        return 0.0

    def _grid_phase_s(self) -> float:
        """The phase of the tick grid (the last tick seen modulo the period), exact in ns:
        the grid of a feedforward does not depend on which tick it was built after."""
        if self._last_stamp is None:
            return 0.0
        period_ns = round(self.dt_s * 1e9)
        return (round(self._last_stamp * 1e9) % period_ns) * 1e-9

    def build_trajectory(self, basis: TrajectoryBasis) -> PreparedTrajectory:
        """The feedforward of ``basis.traj`` (pure: safe in another thread than ``step``)."""
        traj = basis.traj
        ff = build_feedforward(
            self.profile.feedforward,
            traj,
            self.vehicle,
            self.dt_s,
            self.K_nominal,
            grid_anchor_s=basis.grid_anchor_s,
            rotor_drag=self.profile.nominal_rotor_drag,
            u1_limits_mps2=(self.u1_min, self.u1_max),
            euler_acc_max_rad_s2=self.acc_max,
            continue_from=basis.continue_from,
        )
        end = HoldTarget(
            (float(traj.pos_w_m[-1, 0]), float(traj.pos_w_m[-1, 1]), float(traj.pos_w_m[-1, 2])),
            float(traj.euler_rad[-1, 2]),
            "trajectory_end",
        )
        return PreparedTrajectory(ff, end, basis.shift_s, basis)

    def basis_is_current(self, basis: TrajectoryBasis) -> bool:
        """Whether :meth:`trajectory_basis` would give the same basis now."""
        return basis.revision == self._revision and self._late_shift_s(basis.requested) == (
            basis.shift_s
        )

    def install_trajectory(self, prepared: PreparedTrajectory) -> bool:
        """Schedule a built trajectory; False (nothing changed) if its basis is stale.

        Atomic between two :meth:`step` calls: the new trajectory takes over at the first
        tick at or after its start, until then the current reference is flown.
        """
        if not self.basis_is_current(prepared.basis):
            return False
        ff = prepared.feedforward
        # A trajectory replaces every one scheduled to start at or after its own start.
        self._pending = [p for p in self._pending if p[0].start_stamp_s < ff.start_stamp_s]
        self._pending.append((ff, prepared.end))
        self._revision += 1
        return True

    def _in_force_at(self, stamp_s: float) -> Feedforward | None:
        """The trajectory's feedforward that would fly at ``stamp_s`` (None: a hold)."""
        flying = [p[0] for p in self._pending if p[0].start_stamp_s <= stamp_s + STAMP_EPS_S]
        if flying:
            return flying[-1]
        if self._active is not None and stamp_s <= self._active[0].end_stamp_s + STAMP_EPS_S:
            return self._active[0]
        return None

    def _select_source(self, stamp_s: float) -> Source:
        due = [p for p in self._pending if p[0].start_stamp_s <= stamp_s + STAMP_EPS_S]
        if due:
            self._active = due[-1]
            self._pending = self._pending[len(due) :]
            self._revision += 1
        if self._active is not None and stamp_s > self._active[0].end_stamp_s + STAMP_EPS_S:
            self._set_hold(self._active[1])
            self._active = None
            self._revision += 1
        if self._active is not None:
            return self._active[0]
        assert self._hold_source is not None
        return self._hold_source

    def _set_hold(self, target: HoldTarget) -> None:
        self._hold = target
        self._hold_source = _HoldSource(target, self.vehicle.gravity_mps2)

    # --- the law ------------------------------------------------------------------------

    def _law(self, source: Source, x: FloatArray, stamp_s: float) -> tuple[FloatArray, FloatArray]:
        """Eq. 5 split into ``(u_ff, -K (x - x_ref))``."""
        u_ff, u_fb, _, _ = self._law_parts(source, x, stamp_s)
        return u_ff, u_fb

    def _law_parts(
        self, source: Source, x: FloatArray, stamp_s: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """``(u_ff, -K e, e, psi_ref)``: eq. 5 and the error it used (heading frame)."""
        x_ref, u_ff = source.at(stamp_s)
        e = self._error(x, x_ref)
        return u_ff, np.asarray(-(self.K @ e), dtype=float), e, float(x_ref[PSI])

    def _error(self, x: FloatArray, x_ref: FloatArray) -> FloatArray:
        p = self.profile
        return saturate_error(
            tracking_error(x, x_ref),
            p.max_horizontal_error_m,
            p.max_vertical_error_m,
            p.max_velocity_error_mps,
        )

    def _blend(self, stamp_s: float) -> FloatArray:
        tau = self.profile.switch_blend_s
        if tau <= 0.0:
            return np.zeros(4)
        return np.asarray(
            self._blend_offset * math.exp(-max(stamp_s - self._blend_stamp, 0.0) / tau),
            dtype=float,
        )

    def _start_blend(self, stamp_s: float, u_old: FloatArray, u_new: FloatArray) -> None:
        self._blend_offset = self._blend(stamp_s) + (u_old - u_new)
        self._blend_stamp = stamp_s

    def _command(
        self,
        stamp_s: float,
        u: FloatArray,
        euler: FloatArray,
        rate: FloatArray,
        *,
        blind: bool = False,
    ) -> ActuatorCommand:
        requested = u
        u = limit_input(u, self.u1_min, self.u1_max, self.acc_max)
        w_des = self.mixer.rotor_speeds(u, euler, rate)
        w_cmd = self.lag.command(stamp_s, w_des, self.dt_s, blind=blind)
        if self.integrator.enabled:
            self._last_limited = self._limited(requested, u, w_des)
        # What the rotors will deliver on average over the hold, after saturation and lag:
        # the input the failsafe dead-reckons with and recovery blends from (worked out
        # only when needed, see _applied_input).
        self._last_u = u
        self._last_mean_sq = self.lag.model_mean_sq  # the file's lag: what the rotors do
        self._last_attitude = (euler, rate)
        self._last_stamp = stamp_s
        return ActuatorCommand(stamp_s, w_cmd)

    def _limited(self, requested: FloatArray, u: FloatArray, w_des: FloatArray) -> tuple[bool, ...]:
        """Per input: limited by :func:`limit_input`, or by the rotors (then every input):
        a rotor at its speed limit, or a lead the motor limits cut (the hold's mean square
        is not the one asked for)."""
        w2 = w_des * w_des
        rotors = bool(
            np.any(w2 >= self.mixer.w2_max * (1.0 - 1e-9))
            or np.any(w2 <= self.mixer.w2_min * (1.0 + 1e-9) + 1e-9)
        )
        mean_sq = self.lag.last_mean_sq
        if mean_sq is not None and np.any(np.abs(mean_sq - w2) > 1e-3 * w2):
            rotors = True
        return tuple(rotors or bool(requested[j] != u[j]) for j in range(4))

    def step(self, state: VehicleState) -> ActuatorCommand:
        """The command for the tick at ``state.stamp_s`` (held until the next tick).

        A non-finite state gives the failsafe command (see :meth:`failsafe_step`).
        """
        stamp = float(state.stamp_s)
        if not math.isfinite(stamp):
            raise ControllerError(f"state stamp: expected a finite time, got {stamp}")
        x = state.as_vector()
        if not np.isfinite(x).all():
            return self.failsafe_step(stamp)
        if self._hold is None:
            self._set_hold(
                HoldTarget(
                    (float(state.pos_w_m[0]), float(state.pos_w_m[1]), float(state.pos_w_m[2])),
                    float(state.euler_rad[2]),
                    "first_state",
                )
            )
        if self._mode == "idle":
            self.integrator.reset()  # the first state: nothing integrated yet
        previous = self._source
        source = self._select_source(stamp)
        landed = self._ground_rules(stamp, x)
        if landed and source is not self._hold_source:
            assert self._active is not None
            source = self._active[0]  # the clock held: shifted to wait at the plan's start
        u_ff, u_fb, error, psi_ref = self._law_parts(source, x, stamp)
        u = u_ff + u_fb
        if self.integrator.enabled:
            u = u + self.integrator.term(psi_ref)
        if landed and source is not self._hold_source:
            assert self.ground is not None
            u = u + np.array([self.ground.ramp(self.dt_s), 0.0, 0.0, 0.0])
        if self._mode == "failsafe" and self._last_u is not None:
            applied = self._applied_input()
            assert applied is not None
            self._start_blend(stamp, applied, u)  # recovery: no jump either
        elif previous is not None and _unshifted(source) is not _unshifted(previous):
            # Only the feedback is blended: the new feedforward is what the trajectory needs
            # from its first tick on (blending it away would be a lasting error, since the
            # horizontal loop of the paper's weights barely corrects).
            self._start_blend(stamp, self._law(previous, x, stamp)[1], u_fb)
        self._source = source
        self._mode = "hold" if source is self._hold_source else "track"
        self._last_x = x
        command = self._command(
            stamp, u + self._blend(stamp), state.euler_rad, state.euler_rate_rad_s
        )
        # after the command: xi_{k+1} = xi_k + dt e_k (the augmented model of the design);
        # held on the pad (quad_lqr/takeoff.py)
        if not landed:
            self.integrator.update(error, psi_ref, self._last_limited, float(u_ff[0]))
        return command

    def take_liftoff(self) -> dict[str, float] | None:
        """The lift-off of the last :meth:`step` (once; None otherwise): the clock hold [s],
        the ramp and the trim handed to the integrator [m/s^2], the rise and climb rate."""
        out, self._liftoff = self._liftoff, None
        return out

    def _ground_rules(self, stamp_s: float, x: FloatArray) -> bool:
        """A ground start's rules at this tick (quad_lqr/takeoff.py); whether still landed.

        Lift-off hands the ramp over (integrator trim, the rest blended out); landed with a
        plan in force, every installed trajectory is shifted by the time since the last
        held tick, so the reference stays at the plan's start.
        """
        ground = self.ground
        if ground is None or not ground.landed:
            return False
        ground.on_state(x)
        last_u1 = None if self._last_u is None else float(self._last_u[0])
        if last_u1 is not None and ground.lifted_off(x, last_u1):
            previous = self._last_x
            accel = 0.0 if previous is None else (float(x[5]) - float(previous[5])) / self.dt_s
            ramp = ground.ramp_mps2
            trim = ground.lift_off(stamp_s, accel, last_u1)
            trim = self.integrator.add_thrust(trim) if self.integrator.enabled else 0.0
            self._liftoff = {
                "clock_hold_s": self.clock_hold_s,
                "ramp_mps2": ramp,
                "trim_mps2": trim,
                "rise_m": float(x[2]) - float(ground.rest_z_m or 0.0),
                "climb_mps": float(x[5]),
            }
            self._blend_offset = self._blend(stamp_s) + np.array([ramp - trim, 0.0, 0.0, 0.0])
            self._blend_stamp = stamp_s
            self._held_at = None
            return False
        if self._active is None:
            return True  # no plan yet: resting, nothing to hold
        if self._held_at is not None and stamp_s - self._held_at > STAMP_EPS_S:
            self._shift_trajectories(stamp_s - self._held_at)
        self._held_at = stamp_s
        return True

    def _shift_trajectories(self, shift_s: float) -> None:
        """Fly every installed trajectory ``shift_s`` later (the held clock)."""
        self.clock_hold_s += shift_s
        if self._active is not None:
            self._active = (ShiftedFeedforward(self._active[0], shift_s), self._active[1])
        self._pending = [(ShiftedFeedforward(ff, shift_s), end) for ff, end in self._pending]
        self._revision += 1

    def _applied_input(self) -> FloatArray | None:
        """The eq. 12 input the last command actually delivers (after saturation and lag)."""
        if self._last_u is None or self._last_mean_sq is None or self._last_attitude is None:
            return self._last_u
        return self.mixer.input_from_squared_speeds(self._last_mean_sq, *self._last_attitude)

    def failsafe_step(self, stamp_s: float) -> ActuatorCommand:
        """Blind command: level, zero rates, descend at ``failsafe_descent_mps``.

        The last good state is dead-reckoned to ``stamp_s`` with the held model and the
        commands already sent; the stiff nominal gain levels that prediction (it is the
        controller's own model, so there is no noise to amplify). With no state ever seen,
        the rotors get the hover speed.
        """
        if self._last_x is None or self._last_stamp is None or self._last_u is None:
            self._mode = "failsafe"
            w = np.full(4, self.vehicle.hover_rotor_speed_rad_s)
            return ActuatorCommand(stamp_s, self.lag.command(stamp_s, w, self.dt_s, blind=True))
        # Dead-reckon at most MAX_DEAD_RECKONING_S per call: the model integrates in 10 ms
        # substeps, and a clock that jumps by 1e9 s (another /clock publisher) would
        # otherwise hold the control loop for hours. Further than that blind, the prediction
        # means nothing anyway; the failsafe levels and descends from where it got to.
        elapsed = min(stamp_s - self._last_stamp, MAX_DEAD_RECKONING_S)
        x = self._last_x
        applied = self._applied_input()
        assert applied is not None
        if elapsed > STAMP_EPS_S:
            model_input = applied
            if self.integrator.enabled:
                # the integral thrust is taken for what the plant needs beyond the model (a
                # thrust offset): the model predicts with the input it would need for the
                # same motion
                model_input = applied - self.integrator.thrust_term()
            x = self._model.step(x, model_input, elapsed)
        x_ref = x.copy()
        x_ref[3:6] = (0.0, 0.0, -self.profile.failsafe_descent_mps)
        x_ref[6:8] = 0.0
        x_ref[9:12] = 0.0
        u_ff = np.array([self.vehicle.gravity_mps2, 0.0, 0.0, 0.0])
        # the integrator is held: its thrust and tilt keep applying, nothing is integrated
        u = u_ff - self.K_nominal @ self._error(x, x_ref)
        if self.integrator.enabled:
            u = u + self.integrator.thrust_term()  # held: its thrust only (quad_lqr/integral.py)
        if self._mode != "failsafe":
            self._start_blend(stamp_s, applied, u)
        self._mode = "failsafe"
        self._last_x = x
        euler, rate = x[6:9], x[9:12]
        return self._command(stamp_s, u + self._blend(stamp_s), euler, rate, blind=True)
