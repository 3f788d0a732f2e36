# Realtime mode, on top of each node's own file (README "Running nodes by hand"):
#   --ros-args --params-file config/<node>.yaml --params-file config/realtime.yaml
# bringup --mode realtime applies this file too (its topic keys resolved in bringup's namespace;
# by hand in a namespace, write the keys as /<namespace>/joint_states and so on).
# - The consumers' stream subscriptions are best-effort: a paused consumer with a reliable
#   subscription stalls its producer's publish() (Fast DDS, docs/faults.md), and a controller
#   wants the newest sample, not every one.  The sim's effort-command input stays reliable.
# - The control path (sim, wbc, high level) runs SCHED_FIFO at priority 50 (wip_msgs_py/realtime.py):
#   beside other load the fair scheduler makes a woken node wait for its turn, and the effort
#   command went 60-160 ms stale beside two CPU hogs (docs/benchmarks.md).  It needs
#   CAP_SYS_NICE or an rtprio limit >= 50 (docs/running.md); without them a node logs one WARN
#   and runs at normal priority.  The planner stays at normal priority: a DDP solve on
#   SCHED_FIFO would take its core from the control path.
/**/wip_sim:
  ros__parameters:
    mode: realtime
    realtime_priority: 50
/**/wip_wbc:
  ros__parameters:
    realtime_priority: 50
    qos_overrides:
      /joint_states: {subscription: {reliability: best_effort}}
      /imu/data: {subscription: {reliability: best_effort}}
      /wip/balance_command: {subscription: {reliability: best_effort}}
/**/wip_tvlqr:
  ros__parameters:
    realtime_priority: 50
    qos_overrides:
      /wip/com_state: {subscription: {reliability: best_effort}}
/**/wip_mpc:
  ros__parameters:
    realtime_priority: 50
    qos_overrides:
      /wip/com_state: {subscription: {reliability: best_effort}}
/**/wip_planner:
  ros__parameters:
    qos_overrides:
      /wip/com_state: {subscription: {reliability: best_effort}}
/**/wip_responder:
  ros__parameters:
    qos_overrides:
      /joint_states: {subscription: {reliability: best_effort}}
