"""SOS region-of-attraction machinery (eqs. 37-39) on systems with a known answer."""

import math

import numpy as np
import pytest
import scipy.linalg as sla
from wip_tvlqr.roa import (
    RoaOptions,
    TaylorModel,
    certify_fixed_point,
    certify_funnel,
    closed_loop_vdot,
    rk4_closed_loop,
    saturation_rho,
)
from wip_tvlqr.sos import MonomialBasis


def _cubic_model():
    """x' = -x + x^3: the ROA of the origin is |x| < 1 (u unused)."""
    return TaylorModel(lambda X, u: [-X[0] + X[0] ** 3 + 0 * u[0]], 1, 1, 3)


def _vdp_model():
    """Time-reversed Van der Pol: stable origin, ROA bounded by the unstable limit cycle."""
    return TaylorModel(lambda X, u: [-X[1], X[0] + (X[0] ** 2 - 1) * X[1] + 0 * u[0]], 2, 1, 3)


def _vdp_exact_level(P, fhat):
    """max rho with dV/dt < 0 on {V <= rho} minus 0, by a dense angular sweep.

    dV/dt(r d) = a(d) r^2 + c(d) r^4 vanishes at r^2 = -a/c; the level is min V there.
    """
    basis, _, Vd = closed_loop_vdot(P, fhat)
    th = np.linspace(0.0, 2.0 * np.pi, 400_001)
    d = np.stack([np.cos(th), np.sin(th)], axis=1)
    a = np.einsum("ni,ij,nj->n", d, basis.quadratic_part(Vd), d)
    c = basis.evaluate(Vd, d) - a
    m = c > 0
    return float(np.min(-a[m] / c[m] * np.einsum("ni,ij,nj->n", d[m], P, d[m])))


@pytest.mark.parametrize("method", ["alternation", "bisection"])
def test_cubic_1d_certified_level_is_the_unit_interval(method):
    m = _cubic_model()
    fhat = m.closed_loop([0.0], [0.0], [[0.0]])
    roa = certify_fixed_point(fhat, [[1.0]], [[0.0]], [0.0], [0.0], RoaOptions(method=method))
    # V = x^2, so rho = 1 is |x| < 1; eps = 1e-6 costs eps / 2.
    assert 1.0 - 1e-3 <= roa.rho <= 1.0, roa.rho


@pytest.mark.parametrize("method", ["alternation", "bisection"])
def test_vdp_level_matches_the_exact_level(method):
    m = _vdp_model()
    fhat = m.closed_loop([0.0, 0.0], [0.0], [[0.0, 0.0]])
    A = np.array([[0.0, -1.0], [1.0, -1.0]])
    P = sla.solve_continuous_lyapunov(A.T, -np.eye(2))
    exact = _vdp_exact_level(P, fhat)
    roa = certify_fixed_point(fhat, P, [[0.0, 0.0]], [0.0, 0.0], [0.0], RoaOptions(method=method))
    level = roa.rho * roa.scale
    assert level <= exact * (1 + 1e-6), (level, exact)  # sound
    assert level >= exact * (1 - 1e-3), (level, exact)  # tight for a degree-2 multiplier


def test_vdp_certified_set_lies_in_the_true_basin():
    m = _vdp_model()
    fhat = m.closed_loop([0.0, 0.0], [0.0], [[0.0, 0.0]])
    P = sla.solve_continuous_lyapunov(np.array([[0.0, 1.0], [-1.0, -1.0]]), -np.eye(2))
    roa = certify_fixed_point(fhat, P, [[0.0, 0.0]], [0.0, 0.0], [0.0])
    rng = np.random.default_rng(3)
    th = rng.uniform(0, 2 * np.pi, 500)
    d = np.stack([np.cos(th), np.sin(th)], 1)
    d /= np.sqrt(np.einsum("ni,ij,nj->n", d, roa.S_bar, d))[:, None]
    X = math.sqrt(roa.rho) * 0.9999 * d

    def f(X, u):
        return np.stack([-X[:, 1], X[:, 0] + (X[:, 0] ** 2 - 1) * X[:, 1]], 1)

    XT, _ = rk4_closed_loop(
        f, lambda t: (np.zeros(2), np.zeros(1), np.zeros((1, 2))), X, 0, 30, 0.01
    )
    assert np.all(np.linalg.norm(XT, axis=1) < 1e-4), np.nanmax(np.linalg.norm(XT, axis=1))


