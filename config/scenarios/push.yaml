# Balance, then a forward push on the base at t = 1 s (a sim parameter: acts at the same control
# step in every run).
name: push
description: Forward push of 40 N for 0.2 s on the base at t = 1 s; the robot recovers in place.
robot: krang
duration_s: 4.0
control_period_s: 0.01
pushes:
  - {time_s: 1.0, force_n: [40.0, 0.0, 0.0], duration_s: 0.2, body: base_link}
expect:
  falls: 0
