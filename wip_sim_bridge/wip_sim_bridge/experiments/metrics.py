"""Metrics of one experiment run, from its :class:`~wip_sim_bridge.experiments.runner.RunLog`
(plain numpy).

Definitions (all on the ground truth; frame 0 = axle midpoint, heading x, z up):

* ``arrival_time_s``: driving runs (a goal): the first time after which the axle midpoint stays
  within ``goal_tolerance_m`` of the goal and |x_dot| < 0.01 m/s, |theta_dot| < 0.03 rad/s
  (and |psi_dot| < 0.03 rad/s in 3-D) until the end, [8]'s exit thresholds; reaching runs (no
  goal): the first time after which every reaching hand stays within ``reach_tolerance_m`` of
  its target.  ``nan`` when it never happens (or the robot fell).
* ``x_rms_m``, ``theta_rms_rad``: RMS of x - x_ref(t) and theta - theta_ref(t) against the DDP
  plan (heading distance x; 3-D runs also ``xy_rms_m`` of the axle midpoint).
* ``ee_pos_max_dev_m``: largest position deviation of a *held* end effector from its target;
  ``reach_final_error_m``: the reaching hands' final position error; ``ee_rot_max_dev_rad``:
  largest orientation deviation of any hand (every hand holds its orientation).
* ``cup_max_slip_m``: largest displacement of the cup centre in the tray plane from where it
  started; ``cup_max_lift_m``: largest rise above its resting height;
  ``cup_slip_after_settle_m``: its largest slip after the first ``CUP_SETTLE_S`` (tray runs).
* ``torque_peak_ratio``: max over ticks and actuators of |tau| / effort limit (commanded).
* ``clf_satisfied_ratio``: fraction of all ticks whose predicted CLF margins (eq. 27) are all
  <= 0 (an ERROR tick counts as not satisfied); ``qp_relaxed_ticks`` / ``qp_error_ticks``:
  ticks that needed the section-V relaxation / fell back to the safe output.
* ``x_ddot_model_gain``: how the full robot's x responds to theta_ddot compared with the simplified
  model the high level plans and tracks with: the least-squares gain k of
  ``x_ddot_robot ~ k x_ddot_model(X, theta_ddot_robot)`` over the run, both accelerations from
  central differences of the logged x_dot and theta_dot, ``x_ddot_model`` the simplified model's
  (``wip_params`` of the run) at the logged state (1 = the lumped model's coupling; with the body
  joints locked it is exactly 1, ``tests/test_simplified_vs_full.py``).  ``nan`` for runs of
  fewer than 3 ticks or without x accelerations.
* ``wbc_tick_us_median``: median wall time of the low-level step; ``high_tick_us_median``:
  median wall time of a high-level answer.
* ``success``: no fall and every threshold of the experiment's ``success`` section met
  (``checks`` lists each one).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_sim_bridge.bringup.summary import Metrics, MetricsCollector

FloatArray = NDArray[np.float64]

X_DOT_EXIT = 0.01
THETA_DOT_EXIT = 0.03
PSI_DOT_EXIT = 0.03
CUP_SETTLE_S = 0.2
"""``cup_slip_after_settle_m``: the cup's slip after this time, from where it was then."""


def settle_time(times: FloatArray, ok: ArrayLike) -> float:
    """First time after which ``ok`` holds to the end (``nan`` if it does not hold at the end)."""
    ok = np.asarray(ok, dtype=bool)
    if ok.size == 0 or not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    return float(times[0] if bad.size == 0 else times[bad[-1] + 1])


def _rms(v: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.square(v)))) if v.size else math.nan


def _max(v: FloatArray) -> float:
    return float(np.max(v)) if v.size else 0.0


