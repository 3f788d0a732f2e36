# DDP planner (paper section III-A, eq. 6) with reference [8]'s settings; see wip_planner/planner.py.
# Weights in 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0], controls
# [theta_ddot, tau0]; the planar model uses the x0, theta, x_dot, theta_dot entries.
wip_planner:
  ros__parameters:
    planar: false          # false: 3-D Krang model (x, psi, theta, x0, y0); true: planar robot
    frame_id: odom         # goals must be in this frame
    # Simplified two-body model (section II-B).  Krang figures (shared/reference/README.md):
    # total 162 kg = body 152.7 kg + 2 x 4.66 kg wheels, R = 0.275 m, L = 0.715 m.  The COM
    # distance d = 0.6 m and the body inertias are estimates (the URDF's zero pose puts the COM
    # higher, ~0.93 m); the full-body model re-parameterises them (WipParameters.from_lumped_body).
    wip:
      wheel_radius_m: 0.275
      axle_track_m: 0.715
      wheel_mass_kg: 4.66
      wheel_inertia_axial_kgm2: 0.176       # 1/2 m R^2 (solid disc)
      wheel_inertia_diametral_kgm2: 0.0906  # 1/4 m R^2 + 1/12 m w^2, w = 0.08 m
      body_mass_kg: 152.7
      com_distance_m: 0.6
      body_inertia_roll_kgm2: 12.0
      body_inertia_pitch_kgm2: 12.0
      body_inertia_yaw_kgm2: 6.0
      body_inertia_xz_kgm2: 0.0
      gravity_mps2: 9.81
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