def test_taylor_model_is_exact_for_polynomial_dynamics():
    m = _vdp_model()
    K = np.array([[0.3, -0.7]])
    X0 = np.array([0.4, -0.2])
    u0 = np.array([0.0])
    fhat = m.closed_loop(X0, u0, K)
    basis = MonomialBasis(2, 3)
    rng = np.random.default_rng(0)
    Xb = rng.normal(size=(50, 2))
    X = X0 + Xb
    exact = np.stack([-X[:, 1], X[:, 0] + (X[:, 0] ** 2 - 1) * X[:, 1]], 1) - np.array(
        [-X0[1], X0[0] + (X0[0] ** 2 - 1) * X0[1]]
    )
    approx = np.stack([basis.evaluate(fhat[i], Xb) for i in range(2)], 1)
    np.testing.assert_allclose(approx, exact, atol=1e-12)


def test_funnel_matches_the_scalar_recursion():
    """x' = -x + x^3, V = x^2 frozen: on x^2 = rho_k the condition (rho_{k+1} - rho_k)/h >=
    dV/dt + eps V = -2 rho_k + 2 rho_k^2 + eps rho_k gives the largest rho_k in closed form."""
    m = _cubic_model()
    M, h, eps = 15, 0.1, 1e-6
    t = np.arange(M) * h
    S = np.ones((M, 1, 1))
    funnel = certify_funnel(
        m,
        t,
        np.zeros((M, 1)),
        np.zeros((M, 1)),
        np.zeros((M, 1, 1)),
        S,
        np.zeros((M, 1, 1)),
        rho_final=0.5,
        options=RoaOptions(eps=eps, rel_tol=1e-6),
        scale=1.0,
    )
    expect = np.zeros(M)
    expect[-1] = 0.5
    for k in range(M - 2, -1, -1):
        a, b, c = 2 * h, 1 - 2 * h + eps * h, -expect[k + 1]
        expect[k] = (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)
    np.testing.assert_allclose(funnel.rho, expect, rtol=1e-5)
    assert funnel.rho[0] > funnel.rho[-1]  # the funnel widens backwards towards |x| < 1
    assert np.all(funnel.rho < 1.0)


def test_saturation_level_is_exact():
    rng = np.random.default_rng(7)
    G = rng.normal(size=(4, 4))
    S = G @ G.T + 0.5 * np.eye(4)
    K = rng.normal(size=(1, 4))
    u0, u_max = np.array([0.3]), (1.2,)
    rho = saturation_rho(S, K, u0, u_max)
    # maximiser of K x on the ellipse boundary reaches the bound exactly
    Sinv_kt = np.linalg.solve(S, K[0])
    x_star = -math.sqrt(rho) * Sinv_kt / math.sqrt(K[0] @ Sinv_kt)
    assert x_star @ S @ x_star == pytest.approx(rho, rel=1e-12)
    assert abs(u0[0] - K[0] @ x_star) == pytest.approx(u_max[0], rel=1e-12)
    # random boundary points never exceed it
    z = rng.normal(size=(20_000, 4))
    L = np.linalg.cholesky(S)
    x = math.sqrt(rho) * np.linalg.solve(L.T, (z / np.linalg.norm(z, axis=1)[:, None]).T).T
    assert np.max(np.abs(u0[0] - x @ K[0])) <= u_max[0] * (1 + 1e-12)
    assert saturation_rho(S, K, np.array([1.3]), u_max) == 0.0
    assert saturation_rho(S, K, u0, None) == math.inf


def test_linear_substitution_and_whitening_preserve_the_polynomial():
    from wip_tvlqr.roa.lyapunov import whiten

    rng = np.random.default_rng(5)
    basis = MonomialBasis(3, 3)
    c = rng.normal(size=basis.size)
    T = rng.normal(size=(3, 3))
    q = basis.substitute_linear(c, T)
    Z = rng.normal(size=(40, 3))
    np.testing.assert_allclose(basis.evaluate(q, Z), basis.evaluate(c, Z @ T.T), rtol=1e-10)
    # whitening: V(T z) = z^T z and g(z) = T^-1 f(T z)
    G = rng.normal(size=(3, 3))
    S = G @ G.T + np.eye(3)
    fhat = rng.normal(size=(3, basis.size))
    eye, g, _, Tw = whiten(S, fhat)
    np.testing.assert_allclose(Tw.T @ S @ Tw, eye, atol=1e-12)
    fz = np.stack([basis.evaluate(fhat[i], Z @ Tw.T) for i in range(3)], 1)
    gz = np.stack([basis.evaluate(g[i], Z) for i in range(3)], 1)
    np.testing.assert_allclose(gz, fz @ np.linalg.inv(Tw).T, rtol=1e-9, atol=1e-9)
