"""quad_lqr: LQR design, stability region and the tracking law (paper sections 2-3)."""
