"""From the control input of eq. 12 to four rotor-speed commands (eqs. 6-9, 13-14).

``u = [u1, phi_dd, theta_dd, psi_dd]`` becomes

1. the body angular acceleration ``omega_dot_b = W eta_dd + W_dot eta_dot`` (the kinematic
   part of eq. 14, :func:`quad_msgs_py.attitude.body_acc_from_euler_acc`);
2. the body torques of Euler's equation ``tau = J omega_dot + omega x J omega`` and the
   thrust ``T = m u1``;
3. squared rotor speeds through the inverse of the mixer of eqs. 6-9
   (:attr:`quad_msgs_py.vehicle.VehicleParams.mixer`), with a saturation policy that keeps
   the thrust first, then roll/pitch, and gives up yaw torque first;
4. rotor speeds ``sqrt`` of those, optionally with a lead that cancels the first-order motor
   lag on average over each hold interval (:class:`MotorLagCompensator`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import NDArray

from quad_msgs_py.vehicle import VehicleParams, input_from_squared_speeds

__all__ = [
    "MotorLagCompensator",
    "RotorMixer",
]


FloatArray = NDArray[np.float64]


def _max_scale(base: list[float], delta: list[float], lo: float, hi: float) -> float:
    """Largest ``s`` in [0, 1] with ``lo <= base + s delta <= hi`` (``base`` inside)."""
    s = 1.0
    for b, d in zip(base, delta, strict=True):
        if d > 0.0 and b + d > hi:
            s = min(s, max(hi - b, 0.0) / d)
        elif d < 0.0 and b + d < lo:
            s = min(s, max(b - lo, 0.0) / -d)
    return s


class RotorMixer:
    """Eqs. 6-9 and 14 for one vehicle: ``(u, attitude, rates) -> squared rotor speeds``."""

    def __init__(self, vehicle: VehicleParams) -> None:
        self.vehicle = vehicle
        self.mass_kg = vehicle.mass_kg
        self.inertia = np.asarray(vehicle.inertia_kg_m2, dtype=float)
        self._j = [float(v) for v in self.inertia.reshape(-1)]
        mixer_inv = np.linalg.inv(np.asarray(vehicle.mixer, dtype=float))
        # Columns: squared speeds per unit thrust, roll-pitch torque and yaw torque.
        self._thrust_col = mixer_inv[:, 0].copy()
        self._rp_cols = mixer_inv[:, 1:3].copy()
        self._yaw_col = mixer_inv[:, 3].copy()
        self._thrust_list = [float(v) for v in self._thrust_col]
        self._rp_list = [(float(a), float(b)) for a, b in self._rp_cols]
        self._yaw_list = [float(v) for v in self._yaw_col]
        self.w2_min = vehicle.rotor_speed_min_rad_s**2
        self.w2_max = vehicle.rotor_speed_max_rad_s**2

    def torque(
        self, euler_rad: FloatArray, euler_rate_rad_s: FloatArray, euler_acc_rad_s2: FloatArray
    ) -> FloatArray:
        """Body torque [N m] that gives the Euler accelerations at this attitude and rate.

        ``omega = W eta_dot``, ``omega_dot = W eta_dd + W_dot eta_dot`` (the same as
        :func:`quad_msgs_py.attitude.body_acc_from_euler_acc`, written out in scalars because
        this runs every tick), then ``tau = J omega_dot + omega x J omega``.
        """
        phi, theta = float(euler_rad[0]), float(euler_rad[1])
        dphi, dtheta, dpsi = (float(v) for v in euler_rate_rad_s)
        ddphi, ddtheta, ddpsi = (float(v) for v in euler_acc_rad_s2)
        cf, sf = math.cos(phi), math.sin(phi)
        ct, st = math.cos(theta), math.sin(theta)
        p = dphi - st * dpsi
        q = cf * dtheta + sf * ct * dpsi
        r = -sf * dtheta + cf * ct * dpsi
        pd = ddphi - st * ddpsi - ct * dtheta * dpsi
        qd = (
            cf * ddtheta
            + sf * ct * ddpsi
            - sf * dphi * dtheta
            + (cf * ct * dphi - sf * st * dtheta) * dpsi
        )
        rd = (
            -sf * ddtheta
            + cf * ct * ddpsi
            - cf * dphi * dtheta
            + (-sf * ct * dphi - cf * st * dtheta) * dpsi
        )
        j = self._j
        jw0 = j[0] * p + j[1] * q + j[2] * r
        jw1 = j[3] * p + j[4] * q + j[5] * r
        jw2 = j[6] * p + j[7] * q + j[8] * r
        return np.array(
            [
                j[0] * pd + j[1] * qd + j[2] * rd + (q * jw2 - r * jw1),
                j[3] * pd + j[4] * qd + j[5] * rd + (r * jw0 - p * jw2),
                j[6] * pd + j[7] * qd + j[8] * rd + (p * jw1 - q * jw0),
            ]
        )

    def squared_speeds(self, thrust_N: float, torque_Nm: FloatArray) -> FloatArray:
        """Inverse mixer with saturation: yaw torque is reduced first, then roll/pitch.

        Thrust is kept whenever the four rotors can give it with zero torque; the result is
        finally clipped to the rotor-speed range. (Scalar code: this runs every tick.)
        """
        lo, hi = self.w2_min, self.w2_max
        t = float(thrust_N)
        tx, ty, tz = float(torque_Nm[0]), float(torque_Nm[1]), float(torque_Nm[2])
        base = [min(max(c * t, lo), hi) for c in self._thrust_list]
        rp = [cx * tx + cy * ty for cx, cy in self._rp_list]
        s_rp = _max_scale(base, rp, lo, hi)
        base = [b + s_rp * d for b, d in zip(base, rp, strict=True)]
        yaw = [c * tz for c in self._yaw_list]
        s_yaw = _max_scale(base, yaw, lo, hi)
        return np.array([min(max(b + s_yaw * d, lo), hi) for b, d in zip(base, yaw, strict=True)])

    def input_from_squared_speeds(
        self, w2: FloatArray, euler_rad: FloatArray, euler_rate_rad_s: FloatArray
    ) -> FloatArray:
        """The eq. 12 input that squared speeds ``w2`` give at this attitude and rate (the
        inverse of :meth:`rotor_speeds`; what saturation actually left of a request)."""
        return input_from_squared_speeds(self.vehicle, w2, euler_rad, euler_rate_rad_s)

    def rotor_speeds(
        self,
        u: FloatArray,
        euler_rad: FloatArray,
        euler_rate_rad_s: FloatArray,
    ) -> FloatArray:
        """Rotor speeds [rad/s] (4,) for the input ``u`` of eq. 12 at the current attitude."""
        tau = self.torque(euler_rad, euler_rate_rad_s, u[1:4])
        w2 = self.squared_speeds(self.mass_kg * float(u[0]), tau)
        return np.sqrt(w2)


class MotorLagCompensator:
    """Lead for the first-order motor ``w_dot = (w_cmd - w) / tau``.

    Thrust and torques are linear in the squared speeds (eqs. 6-9), so the lead makes the
    *mean of w^2* over each hold the one the mixer asked for. From ``w0`` towards command
    ``c``, ``w(t) = c + (w0 - c) e^(-t/tau)``, whose mean square over a hold ``dt`` is
    ``c^2 (1 - 2 b1 + b2) + 2 c w0 (b1 - b2) + w0^2 b2`` with
    ``b_n = (tau / (n dt)) (1 - exp(-n dt / tau))``; the positive root of that quadratic
    equal to ``w_des^2`` is the command. (Matching the mean of ``w`` instead leaves a bias
    in the sum of squares that shows up as a yaw torque.) The speeds at the ticks are not
    measured, so they are predicted from the commands sent (after the rotor-speed limits,
    as the motors see them).

    ``lead_scale`` designs the lead (and its prediction) for a lag that many times the
    vehicle's: a real vehicle's motors are not its file's, and at 10 Hz the lead sets which
    real lags the loop survives (:mod:`quad_lqr.motor_lag`; `tuned` with the file's lead:
    0.35-3.2x). A lead for 1.4x with less rate damping was tried for `tuned` and not kept: it
    lost frames with more roll/pitch authority (docs/results/robustness.md). A ``blind``
    command (the failsafe, which flies its own prediction with a stiff gain and no
    measurement) uses the file's lag, the best estimate of the motors, and so does
    :attr:`model_mean_sq`, the input the failsafe dead-reckons with: a lead for a slower lag
    on motors that are the file's over-drives each change, and the blind prediction drifts
    from the plant (with the 1.4x lead, 16 deg of tilt in 3 s where
    ``tests/lqr/test_controller.py`` allows 3). With ``lead_scale`` 1 both predictions are
    the same numbers (``tests/lqr/test_motor_lag.py``).
    """

    def __init__(
        self, vehicle: VehicleParams, enabled: bool = True, lead_scale: float = 1.0
    ) -> None:
        #: the lag the lead is designed for, and the file's (``blind`` commands)
        self.tau_s = vehicle.motor_time_constant_s * lead_scale
        self.model_tau_s = vehicle.motor_time_constant_s
        self.enabled = enabled and self.tau_s > 0.0
        self.w_min = vehicle.rotor_speed_min_rad_s
        self.w_max = vehicle.rotor_speed_max_rad_s
        # the rotor speeds predicted from the commands sent: with the lead's lag (what the
        # lead inverts) and with the file's (the best estimate of what the rotors do)
        self._w_lead: FloatArray | None = None
        self._w_model: FloatArray | None = None
        self._last_cmd: FloatArray | None = None
        self._last_stamp: float | None = None
        self._last_blind = False
        #: Mean squared rotor speeds over the last hold as the lead planned them: the ones
        #: asked for unless a rotor limit cut the command.
        self.last_mean_sq: FloatArray | None = None
        #: ... and as the file's lag predicts them (the input the plant got, best estimate).
        self.model_mean_sq: FloatArray | None = None

    def reset(self) -> None:
        self._w_lead = None
        self._w_model = None
        self._last_cmd = None
        self._last_stamp = None

    def _advance(self, stamp_s: float) -> None:
        """Predict the rotor speeds at ``stamp_s`` from the last command."""
        if (
            self._w_lead is None
            or self._w_model is None
            or self._last_cmd is None
            or self._last_stamp is None
        ):
            return
        elapsed = max(stamp_s - self._last_stamp, 0.0)
        c = self._last_cmd
        lead_tau = self.model_tau_s if self._last_blind else self.tau_s
        self._w_lead = c + (self._w_lead - c) * _decay(elapsed, lead_tau)
        self._w_model = c + (self._w_model - c) * _decay(elapsed, self.model_tau_s)
        self._last_stamp = stamp_s

    def command(
        self, stamp_s: float, w_des: FloatArray, dt_s: float, *, blind: bool = False
    ) -> FloatArray:
        """The rotor command for the hold ``[stamp_s, stamp_s + dt_s)`` (``blind``: with the
        file's lag, see the class docstring)."""
        self._advance(stamp_s)
        if self._w_lead is None or self._w_model is None:
            start = np.clip(w_des, self.w_min, self.w_max)  # first: rotors are there
            self._w_lead, self._w_model = start, start.copy()
        if blind:
            self._w_lead = self._w_model.copy()  # blind: the lead works from the file's lag
        b1, b2, qa = _hold_coeffs(dt_s, self.model_tau_s if blind else self.tau_s)
        cmd, mean_sq = [], []
        for w0, wd in zip(self._w_lead.tolist(), w_des.tolist(), strict=True):
            qb = 2.0 * w0 * (b1 - b2)
            if self.enabled:
                qc = w0 * w0 * b2 - wd * wd
                c = (-qb + math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa)
            else:
                c = wd
            c = min(max(c, self.w_min), self.w_max)
            cmd.append(c)
            mean_sq.append(qa * c * c + qb * c + w0 * w0 * b2)
        self.last_mean_sq = np.array(mean_sq)
        self._last_cmd = np.array(cmd)
        self.model_mean_sq = self._mean_sq_with_model_lag(self._last_cmd, dt_s)
        self._last_stamp = stamp_s
        self._last_blind = blind
        return self._last_cmd.copy()

    def _mean_sq_with_model_lag(self, cmd: FloatArray, dt_s: float) -> FloatArray:
        """Mean squared rotor speeds over the hold of ``cmd`` under the file's lag."""
        assert self._w_model is not None
        b1, b2, qa = _hold_coeffs(dt_s, self.model_tau_s)
        w0 = self._w_model
        return np.array(
            [
                qa * c * c + 2.0 * w * (b1 - b2) * c + w * w * b2
                for w, c in zip(w0.tolist(), cmd.tolist(), strict=True)
            ]
        )


def _decay(elapsed_s: float, tau_s: float) -> float:
    return math.exp(-elapsed_s / tau_s) if tau_s > 0.0 else 0.0


@functools.lru_cache(maxsize=16)
def _hold_coeffs(dt_s: float, tau_s: float) -> tuple[float, float, float]:
    """``(b1, b2, 1 - 2 b1 + b2)`` of a hold ``dt_s`` through a lag ``tau_s`` (the class
    docstring's mean square); a lag of 0 reaches the command at once."""
    if tau_s <= 0.0:
        return 0.0, 0.0, 1.0
    r = dt_s / tau_s
    b1 = (1.0 - math.exp(-r)) / r
    b2 = (1.0 - math.exp(-2.0 * r)) / (2.0 * r)
    return b1, b2, 1.0 - 2.0 * b1 + b2
