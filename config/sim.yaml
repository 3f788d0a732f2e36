# Parameters of wip_sim_bridge's sim_node (the same defaults are declared in sim_node.py).
# Use: sim_node --ros-args --params-file config/sim.yaml
/**/wip_sim:
  ros__parameters:
    robot: krang              # config/robots/<robot>
    mode: lockstep            # lockstep | realtime
    physics_dt: 0.001         # MuJoCo step [s]
    control_period: 0.01      # sim time per effort command [s] (paper: QP at 0.01 s)
    fall_pitch_limit: 1.0     # |base pitch| that counts as fallen [rad]
    command_timeout: 0.05     # realtime: command age that starts holding it [sim s]; lockstep: wall s before WARN
    command_hold: 0.1         # realtime: hold a stale command this long, then the fallback + ERROR [sim s]
    command_fallback: balance # realtime fallback: balance (body joints held, balancing on the
                              # wheels: wip_sim_bridge/sim/faults.py) | zero (zero effort: it falls)
    rtf_window: 1.0           # real-time factor measured over this many wall seconds
    min_real_time_factor: 0.9 # realtime: stepping status WARN below this real-time factor
    republish_period: 0.5     # re-publish the initial state until the first command, the final one after end_time [wall s]
    diagnostics_period: 0.1   # /diagnostics period [sim s]
    clock_period: 0.01        # /clock with the first state of each such period [sim s]; 0 = every state
    odom_period: 0.01         # /odom (ground truth) likewise [sim s]; 0 = every state
    realtime_priority: 0     # SCHED_FIFO priority of the node's threads (1-99); 0 = normal (realtime.yaml: 50)
    log_quiet_period: 1.0     # one log line per burst; a burst ends after this quiet time [wall s]
    tray: false
    cup: false
    push_body: base_link      # scheduled pushes act on this body's COM
    # push_start_times: [2.0]               # sim time [s]
    # push_forces: [40.0, 0.0, 0.0]         # 3 per push, odom frame [N]
    # push_durations: [0.2]                 # [s]
    end_time: 0.0             # stop stepping at this sim time and hold the final state [s]; 0 = never
    # wait_for_nodes: [wip_bag_recorder]  # publish the initial state once these subscribe it
    initial_base_pitch: .nan  # [rad]; .nan = the simulator's default
    # initial_joint_names: [JWaist]        # optional body pose, with
    # initial_joint_positions: [1.0]       # the matching positions [rad]
