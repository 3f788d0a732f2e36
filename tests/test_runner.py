"""In-process scenario runner (wip_sim_bridge.experiments.runner): composition, determinism,
logging.

Short horizons only: the full runs are ``make experiments``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from wip_sim_bridge.experiments.config import (
    ControllerParameters,
    RunSpec,
    load_experiments_config,
    wbc_parameter_hash,
)
from wip_sim_bridge.experiments.runner import Runner

TIMING = {"wbc_tick_s", "high_tick_s"}


@pytest.fixture(scope="module")
def cfg():
    return load_experiments_config()


@pytest.fixture(scope="module")
def params():
    return ControllerParameters.load({})


def _spec(cfg, name: str, high: str, low: str, seconds: float) -> RunSpec:
    exp = replace(cfg.experiments[name], duration_s=seconds)
    return RunSpec(exp, high, low, cfg.physics_dt_s, cfg.state_source, cfg.fall_pitch_rad)


def test_config_names_the_issue_scenarios(cfg) -> None:
    assert {"planar_move", "krang_reach", "krang_tray"} <= set(cfg.experiments)
    pm = cfg.experiments["planar_move"]
    assert pm.scenario.robot == "krang_planar" and pm.plan_final_time_s == 20.0
    assert pm.scenario.goals[0].x == 5.0 and pm.scenario.control_period_s == 0.01
    assert pm.success == {"goal_tolerance_m": 0.02, "ee_pos_max_dev_m": 0.02}
    tray = cfg.experiments["krang_tray"].scenario
    assert tray.tray and tray.cup and tray.goals
    reach = cfg.experiments["krang_reach"].scenario
    assert [t.hand for t in reach.hand_targets] == ["left"] and not reach.goals
    assert cfg.experiments["krang_tray"].success["cup_max_slip_m"] == 0.05


def test_reach_run_is_deterministic_and_composed(cfg, params) -> None:
    spec = _spec(cfg, "krang_reach", "tvlqr", "res_clf_qp", 0.2)
    a = Runner(spec, params).run()
    b = Runner(spec, params).run()
    assert set(a.arrays) == set(b.arrays)
    for key in set(a.arrays) - TIMING:
        np.testing.assert_array_equal(a.arrays[key], b.arrays[key], err_msg=key)
    arr = a.arrays
    assert arr["t"].size == 20 and not a.meta["fell"]
    # TVLQR answers at 0.1 s: ticks 0 and 10 only; between them the reference is propagated
    assert np.flatnonzero(arr["high_tick_s"] > 0).tolist() == [0, 10]
    assert arr["cmd_theta_ddot"][1] == arr["cmd_theta_ddot"][0]
    # the scenario's left-hand step (10 cm forward) is the target from tick 0
    assert arr["ee_pos_err_left_hand"][0] == pytest.approx(0.10, abs=1e-6)
    assert arr["ee_pos_err_left_hand"][-1] < arr["ee_pos_err_left_hand"][0]
    assert arr["ee_pos_err_right_hand"].max() < 0.005
    assert arr["tau"].shape == (20, len(a.meta["effort_limits"]))
    assert a.meta["wbc_parameters_sha1"] == wbc_parameter_hash(
        replace(params.wbc, controller="res_clf_qp", control_period_s=0.01)
    )


def test_mpc_answers_every_tick_and_tray_logs_the_cup(cfg, params) -> None:
    spec = _spec(cfg, "krang_tray", "mpc", "weighted_qp", 0.1)
    log = Runner(spec, params).run()
    assert np.all(log.arrays["high_tick_s"] > 0)
    assert log.meta["cup"] and log.arrays["cup_rel"].shape == (10, 3)
    assert np.abs(log.arrays["cup_rel"]).max() < 0.05  # it slides ~2 cm as the tray hand sags
    assert log.meta["goal_xy"] == [1.0, 0.5]


def test_one_low_level_parameter_set(cfg, params) -> None:
    """The paper's claim, as configured: every scenario gets the same low-level parameters (the
    weighted-QP weights chosen on krang_reach are those used on krang_tray)."""
    hashes = set()
    for name in ("krang_reach", "krang_tray", "planar_move"):
        sc = cfg.experiments[name].scenario
        for low in ("res_clf_qp", "weighted_qp"):
            c = replace(params.wbc, controller=low, control_period_s=sc.control_period_s)
            hashes.add(wbc_parameter_hash(c))
    assert len(hashes) == 1
