"""Simplified WIP model (section II-B): derivatives vs finite differences, sympy evaluation,
wheel-level consistency, lumped-body constructor, energy, and the MuJoCo cross-check."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy
from wip_planner.discrete import LaggedControlDynamics, Rk4Dynamics
from wip_planner.model import WipModel
from wip_planner.params import WipParameters

PARAMS = WipParameters(body_inertia_xz_kgm2=0.4, body_inertia_roll_kgm2=13.0)


def _random_states(model: WipModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.normal(scale=0.5, size=(n, model.nx))
    U = rng.normal(scale=2.0, size=(n, model.nu))
    if not model.planar:
        U[:, 1] *= 10.0
    return X, U


def _fd_jacobians(fun, X: np.ndarray, U: np.ndarray, eps: float = 1e-6):
    nx, nu = X.shape[-1], U.shape[-1]
    n_out = fun(X, U).shape[-1]
    jx = np.zeros((X.shape[0], n_out, nx))
    ju = np.zeros((X.shape[0], n_out, nu))
    for i in range(nx):
        d = np.zeros(nx)
        d[i] = eps
        jx[:, :, i] = (fun(X + d, U) - fun(X - d, U)) / (2 * eps)
    for i in range(nu):
        d = np.zeros(nu)
        d[i] = eps
        ju[:, :, i] = (fun(X, U + d) - fun(X, U - d)) / (2 * eps)
    return jx, ju


@pytest.mark.parametrize("planar", [True, False])
def test_continuous_jacobians_match_finite_differences(planar: bool) -> None:
    model = WipModel(PARAMS, planar=planar)
    X, U = _random_states(model, 20, seed=1)
    fx, fu = model.derivatives(X, U)
    jx, ju = _fd_jacobians(model.f, X, U)
    np.testing.assert_allclose(fx, jx, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(fu, ju, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("planar", [True, False])
def test_rk4_jacobians_match_finite_differences(planar: bool) -> None:
    model = WipModel(PARAMS, planar=planar)
    disc = Rk4Dynamics(model, 0.1)
    X, U = _random_states(model, 10, seed=2)
    Fx, Fu = disc.derivatives(X, U)
    jx, ju = _fd_jacobians(disc.step_batch, X, U)
    np.testing.assert_allclose(Fx, jx, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(Fu, ju, rtol=1e-6, atol=1e-7)


def test_lagged_dynamics_jacobians_match_finite_differences() -> None:
    model = WipModel(PARAMS, planar=False)
    lag = LaggedControlDynamics(Rk4Dynamics(model, 0.05))
    rng = np.random.default_rng(3)
    Z = rng.normal(scale=0.4, size=(5, lag.nx))
    U = rng.normal(scale=1.0, size=(5, lag.nu))

    def step_batch(Zb: np.ndarray, Ub: np.ndarray) -> np.ndarray:
        return np.array([lag.step(z.tolist(), u.tolist()) for z, u in zip(Zb, Ub, strict=True)])

    Fz, Fu = lag.derivatives(Z, U)
    jz, ju = _fd_jacobians(step_batch, Z, U)
    np.testing.assert_allclose(Fz, jz, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(Fu, ju, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("planar", [True, False])
def test_scalar_batch_and_sympy_evaluations_agree(planar: bool) -> None:
    model = WipModel(PARAMS, planar=planar)
    X, U = _random_states(model, 3, seed=4)
    batch = model.f(X, U)
    xs = sympy.symbols(f"x0:{model.nx}")
    us = sympy.symbols(f"u0:{model.nu}")
    exprs = model.f_components(list(xs), list(us), ns=sympy)
    fn = sympy.lambdify([*xs, *us], exprs, "math")
    for i in range(3):
        scalar = model.f_components(X[i].tolist(), U[i].tolist())
        np.testing.assert_allclose(scalar, batch[i], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(fn(*X[i], *U[i]), batch[i], rtol=1e-12, atol=1e-12)
    # fast planar RK4 step equals the batched one
    disc = Rk4Dynamics(model, 0.1)
    np.testing.assert_allclose(disc.step(X[0].tolist(), U[0].tolist()), disc.step_batch(X[0], U[0]))


def test_planar_model_is_the_3d_model_without_spin() -> None:
    m2 = WipModel(PARAMS, planar=True)
    m3 = WipModel(PARAMS, planar=False)
    X2, U2 = _random_states(m2, 5, seed=5)
    X3 = np.zeros((5, 8))
    X3[:, [0, 2, 3, 5]] = X2
    X3[:, 6] = X2[:, 0]
    U3 = np.column_stack([U2[:, 0], np.zeros(5)])
    np.testing.assert_allclose(m3.f(X3, U3)[:, [0, 2, 3, 5]], m2.f(X2, U2), rtol=1e-13)


@pytest.mark.parametrize("planar", [True, False])
def test_wheel_torque_inverse_and_forward_dynamics_agree(planar: bool) -> None:
    model = WipModel(PARAMS, planar=planar)
    X, U = _random_states(model, 10, seed=6)
    tau = model.wheel_torques(X, U)
    np.testing.assert_allclose(model.f_wheel_torques(X, tau), model.f(X, U), rtol=1e-10, atol=1e-10)


def test_wheel_torque_signs() -> None:
    """Leaning forward at rest with theta_ddot = 0 needs forward acceleration: positive equal
    wheel torques (about +y, driving forward); tau0 > 0 turns left: tau_R > tau_L."""
    model = WipModel(PARAMS, planar=False)
    X = np.zeros(8)
    X[2] = 0.05
    assert model.f(X, np.zeros(2))[3] > 0.0
    tl, tr = model.wheel_torques(X, np.zeros(2))
    assert tl > 0.0 and tr > 0.0 and math.isclose(tl, tr)
    tl, tr = model.wheel_torques(np.zeros(8), np.array([0.0, 10.0]))
    assert tr > 0.0 > tl
    assert model.f(np.zeros(8), np.array([0.0, 10.0]))[4] > 0.0


def _energy(model: WipModel, X: np.ndarray) -> float:
    p = model.params
    _, _, th, xd, psid, thd, _, _ = X
    s, c = math.sin(th), math.cos(th)
    m, d = p.body_mass_kg, p.com_distance_m
    mx = m + 2 * p.wheel_mass_kg + 2 * p.wheel_inertia_axial_kgm2 / p.wheel_radius_m**2
    i_psi = model._i0 + model._a1 * s * s - model._ixz * 2 * s * c
    kinetic = (
        0.5 * mx * xd**2
        + m * d * c * xd * thd
        + 0.5 * (m * d * d + p.body_inertia_pitch_kgm2) * thd**2
        + 0.5 * i_psi * psid**2
    )
    return kinetic + m * p.gravity_mps2 * d * c


def test_unforced_motion_conserves_energy() -> None:
    """With zero wheel torques the two-body system is conservative (the nonholonomic terms do
    no work): energy drift over 2 s of RK4 at 1 ms stays at integration-error level."""
    model = WipModel(PARAMS, planar=False)
    X = np.array([0.0, 0.0, math.pi - 0.4, 0.3, 0.8, 0.5, 0.0, 0.0])
    e0 = _energy(model, X)
    h = 1e-3
    for _ in range(2000):
        k1 = model.f_wheel_torques(X, np.zeros(2))
        k2 = model.f_wheel_torques(X + 0.5 * h * k1, np.zeros(2))
        k3 = model.f_wheel_torques(X + 0.5 * h * k2, np.zeros(2))
        k4 = model.f_wheel_torques(X + h * k3, np.zeros(2))
        X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(_energy(model, X) - e0) < 1e-8 * abs(e0) + 1e-8


def test_from_lumped_body_round_trip() -> None:
    theta, d = 0.2, 0.55
    inertia_b = np.array([[11.0, 0.0, 0.7], [0.0, 12.5, 0.0], [0.7, 0.0, 5.5]])
    c, s = math.cos(theta), math.sin(theta)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    inertia_0 = rot_y @ inertia_b @ rot_y.T
    params, th = WipParameters.from_lumped_body(
        150.0, [d * s, 0.01, d * c], inertia_0, 4.66, 0.176, 0.0906, 0.275, 0.715
    )
    assert math.isclose(th, theta, abs_tol=1e-12)
    assert math.isclose(params.com_distance_m, d, rel_tol=1e-12)
    assert math.isclose(params.body_inertia_roll_kgm2, 11.0, rel_tol=1e-12)
    assert math.isclose(params.body_inertia_pitch_kgm2, 12.5, rel_tol=1e-12)
    assert math.isclose(params.body_inertia_yaw_kgm2, 5.5, rel_tol=1e-12)
    assert math.isclose(params.body_inertia_xz_kgm2, 0.7, rel_tol=1e-12)


def test_from_lumped_duck_typed_planar_wheel_split() -> None:
    from types import SimpleNamespace

    lumped = SimpleNamespace(
        body_mass=150.0,
        com_in_frame0=np.array([0.0, 0.0, 0.6]),
        inertia_about_com_in_frame0=np.diag([10.0, 11.0, 5.0]),
        wheel_mass=9.32,
        n_wheels=1,
        wheel_spin_inertia=0.352,
        wheel_diametral_inertia=0.17,
        wheel_radius=0.275,
        axle_track=0.0,
    )
    params, th = WipParameters.from_lumped(lumped)
    assert th == 0.0 and params.com_distance_m == pytest.approx(0.6)
    assert params.wheel_mass_kg == pytest.approx(4.66)
    assert params.wheel_inertia_axial_kgm2 == pytest.approx(0.176)
    assert params.wheel_inertia_diametral_kgm2 == pytest.approx(0.085)
    assert params.axle_track_m == WipParameters().axle_track_m  # unused by the planar model
    assert params.total_mass_kg == pytest.approx(159.32)


def test_parameters_reject_bad_values() -> None:
    with pytest.raises(ValueError, match="com_distance_m"):
        WipParameters(com_distance_m=-0.1)
    with pytest.raises(ValueError, match="finite"):
        WipParameters(body_mass_kg=float("nan"))
    with pytest.raises(KeyError, match="typo"):
        WipParameters.from_dict({"typo": 1.0})


def test_com_position_eq5() -> None:
    model = WipModel(PARAMS, planar=False)
    X = np.array([0.0, 0.5, 0.1, 0, 0, 0, 1.0, 2.0])
    d, R = PARAMS.com_distance_m, PARAMS.wheel_radius_m
    expected = [
        1.0 + d * math.sin(0.1) * math.cos(0.5),
        2.0 + d * math.sin(0.1) * math.sin(0.5),
        R + d * math.cos(0.1),
    ]
    np.testing.assert_allclose(model.com_position(X), expected, rtol=1e-14)


# ---------------------------------------------------------------------------- MuJoCo cross-check
def _open_loop(theta0: float, amplitude: float) -> tuple[np.ndarray, np.ndarray]:
    from wip_planner.two_body_mujoco import TwoBodyWipSim

    model = WipModel(PARAMS, planar=False)
    h, n = 1e-3, 2000
    t = np.arange(n) * h
    base = amplitude * np.sin(3 * t) + 0.5 * amplitude
    taus = np.stack([base, base + 0.8 * amplitude * np.sin(2 * t)], axis=1)
    X = np.zeros(8)
    X[2] = theta0
    sim = TwoBodyWipSim(PARAMS, h)
    sim.reset(X)
    xs, zs = [X], [sim.state()]
    for tau in taus:
        k1 = model.f_wheel_torques(X, tau)
        k2 = model.f_wheel_torques(X + 0.5 * h * k1, tau)
        k3 = model.f_wheel_torques(X + 0.5 * h * k2, tau)
        k4 = model.f_wheel_torques(X + h * k3, tau)
        X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        sim.step(tau)
        xs.append(X)
        zs.append(sim.state())
    err = np.array(zs) - np.array(xs)
    err[:, 1:3] = np.angle(np.exp(1j * err[:, 1:3]))
    return np.abs(err), np.array(xs)


def test_model_matches_mujoco_two_body_hanging_open_loop_2s() -> None:
    """Body below the axle (open-loop stable) under a turning torque sequence for 2 s: the
    simplified 3-D model and the MuJoCo two-body WIP agree (measured: theta 1.4e-3 rad, psi
    8.8e-4 rad, x0/y0 1.1e-3 m, theta_dot 1.4e-2 rad/s, dominated by the contact settling)."""
    err, xs = _open_loop(math.pi - 0.3, 10.0)
    assert np.ptp(xs[:, 1]) > 1.0  # it really turned (> 1 rad of heading change)
    worst = err.max(axis=0)
    assert worst[[1, 2]].max() < 3e-3, worst
    assert worst[[0, 6, 7]].max() < 3e-3, worst
    assert worst[[3, 4, 5]].max() < 3e-2, worst


def test_model_matches_mujoco_two_body_upright_open_loop() -> None:
    """Upright (open-loop unstable, both fall): agreement over the first 0.5 s (measured theta
    1.2e-3 rad, x0 7.9e-4 m); afterwards the unstable mode amplifies the contact differences."""
    err, _ = _open_loop(0.0, 3.0)
    worst = err[:501].max(axis=0)
    assert worst[[1, 2]].max() < 3e-3, worst
    assert worst[[0, 6, 7]].max() < 2e-3, worst
