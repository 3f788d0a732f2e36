# Paper task (a): move the left end effector to a target while the right one holds its pose,
# balancing in place.  Run: bringup --scenario reach
name: reach
description: >
  Left hand 10 cm forward (frame-0 x) from its initial position at t = 0, orientation held; the
  right hand holds its initial pose; the robot balances in place (no goal).
robot: krang
duration_s: 3.0
control_period_s: 0.01     # the paper's QP period
initial:
  base_pitch: null         # the simulator's balanced pitch
hand_targets:
  - {hand: left, time_s: 0.0, offset_m: [0.10, 0.0, 0.0]}
goals: []
pushes: []
expect:
  falls: 0
  max_abs_theta_rad: 0.2
  final_ee_error_m: 0.02
