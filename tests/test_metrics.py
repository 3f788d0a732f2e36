"""Metrics of the experiment runs on synthetic logs (no simulation)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wip_planner.model import WipModel
from wip_planner.params import WipParameters
from wip_sim_bridge.experiments.metrics import (
    compute_metrics,
    judge,
    settle_time,
    x_ddot_model_gain,
)
from wip_sim_bridge.experiments.runner import RunLog


def test_settle_time() -> None:
    t = np.arange(6) * 0.5
    assert settle_time(t, np.array([0, 0, 1, 0, 1, 1])) == pytest.approx(2.0)
    assert settle_time(t, np.ones(6)) == 0.0
    assert math.isnan(settle_time(t, np.array([1, 1, 1, 1, 1, 0])))
    assert math.isnan(settle_time(t[:0], np.zeros(0)))


def _log(n: int = 101, **meta: object) -> RunLog:
    """A planar driving run: x ramps 0 -> 5 m over 0..5 s, then rests; hand error 1 cm max."""
    t = np.arange(n) * 0.1
    x = np.minimum(t, 5.0)
    x_dot = np.where(t < 5.0, 1.0, 0.0)
    a = {
        "t": t,
        "x": x,
        "x0": x.copy(),
        "y0": np.zeros(n),
        "psi": np.zeros(n),
        "x_dot": x_dot,
        "psi_dot": np.zeros(n),
        "theta": np.full(n, 0.01),
        "theta_dot": np.zeros(n),
        "ref_x": x + 0.02,
        "ref_theta": np.zeros(n),
        "ref_x0": x + 0.02,
        "ref_y0": np.zeros(n),
        "tau": np.tile([150.0, -30.0], (n, 1)),
        "status": np.where(np.arange(n) == 3, 1.0, 0.0),
        "clf_ok": np.where(np.arange(n) < 50, 1.0, 0.0),
        "wbc_tick_s": np.full(n, 2e-4),
        "high_tick_s": np.where(np.arange(n) % 10 == 0, 5e-5, 0.0),
        "ee_pos_err_hand": np.linspace(0.0, 0.01, n),
        "ee_rot_err_hand": np.full(n, 0.002),
    }
    m = {
        "experiment": "planar_move",
        "high": "tvlqr",
        "low": "res_clf_qp",
        "planned_ticks": n,
        "control_period_s": 0.1,
        "fell": False,
        "fell_at_s": None,
        "planar": True,
        "goal_xy": [5.0, 0.0],
        "end_effectors": ["hand"],
        "reaching_end_effectors": [],
        "effort_limits": [300.0, 600.0],
        "clamp_count": 2,
        "success_thresholds": {"goal_tolerance_m": 0.02, "ee_pos_max_dev_m": 0.02},
        "wip_params": WipParameters().as_dict(),
    }
    m.update(meta)
    return RunLog(m, a)


def test_driving_metrics() -> None:
    m = compute_metrics(_log())
    assert m["arrival_time_s"] == pytest.approx(5.0)
    assert m["final_position_error_m"] == pytest.approx(0.0)
    assert m["x_rms_m"] == pytest.approx(0.02)
    assert m["theta_rms_rad"] == pytest.approx(0.01)
    assert m["ee_pos_max_dev_m"] == pytest.approx(0.01)
    assert m["ee_rot_max_dev_rad"] == pytest.approx(0.002)
    assert m["torque_peak_ratio"] == pytest.approx(0.5)
    assert m["clamp_count"] == 2
    assert m["clf_satisfied_ratio"] == pytest.approx(50 / 101)
    assert m["qp_relaxed_ticks"] == 1 and m["qp_error_ticks"] == 0
    assert m["wbc_tick_us_median"] == pytest.approx(200.0)
    assert m["high_tick_us_median"] == pytest.approx(50.0)
    assert m["success"] and all(m["checks"].values())


def test_failures_are_reported() -> None:
    log = _log()
    log.arrays["ee_pos_err_hand"] = np.linspace(0.0, 0.03, 101)
    m = compute_metrics(log)
    assert not m["success"] and m["checks"] == {
        "no_fall": True,
        "arrived": True,
        "ee_pos_held": False,
    }
    fell = _log(n=40, planned_ticks=101, fell=True, fell_at_s=4.0)
    m = compute_metrics(fell)
    assert not m["success"] and not m["checks"]["no_fall"] and math.isnan(m["arrival_time_s"])


def test_reaching_and_cup() -> None:
    log = _log(
        goal_xy=None,
        planar=False,
        end_effectors=["left_hand", "right_hand"],
        reaching_end_effectors=["left_hand"],
        cup=True,
        success_thresholds={"reach_tolerance_m": 0.021, "cup_max_slip_m": 0.05, "cup_lift_m": 0.02},
    )
    n = log.arrays["t"].size
    log.arrays["ee_pos_err_left_hand"] = np.maximum(0.1 - log.arrays["t"] * 0.05, 0.001)
    log.arrays["ee_rot_err_left_hand"] = np.full(n, 0.01)
    log.arrays["ee_pos_err_right_hand"] = np.full(n, 0.004)
    log.arrays["ee_rot_err_right_hand"] = np.full(n, 0.02)
    rel = np.zeros((n, 3))
    rel[:, 0] = 0.03
    rel[:, 1] = 0.04
    log.arrays["cup_rel"] = rel
    m = compute_metrics(log)
    assert m["arrival_time_s"] == pytest.approx(1.6)  # 0.1 - 0.05 t < 0.021 from t = 1.6
    assert m["reach_final_error_m"] == pytest.approx(0.001)
    assert m["ee_pos_max_dev_m"] == pytest.approx(0.004)  # the held hand only
    assert m["ee_rot_max_dev_rad"] == pytest.approx(0.02)
    assert m["cup_max_slip_m"] == pytest.approx(0.05)
    assert not m["checks"]["cup_on_tray"]  # 5 cm is not < 5 cm
    assert "xy_rms_m" in m


def test_judge_thresholds() -> None:
    base = {"fell": False, "ticks": 10, "planned_ticks": 10, "ee_pos_max_dev_m": 0.01}
    assert judge(base, {"ee_pos_max_dev_m": 0.02}, False, False) == {
        "no_fall": True,
        "ee_pos_held": True,
    }
    assert not judge({**base, "ticks": 9}, {}, False, False)["no_fall"]


def test_x_ddot_model_gain_recovers_a_scaled_coupling() -> None:
    """A planar run whose x_ddot is 1.1 times the simplified model's at the run's own theta,
    theta_dot and theta_ddot: the metric gives 1.1."""
    dt = 1e-3
    t = np.arange(2001) * dt
    theta, theta_dot, theta_ddot = 0.05 * np.sin(3 * t), 0.15 * np.cos(3 * t), -0.45 * np.sin(3 * t)
    wip = WipModel(WipParameters(), planar=True)
    X = np.stack([np.zeros_like(t), theta, np.zeros_like(t), theta_dot], axis=1)
    x_ddot = 1.1 * wip.f(X, theta_ddot[:, None])[:, 2]  # planar x_ddot needs no x, x_dot
    x_dot = np.concatenate(([0.0], np.cumsum(0.5 * (x_ddot[1:] + x_ddot[:-1]) * dt)))
    log = _log()
    log.arrays.update(t=t, x=np.zeros_like(t), x_dot=x_dot, theta=theta, theta_dot=theta_dot)
    assert x_ddot_model_gain(log) == pytest.approx(1.1, rel=1e-5)
    log.arrays.update(x_dot=np.zeros_like(t), theta=np.zeros_like(t), theta_dot=np.zeros_like(t))
    assert math.isnan(x_ddot_model_gain(log))  # no x acceleration at all
