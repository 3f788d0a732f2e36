# DDP planner (paper section III-A, eq. 6) with reference [8]'s settings; see wip_planner/planner.py.
# Weights in 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0], controls
# [theta_ddot, tau0]; the planar model uses the x0, theta, x_dot, theta_dot entries.
/**/wip_planner:
  ros__parameters:
    planar: false          # false: 3-D Krang model (x, psi, theta, x0, y0); true: planar robot
    frame_id: odom         # goals must be in this frame
    stamp_future_tolerance_s: 0.05  # an input stamped further ahead of this node's clock is rejected [s]
    # Simplified two-body model (section II-B): its parameters live in ONE file, wip_model.yaml
    # (relative names are looked up in the config directory); wip.* set here would override it.
    model_file: wip_model.yaml
    # Goals at any time (docs/goals_and_handover.md): a goal's plan starts plan_lead_s after the
    # goal (the goal's sim-time stamp, else the newest com state), on a multiple of ddp.dt_s.
    plan_lead_s: 1.5       # realtime: at least 1.5x the last plan's latency (sim time)
    start_wait_s: 0.0      # > 0 (lockstep, bringup sets 20): plan from the measured state at the
                           # start, waited for this long; 0: from the state predicted there
    goal_max_tilt_rad: 0.01  # a goal orientation tilted more than this from a heading: rejected
    planning_nice: 5       # niceness of the planning thread: DDP yields the CPU to the loop
    ddp:
      dt_s: 0.1
      final_time_s: 20.0
      state_weights: [0.0, 0.1, 1.0, 0.1, 0.1, 0.1, 0.1, 0.1]
      terminal_weights: [0.0, 10000.0, 10000.0, 10000.0, 10000.0, 10000.0, 10000.0, 10000.0]
      control_weights: [0.01, 0.01]
      control_change_weights: [0.01, 0.01]
      negative_theta_factor: 100.0
      penalised_theta_side: 1.0    # +1: factor where theta > 0 (see PlannerSettings docstring)
      u_max: [10.0, 100.0]         # |theta_ddot| [rad/s^2], |tau0| [N m]
      max_iterations: 50
      tolerance: 1.0e-5
      goal_tolerance_m: 0.05
      max_goal_distance_m: 20.0
