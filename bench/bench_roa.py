"""ROA benchmark (sections III-C, V): SOS certificate at the goal and along the planar plan.

``run()`` returns medians on this machine:

* ``roa_taylor_build_s``: one-off symbolic Taylor derivatives (sympy) of the planar model;
* ``roa_goal_s``: certify the goal LQR (eq. 39, alternation), median of ``repeats``;
* ``roa_goal_rho`` and ``roa_goal_ratio``: certified level and certified / sampled basin level
  (sampled by bisection along random V~-directions with the TRUE model);
* ``roa_goal3d_s``, ``roa_goal3d_rho``: the same certificate for the 3-D model (5 states);
* with ``funnel``: ``roa_funnel_s`` (whole 200-knot funnel, no cache, one run), and for each
  of ``ratio_knots``: ``roa_knot<k>_ratio`` (certified / sampled basin level at that knot) and
  ``roa_knot<k>_inside_ok`` (fraction of ``n_inside`` certified initial states whose true
  closed loop stays in the funnel at every later knot and converges at the goal).

Environment: ``WIP_BENCH_ROA_FUNNEL=0`` skips the funnel part (quick run).
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Sequence

import numpy as np
from wip_planner.params import WipParameters
from wip_planner.planner import DdpPlanner
from wip_tvlqr.roa import wip as roa_wip
from wip_tvlqr.tvlqr import TvlqrSettings, lqr_fixed_point, tvlqr_along_plan

from wip_tvlqr import roa


def _dirs(rng, S, n):
    z = rng.standard_normal((n, S.shape[0]))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    return np.linalg.solve(np.linalg.cholesky(S).T, z.T).T


def _setup():
    planner = DdpPlanner(WipParameters(), planar=True)
    model = planner.model
    plan = planner.plan(np.zeros(4), planner.goal_state(5.0))
    settings = TvlqrSettings()
    Q, _, R = settings.weights_for(model)
    gains = tvlqr_along_plan(model, plan, settings)
    lqr = lqr_fixed_point(model, plan.X[-1], np.zeros(1), Q, R, u_max=settings.u_max_for(model))
    return model, gains, lqr, Q, R


def _goal_converged(model, goal, lqr, X, T=25.0):
    XT, _ = roa.rk4_closed_loop(
        model.f, lambda t: (goal.x_goal, goal.u_goal, goal.K), X, 0.0, T, 0.02, u_max=lqr.u_max
    )
    v = goal.value(XT)
    return np.isfinite(v) & (v < 1e-6 * goal.rho)


def _plan_converged(model, gains, goal, lqr, k, X, record=None):
    def ref(tq):
        X0, u0 = gains.nominal(tq)
        return X0, u0, gains.K[gains.index(tq)]

    t = gains.times_s
    XT, rec = roa.rk4_closed_loop(
        model.f, ref, X, t[k], t[-1], 0.01, u_max=gains.u_max, record=record
    )
    return _goal_converged(model, goal, lqr, XT), rec


def _basin_level(conv, S, center, rng, n_dir=48, iters=9, r_hi=8.0):
    D = _dirs(rng, S, n_dir)
    lo, hi = np.zeros(n_dir), np.full(n_dir, r_hi)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        c = conv(center + mid[:, None] * D)
        lo, hi = np.where(c, mid, lo), np.where(c, hi, mid)
    return float(np.min(lo**2))


def run(
    funnel: bool | None = None,
    repeats: int = 3,
    ratio_knots: Sequence[int] = (0, 30, 60),
    n_inside: int = 1000,
) -> dict[str, float]:
    """Benchmark; see the module docstring for the keys.

    Args:
        funnel: include the 200-knot funnel (default: env ``WIP_BENCH_ROA_FUNNEL``, else True).
        repeats: repetitions of the goal certification (median).
        ratio_knots: knots at which the certified / sampled ratio is measured.
        n_inside: certified initial states simulated per knot.
    """
    if funnel is None:
        funnel = os.environ.get("WIP_BENCH_ROA_FUNNEL", "1") != "0"
    out: dict[str, float] = {}
    model, gains, lqr, Q, R = _setup()
    roa_wip._TAYLOR_CACHE.clear()
    t0 = time.perf_counter()
    roa.wip_taylor_model(model)
    out["roa_taylor_build_s"] = time.perf_counter() - t0
    times, goal = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        goal = roa.certify_goal(model, lqr)
        times.append(time.perf_counter() - t0)
    assert goal is not None
    out["roa_goal_s"] = statistics.median(times)
    out["roa_goal_rho"] = goal.rho
    rng = np.random.default_rng(0)
    level = _basin_level(
        lambda X: _goal_converged(model, goal, lqr, X),
        goal.S_bar,
        goal.x_goal,
        rng,
        r_hi=8.0 * math.sqrt(goal.rho),
    )
    out["roa_goal_sampled_level"] = level
    out["roa_goal_ratio"] = goal.rho / level
    # 3-D model at the goal (psi, theta, x_dot, psi_dot, theta_dot certified)
    planner3 = DdpPlanner(WipParameters(), planar=False)
    settings = TvlqrSettings()
    Q3, _, R3 = settings.weights_for(planner3.model)
    lqr3 = lqr_fixed_point(
        planner3.model,
        planner3.goal_state(5.0),
        np.zeros(2),
        Q3,
        R3,
        u_max=settings.u_max_for(planner3.model),
    )
    roa.wip_taylor_model(planner3.model)
    times3 = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        goal3 = roa.certify_goal(planner3.model, lqr3)
        times3.append(time.perf_counter() - t0)
    out["roa_goal3d_s"] = statistics.median(times3)
    out["roa_goal3d_rho"] = goal3.rho
    if not funnel:
        return out
    t0 = time.perf_counter()
    fun, _ = roa.certify_plan(model, gains, Q, R, goal, cache=False)
    out["roa_funnel_s"] = time.perf_counter() - t0
    out["roa_funnel_n_sdp"] = float(fun.n_sdp)
    out["roa_funnel_rho_min"] = float(np.min(fun.rho * fun.scale))
    t = gains.times_s
    for k in ratio_knots:
        rk = float(fun.rho[k])
        level = _basin_level(
            lambda X, k=k: _plan_converged(model, gains, goal, lqr, k, X)[0],
            fun.S_bar[k],
            fun.X0[k],
            rng,
            r_hi=8.0 * math.sqrt(rk),
        )
        out[f"roa_knot{k}_rho"] = rk * fun.scale
        out[f"roa_knot{k}_ratio"] = rk / level
        r = rng.uniform(0.0, 1.0, n_inside) ** 0.25
        r[: n_inside // 3] = 0.9999
        X = fun.X0[k] + math.sqrt(rk) * r[:, None] * _dirs(rng, fun.S_bar[k], n_inside)
        conv, rec = _plan_converged(model, gains, goal, lqr, k, X, record=list(t[k:]))
        inside = np.ones(n_inside, bool)
        worst = 0.0
        for tj in t[k:]:
            m = fun.margin(rec[tj], tj)
            worst = max(worst, float(np.max(m)))
            inside &= m <= 1.0
        out[f"roa_knot{k}_inside_ok"] = float(np.mean(inside & conv))
        out[f"roa_knot{k}_worst_margin"] = worst
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
