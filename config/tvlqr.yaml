# TVLQR along the plan (paper section III-C, eqs. 29-36); see wip_tvlqr/tvlqr.py.
# Weights in 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0]; the planar
# model uses the x0, theta, x_dot, theta_dot entries.  The model parameters: model_file.
/**/wip_tvlqr:
  ros__parameters:
    planar: false
    control_period_s: 0.1          # the paper's TVLQR step
    stamp_future_tolerance_s: 0.05  # an input stamped further ahead of this node's clock is rejected [s]
    realtime_priority: 0          # SCHED_FIFO priority of the node's threads (1-99); 0 = normal (realtime.yaml: 50)
    plan_max_lead_s: 10.0          # a plan (stamped with its start) may start this far ahead [s]
    model_file: wip_model.yaml     # the simplified model's parameters (one file for all nodes)
    plan_wait_s: 0.0               # lockstep (bringup sets 20): wall s to hold the state at an
                                   # announced plan's start until the plan is in; 0: realtime
    tvlqr:
      state_weights: [0.0, 10.0, 10.0, 10.0, 1.0, 1.0, 30.0, 30.0]
      terminal_weights: [0.0, 100.0, 100.0, 100.0, 10.0, 10.0, 300.0, 300.0]
      control_weights: [1.0, 0.01]
      substeps: 1
      u_max: [20.0, 200.0]
    # Live ROA monitor (section V, eqs. 37-39; wip_tvlqr/monitor.py): margin = V~(X, t) / rho(t)
    # of the certified funnel on /diagnostics ("wip_tvlqr: funnel") with every command, the
    # funnel on /wip/markers, and a /wip/replan_request (std_msgs/Header) when the state leaves it.
    # Off by default for this (3-D Krang) file: a 3-D funnel costs ~12 s of CPU a knot (minutes
    # for 21 knots), and a background certification finishes at a wall-clock-dependent sim time,
    # so its replan requests would break lockstep's bit-for-bit runs.  Enable it for the planar
    # robot, in realtime mode, or with a warm cache; background: false certifies in the plan
    # callback (lockstep stays deterministic, the sim waits for the certificate).
    monitor:
      enabled: false
      margin_threshold: 1.0        # out of the funnel at margin >= this (1: certified boundary)
      clear_threshold: 0.8         # hysteresis: back inside below this
      debounce_samples: 2          # consecutive control periods before the state changes
      replan: true                 # request a replan on each out-of-funnel event (once per plan)
      # Certify every k-th knot (the last always kept).  Measured cold (2 shared cores): planar
      # 200 knots 11-35 s, 41 knots ~3-7 s, 21 knots ~2 s; 3-D 11 knots 139 s (~12 s a knot).
      # Cached on disk by plan hash; the node keeps commanding with the uncertified plan
      # meanwhile ("funnel pending").
      knot_stride: 10
      background: true             # certify in a worker thread (false: in the plan callback)
      cache_dir: ""                # "": $WIP_WBC_CACHE/roa or ~/.cache/wip_wbc/roa
      marker_knot_stride: 2        # draw every 2nd funnel knot
      marker_points: 32
      marker_states: [x0, y0]      # 3-D: position on the ground; planar robot: [x, theta]
