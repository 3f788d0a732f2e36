# MPC baseline of reference [8] (receding-horizon DDP tracking the plan); see wip_tvlqr/mpc.py.
wip_mpc:
  ros__parameters:
    planar: false
    control_period_s: 0.01
    use_lockstep: true
    mpc:
      horizon_steps: 10
      dt_s: 0.01
      state_weights: [0.0, 10.0, 10.0, 0.1, 0.1, 0.1, 10.0, 10.0]
      terminal_weights: [0.0, 100000.0, 100000.0, 10000.0, 10000.0, 10000.0, 100000.0, 100000.0]
      control_weights: [0.01, 0.01]
      control_change_weights: [0.01, 0.01]
      u_max: [20.0, 200.0]
      max_iterations: 50
      tolerance: 1.0e-4
      exit_x_dot_mps: 0.01
      exit_psi_dot_radps: 0.03
      exit_theta_dot_radps: 0.03
    wip:
      wheel_radius_m: 0.275
      axle_track_m: 0.715
      wheel_mass_kg: 4.66
      wheel_inertia_axial_kgm2: 0.176
      wheel_inertia_diametral_kgm2: 0.0906
      body_mass_kg: 152.7
      com_distance_m: 0.6
      body_inertia_roll_kgm2: 12.0
      body_inertia_pitch_kgm2: 12.0
      body_inertia_yaw_kgm2: 6.0
      body_inertia_xz_kgm2: 0.0
      gravity_mps2: 9.81
