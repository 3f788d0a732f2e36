# The paper's experiments (section IV) side by side with the baselines of [8]:
# every scenario below x {TVLQR, MPC} x {RES-CLF-QP, weighted QP}, in-process lockstep
# (wip_sim_bridge.experiments.runner; this file is parsed by wip_sim_bridge.experiments.config),
# written to <output_dir>/<experiment>/<high>-<low>/.
# Run: make experiments   (python -m wip_sim_bridge.experiments --help)
#
# Only experiment settings live here; the robot, initial pose, targets and goals are the scenario
# files' (config/scenarios/<scenario>.yaml, shared with bringup), and the controllers' parameters
# are the node files' (wbc.yaml, planner.yaml, tvlqr.yaml, mpc.yaml), loaded unchanged: ONE
# low-level parameter set for every scenario (the paper's claim); the weighted-QP weights are
# tuned on krang_reach (weighted_qp_tuning below) and used unchanged on every other task.
output_dir: runs/experiments
workers: 2                     # worker processes (the runs are independent and deterministic)
physics_dt_s: 0.001            # MuJoCo step
state_source: estimator        # estimator (the wbc node's pipeline) | truth (physics engine)
fall_pitch_rad: 1.0            # |base pitch| or |roll| beyond this ends a run as a fall
high_levels: [tvlqr, mpc]
low_levels: [res_clf_qp, weighted_qp]
parameter_files:
  wbc: wbc.yaml
  planner: planner.yaml
  tvlqr: tvlqr.yaml
  mpc: mpc.yaml
# The simplified model the high level plans and tracks with: "lumped" re-parameterises
# WipParameters from the full model's lumped body at the start pose (section II-B, last
# paragraph); "file" takes planner.yaml's wip.* estimates.
simplified_model: lumped
snapshots: 6                   # instants drawn per snapshot figure (Figs. 3 and 5)
# Every run is made at each of these control periods of the whole-body controller (and of the
# simulator's lockstep period): the paper's 100 Hz and 1 kHz; the high levels keep their own
# periods (tvlqr.yaml, mpc.yaml).  A run at another period than its scenario's is labelled
# <high>-<low>@<rate>hz.
control_periods_s: [0.01, 0.001]
# The largest 0.2 s forward torso push the low level alone recovers (standing, hands held; no
# fall and both hands back within 1 cm after `seconds`), by bisection between 0 and 2000 N
# (10 steps: 2 N), for each robot x low level x control period above (push_recovery.json).
push_recovery:
  robots: [krang_planar, krang]
  iterations: 10
  seconds: 3.0

experiments:
  planar_move:
    scenario: planar_move
    plan_final_time_s: 20.0    # the paper's t_f
    duration_s: 20.0
    success:                   # issue: |x - 5| < 2 cm, EE deviation < 2 cm, no fall
      goal_tolerance_m: 0.02
      ee_pos_max_dev_m: 0.02
  krang_reach:
    scenario: reach            # B's scenario file (left hand 10 cm forward, right hand held)
    plan_final_time_s: 3.0     # a stay-in-place plan: the high level balances at the start
    duration_s: 3.0
    success:
      reach_tolerance_m: 0.02  # reaching hand's final position error
      ee_pos_max_dev_m: 0.02   # held hand's largest position deviation
      ee_rot_max_dev_rad: 0.05 # largest orientation deviation (both hands hold orientation)
  krang_tray:
    scenario: tray_cup         # B's scenario file (tray in the left hand, cup on it)
    plan_final_time_s: 10.0
    duration_s: 12.0           # plan t_f + 2 s of station keeping
    # The controllers' model (wbc and the simplified model) carries the tray fixed in the left
    # hand and the cup where it rests (0.8 kg, from the scene itself), as the paper's simulated
    # robot and controller share one skeleton.  krang_tray_payload_unmodelled below is the same
    # task with the payload left out of the model.
    payload_model: tray_and_cup
    success: &tray_success
      cup_max_slip_m: 0.05     # the cup stays on the tray: slip < 5 cm, never lifts off
      cup_lift_m: 0.02
      goal_tolerance_m: 0.05   # final axle-midpoint distance to the goal
  krang_tray_payload_unmodelled:
    scenario: tray_cup
    plan_final_time_s: 10.0
    duration_s: 12.0
    payload_model: none        # the URDF alone: tray and cup are unknown disturbances
    success: *tray_success

# The weighted QP of [8] needs its weights tuned per task: they are tuned here on krang_reach
# only (TVLQR high level), over this grid of weights per task kind, keeping the candidate that
# uses the smallest fraction of krang_reach's success tolerances (reach error, held-hand position
# and orientation deviation: the largest of the three ratios) among those that pass; every run of
# every experiment then uses that one set unchanged (the other weights are wbc.yaml's).  The
# RES-CLF-QP has no weights: it runs wbc.yaml as it is.  Results: weighted_qp_tuning.json.
weighted_qp_tuning:
  experiment: krang_reach
  high: tvlqr
  grid:
    balance: [1000.0, 10000.0]
    position: [100.0, 1000.0, 10000.0]
    orientation: [10.0, 100.0, 1000.0]

# Short versions for the tests (tests/test_experiments.py): same code, a fraction of the time.
short:
  planar_move: {duration_s: 1.0}
  krang_reach: {duration_s: 0.5}
  krang_tray: {duration_s: 0.5}
  krang_tray_payload_unmodelled: {duration_s: 0.5}
