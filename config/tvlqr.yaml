# TVLQR along the plan (paper section III-C, eqs. 29-36); see wip_tvlqr/tvlqr.py.
# Weights in 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0]; the planar
# model uses the x0, theta, x_dot, theta_dot entries.  The model parameters are the planner's
# (wip.* as in planner.yaml).
wip_tvlqr:
  ros__parameters:
    planar: false
    control_period_s: 0.1          # the paper's TVLQR step
    use_lockstep: true             # answer each com_state on a period boundary, stamped with it
    tvlqr:
      state_weights: [0.0, 10.0, 10.0, 10.0, 1.0, 1.0, 30.0, 30.0]
      terminal_weights: [0.0, 100.0, 100.0, 100.0, 10.0, 10.0, 300.0, 300.0]
      control_weights: [1.0, 0.01]
      substeps: 1
      u_max: [20.0, 200.0]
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
