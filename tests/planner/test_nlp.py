"""The NLP's lifted Hessian of the Lagrangian against CasADi's own (pure, no solve)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from quad_planner.nlp import NlpKey, NlpSettings, TrajectoryNlp, ipopt_options


@pytest.mark.parametrize("basis", ["laguerre", "polynomial"])
def test_lifted_hessian_is_casadis_hessian_of_the_lagrangian(basis: str) -> None:
    """``A^T H_q A`` over the lifted samples is the same matrix as CasADi's symbolic Hessian
    of the expressions in the free coefficients, at a random point, with every kind of
    constraint (sphere, column, shaft, geofence) and random multipliers."""
    key = NlpKey(basis, 8, 1, 1, 1, end_at_rest=True, geofence=True)
    settings = NlpSettings(
        collocation_points=6,
        obstacle_points=8,
        quadrature_points=5,
        cost_weights=(1.0, 1.0, 1.0),
        shaft_rounding_m=1.0,
        gravity_mps2=9.81,
    )
    nlp = TrajectoryNlp(key, settings, ipopt_options(10, 1.0, 1e-6))
    x, par, objective, g = nlp._slsqp_exprs
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", nlp.n_g)
    exact = ca.Function(
        "exact", [x, par, lam_f, lam_g], [ca.hessian(lam_f * objective + ca.dot(lam_g, g), x)[0]]
    )
    rng = np.random.default_rng(3)
    for _ in range(3):
        args = (
            rng.normal(size=nlp.n_x),
            rng.uniform(0.5, 2.0, size=nlp.n_params),
            rng.uniform(0.5, 2.0),
            rng.normal(size=nlp.n_g),
        )
        want = np.asarray(ca.densify(exact(*args)), dtype=float)
        got = np.asarray(ca.densify(nlp._hess_lag(*args)), dtype=float)
        np.testing.assert_allclose(got, np.triu(want), rtol=0, atol=1e-9 * np.abs(want).max())
