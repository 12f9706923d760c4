# A tiny sweep of the walker with a torso for the tests (test/test_sweep_walkers.py): the torso
# weight of eq. (5) at 1 and 4 x the paper's x 3 velocities on a coarse grid, one round of local refinement.
model: torso
velocities: [1.0, 2.5, 5.0]                # desired v (m/s) solved in every cell
schedule:                                  # closed-loop settle test: policies by design v
  velocities: [1.0, 5.0, 2.5]
  hold: 5.0                                # s per entry
fixed:                                     # coarse grid: 31 x 4 states x 10 step angles x 5 torques x 4 targets
  n_pitch_rates: 31
  torso_state_step: 0.2
  torso_target_step: 0.2
  step_angle_step: 0.08
  torque_step: 0.5
  refine_levels: 1
axes:
  torso: [100.0, 400.0]                    # w_torso of eq. (5) (paper 100)
