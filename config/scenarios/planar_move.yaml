# Paper section IV, planar task: the 7-DoF planar robot drives x from 0 to 5 m (DDP plan with
# t_f = 20 s, tracked by the high level at 0.1 s, QP at 0.01 s), its end effector held fixed in
# position and orientation relative to the body (frame 0).
# Initial state: the paper's body joints q2..q6 = [56.2, 138.7, -21.2, -21.2, -21.2] deg (the
# simulator's default planar pose) with the base pitch that balances them, q1 = -0.512 rad
# (-29.3 deg) instead of the paper's -24.3 deg, so that theta(0) = 0 as the paper's simplified
# initial state [x, theta, x_dot, theta_dot] = 0 (with q1 = -24.3 deg, theta(0) = +5.0 deg).
name: planar_move
description: >
  Planar Krang drives x 0 -> 5 m (plan t_f = 20 s), the hand held at its initial pose relative
  to the body; initial body joints per the paper, base pitch balancing them (theta(0) = 0).
robot: krang_planar
duration_s: 20.0
control_period_s: 0.01     # the paper's QP period
initial:
  base_pitch: null         # the simulator's balanced pitch (theta = 0)
hand_targets: []           # held: the initial pose is latched on the first tick
goals:
  - {time_s: 0.0, x: 5.0, y: 0.0, yaw: 0.0}
pushes: []
expect:
  falls: 0
  final_position_error_m: 0.02
  max_ee_error_m: 0.02
