# Stand still and balance, hands held: the smallest closed loop of the whole stack.
name: balance
description: Balance in place for the whole run, hands held at their initial poses.
robot: krang
duration_s: 2.0
control_period_s: 0.01
expect:
  falls: 0
  max_abs_theta_rad: 0.2
