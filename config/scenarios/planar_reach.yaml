# The 7-DoF planar robot: its hand 10 cm forward, balancing in place.
name: planar_reach
description: Planar Krang, hand 10 cm forward (frame-0 x) at t = 0, balancing in place.
robot: krang_planar
duration_s: 3.0
control_period_s: 0.01
hand_targets:
  - {hand: left, time_s: 0.0, offset_m: [0.10, 0.0, 0.0]}
expect:
  falls: 0
