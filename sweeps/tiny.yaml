# A tiny sweep for the tests (test/test_sweep.py): 3 x 3 weights
# x 4 velocities on a coarse grid; each cell takes well under a second.
model: planar
velocities: [0.75, 1.0, 2.5, 5.0]         # desired v (m/s) solved in every cell
schedule:                                  # closed-loop settle test: policies by design v
  velocities: [1.0, 2.5, 0.75, 5.0, 1.0]
  hold: 4.0                                # s per entry
fixed:                                     # coarse grid: 31 states x 19 step angles x 9 torques
  n_states: 31
  step_angle_step: 0.05
  torque_step: 0.25
axes:
  torque: [5.0, 10.0, 20.0]                # w_torque of eq. (3) (paper 10)
  swing: [0.5, 1.0, 2.0]                   # w_swing of eq. (3) (paper 1)
