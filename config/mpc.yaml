# MPC baseline of reference [8] (receding-horizon DDP tracking the plan); see wip_tvlqr/mpc.py.
/**/wip_mpc:
  ros__parameters:
    planar: false
    control_period_s: 0.01
    stamp_future_tolerance_s: 0.05  # an input stamped further ahead of this node's clock is rejected [s]
    realtime_priority: 0          # SCHED_FIFO priority of the node's threads (1-99); 0 = normal (realtime.yaml: 50)
    plan_max_lead_s: 10.0          # a plan (stamped with its start) may start this far ahead [s]
    model_file: wip_model.yaml     # the simplified model's parameters (one file for all nodes)
    plan_wait_s: 0.0               # lockstep (bringup sets 20): wall s to hold the state at an
                                   # announced plan's start until the plan is in; 0: realtime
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
