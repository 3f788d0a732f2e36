"""ROA certificates of the planar WIP (sections III-C and V) checked against the TRUE model."""

import math

import numpy as np
import pytest
from wip_planner.params import WipParameters
from wip_planner.planner import DdpPlanner
from wip_tvlqr.roa import (
    Funnel,
    RoaOptions,
    certify_goal,
    certify_plan,
    rk4_closed_loop,
    wip_taylor_model,
)
from wip_tvlqr.sos import MonomialBasis
from wip_tvlqr.tvlqr import TvlqrSettings, lqr_fixed_point, tvlqr_along_plan


@pytest.fixture(scope="module")
def setup(planar_paper_plan):
    planner, plan = planar_paper_plan
    model = planner.model
    settings = TvlqrSettings()
    Q, _, R = settings.weights_for(model)
    gains = tvlqr_along_plan(model, plan, settings)
    lqr = lqr_fixed_point(model, plan.X[-1], np.zeros(1), Q, R, u_max=settings.u_max_for(model))
    goal = certify_goal(model, lqr)
    return model, plan, gains, lqr, goal, Q, R


def _unit_dirs(rng, S, n):
    """n random directions d with d^T S d = 1."""
    z = rng.standard_normal((n, S.shape[0]))
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    return np.linalg.solve(np.linalg.cholesky(S).T, z.T).T


def _converges(model, goal, X, u_max, T=25.0, dt=0.02):
    XT, _ = rk4_closed_loop(
        model.f, lambda t: (goal.x_goal, goal.u_goal, goal.K), X, 0.0, T, dt, u_max=u_max
    )
    v = goal.value(XT)
    return np.isfinite(v) & (v < 1e-6 * goal.rho)


def test_taylor_remainder_is_fourth_order(setup):
    model, _, gains, *_ = setup
    tm = wip_taylor_model(model)
    k = 15  # a knot in motion
    X0, u0, K = gains.X0[k], gains.U0[k], gains.K[k]
    fhat = tm.closed_loop(X0, u0, K)
    basis = MonomialBasis(4, 3)
    A, B = model.derivatives(X0, u0)
    J = np.array([basis.jacobian_at_zero(fhat[i]) for i in range(4)])
    np.testing.assert_allclose(J, A - B @ K, atol=1e-10)
    d = np.random.default_rng(0).normal(size=4)

    def err(s):
        x = s * d
        true = model.f(X0 + x, u0 - K @ x) - model.f(X0, u0)
        return np.linalg.norm(true - [basis.evaluate(fhat[i], x)[0] for i in range(4)])

    ratio = err(0.02) / err(0.01)
    assert 14.0 < ratio < 18.0, ratio  # O(|x|^4) remainder of a degree-3 polynomial


def test_goal_alternation_agrees_with_bisection(setup):
    model, _, _, lqr, goal, *_ = setup
    bis = certify_goal(model, lqr, RoaOptions(method="bisection"))
    assert goal.rho_sos == pytest.approx(bis.rho_sos, rel=1e-3), (goal.history, bis.rho_sos)
    assert goal.rho > 0.0 and goal.solve_time_s < 5.0


def test_goal_certified_set_converges_under_true_dynamics(setup):
    model, _, _, lqr, goal, *_ = setup
    rng = np.random.default_rng(11)
    D = _unit_dirs(rng, goal.S_bar, 1000)
    r = rng.uniform(0.0, 1.0, 1000) ** 0.25
    r[:300] = 0.9999  # a third on the boundary shell
    X = goal.x_goal + math.sqrt(goal.rho) * r[:, None] * D
    ok = _converges(model, goal, X, lqr.u_max)
    assert ok.all(), f"{(~ok).sum()} of 1000 certified initial states did not converge"


