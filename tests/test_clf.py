"""RES-CLF per task: ARE (eq. 24), epsilon scaling, Lie derivatives (eq. 26), decay (eq. 27)."""

import numpy as np
import pytest
from wip_wbc.clf import StackClf, TaskClf, normal_form


@pytest.mark.parametrize(
    ("dim", "rd", "Q", "eps"), [(3, 2, [2.0, 1.0], 0.2), (1, 2, 1.0, 1.0), (2, 1, 3.0, 1.0)]
)
def test_are_solution_and_rate(dim, rd, Q, eps):
    clf = TaskClf(dim, rd, Q, eps)
    F, G = normal_form(dim, rd)
    P = clf.P
    residual = F.T @ P + P @ F - P @ G @ G.T @ P + clf.Q
    assert np.abs(residual).max() < 1e-9
    assert np.linalg.eigvalsh(P)[0] > 0.0
    rate = np.linalg.eigvalsh(clf.Q)[0] / np.linalg.eigvalsh(P)[-1] / eps
    assert clf.rate == pytest.approx(rate, rel=1e-12)
    # P_eps is P in the eps-scaled coordinates eta_eps = [e / eps; e_dot]
    rng = np.random.default_rng(0)
    eta = rng.normal(size=F.shape[0])
    eta_eps = eta.copy()
    if rd == 2:
        eta_eps[:dim] /= eps
    assert eta @ clf.P_eps @ eta == pytest.approx(eta_eps @ P @ eta_eps, rel=1e-12)


def test_lie_derivatives_match_time_derivative():
    clf = TaskClf(3, 2, [1.0, 2.0], 0.3)
    rng = np.random.default_rng(2)
    eta, a, mu = rng.normal(size=6), rng.normal(size=3), rng.normal(size=3)
    ev = clf.evaluate(eta, a)
    h = 1e-7
    eta_dot = clf.F @ eta + clf.G @ (a + mu)
    fd = (eta + h * eta_dot) @ clf.P_eps @ (eta + h * eta_dot) - (eta - h * eta_dot) @ clf.P_eps @ (
        eta - h * eta_dot
    )
    assert ev.v_dot(mu) == pytest.approx(fd / (2 * h), rel=1e-6)
    row, ub = ev.constraint()
    assert row @ mu <= ub or ev.margin(mu) > 0.0
    assert (row @ mu - ub) == pytest.approx(ev.margin(mu), rel=1e-9, abs=1e-12)


def test_min_norm_mu_always_feasible_and_minimal():
    clf = TaskClf(3, 2, [1.0, 1.0], 0.2)
    rng = np.random.default_rng(3)
    active = 0
    for _ in range(200):
        eta, a = rng.normal(size=6), rng.normal(size=3) * 5
        ev = clf.evaluate(eta, a)
        mu = clf.min_norm_mu(ev)
        assert ev.margin(mu) <= 1e-9 * max(1.0, ev.V)
        if np.any(mu):
            active += 1
            # min-norm: mu is along the constraint normal and the constraint is tight
            assert ev.margin(mu) == pytest.approx(0.0, abs=1e-9 * max(1.0, ev.V))
    assert active > 20


@pytest.mark.parametrize("rd", [1, 2])
def test_min_norm_closed_loop_decays_at_promised_rate(rd):
    dim, eps = 2, 0.25
    clf = TaskClf(dim, rd, 1.0, eps)
    eta = np.array([0.1, -0.05, 0.3, 0.2]) if rd == 2 else np.array([0.1, -0.05])
    V0 = clf.evaluate(eta, np.zeros(dim)).V
    dt, t = 1e-4, 0.0
    worst = -np.inf
    for _ in range(20000):
        ev = clf.evaluate(eta, np.zeros(dim))
        mu = clf.min_norm_mu(ev)
        # exact integration of the chain of integrators with mu held for dt
        if rd == 2:
            e, ed = eta[:dim], eta[dim:]
            eta = np.concatenate((e + dt * ed + 0.5 * dt * dt * mu, ed + dt * mu))
        else:
            eta = eta + dt * mu
        t += dt
        V = clf.evaluate(eta, np.zeros(dim)).V
        worst = max(worst, np.log(V / V0) + clf.rate * t)
    assert worst < 1e-3, f"V(t) exceeded V0 exp(-c t) by a factor exp({worst:.4f})"


def test_invalid_parameters_raise():
    with pytest.raises(ValueError):
        TaskClf(2, 2, -1.0)
    with pytest.raises(ValueError):
        TaskClf(2, 2, 1.0, epsilon=0.0)
    with pytest.raises(ValueError):
        TaskClf(2, 3, 1.0)
    with pytest.raises(ValueError):
        TaskClf(2, 2, np.ones((3, 3)))


def test_mu_independent_rows_are_the_numerically_zero_lgv_ones():
    """L_G V at the round-off of its evaluation (eta in the kernel of G^T P_eps) marks the row
    mu-independent, and its scalar condition holds (the CLF property: L_F V + c V < 0 there);
    a uniformly tiny eta (exact, well-scaled L_G V) and a generic eta do not."""
    clf = TaskClf(3, 2, [4.0, 1.0], epsilon=0.2)
    stack = StackClf([clf])
    rng = np.random.default_rng(3)
    # kernel of G^T P_eps: e_dot = -(P_eps[vel, vel])^-1 P_eps[vel, pos] e
    P = clf.P_eps
    e = rng.normal(size=3)
    e_dot = -np.linalg.solve(P[3:, 3:], P[3:, :3] @ e)
    cases = {
        "kernel": (e, e_dot),
        "tiny": (1e-16 * e, 1e-16 * rng.normal(size=3)),
        "generic": (e, rng.normal(size=3)),
    }
    for name, (err, err_dot) in cases.items():
        ev = stack.evaluate(err, err_dot, np.zeros(3))
        norms = np.array([np.linalg.norm(ev.LgV)])
        assert stack.mu_independent(ev, norms)[0] == (name == "kernel"), name
        if name == "kernel":
            assert ev.V[0] > 1e-3 and norms[0] < 1e-13
            assert stack.scalar_holds(ev, ev.upper_bounds())[0]
