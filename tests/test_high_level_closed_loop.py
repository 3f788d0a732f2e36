"""The paper's planar task (section IV): x 0 -> 5 m, t_f = 20 s, plan by DDP, tracked by TVLQR
(0.1 s period) and by [8]'s MPC (0.01 s), on the simplified model and on the MuJoCo two-body WIP
with an inverse-dynamics low level.  Arrival: |x - 5| < 2 cm with |x_dot| < 0.01 m/s and
|theta_dot| < 0.03 rad/s ([8]'s exit thresholds) from then on."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wip_planner.params import WipParameters
from wip_planner.planner import DdpPlanner, PlannerSettings
from wip_planner.simulate import (
    ClosedLoopLog,
    TrackingMetrics,
    simulate_simplified,
    tracking_metrics,
)
from wip_planner.two_body_mujoco import TwoBodyWipSim, simulate_mujoco
from wip_tvlqr.mpc import MpcController, MpcSettings
from wip_tvlqr.tvlqr import TvlqrSettings, tvlqr_along_plan

PARAMS = WipParameters()
GOAL_M = 5.0


@pytest.fixture(scope="module")
def task():
    planner = DdpPlanner(PARAMS, PlannerSettings(), planar=True)
    plan = planner.plan(np.zeros(4), planner.goal_state(GOAL_M))
    gains = tvlqr_along_plan(planner.model, plan, TvlqrSettings())
    plan_arrival = tracking_metrics(
        plan.times_s, *plan.X[:, [0, 1, 2, 3]].T, plan.X[:, 0], plan.X[:, 1], GOAL_M
    ).arrival_time_s
    return planner.model, plan, gains, plan_arrival


def _metrics(plan, log: ClosedLoopLog) -> TrackingMetrics:
    ref = np.array([plan.sample(t)[0] for t in log.times_s])
    X = log.X
    return tracking_metrics(
        log.times_s, X[:, 0], X[:, 1], X[:, 2], X[:, 3], ref[:, 0], ref[:, 1], GOAL_M
    )


def _assert_arrives(m: TrackingMetrics, plan_arrival: float, rms_x_max: float) -> None:
    assert not math.isnan(m.arrival_time_s), m
    assert m.final_position_error_m < 0.02 and m.final_x_dot_mps < 0.01, m
    assert m.final_theta_dot_radps < 0.03, m
    assert abs(m.arrival_time_s - plan_arrival) < 0.5, (m, plan_arrival)
    assert m.rms_x_error_m < rms_x_max, m


def test_plan_arrival_time(task) -> None:
    """The DDP plan with [8]'s weights arrives at 8.9 s (paper: ~6 s with its own model)."""
    _, _, _, plan_arrival = task
    assert 5.0 < plan_arrival < 12.0


@pytest.mark.parametrize("theta0", [0.0, 0.1])
def test_tvlqr_simplified_model_arrives(task, theta0: float) -> None:
    model, plan, gains, plan_arrival = task
    log = simulate_simplified(model, gains.control, [0.0, theta0, 0.0, 0.0], 20.0, 0.1, 0.01)
    m = _metrics(plan, log)
    _assert_arrives(m, plan_arrival, rms_x_max=0.005 if theta0 == 0.0 else 0.06)


def test_mpc_simplified_model_arrives(task) -> None:
    model, plan, _, plan_arrival = task
    mpc = MpcController(model, plan, MpcSettings())
    log = simulate_simplified(model, mpc.control, np.zeros(4), 20.0, 0.01, 0.01)
    m = _metrics(plan, log)
    _assert_arrives(m, plan_arrival, rms_x_max=0.005)
    assert mpc.done(20.0, log.X[-1]) and not mpc.done(5.0, log.X[-1])
    assert mpc.info.failures == 0


@pytest.mark.slow
@pytest.mark.parametrize("theta0", [0.0, 0.1])
def test_tvlqr_mujoco_two_body_arrives(task, theta0: float) -> None:
    _, plan, gains, plan_arrival = task
    sim = TwoBodyWipSim(PARAMS, 0.001)
    log = simulate_mujoco(sim, gains.control, [0.0, theta0, 0.0, 0.0], 20.0, 0.1, planar=True)
    m = _metrics(plan, log)
    _assert_arrives(m, plan_arrival, rms_x_max=0.005 if theta0 == 0.0 else 0.06)
    assert abs(sim.data.qpos[1]) < 1e-6  # stayed on its line


@pytest.mark.slow
def test_mpc_mujoco_two_body_arrives(task) -> None:
    model, plan, _, plan_arrival = task
    sim = TwoBodyWipSim(PARAMS, 0.001)
    mpc = MpcController(model, plan, MpcSettings())
    log = simulate_mujoco(sim, mpc.control, np.zeros(4), 20.0, 0.01, planar=True)
    _assert_arrives(_metrics(plan, log), plan_arrival, rms_x_max=0.005)


@pytest.mark.slow
def test_tvlqr_mujoco_two_body_3d_turning_plan() -> None:
    """3-D: x0, y0, psi goal (2 m, 1 m, 0.5 rad), t_f = 10 s, TVLQR on the MuJoCo two-body WIP."""
    planner = DdpPlanner(PARAMS, PlannerSettings(final_time_s=10.0), planar=False)
    plan = planner.plan(np.zeros(8), planner.goal_state(2.0, 1.0, 0.5))
    gains = tvlqr_along_plan(planner.model, plan, TvlqrSettings())
    sim = TwoBodyWipSim(PARAMS, 0.001)
    log = simulate_mujoco(sim, gains.control, np.zeros(8), 12.0, 0.1, planar=False)
    final = log.X[-1]
    assert np.hypot(final[6] - 2.0, final[7] - 1.0) < 0.02, final
    assert abs(final[1] - 0.5) < 0.01 and np.all(np.abs(final[[3, 4, 5]]) < 0.01), final
    ref = np.array([gains.nominal(t)[0] for t in log.times_s])
    rms_xy = np.sqrt(np.mean(np.sum((log.X[:, 6:8] - ref[:, 6:8]) ** 2, axis=1)))
    assert rms_xy < 0.01, rms_xy
