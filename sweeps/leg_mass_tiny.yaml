# A tiny sweep of the walker with leg mass for the tests (test/test_sweep_walkers.py): the leg mass
# at 0.1 (the shipped walker) and 0.2 kg x 3 velocities on a coarse grid, the paper's weights.
model: leg_mass
velocities: [1.0, 2.5, 5.0]                # desired v (m/s) solved in every cell
schedule:                                  # closed-loop settle test: policies by design v
  velocities: [1.0, 5.0, 2.5]
  hold: 5.0                                # s per entry
fixed:                                     # coarse grid: 16 x 4 x 3 states x 11 step angles x 5 torques
  n_pitch_rates: 16
  swing_angle_step: 0.3
  swing_rate_step: 1.5
  step_angle_min: 0.3
  step_angle_max: 0.8
  step_angle_step: 0.05
  torque_step: 0.5
axes:
  leg_mass: [0.1, 0.2]                     # kg on each leg (0.1: the shipped walker)
