"""TVLQR of section III-C (eqs. 29-36) and the fixed-point balance LQR."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are
from wip_planner.model import WipModel
from wip_planner.params import WipParameters
from wip_planner.planner import Plan
from wip_planner.simulate import simulate_simplified
from wip_tvlqr.tvlqr import (
    TvlqrSettings,
    lqr_fixed_point,
    riccati_backward,
    tvlqr_along_plan,
)

PARAMS = WipParameters()


@pytest.fixture(scope="module")
def paper_plan(planar_paper_plan):
    planner, plan = planar_paper_plan
    return planner.model, plan


def _constant_plan(model: WipModel, t_f: float = 20.0, dt: float = 0.1) -> Plan:
    N = round(t_f / dt)
    return Plan(
        times_s=np.arange(N + 1) * dt,
        X=np.zeros((N + 1, model.nx)),
        U=np.zeros((N, model.nu)),
        K_ddp=np.zeros((N, model.nu, model.nx + model.nu)),
        cost=0.0,
        iterations=0,
        planar=model.planar,
    )


def test_time_invariant_gain_converges_backward_to_care() -> None:
    model = WipModel(PARAMS, planar=True)
    settings = TvlqrSettings()
    gains = tvlqr_along_plan(model, _constant_plan(model), settings)
    Q, Qf, R = settings.weights_for(model)
    A, B = model.derivatives(np.zeros(4), np.zeros(1))
    P = solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    np.testing.assert_allclose(gains.S[0], P, rtol=1e-6)
    np.testing.assert_allclose(gains.K[0], K, rtol=1e-6)
    # near t_f it is still the terminal condition
    np.testing.assert_allclose(gains.S[-1], Qf)
    assert np.abs(gains.S[-2] - P).max() > 1e-3 * np.abs(P).max()


def test_riccati_matches_fine_rk4_integration() -> None:
    """The expm step is exact for piecewise-constant A, B: compare with RK4 at h/200."""
    rng = np.random.default_rng(0)
    n, m, M, h = 4, 1, 5, 0.1
    A = rng.normal(size=(M, n, n))
    B = rng.normal(size=(M, n, m))
    Q = np.diag([1.0, 2.0, 0.5, 0.1])
    R = np.array([[0.3]])
    Qf = np.eye(n) * 3.0
    S = riccati_backward(A, B, Q, R, Qf, h)

    def rhs(Si: np.ndarray, Ai: np.ndarray, Bi: np.ndarray) -> np.ndarray:
        # dS/d(tau) in reversed time tau = t_f - t (eq. 34)
        return Ai.T @ Si + Si @ Ai - Si @ Bi @ np.linalg.solve(R, Bi.T) @ Si + Q

    Si = Qf.copy()
    steps = 200
    dtau = h / steps
    for i in range(M - 1, -1, -1):
        for _ in range(steps):
            k1 = rhs(Si, A[i], B[i])
            k2 = rhs(Si + 0.5 * dtau * k1, A[i], B[i])
            k3 = rhs(Si + 0.5 * dtau * k2, A[i], B[i])
            k4 = rhs(Si + dtau * k3, A[i], B[i])
            Si = Si + dtau / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(S[i], Si, rtol=1e-8, atol=1e-8 * np.abs(Si).max())


def test_s_symmetric_positive_definite_and_substeps_converge(paper_plan) -> None:
    model, plan = paper_plan
    g1 = tvlqr_along_plan(model, plan, TvlqrSettings(substeps=1))
    g8 = tvlqr_along_plan(model, plan, TvlqrSettings(substeps=8))
    for S in g1.S:
        np.testing.assert_allclose(S, S.T, atol=1e-9 * np.abs(S).max())
        assert np.linalg.eigvalsh(S)[0] > 0.0
    # midpoint A(t), B(t) per 0.1 s interval vs 8 sub-intervals: S(0) within 1 %
    rel = np.abs(g8.S[0] - g1.S[0]).max() / np.abs(g8.S[0]).max()
    assert rel < 1e-2, rel
    assert g8.S.shape[0] == 8 * 200 + 1


def test_policy_is_eq36(paper_plan) -> None:
    model, plan = paper_plan
    gains = tvlqr_along_plan(model, plan, TvlqrSettings())
    t = 3.0
    X0, u0 = gains.nominal(t)
    np.testing.assert_allclose(gains.control(t, X0), u0)
    dX = np.array([0.01, -0.02, 0.0, 0.03])
    k = gains.index(t)
    np.testing.assert_allclose(gains.control(t, X0 + dX), u0 - gains.K[k] @ dX)
    np.testing.assert_allclose(gains.S_at(t), gains.S[k])


def test_closed_loop_from_off_plan_start_tracking_error_shrinks(paper_plan) -> None:
    model, plan = paper_plan
    gains = tvlqr_along_plan(model, plan, TvlqrSettings())
    X_init = np.array([0.2, 0.05, -0.1, 0.0])
    log = simulate_simplified(model, gains.control, X_init, 20.0, 0.1, 0.01)
    ref = np.array([gains.nominal(t)[0] for t in log.times_s])
    err = np.linalg.norm(log.X - ref, axis=1)
    e0 = err[0]
    assert err[log.times_s >= 3.0].max() < 0.1 * e0
    assert err[-1] < 1e-3 * e0


def test_fixed_point_lqr_equals_care_and_stabilises() -> None:
    m2 = WipModel(PARAMS, planar=True)
    Q = np.array([10.0, 10.0, 10.0, 1.0])
    lqr = lqr_fixed_point(m2, np.zeros(4), np.zeros(1), Q, [1.0])
    A, B = m2.derivatives(np.zeros(4), np.zeros(1))
    P = solve_continuous_are(A, B, np.diag(Q), np.array([[1.0]]))
    np.testing.assert_allclose(lqr.S, P, rtol=1e-9)
    assert np.all(np.linalg.eigvals(A - B @ lqr.K).real < 0.0)
    m3 = WipModel(PARAMS, planar=False)
    lqr3 = lqr_fixed_point(m3, np.zeros(8), np.zeros(2), np.ones(8), [1.0, 1.0])
    assert np.all(lqr3.K[:, 6:] == 0.0)
    A3, B3 = m3.derivatives(np.zeros(8), np.zeros(2))
    closed = (A3 - B3 @ lqr3.K)[:6, :6]
    assert np.all(np.linalg.eigvals(closed).real < 0.0)
    # station keeping from a push: the simplified model comes back to rest
    log = simulate_simplified(m2, lambda t, X: lqr.control(X), [0.0, 0.1, 0.3, 0.0], 10.0, 0.01)
    assert np.abs(log.X[-1]).max() < 1e-3
