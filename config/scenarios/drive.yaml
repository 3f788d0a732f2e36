# Locomotion: a goal 1 m ahead at t = 0 (planned before the sim starts), hands held.
name: drive
description: Drive to (1, 0) in odom, heading 0, hands held; DDP plan, TVLQR tracking.
robot: krang
duration_s: 8.0
control_period_s: 0.01
goals:
  - {time_s: 0.0, x: 1.0, y: 0.0, yaw: 0.0}
expect:
  falls: 0
  final_position_error_m: 0.2
