"""DDP planner of section III-A (eq. 6) with [8]'s settings: the paper's planar task, 3-D goals,
typed failures, YAML configuration."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from wip_planner.ddp import NotConverged, PlanningError
from wip_planner.params import (
    WipParameters,
    load_wip_parameters,
    load_yaml_section,
    resolve_model_file,
)
from wip_planner.planner import DdpPlanner, PlannerSettings, load_parameters_yaml

CONFIG = Path(__file__).resolve().parents[1] / "config"


def test_paper_planar_task_plan(planar_paper_plan) -> None:
    planner, plan = planar_paper_plan
    s = planner.settings
    assert plan.X.shape == (201, 4) and plan.U.shape == (200, 1)
    assert plan.dt_s == pytest.approx(0.1)
    assert plan.iterations <= s.max_iterations
    assert abs(plan.X[-1, 0] - 5.0) < 1e-3
    assert np.all(np.abs(plan.X[-1, 1:]) < 1e-3)
    assert np.all(np.abs(plan.U) <= s.u_max[0] + 1e-12)
    # the iteration log is monotone in cost and ends at the returned cost
    costs = [entry["cost"] for entry in plan.log]
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(costs))
    assert costs[-1] == pytest.approx(plan.cost)
    # the nominal is dynamically consistent: re-rolling its controls reproduces its states
    X = planner.dynamics.inner.rollout(plan.X[0], plan.U)
    np.testing.assert_allclose(X, plan.X, atol=1e-9)
    # forward lean to accelerate, the COM comes back upright at the goal
    assert plan.X[:, 1].max() > 0.05


def test_plan_sample_interpolates_and_holds() -> None:
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=2.0), planar=True)
    plan = planner.plan(np.zeros(4), planner.goal_state(0.3))
    x, u = plan.sample(0.15)
    np.testing.assert_allclose(x, 0.5 * (plan.X[1] + plan.X[2]))
    np.testing.assert_allclose(u, plan.U[1])
    x, u = plan.sample(5.0)
    np.testing.assert_allclose(x, plan.X[-1])
    assert np.all(u == 0.0)


@pytest.mark.parametrize("goal", [(5.0, 0.0, 0.0), (-2.0, 0.0, 0.0), (2.0, -2.0, -1.0)])
def test_3d_plans_reach_the_goal(goal) -> None:
    planner = DdpPlanner(WipParameters(), PlannerSettings(), planar=False)
    plan = planner.plan(np.zeros(8), planner.goal_state(*goal))
    final = plan.X[-1]
    assert np.hypot(final[6] - goal[0], final[7] - goal[1]) < 0.01
    assert abs(final[1] - goal[2]) < 0.01
    assert np.all(np.abs(final[[2, 3, 4, 5]]) < 0.01)
    assert np.all(np.abs(plan.U) <= np.asarray(planner.settings.u_max) + 1e-12)


def test_bad_goals_raise_planning_error() -> None:
    planner = DdpPlanner(WipParameters(), PlannerSettings(max_goal_distance_m=10.0), planar=True)
    with pytest.raises(PlanningError, match="non-finite"):
        planner.plan(np.zeros(4), planner.goal_state(float("nan")))
    with pytest.raises(PlanningError, match="max_goal_distance_m"):
        planner.plan(np.zeros(4), planner.goal_state(10.5))


def test_iteration_limit_raises_not_converged_with_log() -> None:
    planner = DdpPlanner(WipParameters(), PlannerSettings(max_iterations=1), planar=True)
    with pytest.raises(NotConverged) as info:
        planner.plan(np.zeros(4), planner.goal_state(5.0))
    assert len(info.value.log) == 1


def test_yaml_defaults_are_reference_8_settings() -> None:
    params, settings = load_parameters_yaml(CONFIG / "planner.yaml")
    assert params == WipParameters()
    assert settings == PlannerSettings()
    assert settings.n_knots == 200
    assert settings.terminal_weights[1] == 1e4 and settings.negative_theta_factor == 100.0


def test_model_parameters_live_in_one_file_named_by_all_high_level_yaml() -> None:
    """planner.yaml, tvlqr.yaml and mpc.yaml name wip_model.yaml and repeat none of it."""
    import yaml

    model = load_wip_parameters(CONFIG / "wip_model.yaml")
    for name, node in (
        ("planner.yaml", "wip_planner"),
        ("tvlqr.yaml", "wip_tvlqr"),
        ("mpc.yaml", "wip_mpc"),
    ):
        raw = yaml.safe_load((CONFIG / name).read_text())[f"/**/{node}"]["ros__parameters"]
        assert raw["model_file"] == "wip_model.yaml" and "wip" not in raw, name
        section = load_yaml_section(CONFIG / name, node)
        assert WipParameters.from_dict(section["wip"]) == model, name
    assert model.total_mass_kg == pytest.approx(162.02)


def test_model_file_resolution_and_precedence(tmp_path) -> None:
    (tmp_path / "m.yaml").write_text(
        "/**:\n  ros__parameters:\n    wip:\n      wheel_radius_m: 0.3\n"
    )
    (tmp_path / "n.yaml").write_text(
        "wip_planner:\n  ros__parameters:\n    model_file: m.yaml\n    wip:\n"
        "      body_mass_kg: 100.0\n"
    )
    wip = load_yaml_section(tmp_path / "n.yaml", "wip_planner")["wip"]
    assert wip == {"wheel_radius_m": 0.3, "body_mass_kg": 100.0}  # the node's own keys win
    assert load_yaml_section(tmp_path / "n.yaml", "wip_planner", resolve_model=False)["wip"] == {
        "body_mass_kg": 100.0
    }
    found = resolve_model_file("wip_model.yaml")  # the config directory
    assert found.read_text() == (CONFIG / "wip_model.yaml").read_text()
    with pytest.raises(FileNotFoundError):
        resolve_model_file(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("/**:\n  ros__parameters:\n    wip:\n      radius: 1.0\n")
    with pytest.raises(KeyError, match="radius"):
        load_wip_parameters(tmp_path / "bad.yaml")
