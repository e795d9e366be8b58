# Named disturbance presets (quad_sim/disturbances.py reads this file): what the sim applies
# on `quad run --disturbances NAME` and in each cell of `quad campaign --disturbances A,B`.
# The wind itself (drift vector, gust sigma and length scale, region) is the mission's
# (config/missions.yaml, paper section 6.1); a preset says which parts of it blow and what
# noise the motor voltages get. Units: V.
default: realistic

presets:
  realistic:
    description: >-
      The project's default: the mission's drift and Dryden gusts, and an independent
      Gaussian sample of 0.01 V on each motor's voltage every control tick.
    wind_drift: true
    gusts: true
    voltage_noise: {sigma_V: 0.01, mode: per_motor}
  paper:
    description: >-
      The paper read faithfully (section 6.1): the mission's drift (0.01 / 0.01 / 0.05 m/s),
      Dryden gusts, and "random noise ... added to the voltage input into the model",
      singular: one 0.01 V sample of the supply voltage on all four motors every tick.
    wind_drift: true
    gusts: true
    voltage_noise: {sigma_V: 0.01, mode: common}
  wind:
    description: The mission's drift and gusts, no voltage noise.
    wind_drift: true
    gusts: true
    voltage_noise: {sigma_V: 0.0, mode: per_motor}
  noise:
    description: Per-motor voltage noise of 0.01 V only, no wind.
    wind_drift: false
    gusts: false
    voltage_noise: {sigma_V: 0.01, mode: per_motor}
  none:
    description: No disturbance at all.
    wind_drift: false
    gusts: false
    voltage_noise: {sigma_V: 0.0, mode: per_motor}
