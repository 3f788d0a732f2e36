# Parameters of wip_wbc's wbc_node (the same defaults are declared in wbc_node.py and in
# wip_wbc.config.WbcConfig).  Use: wbc_node --ros-args --params-file config/wbc.yaml
# Equation numbers refer to the paper (shared/seed).  SI units.
/**/wip_wbc:
  ros__parameters:
    robot: krang                # config/robots/<robot>.urdf: krang | krang_planar
    controller: res_clf_qp      # res_clf_qp | weighted_qp | pseudo_inverse
    backend: compiled           # the tick in C++ (wip_wbc.compiled) | reference (the Python)
    control_period_s: 0.002     # in-process lockstep period; the node answers every state it gets
    stale_timeout_s: 0.05       # state older than this (sim time) -> output stops, ERROR [s]
    balance_timeout_s: 0.3      # high level stale: newest balance command older than this (sim
                                # time) -> theta_ref = 0 (COM above the axle) + WARN; waiting
                                # at a balance_period_s boundary longer (wall time) -> WARN [s]
    stamp_future_tolerance_s: 0.05  # an input stamped further ahead of this node's clock is rejected [s]
    realtime_priority: 0          # SCHED_FIFO priority of the node's threads (1-99); 0 = normal (realtime.yaml: 50)
    com_state_period_s: 0.01    # /wip/com_state for the first state of each such period (and
                                # at every high-level boundary); 0 = every state [s]
    # a rigid payload (tool, tray) in the controller's model (eqs. 1-5); '' = none
    payload_frame: ""           # e.g. left_hand
    payload_mass_kg: 0.0
    payload_com_m: [0.0, 0.0, 0.0]                                # in payload_frame [m]
    payload_inertia_kgm2: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # about its COM, 3x3
    # eq. (16) gains [kp, kd] per task kind (or per task name, e.g. left_hand_position)
    gains:
      balance: [100.0, 20.0]
      position: [100.0, 20.0]
      orientation: [100.0, 20.0]
      posture: [25.0, 10.0]     # null-space posture task (redundancy resolution)
    # eq. (24) Q = diag(q_e I, q_e_dot I) per task kind (or task name)
    clf_q:
      balance: [1.0, 1.0]
      position: [1.0, 1.0]
      orientation: [1.0, 1.0]
    epsilon: 0.05               # RES-CLF scaling: rate lambda_min(Q)/lambda_max(P)/eps = 7.32 1/s
    # section V relaxation: balance is never relaxed; these get slack, highest priority first
    relaxation_priority: [right_hand_position, left_hand_position, hand_position,
                          right_hand_orientation, left_hand_orientation, hand_orientation]
    relaxation_penalty: 10000.0       # slack penalty of the first task
    relaxation_penalty_ratio: 0.1     # next task's penalty = previous * ratio; posture last
    torque_limit_scale: 1.0     # x the description's effort limits (both QPs and the safe output)
    pinv_damping: 0.0           # added to J J^T (0: exact pseudo-inverse)
    qp_eps_abs: 1.0e-9          # proxsuite eps_abs (<= 1e-7, see the warm-start trap)
    qp_max_iter: 50             # proxsuite outer iterations; bounds the time an undetected
    qp_max_iter_in: 50          # infeasible QP takes (solved ones need <= 19 outer, 43 inner)
    # how far and how fast a hand target may pull the hand (wip_wbc/targets.py): a target
    # farther than this from the hand's nominal position (frame 0) is moved onto that ball, and
    # a target farther than max_step from the current reference is approached at max_speed
    target_max_offset_m: 0.12
    target_max_step_m: 0.11
    target_max_speed_m_s: 0.25
    # weighted QP of [8]: cost weights per task name (or kind), plus speed and regularization
    weights:
      balance: 1000.0
      right_hand_position: 100.0
      left_hand_position: 100.0
      right_hand_orientation: 10.0
      left_hand_orientation: 10.0
      position: 100.0
      orientation: 10.0
      posture: 1.0
      speed: 0.1
      regularization: 0.001