def test_goal_true_basin_boundary_lies_outside_certified_set(setup):
    model, _, _, lqr, goal, *_ = setup
    rng = np.random.default_rng(12)
    n_dir = 48
    D = _unit_dirs(rng, goal.S_bar, n_dir)
    lo = np.zeros(n_dir)
    hi = np.full(n_dir, 8.0 * math.sqrt(goal.rho))
    for _ in range(9):
        mid = 0.5 * (lo + hi)
        c = _converges(model, goal, goal.x_goal + mid[:, None] * D, lqr.u_max)
        lo, hi = np.where(c, mid, lo), np.where(c, hi, mid)
    level = lo**2  # V~ level of the sampled basin boundary in each direction
    ratio = goal.rho / level.min()
    print(
        f"goal: certified rho {goal.rho:.5g}, sampled basin level {level.min():.5g}, "
        f"ratio {ratio:.3f}"
    )
    assert np.all(level >= goal.rho), (goal.rho, np.sort(level)[:3])


def test_goal_saturation_claim(setup):
    """With a binding |u| <= u_max the certified set lies in the unsaturated region, so the
    clipped controller never clips from inside it; without the limit it would."""
    model, _, _, lqr, goal, *_ = setup
    u_max = 1.0  # rad/s^2, tighter than the controller's 20 so that the limit binds
    sat = certify_goal(model, lqr, RoaOptions(u_max=(u_max,)))
    assert sat.rho == sat.rho_saturation < sat.rho_sos == pytest.approx(goal.rho_sos, rel=1e-6)
    rng = np.random.default_rng(13)
    X = sat.x_goal + math.sqrt(sat.rho) * 0.9999 * _unit_dirs(rng, sat.S_bar, 500)
    u = sat.u_goal[0] - (X - sat.x_goal) @ sat.K[0]
    assert np.max(np.abs(u)) <= u_max
    _, rec = rk4_closed_loop(
        model.f,
        lambda t: (sat.x_goal, sat.u_goal, sat.K),
        X,
        0.0,
        10.0,
        0.02,
        u_max=(u_max,),
        record=list(np.arange(0.0, 10.01, 0.1)),
    )
    u_all = np.array([sat.u_goal[0] - (Xt - sat.x_goal) @ sat.K[0] for Xt in rec.values()])
    assert np.max(np.abs(u_all)) <= u_max, np.max(np.abs(u_all))
    assert _converges(model, sat, X, (u_max,)).all()
    # the unsaturated certificate alone contains states that would saturate
    Xw = goal.x_goal + math.sqrt(goal.rho) * 0.9999 * _unit_dirs(rng, goal.S_bar, 500)
    assert np.max(np.abs(goal.u_goal[0] - (Xw - goal.x_goal) @ goal.K[0])) > u_max


@pytest.mark.parametrize(("first", "last", "rho_final"), [(20, 40, 2.0), (180, 200, None)])
def test_funnel_window_is_invariant_under_true_dynamics(setup, first, last, rho_final):
    """Knots 20..40 (t = 2..4 s, robot in motion, arbitrary final level) and 180..200 (S(t)
    swings to Q_f, large S_dot; final slice inside the goal ROA): trajectories of the true
    closed loop started in the first slice stay inside the funnel at every knot."""
    model, _, gains, _, goal, Q, R = setup
    knots = list(range(first, last + 1))
    sub = type(gains)(
        times_s=gains.times_s[: last + 1],
        S=gains.S[: last + 1],
        K=gains.K[: last + 1],
        X0=gains.X0[: last + 1],
        U0=gains.U0[: last + 1],
        u_max=gains.u_max,
    )
    funnel, _ = certify_plan(model, sub, Q, R, goal, knots=knots, rho_final=rho_final, cache=False)
    assert np.all(funnel.rho > 0.0)
    rng = np.random.default_rng(14)
    n = 300
    r = rng.uniform(0.0, 1.0, n) ** 0.25
    r[:100] = 0.9999
    X = funnel.X0[0] + math.sqrt(funnel.rho[0]) * r[:, None] * _unit_dirs(rng, funnel.S_bar[0], n)
    t = gains.times_s

    def ref(tq):
        X0, u0 = gains.nominal(tq)
        return X0, u0, gains.K[gains.index(tq)]

    _, rec = rk4_closed_loop(
        model.f, ref, X, t[first], t[last], 0.005, u_max=gains.u_max, record=list(t[knots])
    )
    worst = max(float(np.max(funnel.margin(rec[tk], tk))) for tk in t[knots])
    assert worst <= 1.0, worst


