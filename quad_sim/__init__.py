"""quad_sim: full nonlinear quadrotor with rotors, motors, wind and noise (paper section 6)."""
