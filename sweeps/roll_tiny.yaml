# A tiny sweep of the 3D walker with roll for the tests (test/test_sweep_walkers.py): the swing
# weight of eq. (4) at 1/2 and 1 x the paper's x 3 velocities on a coarse grid.
model: roll
velocities: [1.0, 2.5, 5.0]                # desired v (m/s) solved in every cell
schedule:                                  # closed-loop settle test: policies by design v
  velocities: [1.0, 5.0, 2.5]
  hold: 5.0                                # s per entry
fixed:                                     # coarse grid: 16 x 5 x 5 states x 7 step angles x 9 step rolls x 5 torques
  n_pitch_rates: 16
  roll_step: 0.125
  roll_rate_step: 0.25
  step_angle_max: 0.8
  step_angle_step: 0.1
  step_roll_step: 0.125
  torque_step: 0.5
  refine_levels: 1                         # one level of the action search (shipped 2)
axes:
  swing: [0.5, 1.0]                        # w_swing of eq. (4) (paper 1)
