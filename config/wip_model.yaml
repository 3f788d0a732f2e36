# Simplified two-body WIP model (paper section II-B): the ONE copy of its parameters.
# Loaded by planner_node, tvlqr_node and mpc_node through their `model_file` parameter
# (default: this file, found with wip_msgs_py.paths.config_path), and by
# wip_planner.params.load_yaml_section for every YAML that names it in `model_file`.
# A node's own wip.* parameters (params file or overrides) still win over this file.
# It is also a valid ROS 2 params file for any node (`/**` wildcard):
#   --ros-args --params-file config/wip_model.yaml
#
# Krang figures (shared/reference/README.md): total 162 kg = body 152.7 kg + 2 x 4.66 kg
# wheels, R = 0.275 m, L = 0.715 m.  The COM distance d = 0.6 m and the body inertias are
# estimates (the URDF's zero pose puts the COM higher, ~0.93 m); the full-body model
# re-parameterises them (WipParameters.from_lumped_body).
/**:
  ros__parameters:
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
