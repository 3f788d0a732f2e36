"""QP workspace (warm start, verification, typed failure) and torque limits as inequalities."""

import numpy as np
import pytest
from wip_wbc.limits import TorqueLimits
from wip_wbc.qp import (
    INF,
    NoSolutionFound,
    QpProblem,
    QpSettings,
    QpWorkspace,
    residuals,
)


def _bounds(C, x0, widths):
    """Bounds around C x0 (so x0 is feasible); the first third of the rows one-sided."""
    c0 = C @ x0
    lo, up = c0 - widths[0], c0 + widths[1]
    lo[: C.shape[0] // 3] = -INF
    return lo, up


def _random_problem(rng, n=19, k=30):
    A = rng.normal(size=(n, n))
    H = A @ A.T + 0.1 * np.eye(n)
    g = rng.normal(size=n) * 10
    C = rng.normal(size=(k, n))
    lo, up = _bounds(C, rng.normal(size=n), rng.uniform(0.01, 1.0, (2, k)))
    return QpProblem(H, g, C, lo, up)


def _reference(problem):
    """Cold proxsuite at very tight tolerance, verified independently."""
    ws = QpWorkspace(problem.n_var, problem.n_in, QpSettings(eps_abs=1e-12))
    return ws.solve(problem).x


def test_warm_started_sequence_matches_cold_reference():
    """Regression for the measured trap: warm-started solves of a slowly varying 19-variable QP
    must each be verified-correct, not just reported SOLVED."""
    rng = np.random.default_rng(7)
    base = _random_problem(rng)
    x0, widths = rng.normal(size=base.n_var), rng.uniform(0.01, 1.0, (2, base.n_in))
    ws = QpWorkspace(base.n_var, base.n_in)
    worst = 0.0
    for _ in range(60):
        C = base.C + rng.normal(size=base.C.shape) * 0.01
        x0 = x0 + rng.normal(size=base.n_var) * 0.01
        p = QpProblem(
            base.H + 0.01 * np.diag(rng.uniform(0, 1, base.n_var)),
            base.g + rng.normal(size=base.n_var) * 0.5,
            C,
            *_bounds(C, x0, widths),
        )
        sol = ws.solve(p)
        worst = max(worst, float(np.abs(sol.x - _reference(p)).max()))
        res = residuals(p, sol.x, sol.z)
        assert res.primal < 1e-6 and res.dual < 1e-5
    assert worst < 1e-5, f"warm-started solution differs from reference by {worst:.3g}"


def test_verification_rejects_wrong_solution():
    rng = np.random.default_rng(1)
    p = _random_problem(rng, n=5, k=8)
    ws = QpWorkspace(5, 8)
    sol = ws.solve(p)
    ok, _ = ws.check(p, sol.x, sol.z)
    assert ok
    ok, res = ws.check(p, sol.x + 0.05, sol.z)
    assert not ok and (res.dual > 1e-4 or res.primal > 1e-4)
    ok, _ = ws.check(p, sol.x, sol.z * 0.0 + 1.0)
    assert not ok
    ok, _ = ws.check(p, sol.x * np.nan, sol.z)
    assert not ok


def test_verification_scales_complementarity_by_each_rows_bound():
    """A stale candidate: stationary and feasible, but with its multiplier on a row of bound
    1e-3 that is not active (x* = 0 is the optimum).  Its complementarity (8.6e-5) passed when
    scaled by the largest bound (860, a torque row); row by row it is rejected, and the optimum
    is accepted."""
    a = np.array([0.6, 0.8])  # unit row, bound 1e-3
    C = np.vstack((a, [1.0, 1.0]))
    p = QpProblem(np.eye(2), np.zeros(2), C, np.array([-INF, -860.0]), np.array([1e-3, 860.0]))
    ws = QpWorkspace(2, 2)
    zs = 0.0088
    x, z = -a * zs, np.array([zs, 0.0])
    res = residuals(p, x, z)
    assert res.primal == 0.0 and res.dual < 1e-15
    assert 1e-5 < res.complementarity < 1e-6 * (1 + zs) * 861.0  # inside the global scale
    assert not ws.check(p, x, z)[0]
    assert ws.check(p, np.zeros(2), np.zeros(2))[0]
    np.testing.assert_allclose(ws.solve(p).x, [0.0, 0.0], atol=1e-9)


def test_residuals_match_their_definition():
    """The vectorised KKT residuals against their textbook definition, for arbitrary candidates
    (multipliers of both signs, some on infinite bounds, infeasible rows)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        p = _random_problem(rng, n=7, k=12)
        p.u[rng.uniform(size=12) < 0.2] = INF
        x, z = rng.normal(size=7), rng.normal(size=12) * (rng.uniform(size=12) < 0.6)
        res = residuals(p, x, z)
        Cx = p.C @ x
        stat = p.H @ x + p.g + p.C.T @ z
        gap = np.where(z > 0.0, p.u - Cx, Cx - p.l)
        on_inf = np.where(z > 0.0, p.u >= INF, p.l <= -INF)
        comp = float(np.max(np.abs(z) * np.minimum(np.abs(gap), INF)))
        assert res.primal == pytest.approx(max(0.0, float(np.max(np.maximum(p.l - Cx, Cx - p.u)))))
        assert res.dual == pytest.approx(float(np.max(np.abs(stat))), rel=1e-12)
        assert res.complementarity == pytest.approx(comp, rel=1e-12)
        if comp > 1e-3:
            assert res.sign == pytest.approx(float(np.max(np.abs(z[on_inf]), initial=0.0)))


def test_infeasible_problem_raises_with_problem_attached():
    H = np.eye(2)
    C = np.array([[1.0, 0.0], [1.0, 0.0]])
    p = QpProblem(H, np.zeros(2), C, np.array([1.0, -INF]), np.array([INF, -1.0]))
    ws = QpWorkspace(2, 2)
    with pytest.raises(NoSolutionFound) as info:
        ws.solve(p)
    assert info.value.problem is p
    assert info.value.status != "PROXQP_SOLVED"
    # the workspace recovers on the next feasible problem
    ok = QpProblem(H, np.ones(2), C, np.array([-1.0, -INF]), np.array([INF, 1.0]))
    np.testing.assert_allclose(ws.solve(ok).x, [-1.0, -1.0], atol=1e-7)


def test_iteration_limits_bound_a_solve_and_raise_when_reached():
    """The outer and inner iteration limits reach proxsuite; a solve stopped by them raises
    (status MAX_ITER_REACHED, after the cold retry of a warm start too) instead of running on;
    a cold first run is not repeated; a problem that converges within the limits is solved."""
    rng = np.random.default_rng(3)
    p = _random_problem(rng)
    ws = QpWorkspace(p.n_var, p.n_in)
    ws.solve(p)  # initialised: the next solve starts warm
    ws._qp.settings.max_iter = ws._qp.settings.max_iter_in = 1
    with pytest.raises(NoSolutionFound) as info:
        ws.solve(_random_problem(rng))
    assert info.value.status == "PROXQP_MAX_ITER_REACHED"
    assert ws._qp.results.info.iter_ext <= 1 and ws.cold_retries == 1
    # a workspace that starts cold does not repeat the same cold run
    limited = QpWorkspace(p.n_var, p.n_in, QpSettings(max_iter=1, max_iter_in=1))
    assert (limited._qp.settings.max_iter, limited._qp.settings.max_iter_in) == (1, 1)
    with pytest.raises(NoSolutionFound):
        limited.solve(p)
    with pytest.raises(NoSolutionFound):
        limited.solve(p)
    assert limited.solves == 2 and limited.cold_retries == 0
    sol = QpWorkspace(p.n_var, p.n_in).solve(p)
    np.testing.assert_allclose(sol.x, _reference(p), atol=1e-6)


def test_non_finite_problem_raises():
    p = QpProblem(np.eye(2), np.array([np.nan, 0.0]), np.eye(2), -np.ones(2), np.ones(2))
    with pytest.raises(NoSolutionFound):
        QpWorkspace(2, 2).solve(p)
    with pytest.raises(ValueError):
        QpWorkspace(3, 2).solve(p)


def _tau_from_gamma(gamma, tau0, R=0.275, L=0.715):
    tau1 = gamma[0]
    return np.concatenate(([-0.5 * tau1 + R / L * tau0, -0.5 * tau1 - R / L * tau0], gamma[1:]))


def test_torque_limits_probe_eq3_map_and_bound_actuators():
    n = 5
    um = np.array([40.0, 40.0, 10.0, 10.0, 5.0, 5.0])
    lim = TorqueLimits.from_tau_map(_tau_from_gamma, n, um, [f"a{i}" for i in range(6)])
    rng = np.random.default_rng(0)
    gamma, tau0 = rng.normal(size=n), 3.0
    np.testing.assert_allclose(lim.actuator_torques(gamma, tau0), _tau_from_gamma(gamma, tau0))
    # tau_1 = -(tau_L + tau_R), tau_0 = L/2R (tau_L - tau_R)  (eq. 3)
    tau = lim.actuator_torques(gamma, tau0)
    assert -(tau[0] + tau[1]) == pytest.approx(gamma[0])
    assert 0.715 / (2 * 0.275) * (tau[0] - tau[1]) == pytest.approx(tau0)
    # inequalities of Gamma = A x + b: feasible x inside, violating x outside
    A, b = rng.normal(size=(n, 3)), rng.normal(size=n)
    C, lo, up = lim.inequalities(A, b, tau0)
    for _ in range(100):
        x = rng.normal(size=3) * 20
        inside = np.all(np.abs(lim.actuator_torques(A @ x + b, tau0)) <= um)
        assert inside == bool(np.all((C @ x >= lo) & (C @ x <= up)))
    assert lim.active(np.array([40.0, 0, 0, -10.0, 0, 0])) == ("a0", "a3")
    with pytest.raises(ValueError):
        TorqueLimits.from_tau_map(_tau_from_gamma, n, um[:-1], ["x"] * 5)
