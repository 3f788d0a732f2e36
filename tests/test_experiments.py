"""``python -m wip_sim_bridge.experiments`` end to end on short runs: every run writes its
metrics file with the issue's keys, the report holds the table and the figures exist."""

from __future__ import annotations

import json

import pytest
from wip_sim_bridge.experiments import kind_weights, main, run_specs
from wip_sim_bridge.experiments.config import load_experiments_config
from wip_sim_bridge.experiments.report import summary_table

REQUIRED = {
    "success",
    "arrival_time_s",
    "x_rms_m",
    "theta_rms_rad",
    "ee_pos_max_dev_m",
    "ee_rot_max_dev_rad",
    "torque_peak_ratio",
    "clamp_count",
    "clf_satisfied_ratio",
    "qp_relaxed_ticks",
    "wbc_tick_us_median",
}


def test_the_issue_runs_are_configured() -> None:
    only = ["planar_move", "krang_reach", "krang_tray"]
    specs = run_specs(load_experiments_config(), only)
    labels = {(s.experiment.name, s.label) for s in specs}
    assert len(specs) == len(labels) == 24  # at 100 Hz (the scenarios' own rate) and 1 kHz
    combos = {"tvlqr-res_clf_qp", "tvlqr-weighted_qp", "mpc-res_clf_qp", "mpc-weighted_qp"}
    assert {s.label for s in specs} == combos | {f"{c}@1000hz" for c in combos}
    assert {s.control_period_s for s in specs} == {None, 0.001}


@pytest.fixture(scope="module")
def short_output(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    args = ["--short", "--workers", "1", "--only", "krang_reach", "--no-render", "--no-tune"]
    assert main([*args, "--no-push", "--output", str(out)]) == 0
    return out


def test_metrics_files_and_report(short_output) -> None:
    runs = sorted(short_output.glob("krang_reach/*/metrics.json"))
    combos = ["mpc-res_clf_qp", "mpc-weighted_qp", "tvlqr-res_clf_qp", "tvlqr-weighted_qp"]
    assert [p.parent.name for p in runs] == sorted(combos + [f"{c}@1000hz" for c in combos])
    for p in runs:
        m = json.loads(p.read_text())
        assert set(m) >= REQUIRED, REQUIRED - set(m)
        at_1khz = p.parent.name.endswith("@1000hz")
        assert m["control_period_s"] == (0.001 if at_1khz else 0.01)
        assert m["ticks"] == (500 if at_1khz else 50) and not m["fell"]
    report = (short_output / "report.md").read_text()
    assert "## Summary of all runs" in report
    lines = report.splitlines()
    assert sum(line.startswith("| krang_reach | ") for line in lines) == 8 + 4  # + side by side
    assert "## The same runs at each control rate" in report
    side_by_side = "| krang_reach | TVLQR | RES-CLF-QP | **PASS** / "
    assert any(line.startswith(side_by_side) for line in lines)
    for name in ("ee_error_krang_reach.png", "snapshots_krang_reach_tvlqr-res_clf_qp.png"):
        assert (short_output / name).stat().st_size > 10_000, name
        assert f"({name})" in report
    summary = json.loads((short_output / "summary.json").read_text())
    assert summary["runs"] == 8 and summary["failed_to_run"] == []


def test_crashed_run_shows_in_table() -> None:
    runs = {"krang_reach": {"tvlqr-res_clf_qp": {"metrics": None, "log": None, "error": "x"}}}
    assert "CRASHED" in summary_table(runs)


def test_kind_weights_override_every_task_of_a_kind() -> None:
    base = {"balance": 1.0, "left_hand_position": 2.0, "position": 3.0, "orientation": 4.0}
    assert kind_weights(base, {"position": 10.0}) == {"position": 10.0, "left_hand_position": 10.0}
    cfg = load_experiments_config()
    assert cfg.weighted_qp_tuning["experiment"] == "krang_reach"  # tuned on the reach task only


def test_tuned_weights_go_unchanged_to_every_run() -> None:
    """The weighted-QP weights tuned on krang_reach reach every run (krang_tray included)."""
    tuned = {"position": 5.0, "left_hand_position": 5.0}
    specs = run_specs(load_experiments_config(), None, tuned)
    assert {s.experiment.name for s in specs} >= {"krang_reach", "krang_tray", "planar_move"}
    assert all(s.wbc_weights == tuned for s in specs)


def test_push_recovery_bisects_at_each_control_rate(tmp_path) -> None:
    """One bisection step (0 N, then 1000 N) per robot, low level and rate: the figures land in
    push_recovery.json and the report's table, one column per rate."""
    from dataclasses import replace

    from wip_sim_bridge.experiments.report.tables import push_section
    from wip_sim_bridge.experiments.suite import push_recovery

    cfg = replace(
        load_experiments_config(),
        low_levels=("res_clf_qp",),
        control_periods_s=(0.01, 0.001),
        push_recovery={"robots": ["krang_planar"], "iterations": 1, "seconds": 0.3},
    )
    out = push_recovery(cfg, tmp_path, workers=1)
    rows = json.loads((tmp_path / "push_recovery.json").read_text())["rows"]
    assert rows == out["rows"] and [r["rate_hz"] for r in rows] == [100, 1000]
    for r in rows:
        assert r["error"] == "" and r["max_push_n"] in (0.0, 1000.0)  # one step from [0, 2000]
    table = push_section(tmp_path)
    assert "| robot | low level | 100 Hz [N] | 1000 Hz [N] |" in table
    assert "| krang_planar | RES-CLF-QP | " in table