def x_ddot_model_gain(log: Any) -> float:
    """``x_ddot_model_gain`` of the module docstring."""
    from wip_planner.model import WipModel
    from wip_planner.params import WipParameters

    a, meta = log.arrays, log.meta
    t = a["t"]
    if t.size < 3:
        return math.nan
    planar = bool(meta.get("planar", False))
    wip = WipModel(WipParameters.from_dict(meta["wip_params"]), planar=planar)
    v = np.stack([a["x_dot"], a["theta_dot"]], axis=1)
    x_ddot, theta_ddot = ((v[2:] - v[:-2]) / (t[2:] - t[:-2])[:, None]).T
    mid = slice(1, -1)
    names = ("x", "theta", "x_dot", "theta_dot") if planar else wip.state_names
    X = np.stack([a[n][mid] for n in names], axis=1)
    u = theta_ddot[:, None] if planar else np.stack([theta_ddot, np.zeros_like(theta_ddot)], 1)
    model_x_ddot = wip.f(X, u)[:, wip.index("x_dot")]
    denominator = float(model_x_ddot @ model_x_ddot)
    return float(model_x_ddot @ x_ddot) / denominator if denominator > 0.0 else math.nan


def collected_figures(log: Any, hands: Sequence[str]) -> Metrics:
    """The figures of the run that bringup's monitor also computes, by the one implementation
    (:class:`~wip_sim_bridge.bringup.summary.MetricsCollector`) fed the log's ground truth tick
    by tick: the COM angle, the axle midpoint (heading distance only, planar) against the goal,
    and the position errors of ``hands``."""
    a, meta = log.arrays, log.meta
    t = a["t"]
    planar = bool(meta.get("planar", False))
    collector = MetricsCollector(float(t[-1]) if t.size else 0.0)
    goal = meta.get("goal_xy")
    if goal is not None:
        collector.accepted_goal(float(goal[0]), 0.0 if planar else float(goal[1]), 0.0)
    errors = {e: a[f"ee_pos_err_{e}"] for e in hands}
    for k in range(t.size):
        stamp_ns = round(float(t[k]) * 1e9)
        collector.com_state(stamp_ns, float(a["x"][k]), float(a["theta"][k]))
        y0 = 0.0 if planar else float(a["y0"][k])
        collector.odom(stamp_ns, float(a["x0"][k]), y0, float(a["psi"][k]), 0.0)
        collector.hand_errors(stamp_ns, {e: float(err[k]) for e, err in errors.items()})
    return collector.m


