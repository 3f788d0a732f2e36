"""High-level benchmark (sections III-A, III-C, [8]'s MPC) on the paper's planar task.

``run()`` returns medians on this machine (wall-clock, one process):

* ``plan_ms_median``: DDP solve of x 0 -> 5 m, t_f = 20 s, 0.1 s steps, 200 knots (goal <= 100);
* ``plan3d_ms_median``: the same task on the 3-D model (8 states, 2 controls);
* ``plan_iterations``: DDP iterations of that solve;
* ``tvlqr_gains_ms_median``: linearisation + Riccati (eq. 34) + gains along that plan (goal <= 10);
* ``mpc_step_ms_median`` / ``mpc_step_ms_p95``: one MPC step (10 x 0.01 s horizon) over a
  closed-loop run of the task on the simplified model (goal <= 5);
* closed loop on the simplified model: ``tvlqr_arrival_s``, ``tvlqr_rms_x_m``,
  ``tvlqr_rms_theta_rad``, ``mpc_arrival_s``, ``mpc_rms_x_m``, ``mpc_rms_theta_rad``,
  ``tvlqr_offset0p1_arrival_s`` (initial theta 0.1 rad), ``plan_arrival_s``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
from wip_planner.params import WipParameters
from wip_planner.planner import DdpPlanner, PlannerSettings
from wip_planner.simulate import simulate_simplified, tracking_metrics
from wip_tvlqr.mpc import MpcController, MpcSettings
from wip_tvlqr.tvlqr import TvlqrSettings, tvlqr_along_plan

GOAL_M = 5.0


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def _metrics(plan, log):
    ref = np.array([plan.sample(t)[0] for t in log.times_s])
    X = log.X
    return tracking_metrics(
        log.times_s, X[:, 0], X[:, 1], X[:, 2], X[:, 3], ref[:, 0], ref[:, 1], GOAL_M
    )


def run(repeats: int = 7) -> dict[str, float]:
    """Run the benchmark; see the module docstring for the keys."""
    params = WipParameters()
    planner = DdpPlanner(params, PlannerSettings(), planar=True)
    model = planner.model
    X0, goal = np.zeros(4), planner.goal_state(GOAL_M)
    plan = planner.plan(X0, goal)  # warm-up (imports, cached guess gain)
    out: dict[str, float] = {}
    out["plan_ms_median"] = _median_ms(lambda: planner.plan(X0, goal), repeats)
    out["plan_iterations"] = float(plan.iterations)
    planner3 = DdpPlanner(params, PlannerSettings(), planar=False)
    goal3 = planner3.goal_state(GOAL_M)
    planner3.plan(np.zeros(8), goal3)
    out["plan3d_ms_median"] = _median_ms(lambda: planner3.plan(np.zeros(8), goal3), 3)
    settings = TvlqrSettings()
    gains = tvlqr_along_plan(model, plan, settings)
    out["tvlqr_gains_ms_median"] = _median_ms(
        lambda: tvlqr_along_plan(model, plan, settings), repeats * 3
    )
    out["plan_arrival_s"] = tracking_metrics(
        plan.times_s, *plan.X.T, plan.X[:, 0], plan.X[:, 1], GOAL_M
    ).arrival_time_s

    m = _metrics(plan, simulate_simplified(model, gains.control, X0, 20.0, 0.1, 0.01))
    out["tvlqr_arrival_s"] = m.arrival_time_s
    out["tvlqr_rms_x_m"] = m.rms_x_error_m
    out["tvlqr_rms_theta_rad"] = m.rms_theta_error_rad
    m = _metrics(
        plan, simulate_simplified(model, gains.control, [0.0, 0.1, 0.0, 0.0], 20.0, 0.1, 0.01)
    )
    out["tvlqr_offset0p1_arrival_s"] = m.arrival_time_s

    mpc = MpcController(model, plan, MpcSettings())
    step_ms: list[float] = []

    def timed(t: float, X: np.ndarray) -> np.ndarray:
        u = mpc.control(t, X)
        step_ms.append(mpc.info.solve_time_s * 1e3)
        return u

    m = _metrics(plan, simulate_simplified(model, timed, X0, 20.0, 0.01, 0.01))
    out["mpc_step_ms_median"] = statistics.median(step_ms)
    out["mpc_step_ms_p95"] = float(np.percentile(step_ms, 95))
    out["mpc_arrival_s"] = m.arrival_time_s
    out["mpc_rms_x_m"] = m.rms_x_error_m
    out["mpc_rms_theta_rad"] = m.rms_theta_error_rad
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value:.4g}")
