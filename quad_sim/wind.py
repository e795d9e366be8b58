"""Wind: mean drift plus Dryden gusts (MIL-F-8785C shaping filters), seeded.

The paper's "translational drift and random gusting" (section 6.1). Gust components are
generated in a frame aligned with the mean horizontal wind (``u`` along the drift, ``v``
across it, ``w`` vertical; world x when there is no drift) and rotated into the world frame.
Each component has standard deviation ``sigma`` (``WindSpec.gust_sigma_mps``, the
low-altitude isotropic case) and the Dryden spectra with the length scale ``L``
(``WindSpec.gust_length_m``), in time-frequency form with the correlation time ``T = L / V``:

* longitudinal ``H_u(s) = 1 / (1 + T s)``: autocorrelation ``sigma^2 exp(-t / T)``;
* lateral and vertical ``H_v(s) = (1 + sqrt(3) T s) / (1 + T s)^2``: autocorrelation
  ``sigma^2 (1 - t / (2 T)) exp(-t / T)``.

**Correlation time.** Dryden turbulence is frozen in space and ``V`` is the speed at which
the vehicle moves through it, i.e. the airspeed. A rotorcraft hovers at airspeeds near zero,
where ``L / V`` would be unbounded, so ``V = max(airspeed, V_min)`` with ``V_min`` from
``config/sim.yaml`` (``gust_min_airspeed_mps``, 1 m/s: the speed at which the air itself
carries the turbulence past a hovering vehicle in a light breeze). With L = 5 m a hovering
vehicle sees gusts correlated over 5 s.

**Sampling.** The process is advanced exactly (matrix exponential of the filter, discrete
noise covariance ``P - Phi P Phi^T`` from the stationary covariance ``P``) on the control-tick
grid and linearly interpolated in between (the sim's integrator takes the wind linear in
time over each hold). The filter states are normalised to unit variance, so changing the
mission's sigma or length scale rescales the gusts without a transient; ``T`` is
re-evaluated at every tick from the current airspeed.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DrydenGusts",
    "along_wind_rotation",
    "correlation_time_s",
    "dryden_autocorrelation",
    "lateral_transition",
]


FloatArray = NDArray[np.float64]

# Lateral/vertical filter in normalised time s = t / T, controllable canonical form of
# (1 + sqrt(3) s) / (1 + s)^2: x1' = x2, x2' = -x1 - 2 x2 + b xi, y = x1 + sqrt(3) x2.
_SQRT3 = math.sqrt(3.0)
# Stationary covariance for b = 1 (Lyapunov A P + P A^T + B B^T = 0 solved by hand):
# P = [[1/4, 0], [0, 1/4]], so var(y) = (1 + 3) / 4 = 1 and b = 1 gives unit variance.
_P_LATERAL = np.diag([0.25, 0.25])
_C_LATERAL = np.array([1.0, _SQRT3])


def lateral_transition(ds: float) -> FloatArray:
    """``exp(A ds)`` of the normalised lateral filter (double pole at -1)."""
    e = math.exp(-ds)
    return e * np.array([[1.0 + ds, ds], [-ds, 1.0 - ds]])


def dryden_autocorrelation(lag_s: FloatArray, corr_time_s: float) -> FloatArray:
    """Normalised autocorrelation of the (longitudinal, lateral, vertical) components.

    Returns shape ``(len(lag), 3)``: ``exp(-t/T)``, and ``(1 - t/(2T)) exp(-t/T)`` twice.
    """
    r = np.asarray(lag_s, dtype=float) / corr_time_s
    lon = np.exp(-r)
    lat = (1.0 - 0.5 * r) * np.exp(-r)
    return np.stack([lon, lat, lat], axis=1)


class DrydenGusts:
    """Three Dryden gust components with unit variance, advanced in exact discrete steps."""

    def __init__(self, rng: np.random.Generator) -> None:
        self._rng = rng
        # Start in the stationary distribution so statistics hold from t = 0.
        self._lon = float(rng.standard_normal())
        chol = np.linalg.cholesky(_P_LATERAL)
        self._lat: FloatArray = np.asarray(chol @ rng.standard_normal(2), dtype=float)
        self._ver: FloatArray = np.asarray(chol @ rng.standard_normal(2), dtype=float)
        self._cache: tuple[float, float, FloatArray, FloatArray] | None = None

    @property
    def normalised_wind(self) -> FloatArray:
        """Current ``(u, v, w)`` in units of sigma (along-wind frame)."""
        return np.array([self._lon, _C_LATERAL @ self._lat, _C_LATERAL @ self._ver])

    def _discrete(self, ds: float) -> tuple[float, FloatArray, FloatArray]:
        if self._cache is not None and self._cache[0] == ds:
            _, a, phi, chol = self._cache
            return a, phi, chol
        a = math.exp(-ds)
        phi = lateral_transition(ds)
        q = _P_LATERAL - phi @ _P_LATERAL @ phi.T
        factor: FloatArray = np.asarray(np.linalg.cholesky(q + 1e-18 * np.eye(2)), dtype=float)
        self._cache = (ds, a, phi, factor)
        return a, phi, factor

    def step(self, dt_s: float, corr_time_s: float) -> FloatArray:
        """Advance by ``dt_s`` with correlation time ``T``; returns the new normalised wind."""
        if not (dt_s > 0.0 and corr_time_s > 0.0):
            raise ValueError(f"gust step: expected dt > 0 and T > 0, got {dt_s}, {corr_time_s}")
        a, phi, chol = self._discrete(dt_s / corr_time_s)
        n = self._rng.standard_normal(5)
        self._lon = a * self._lon + math.sqrt(1.0 - a * a) * n[0]
        self._lat = phi @ self._lat + chol @ n[1:3]
        self._ver = phi @ self._ver + chol @ n[3:5]
        return self.normalised_wind


def along_wind_rotation(drift_w_mps: FloatArray) -> FloatArray:
    """Rotation from the along-wind gust frame (u, v, w) to the world frame."""
    dx, dy = float(drift_w_mps[0]), float(drift_w_mps[1])
    heading = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-12 else 0.0
    c, s = math.cos(heading), math.sin(heading)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: Airspeeds no flight reaches [m/s]: a diverged (tumbling, overflowing) state is taken at this
#: speed, where the gusts decorrelate within one step, instead of a correlation time of 0
#: that the filter cannot take (it raised and stopped the sim: seen in campaigns of the paper
#: gains under per-motor noise).
MAX_AIRSPEED_MPS = 1e4


def correlation_time_s(length_m: float, airspeed_mps: float, min_airspeed_mps: float) -> float:
    """Dryden ``T = L / max(airspeed, V_min)`` (see the module docstring), the airspeed capped
    at :data:`MAX_AIRSPEED_MPS` (a non-finite one taken as that)."""
    speed = min(airspeed_mps, MAX_AIRSPEED_MPS) if math.isfinite(airspeed_mps) else MAX_AIRSPEED_MPS
    return length_m / max(speed, min_airspeed_mps)
