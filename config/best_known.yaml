note: 'Best-known optima of eq. 29 for the paper''s missions from hover at the origin
  (order 30, IPOPT tol 1e-09); made by: python -m quad_planner.reference --write'
missions:
  well:
    cost_mps: 0.553224
    cost_bound_mps: 0.53373
    basis: chebyshev
    order: 30
    ipopt_tol: 1.0e-09
    iterations: 15
    solver_status: Solve_Succeeded
  vertical:
    cost_mps: 0.696714
    cost_bound_mps: 0.696429
    basis: chebyshev
    order: 30
    ipopt_tol: 1.0e-09
    iterations: 9
    solver_status: Solve_Succeeded
  obstacle:
    cost_mps: 0.421216
    cost_bound_mps: 0.420393
    basis: chebyshev
    order: 30
    ipopt_tol: 1.0e-09
    iterations: 20
    solver_status: Solve_Succeeded
