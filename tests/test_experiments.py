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
    assert len(specs) == len(labels) == 12
    assert {s.label for s in specs} == {
        "tvlqr-res_clf_qp",
        "tvlqr-weighted_qp",
        "mpc-res_clf_qp",
        "mpc-weighted_qp",
    }


@pytest.fixture(scope="module")
def short_output(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    args = ["--short", "--workers", "1", "--only", "krang_reach", "--no-render", "--no-tune"]
    assert main([*args, "--output", str(out)]) == 0
    return out


def test_metrics_files_and_report(short_output) -> None:
    runs = sorted(short_output.glob("krang_reach/*/metrics.json"))
    assert [p.parent.name for p in runs] == [
        "mpc-res_clf_qp",
        "mpc-weighted_qp",
        "tvlqr-res_clf_qp",
        "tvlqr-weighted_qp",
    ]
    for p in runs:
        m = json.loads(p.read_text())
        assert set(m) >= REQUIRED, REQUIRED - set(m)
        assert m["ticks"] == 50 and not m["fell"]
    report = (short_output / "report.md").read_text()
    assert "## Summary of all runs" in report
    assert sum(line.startswith("| krang_reach | ") for line in report.splitlines()) == 4
    for name in ("ee_error_krang_reach.png", "snapshots_krang_reach_tvlqr-res_clf_qp.png"):
        assert (short_output / name).stat().st_size > 10_000, name
        assert f"({name})" in report
    summary = json.loads((short_output / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["failed_to_run"] == []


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