def compute_metrics(log: Any) -> dict[str, Any]:
    """Metrics dict of a run log (see the module docstring); JSON-serialisable."""
    a, meta = log.arrays, log.meta
    thr = dict(meta.get("success_thresholds") or {})
    t = a["t"]
    fell = bool(meta.get("fell", False))
    out: dict[str, Any] = {
        "experiment": meta.get("experiment"),
        "high": meta.get("high"),
        "low": meta.get("low"),
        "control_period_s": meta.get("control_period_s"),
        "ticks": int(t.size),
        "planned_ticks": int(meta.get("planned_ticks", t.size)),
        "simulated_s": float(t[-1] + meta.get("control_period_s", 0.0)) if t.size else 0.0,
        "fell": fell,
        "fell_at_s": meta.get("fell_at_s"),
    }
    goal = meta.get("goal_xy")
    planar = bool(meta.get("planar", False))
    ees = list(meta.get("end_effectors", []))
    reaching = list(meta.get("reaching_end_effectors", []))
    held = [e for e in ees if e not in reaching]
    figures = collected_figures(log, held)
    if goal is not None:
        if planar:
            dist = np.abs(a["x0"] - goal[0])
        else:
            dist = np.hypot(a["x0"] - goal[0], a["y0"] - goal[1])
        ok = (
            (dist < thr.get("goal_tolerance_m", 0.02))
            & (np.abs(a["x_dot"]) < X_DOT_EXIT)
            & (np.abs(a["theta_dot"]) < THETA_DOT_EXIT)
        )
        if not planar:
            ok &= np.abs(a["psi_dot"]) < PSI_DOT_EXIT
        out["final_position_error_m"] = figures.goal_error_m
        out["arrival_time_s"] = math.nan if fell else settle_time(t, ok)
    if reaching:
        err = np.max([a[f"ee_pos_err_{e}"] for e in reaching], axis=0)
        out["reach_final_error_m"] = collected_figures(log, reaching).ee_error_m
        if goal is None:
            ok = err < thr.get("reach_tolerance_m", 0.02)
            out["arrival_time_s"] = math.nan if fell else settle_time(t, ok)
    out.setdefault("arrival_time_s", math.nan)
    out["x_rms_m"] = _rms(a["x"] - a["ref_x"])
    out["theta_rms_rad"] = _rms(a["theta"] - a["ref_theta"])
    if not planar:
        out["xy_rms_m"] = _rms(np.hypot(a["x0"] - a["ref_x0"], a["y0"] - a["ref_y0"]))
    out["max_abs_theta_rad"] = figures.max_abs_theta_rad
    out["ee_pos_max_dev_m"] = figures.max_ee_error_m if held else 0.0
    out["ee_rot_max_dev_rad"] = max([_max(a[f"ee_rot_err_{e}"]) for e in ees], default=0.0)
    if meta.get("cup"):
        rel = a["cup_rel"]
        out["cup_max_slip_m"] = _max(np.hypot(rel[:, 0], rel[:, 1]))
        out["cup_max_lift_m"] = _max(rel[:, 2])
        late = t >= t[0] + CUP_SETTLE_S
        if np.any(late):
            k0 = int(np.flatnonzero(late)[0])
            d = rel[late, :2] - rel[k0, :2]
            out["cup_slip_after_settle_m"] = _max(np.hypot(d[:, 0], d[:, 1]))
    limits = np.asarray(meta["effort_limits"], dtype=float)
    out["torque_peak_ratio"] = _max(np.abs(a["tau"]) / limits) if t.size else 0.0
    out["clamp_count"] = int(meta.get("clamp_count", 0))
    status = a["status"]
    out["clf_satisfied_ratio"] = float(np.mean(a["clf_ok"])) if t.size else 0.0
    out["qp_relaxed_ticks"] = int(np.sum(status == 1))
    out["qp_error_ticks"] = int(np.sum(status == 2))
    out["x_ddot_model_gain"] = x_ddot_model_gain(log)
    out["wbc_tick_us_median"] = float(np.median(a["wbc_tick_s"]) * 1e6) if t.size else math.nan
    hl = a["high_tick_s"][a["high_tick_s"] > 0]
    out["high_tick_us_median"] = float(np.median(hl) * 1e6) if hl.size else math.nan
    if meta.get("mpc_failures") is not None:
        out["mpc_failures"] = int(meta["mpc_failures"])
    out["wall_time_s"] = float(meta.get("wall_time_s", math.nan))
    checks = judge(out, thr, goal is not None, bool(reaching))
    out["checks"] = checks
    out["success"] = bool(all(checks.values()))
    return out


def judge(m: dict[str, Any], thr: dict[str, float], driving: bool, reaching: bool) -> dict:
    """Each pass criterion of a run -> bool (see ``config/experiments.yaml``'s ``success``)."""
    checks = {"no_fall": not m["fell"] and m["ticks"] == m["planned_ticks"]}
    if driving:
        checks["arrived"] = not math.isnan(m["arrival_time_s"]) and (
            m["final_position_error_m"] < thr.get("goal_tolerance_m", 0.02)
        )
    if reaching:
        checks["reached"] = m["reach_final_error_m"] < thr.get("reach_tolerance_m", 0.02)
    if "ee_pos_max_dev_m" in thr:
        checks["ee_pos_held"] = m["ee_pos_max_dev_m"] < thr["ee_pos_max_dev_m"]
    if "ee_rot_max_dev_rad" in thr:
        checks["ee_rot_held"] = m["ee_rot_max_dev_rad"] < thr["ee_rot_max_dev_rad"]
    if "cup_max_slip_m" in thr:
        checks["cup_on_tray"] = m.get("cup_max_slip_m", math.inf) < thr["cup_max_slip_m"] and (
            m.get("cup_max_lift_m", math.inf) < thr.get("cup_lift_m", math.inf)
        )
    return checks