def test_riccati_sdot_matches_the_riccati_solution(setup):
    """eq. (34) vs central differences of S from 5x and 10x finer Riccati sweeps, at points
    inside plan intervals (u0 is held on an interval, so S_dot jumps at the plan knots): the
    difference is the O(h^2) error of the central difference, so it must shrink 4x."""
    model, plan, _, _, _, Q, R = setup
    from wip_tvlqr.roa import riccati_sdot

    errs = []
    for sub in (5, 10):
        fine = tvlqr_along_plan(model, plan, TvlqrSettings(substeps=sub))
        k = np.arange(sub + sub // 2, fine.times_s.size - sub, sub)  # mid-interval sub-knots
        h = fine.times_s[1] - fine.times_s[0]
        fd = (fine.S[k + 1] - fine.S[k - 1]) / (2 * h)
        A, B = model.derivatives(fine.X0[k], fine.U0[k])
        sd = riccati_sdot(A, B, Q, R, fine.S[k])
        errs.append(
            float(np.max(np.abs(fd - sd).max(axis=(1, 2)) / np.abs(fine.S[k]).max(axis=(1, 2))))
        )
    print(f"max relative S_dot error: {errs[0]:.2e} (h = 0.02 s), {errs[1]:.2e} (h = 0.01 s)")
    assert errs[1] < 3e-3, errs
    assert 3.5 < errs[0] / errs[1] < 4.5, errs


def test_funnel_cache_round_trip(setup, tmp_path):
    model, _, gains, _, goal, Q, R = setup
    knots = list(range(195, 201))
    f1, hit1 = certify_plan(model, gains, Q, R, goal, knots=knots, directory=tmp_path)
    f2, hit2 = certify_plan(model, gains, Q, R, goal, knots=knots, directory=tmp_path)
    assert (hit1, hit2) == (False, True)
    assert isinstance(f2, Funnel)
    np.testing.assert_array_equal(f1.rho, f2.rho)
    np.testing.assert_array_equal(f1.S_bar, f2.S_bar)
    _, hit3 = certify_plan(model, gains, 2.0 * Q, R, goal, knots=knots, directory=tmp_path)
    assert not hit3
    assert len(list(tmp_path.glob("*.npz"))) == 2
    # the last slice lies inside the goal certificate
    Xb = f1.X0[-1] + math.sqrt(f1.rho[-1]) * _unit_dirs(
        np.random.default_rng(15), f1.S_bar[-1], 2000
    )
    assert np.max(goal.margin(Xb)) <= 1.0 + 1e-9


def test_goal_3d_certificate_converges_under_true_dynamics():
    """3-D model at the goal: the certificate covers the weighted states (psi, theta, x_dot,
    psi_dot, theta_dot); x, x0, y0 are left free (no cost weight / not regulated)."""
    planner = DdpPlanner(WipParameters(), planar=False)
    model = planner.model
    settings = TvlqrSettings()
    Q, _, R = settings.weights_for(model)
    x_eq = planner.goal_state(5.0)
    lqr = lqr_fixed_point(model, x_eq, np.zeros(2), Q, R, u_max=settings.u_max_for(model))
    goal = certify_goal(model, lqr)
    assert goal.states == (1, 2, 3, 4, 5)
    assert goal.rho > 0.0
    rng = np.random.default_rng(16)
    n = 400
    r = rng.uniform(0.0, 1.0, n) ** 0.2
    r[: n // 3] = 0.9999
    X = np.tile(x_eq, (n, 1))
    X[:, list(goal.states)] += math.sqrt(goal.rho) * r[:, None] * _unit_dirs(rng, goal.S_bar, n)
    X[:, [0, 6, 7]] += rng.normal(scale=0.5, size=(n, 3))
    XT, _ = rk4_closed_loop(
        model.f, lambda t: (lqr.X_eq, lqr.u_eq, lqr.K), X, 0.0, 25.0, 0.02, u_max=lqr.u_max
    )
    v = goal.value(XT)
    assert np.all(np.isfinite(v) & (v < 1e-6 * goal.rho)), np.nanmax(v) / goal.rho
