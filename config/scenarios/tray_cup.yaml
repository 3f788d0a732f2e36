# Paper task (b): carry a cup on a tray held in the left hand to a goal.
name: tray_cup
description: Tray in the left hand with a cup on it; drive to (1, 0.5) heading 0.5 rad.
robot: krang
duration_s: 20.0           # the plan's t_f (planner.yaml final_time_s): the run ends at the goal
control_period_s: 0.01
tray: true
cup: true
goals:
  - {time_s: 0.0, x: 1.0, y: 0.5, yaw: 0.5}
expect:
  falls: 0
