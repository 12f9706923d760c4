# The sweep behind docs/sweep.md: the planar walker's cost weights around the
# paper's (w_torque 10, w_swing 1, w_velocity 10), at three ankle-torque limits,
# on the shipped grid, with the paper's 15 velocities and the Fig. 6 schedule.
#   walker_dp sweep --model planar --spec sweeps/paper_weights.yaml --out out/sweep_paper_weights
#   walker_dp sweep-report out/sweep_paper_weights
# Only weight ratios shape a policy, so w_velocity stays at 10 and the other two
# are swept by factors of 2 either side of the paper's value.
model: planar
velocities: [0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]   # m/s
schedule:                       # the paper's Fig. 6, from standing
  velocities: [2.5, 1.0, 5.0, 0.75, 10.0, 2.5]
  hold: 5.0                     # s per entry
fixed:                          # the shipped grid: 301 states x 99 step angles x 41 torques
  n_states: 301
  step_angle_step: 0.01
  torque_step: 0.05
axes:
  torque: [1.25, 2.5, 5.0, 10.0, 20.0, 40.0, 80.0]     # w_torque of eq. (3)
  swing: [0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0]        # w_swing of eq. (3)
  torque_limit: [0.5, 1.0, 2.0]                        # N m, ankle torque bound |tau|
solver:
  discount: 0.99
  method: policy_iteration
