"""quad_planner: optimal trajectories in flat-output space (paper sections 4-5)."""
