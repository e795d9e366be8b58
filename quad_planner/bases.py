"""Basis functions of the flat-output parameterisation (paper eqs. 30-34), on scaled time.

Each flat output is ``f(t) = sum_{k=0..M} a_k Gamma_k(t)`` (eq. 30), so the search space is
R^(4(M+1)). All four bases are evaluated on the scaled time ``tau = t / T`` in [0, 1], so
the same (well conditioned) basis matrices serve every horizon ``T`` (5-30 s); time
derivatives follow by the chain rule ``d^j/dt^j = T^-j d^j/dtau^j``.

* ``polynomial`` (eq. 31): ``Gamma_k = tau^k``.
* ``chebyshev`` (eq. 32): ``Gamma_k = T_k(x)``, ``T_k(cos y) = cos(k y)``, with ``x = 2 tau - 1``
  mapping the horizon onto [-1, 1] where the polynomials are bounded by 1.
* ``laguerre`` (eq. 33): ``Gamma_k = L_k(s)`` by the recurrence ``(k+1) L_{k+1} = (2k + 1 - s)
  L_k - k L_{k-1}``, ``L_0 = 1``, ``L_1 = 1 - s``, on ``s = 2 M tau``. Laguerre polynomials
  are orthogonal on [0, inf) under ``e^-s``, and their zeros spread over (0, ~4M); on
  ``[0, 2M]`` the basis matrix is best conditioned (cond ~ 8e3 at M = 10, against 1e15 on
  ``s = tau`` and 9e7 on ``s = 4M tau``). The paper used ``s = t`` in seconds; for its
  horizons of 7-25 s and orders near 10 that is in the same regime.
* ``taylor`` (eq. 34): ``Gamma_k = s^k / k!`` with ``s = M tau`` (the factorials balance the
  powers over the horizon).

Derivatives in ``s`` come from the same recurrences (``L_k' = L_{k-1}' - L_{k-1}``,
Chebyshev via numpy's Chebyshev series), never through monomial coefficients, so they stay
accurate at high order.
"""

from __future__ import annotations

from math import factorial

import numpy as np
from numpy.polynomial import chebyshev
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BASES",
    "basis_derivs",
    "evaluate",
    "time_scale",
]


FloatArray = NDArray[np.float64]

BASES = ("polynomial", "laguerre", "chebyshev", "taylor")


def time_scale(basis: str, order: int) -> float:
    """``ds/dtau`` of the basis' own variable ``s`` (see the module docstring)."""
    if basis == "laguerre":
        return 2.0 * order
    if basis == "taylor":
        return float(order)
    if basis == "chebyshev":
        return 2.0
    if basis == "polynomial":
        return 1.0
    raise ValueError(f"basis: expected one of {BASES}, got {basis!r}")


def _laguerre(s: FloatArray, order: int, count: int) -> FloatArray:
    """Recurrence 33 for ``L_k(s)`` and ``d^j/ds^j L_k`` for ``j < count``: (count, N, M+1)."""
    out = np.zeros((count, s.size, order + 1))
    out[0, :, 0] = 1.0
    if order >= 1:
        out[0, :, 1] = 1.0 - s
        if count > 1:
            out[1, :, 1] = -1.0
    for k in range(1, order):
        # (k+1) L_{k+1} = (2k+1-s) L_k - k L_{k-1}, differentiated j times in s:
        # (k+1) L_{k+1}^(j) = (2k+1-s) L_k^(j) - j L_k^(j-1) - k L_{k-1}^(j).
        for j in range(count):
            val = (2 * k + 1 - s) * out[j, :, k] - k * out[j, :, k - 1]
            if j > 0:
                val -= j * out[j - 1, :, k]
            out[j, :, k + 1] = val / (k + 1)
    return out


def _chebyshev(x: FloatArray, order: int, count: int) -> FloatArray:
    out = np.zeros((count, x.size, order + 1))
    eye = np.eye(order + 1)
    for k in range(order + 1):
        c = eye[k]
        for j in range(count):
            out[j, :, k] = chebyshev.chebval(x, c)
            c = chebyshev.chebder(c) if c.size > 1 else np.zeros(1)
    return out


def _powers(s: FloatArray, order: int, count: int, *, scaled: bool) -> FloatArray:
    """``s^k`` (or ``s^k / k!``) and derivatives in ``s``."""
    out = np.zeros((count, s.size, order + 1))
    for k in range(order + 1):
        for j in range(min(count, k + 1)):
            coef = 1.0 / factorial(k - j) if scaled else factorial(k) / factorial(k - j)
            out[j, :, k] = coef * s ** (k - j)
    return out


def basis_derivs(basis: str, order: int, tau: ArrayLike, count: int = 5) -> FloatArray:
    """``d^j/dtau^j Gamma_k(tau)`` for ``j < count``, shape (count, N, M+1).

    Multiply derivative ``j`` by ``T^-j`` for time derivatives of a horizon ``T``.
    """
    if basis not in BASES:
        raise ValueError(f"basis: expected one of {BASES}, got {basis!r}")
    if order < 1:
        raise ValueError(f"order: expected at least 1, got {order}")
    t = np.atleast_1d(np.asarray(tau, dtype=float))
    scale = time_scale(basis, order)
    if basis == "laguerre":
        out = _laguerre(scale * t, order, count)
    elif basis == "chebyshev":
        out = _chebyshev(scale * t - 1.0, order, count)
    else:
        out = _powers(scale * t, order, count, scaled=basis == "taylor")
    out *= (scale ** np.arange(count))[:, None, None]  # chain rule ds/dtau
    return out


def evaluate(  # noqa: PLR0917 (a numerical function of six arrays and numbers)
    basis: str,
    order: int,
    coefficients: ArrayLike,
    t_s: ArrayLike,
    horizon_s: float,
    count: int = 5,
) -> FloatArray:
    """Flat outputs and time derivatives ``0..count-1`` at times ``t_s``: (count, N, 4).

    ``coefficients``: (M+1, 4), columns ``x, y, z, psi``. Times beyond the horizon are
    clamped (the plan holds its end point: velocity and higher derivatives are not
    extrapolated, which is exact for a plan that ends at rest).
    """
    coef = np.asarray(coefficients, dtype=float)
    t = np.atleast_1d(np.asarray(t_s, dtype=float))
    tau = np.clip(t / horizon_s, 0.0, 1.0)
    mats = basis_derivs(basis, order, tau, count)
    out = np.einsum("jnk,kc->jnc", mats, coef)
    out *= (horizon_s ** -np.arange(count, dtype=float))[:, None, None]
    beyond = (t > horizon_s) | (t < 0.0)
    out[1:, beyond, :] = 0.0
    return np.asarray(out, dtype=float)
