"""Box-DDP solver and tracking cost: cost derivatives vs finite differences, the box QP, optimality
against the LQR solution of a linear problem, limits, and typed failures."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from wip_planner.cost import TrackingCost
from wip_planner.ddp import BoxDdp, DdpOptions, NotConverged, PlanningError, box_qp


def _cost(theta_factor: float = 100.0) -> TrackingCost:
    rng = np.random.default_rng(0)
    return TrackingCost(
        state_weights=[0.1, 1.0, 0.1, 0.1],
        terminal_weights=[1e4, 1e4, 1e4, 1e4],
        control_weights=[0.01],
        control_change_weights=[0.02],
        dt_s=0.1,
        X_ref=rng.normal(size=(6, 4)),
        u_ref=rng.normal(size=(5, 1)),
        theta_index=1,
        negative_theta_factor=theta_factor,
        penalised_theta_side=1.0,
    )


def test_cost_derivatives_match_finite_differences() -> None:
    cost = _cost()
    rng = np.random.default_rng(1)
    Z = rng.normal(size=(6, 5))
    Z[:, 1] = cost.X_ref[:, 1] + np.where(np.arange(6) % 2 == 0, 0.3, -0.3)  # both theta sides
    U = rng.normal(size=(5, 1))
    lz, lu, lzz, luu, luz = cost.running_derivatives(Z, U)
    eps = 1e-6

    def stage(k: int, z: np.ndarray, u: np.ndarray) -> float:
        Zk = Z.copy()
        Uk = U.copy()
        Zk[k] = z
        Uk[k] = u
        Zk[-1] = [*cost.X_ref[-1].tolist(), 0.0]  # terminal term constant
        return cost.total(Zk, Uk)

    for k in range(5):
        for i in range(5):
            d = np.zeros(5)
            d[i] = eps
            g = (stage(k, Z[k] + d, U[k]) - stage(k, Z[k] - d, U[k])) / (2 * eps)
            assert abs(g - lz[k, i]) < 1e-6 * max(1.0, abs(g)), (k, i, g, lz[k, i])
            for j in range(5):
                e = np.zeros(5)
                e[j] = eps
                hzz = (
                    stage(k, Z[k] + d + e, U[k])
                    - stage(k, Z[k] + d - e, U[k])
                    - stage(k, Z[k] - d + e, U[k])
                    + stage(k, Z[k] - d - e, U[k])
                ) / (4 * eps * eps)
                assert abs(hzz - lzz[k, i, j]) < 1e-3, (k, i, j, hzz, lzz[k, i, j])
            hu = np.array([eps])
            huz = (
                stage(k, Z[k] + d, U[k] + hu)
                - stage(k, Z[k] + d, U[k] - hu)
                - stage(k, Z[k] - d, U[k] + hu)
                + stage(k, Z[k] - d, U[k] - hu)
            ) / (4 * eps * eps)
            assert abs(huz - luz[k, 0, i]) < 1e-3
        gu = (stage(k, Z[k], U[k] + eps) - stage(k, Z[k], U[k] - eps)) / (2 * eps)
        assert abs(gu - lu[k, 0]) < 1e-6 * max(1.0, abs(gu))
        huu = (
            stage(k, Z[k], U[k] + eps) - 2 * stage(k, Z[k], U[k]) + stage(k, Z[k], U[k] - eps)
        ) / eps**2
        assert abs(huu - luu[k, 0, 0]) < 1e-3
    Vz, Vzz = cost.terminal_derivatives(Z[-1], 5)
    for i in range(4):
        d = np.zeros(5)
        d[i] = eps
        Zp, Zm = Z.copy(), Z.copy()
        Zp[-1] += d
        Zm[-1] -= d
        g = (cost.total(Zp, U) - cost.total(Zm, U)) / (2 * eps)
        assert abs(g - Vz[i]) < 1e-5 * max(1.0, abs(g))
        assert Vzz[i, i] > 0.0


def test_negative_theta_factor_is_applied_on_the_chosen_side() -> None:
    cost = _cost(theta_factor=100.0)
    Z = np.zeros((6, 5))
    Z[:, :4] = cost.X_ref
    U = np.asarray(cost.u_ref).copy()
    base = cost.total(np.concatenate([Z[:, :4], U[[0, 0, 1, 2, 3, 4]]], axis=1), U)
    Zp = Z.copy()
    Zp[:, 4] = U[[0, 0, 1, 2, 3, 4], 0]
    Zm = Zp.copy()
    Zp[2, 1] += 0.1
    Zm[2, 1] -= 0.1
    plus, minus = cost.total(Zp, U) - base, cost.total(Zm, U) - base
    assert plus == pytest.approx(100.0 * minus, rel=1e-9)


def _brute_force_box_qp(H, g, lo, hi) -> np.ndarray:
    best, best_val = None, np.inf
    n = g.size
    for pattern in itertools.product((None, "lo", "hi"), repeat=n):
        x = np.zeros(n)
        free = [i for i, p in enumerate(pattern) if p is None]
        fixed = [i for i, p in enumerate(pattern) if p is not None]
        for i in fixed:
            x[i] = lo[i] if pattern[i] == "lo" else hi[i]
        if free:
            rhs = -(g[free] + H[np.ix_(free, fixed)] @ x[fixed])
            x[free] = np.linalg.solve(H[np.ix_(free, free)], rhs)
        if np.all(x >= lo - 1e-12) and np.all(x <= hi + 1e-12):
            val = 0.5 * x @ H @ x + g @ x
            if val < best_val:
                best, best_val = x, val
    return best


def test_box_qp_matches_brute_force() -> None:
    rng = np.random.default_rng(2)
    for _ in range(30):
        M = rng.normal(size=(3, 3))
        H = M @ M.T + 0.1 * np.eye(3)
        g = rng.normal(size=3) * 3
        lo, hi = -np.ones(3), np.ones(3)
        x, _ = box_qp(H, g, lo, hi, np.zeros(3))
        xb = _brute_force_box_qp(H, g, lo, hi)
        assert 0.5 * x @ H @ x + g @ x <= 0.5 * xb @ H @ xb + g @ xb + 1e-9
        np.testing.assert_allclose(x, xb, atol=1e-6)


class _Linear:
    """x+ = A x + B u (a discrete double integrator pair), for an exact LQR comparison."""

    def __init__(self) -> None:
        self.A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 1.0]])
        self.B = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
        self.nx, self.nu = 3, 2

    def step(self, x, u):
        return (self.A @ np.asarray(x) + self.B @ np.asarray(u)).tolist()

    def derivatives(self, X, U):
        n = X.shape[0]
        return np.broadcast_to(self.A, (n, 3, 3)).copy(), np.broadcast_to(self.B, (n, 3, 2)).copy()


def test_unconstrained_ddp_equals_finite_horizon_lqr() -> None:
    """On a linear-quadratic problem one DDP iteration is exact: compare with the discrete
    Riccati recursion with the same Q, R, Q_f."""
    dyn = _Linear()
    N = 30
    cost = _StateOnlyCost(dyn)
    solver = BoxDdp(
        dyn, cost, [-1e9, -1e9], [1e9, 1e9], DdpOptions(tolerance=1e-12, mu_init=0.0, mu_min=0.0)
    )
    x0 = np.array([1.0, -0.5, 0.3])
    res = solver.solve(x0, np.zeros((N, 2)))
    Q, R, Qf = cost.Q, cost.R, cost.Qf
    P = Qf.copy()
    gains = []
    for _ in range(N):
        K = np.linalg.solve(R + dyn.B.T @ P @ dyn.B, dyn.B.T @ P @ dyn.A)
        P = Q + dyn.A.T @ P @ (dyn.A - dyn.B @ K)
        gains.append(K)
    gains.reverse()
    x = x0
    for k in range(N):
        u = -gains[k] @ x
        np.testing.assert_allclose(res.U[k], u, atol=1e-7)
        np.testing.assert_allclose(res.K[k], -gains[k], atol=1e-7)
        x = dyn.A @ x + dyn.B @ u
    assert res.converged and res.iterations <= 3


class _StateOnlyCost:
    """l = x^T Q x + u^T R u, l_N = x^T Qf x (plain LQ cost for the exactness test)."""

    def __init__(self, dyn: _Linear) -> None:
        self.Q = np.diag([2.0, 1.0, 0.5])
        self.R = np.diag([0.4, 0.6])
        self.Qf = np.diag([100.0, 100.0, 10.0])

    def total(self, Z, U):
        return float(
            np.einsum("ki,ij,kj->", Z[:-1], self.Q, Z[:-1])
            + np.einsum("ki,ij,kj->", U, self.R, U)
            + Z[-1] @ self.Qf @ Z[-1]
        )

    def running_derivatives(self, Z, U):
        N = U.shape[0]
        return (
            2 * Z[:N] @ self.Q,
            2 * U @ self.R,
            np.broadcast_to(2 * self.Q, (N, 3, 3)).copy(),
            np.broadcast_to(2 * self.R, (N, 2, 2)).copy(),
            np.zeros((N, 2, 3)),
        )

    def terminal_derivatives(self, z, n):
        return 2 * self.Qf @ z, 2 * self.Qf


def test_box_limits_are_respected_and_active() -> None:
    dyn = _Linear()
    cost = _StateOnlyCost(dyn)
    solver = BoxDdp(dyn, cost, [-0.5, -0.5], [0.5, 0.5], DdpOptions(tolerance=1e-10))
    res = solver.solve(np.array([5.0, -3.0, 2.0]), np.zeros((30, 2)))
    assert np.all(np.abs(res.U) <= 0.5 + 1e-12)
    assert np.any(np.isclose(np.abs(res.U), 0.5))
    # optimality: random feasible perturbations never lower the cost
    rng = np.random.default_rng(3)
    for _ in range(20):
        U = np.clip(res.U + rng.normal(scale=0.05, size=res.U.shape), -0.5, 0.5)
        Z = [np.array([5.0, -3.0, 2.0])]
        for u in U:
            Z.append(np.asarray(dyn.step(Z[-1], u)))
        assert cost.total(np.array(Z), U) >= res.cost - 1e-9


def test_not_converged_carries_the_log_and_non_finite_start_raises() -> None:
    dyn = _Linear()
    cost = _StateOnlyCost(dyn)
    solver = BoxDdp(dyn, cost, [-0.05, -0.05], [0.05, 0.05], DdpOptions(max_iterations=1))
    with pytest.raises(NotConverged) as info:
        solver.solve(np.array([5.0, -3.0, 2.0]), np.zeros((30, 2)))
    assert isinstance(info.value, PlanningError)
    assert len(info.value.log) == 1 and "cost" in info.value.log[0]
    with pytest.raises(PlanningError, match="not finite"):
        solver.solve(np.array([np.nan, 0.0, 0.0]), np.zeros((30, 2)))
