"""Controllers on the synthetic eq.-(4) model: eq. (17), RES-CLF-QP (eqs. 20, 28), relaxation
(section V), safe output, weighted QP of [8]."""

import dataclasses
import functools

import golden_ticks
import numpy as np
import pytest
from wip_msgs_py.state import FullState
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import (
    QP_CLOSED_FORM,
    QP_PROXSUITE,
    BalanceReference,
    Observation,
    PseudoInverseController,
    ResClfQpController,
    WbcStatus,
    WeightedQpController,
)
from wip_wbc.controllers import make_controller as _make_controller
from wip_wbc.qp import NoSolutionFound, QpSettings, QpWorkspace
from wip_wbc.synthetic import SyntheticModel, integrate

# These tests exercise the Python reference (on the synthetic model, which the compiled tick
# cannot build: tests/test_compiled.py holds the compiled tick to this reference).
make_controller = functools.partial(_make_controller, backend="reference")


@pytest.fixture(scope="module")
def model():
    return SyntheticModel()


def _disturbed_observation(model, seed=0, scale=0.15, balance_on_reference=False):
    """State away from the latched targets, so every task has an error; with
    ``balance_on_reference`` the balance references equal the current theta and theta_dot."""
    rng = np.random.default_rng(seed)
    q = model.q_stance + rng.uniform(-scale, scale, model.n)
    v = rng.normal(size=model.n) * 0.5
    state = model.state(q, v)
    if not balance_on_reference:
        return Observation(state, BalanceReference(theta=0.1, theta_dot=0.0))
    terms = model.compute(model.create_data(), state)
    theta_dot = float(terms.theta_jacobian @ v)
    return Observation(state, BalanceReference(theta=terms.theta, theta_dot=theta_dot))


def _latched(model, kind, **cfg):
    """Controller whose targets and posture are latched at the stance."""
    c = make_controller(model, WbcConfig(controller=kind, **cfg))
    c.step(Observation(model.state(model.q_stance, np.zeros(model.n))), 0.001)
    return c


def test_pseudo_inverse_realises_desired_task_accelerations(model):
    c = _latched(model, "pseudo_inverse")
    obs = _disturbed_observation(model)
    tick = c.prepare(obs)
    out = c.step(obs, 0.001)
    st = tick.stack
    # eq. (18): z_ddot = z_ddot^des for every task
    np.testing.assert_allclose(
        st.J_aug @ out.q_ddot + st.jdot_qdot_aug, st.desired_acc_aug, atol=1e-8
    )
    # eq. (4): Gamma = Mq q_ddot + kappa_h; the null-space posture term is invisible to the tasks
    np.testing.assert_allclose(
        out.gamma, tick.terms.Mq @ out.q_ddot + tick.terms.kappa_h, atol=1e-8
    )
    assert np.abs(st.J_aug @ tick.N).max() < 1e-9
    assert np.abs(tick.N @ c.posture_acceleration(obs.state.q, obs.state.q_dot)).max() > 1e-3
    assert out.status is WbcStatus.OK and np.abs(out.mu).max() < 1e-8


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_res_clf_qp_is_pointwise_min_norm_when_limits_are_slack(model, seed):
    c = _latched(model, "res_clf_qp", epsilon=0.05, torque_limit_scale=1e4)
    obs = _disturbed_observation(model, seed)
    tick = c.prepare(obs)
    out = c.step(obs, 0.001)
    assert out.status is WbcStatus.OK and out.qp_solver == QP_CLOSED_FORM
    assert out.qp_iterations == 0
    # decoupled CLF rows + identity cost: mu_i is each task's closed-form min-norm input
    expected = np.concatenate(
        [clf.min_norm_mu(ev) for clf, ev in zip(c.clfs, tick.clf, strict=True)]
    )
    np.testing.assert_allclose(out.mu, expected, atol=1e-6)
    assert np.any(np.abs(expected) > 1e-3), "test state must activate at least one CLF"
    for name, margin in out.clf_margin.items():
        assert margin <= 1e-6 * max(1.0, out.clf_V[name]), name
    # eq. (19): z_ddot = z_ddot^des + mu
    st = tick.stack
    np.testing.assert_allclose(
        st.J_aug @ out.q_ddot + st.jdot_qdot_aug, st.desired_acc_aug + out.mu, atol=1e-7
    )


def test_qp_is_inspectable_and_limits_hold(model):
    c = _latched(model, "res_clf_qp", epsilon=0.05, torque_limit_scale=2.0)
    obs = _disturbed_observation(model, 1)
    tick = c.prepare(obs)
    problem = c.build_problem(tick)
    n_tasks, n_act = len(c.stack), len(model.actuated_joint_names)
    assert problem.C.shape == (n_tasks + n_act, c.stack.dim)
    assert problem.row_labels[0] == "clf:balance" and problem.row_labels[-1].startswith("tau:")
    np.testing.assert_array_equal(problem.H, np.eye(c.stack.dim))
    out = c.step(obs, 0.001)
    assert out.status is WbcStatus.OK
    assert np.all(np.abs(out.tau) <= c.limits.limits * (1 + 1e-6))


def _find_scale(model, want, seed=1):
    """Smallest-to-largest torque-limit scale at which a fresh controller reports ``want``."""
    for scale in np.geomspace(0.02, 1.0, 40):
        c = _latched(model, "res_clf_qp", epsilon=0.05, torque_limit_scale=float(scale))
        events = c.relaxation_events
        out = c.step(_disturbed_observation(model, seed, 0.3, True), 0.001)
        if out.status is want:
            return c, out, c.relaxation_events - events
    raise AssertionError(f"no limit scale gives {want}")


@pytest.mark.parametrize("kind", ["res_clf_qp", "weighted_qp"])
def test_binding_torque_limits_go_to_proxsuite(model, kind):
    """At limits that the closed-form optimum exceeds, the tick is solved by proxsuite: the
    torques stay within the limits, some of them at a limit, and the closed-form candidate
    (which a tick without binding limits would output) is outside them."""
    obs = _disturbed_observation(model, 1, 0.3, True)
    loose = _latched(model, kind, epsilon=0.05, torque_limit_scale=1e4).step(obs, 0.001)
    assert loose.status is WbcStatus.OK and loose.qp_solver == QP_CLOSED_FORM
    peak = np.abs(loose.tau) / model.effort_limits
    for scale in np.geomspace(float(peak.max()), float(peak.max()) / 4.0, 12)[1:]:
        c = _latched(model, kind, epsilon=0.05, torque_limit_scale=float(scale))
        out = c.step(obs, 0.001)
        if out.status is WbcStatus.OK:
            break
    assert out.status is WbcStatus.OK and out.qp_solver == QP_PROXSUITE, scale
    assert not c.limits.within(loose.tau) and out.qp_iterations > 0
    assert np.all(np.abs(out.tau) <= c.limits.limits * (1 + 1e-6)) and out.active_limits


def test_relaxation_keeps_balance_hard_and_limits(model):
    c, out, events = _find_scale(model, WbcStatus.RELAXED)
    assert events == 1
    assert out.clf_margin["balance"] <= 1e-6 * max(1.0, out.clf_V["balance"])
    assert np.all(np.abs(out.tau) <= c.limits.limits * (1 + 1e-6))
    assert set(out.slack) == set(c.relaxed_tasks) and max(out.slack.values()) > 0.0
    # each relaxed task's margin is covered by its slack
    for name, delta in out.slack.items():
        assert out.clf_margin[name] <= delta + 1e-6 * max(1.0, out.clf_V[name])
    # priority order: penalties strictly decrease along relaxation_priority
    pens = [c.relaxation_penalties[n] for n in c.relaxed_tasks]
    assert pens == sorted(pens, reverse=True) and len(set(pens)) == len(pens)


def test_unrelaxable_failure_gives_error_with_saturated_eq17_torque(model):
    c = _latched(model, "res_clf_qp", epsilon=0.05, torque_limit_scale=1e-3)
    obs = _disturbed_observation(model, 1, 0.3)
    tick = c.prepare(obs)
    out = c.step(obs, 0.001)
    assert out.status is WbcStatus.ERROR and "balance CLF infeasible" in out.message
    expected = np.clip(
        c.limits.actuator_torques(tick.gamma0, 0.0), -c.limits.limits, c.limits.limits
    )
    np.testing.assert_allclose(out.tau, expected)
    assert np.all(np.isfinite(out.tau))


@pytest.mark.parametrize("kind", ["pseudo_inverse", "res_clf_qp", "weighted_qp"])
def test_non_finite_observation_gives_zero_torque_error(model, kind):
    c = _latched(model, kind)
    q = model.q_stance.copy()
    q[3] = np.nan
    bad = Observation(FullState(0.0, 0.0, 0.0, 0.0, q, np.zeros(model.n + 2)))
    out = c.step(bad, 0.001)
    assert out.status is WbcStatus.ERROR and np.all(out.tau == 0.0)
    out = c.step(
        Observation(
            model.state(model.q_stance, np.zeros(model.n)), BalanceReference(theta_ddot=np.inf)
        ),
        0.001,
    )
    assert out.status is WbcStatus.ERROR and np.all(out.tau == 0.0)


def test_weighted_qp_respects_binding_limits(model):
    c = _latched(model, "weighted_qp", torque_limit_scale=0.3)
    out = c.step(_disturbed_observation(model, 2, 0.3), 0.001)
    assert out.status is WbcStatus.OK
    assert len(out.active_limits) > 0
    assert np.all(np.abs(out.tau) <= c.limits.limits * (1 + 1e-6))


def _step_response(model, kind, epsilon, gains, seconds=0.6, dt=0.001):
    cfg = WbcConfig(controller=kind, epsilon=epsilon)
    cfg.gains["position"] = list(gains)
    cfg.gains["orientation"] = list(gains)
    c = make_controller(model, cfg)
    data = model.create_data()
    theta0 = model.compute(data, model.state(model.q_stance, np.zeros(model.n))).theta
    q, v = model.q_stance.copy(), np.zeros(model.n)
    c.step(Observation(model.state(q, v), BalanceReference(theta=theta0)), dt)
    target = c.hand_target("left_hand")
    target[0, 3] += 0.03
    V = []
    for _ in range(int(seconds / dt)):
        out = c.step(
            Observation(model.state(q, v), BalanceReference(theta=theta0), {"left_hand": target}),
            dt,
        )
        V.append(out.clf_V["left_hand_position"])
        q, v = integrate(model, data, q, v, out.gamma, dt)
    t = np.arange(len(V)) * dt
    V = np.array(V)
    keep = V / V[0] > 1e-10
    excess = float(np.max(np.log(V[keep] / V[0]) + c.clfs[1].rate * t[keep]))
    return c, excess


def test_res_clf_qp_decays_at_promised_rate_where_pd_alone_does_not(model):
    """Perfect-model closed loop, 3 cm step of the left hand: V(t) <= V(0) exp(-c t) for the
    RES-CLF-QP (even with no PD gains); the weighted QP and eq. (17) with the same gains break
    the bound when c is set faster than the PD."""
    _, excess = _step_response(model, "res_clf_qp", 0.05, (0.0, 0.0))
    assert excess <= 1e-3, f"RES-CLF-QP exceeded the promised decay by exp({excess:.4f})"
    _, excess_pd = _step_response(model, "res_clf_qp", 0.05, (100.0, 20.0))
    assert excess_pd <= 1e-3
    _, excess_w = _step_response(model, "weighted_qp", 0.05, (100.0, 20.0))
    assert excess_w > 0.5, f"weighted QP unexpectedly met the CLF rate (excess {excess_w:.3f})"


def test_controller_classes_share_interface(model):
    state = model.state(model.q_stance, np.zeros(model.n))
    theta = model.compute(model.create_data(), state).theta
    for cls in (PseudoInverseController, ResClfQpController, WeightedQpController):
        c = cls(model, WbcConfig(controller=cls.name))
        out = c.step(Observation(state, BalanceReference(theta=theta)), 0.001)
        assert out.tau.shape == (len(model.actuated_joint_names),)
        assert out.status is WbcStatus.OK


def test_balance_command_propagation_is_consistent():
    """theta_ddot_ref is the second derivative of the propagated theta_ref (eq. 21 normal form)
    and propagating in two steps equals one step."""
    cmd = BalanceReference(theta=0.02, theta_dot=-0.3, theta_ddot=4.0, tau0=1.5)
    assert cmd.propagate(0.0) is cmd
    h, d = 0.037, 1e-4
    p, pp, pm = cmd.propagate(h), cmd.propagate(h + d), cmd.propagate(h - d)
    assert p.theta_ddot == cmd.theta_ddot and p.tau0 == cmd.tau0
    assert (pp.theta - pm.theta) / (2 * d) == pytest.approx(p.theta_dot, rel=1e-9)
    assert (pp.theta - 2 * p.theta + pm.theta) / d**2 == pytest.approx(cmd.theta_ddot, rel=1e-5)
    two = cmd.propagate(0.01).propagate(h - 0.01)
    assert two.theta == pytest.approx(p.theta, abs=1e-15)
    assert two.theta_dot == pytest.approx(p.theta_dot, abs=1e-15)


# Relative differences allowed against the recording: torques and V to 1e-12; q_ddot, mu and the
# margins (amplified by the conditioning of J_aug^+) to 1e-10.  A run with relaxed ticks (cold
# restarts, the relaxed QP) is held to 1e-9: its QP solutions are defined to the solver tolerance
# qp_eps_abs = 1e-9 only, so round-off in the QP data moves them by up to that much.
GOLDEN_TOL = {
    "tau": 1e-12,
    "gamma": 1e-12,
    "V": 1e-12,
    "q_ddot": 1e-10,
    "mu": 1e-10,
    "margin": 1e-10,
}
GOLDEN_TOL_RELAXED = 1e-9


@pytest.mark.parametrize("run", golden_ticks.RUNS)
def test_ticks_reproduce_recorded_outputs(run):
    """Regression guard of the optimised tick: observations recorded in closed loops (Krang 3-D
    and planar; RES-CLF-QP incl. relaxed ticks at tight limits, weighted QP, eq. 17) replayed
    through a fresh controller give the recorded torques (re-recorded only for intended
    changes of the numbers: ``tests/golden_ticks.py``)."""
    g = np.load(golden_ticks.GOLDEN)
    worst = dict.fromkeys(GOLDEN_TOL, 0.0)
    relaxed_run = WbcStatus.RELAXED.value in g[f"{run}/status"]
    for k, out in golden_ticks.replay(g, run):
        assert out.status.value == g[f"{run}/status"][k], k
        for f, v in golden_ticks.outputs(out).items():
            worst[f] = max(worst[f], golden_ticks.relative_difference(v, g[f"{run}/{f}"][k]))
    print(f"\n{run}: worst relative differences {worst}")
    for f, tol in GOLDEN_TOL.items():
        assert worst[f] <= (GOLDEN_TOL_RELAXED if relaxed_run else tol), (f, worst[f])


def test_pseudo_inverse_cholesky_and_rank_deficient_fallback(model):
    """J^+ by one Cholesky solve equals the SVD pseudo-inverse; a rank-deficient J (J J^T
    singular) falls back to the SVD one."""
    c = make_controller(model, WbcConfig(controller="pseudo_inverse"))
    rng = np.random.default_rng(5)
    J = rng.normal(size=(9, model.n))
    np.testing.assert_allclose(c._pseudo_inverse(J), np.linalg.pinv(J), atol=1e-12)
    J[4] = J[2]  # two identical task rows
    np.testing.assert_allclose(c._pseudo_inverse(J), np.linalg.pinv(J, rcond=1e-10), atol=1e-12)


def _with_tiny_lgv(tick, task, ub, lgv=1e-17):
    """``tick`` with task ``task``'s L_G V set to ``lgv`` (eta near the kernel of G^T P_eps, V
    unchanged), a = 0 and L_F V such that the row of eq. (28) reads ``~0 mu <= ub``."""
    cs = tick.clf_stack
    sel = cs.task_of_mu == task
    LgV, a, LfV = cs.LgV.copy(), cs.a.copy(), cs.LfV.copy()
    LgV[sel] = lgv * np.linspace(1.0, -2.9, sel.sum())
    a[sel] = 0.0
    LfV[task] = -cs.rate[task] * cs.V[task] - ub
    return dataclasses.replace(tick, clf_stack=dataclasses.replace(cs, LgV=LgV, LfV=LfV, a=a))


@pytest.mark.parametrize(("lgv", "ub"), [(1e-17, 1e-31), (1e-17, 0.0), (1e-17, -1e-31), (0.0, 0.0)])
def test_mu_independent_clf_row_that_holds_is_dropped(model, lgv, ub):
    """|L_G V| = 1e-17 (or 0) at V ~ 10: the row does not depend on mu and its scalar condition
    holds (up to round-off).  Sent to proxsuite as a row of norm ~1e-8 it gave PRIMAL_INFEASIBLE
    on this feasible problem; it is dropped and the other tasks keep their min-norm mu."""
    c = _latched(model, "res_clf_qp", epsilon=0.05, torque_limit_scale=1e4)
    tick = _with_tiny_lgv(c.prepare(_disturbed_observation(model)), 1, ub, lgv)
    problem = c.build_problem(tick)
    assert not problem.C[1].any() and problem.u[1] >= 1e20
    out = c._control(tick, 0.001, 0.0)
    assert out.status is WbcStatus.OK and c.last_violated_rows == ()
    expected = np.concatenate(
        [clf.min_norm_mu(ev) for clf, ev in zip(c.clfs, tick.clf, strict=True)]
    )
    expected[tick.clf_stack.task_of_mu == 1] = 0.0
    np.testing.assert_allclose(out.mu, expected, atol=1e-6)


def test_mu_independent_clf_row_that_fails_goes_to_the_relaxation_ladder(model):
    """The same row with ``0 <= ub`` violated is an infeasibility of the strict QP: a relaxable
    task is relaxed (its slack covers -ub), the balance task gives the ERROR safe output."""
    c = _latched(model, "res_clf_qp", epsilon=0.05, torque_limit_scale=1e4)
    tick = c.prepare(_disturbed_observation(model))
    name = c.stack.names[1]
    out = c._control(_with_tiny_lgv(tick, 1, -1e-3), 0.001, 0.0)
    assert out.status is WbcStatus.RELAXED and c.last_violated_rows == (name,)
    assert out.slack[name] >= 1e-3 * (1 - 1e-6)
    out = c._control(_with_tiny_lgv(tick, 0, -1e-3), 0.001, 0.0)
    assert out.status is WbcStatus.ERROR and "balance CLF infeasible" in out.message


def test_config_file_matches_defaults_and_iteration_limits_reach_the_solvers(model):
    """config/wbc.yaml holds the dataclass defaults; the QP iteration limits are validated and
    configure the strict, relaxed and weighted workspaces."""
    from wip_msgs_py.paths import config_path

    assert WbcConfig.from_yaml(config_path("wbc.yaml")) == WbcConfig()
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="qp_max_iter"):
            WbcConfig(qp_max_iter=bad)
        with pytest.raises(ValueError, match="qp_max_iter_in"):
            WbcConfig(qp_max_iter_in=bad)
    res = make_controller(model, WbcConfig(qp_max_iter=7, qp_max_iter_in=9))
    weighted = make_controller(
        model, WbcConfig(controller="weighted_qp", qp_max_iter=7, qp_max_iter_in=9)
    )
    for ws in (res.workspace, res.relaxed_workspace, weighted.workspace):
        assert (ws._qp.settings.max_iter, ws._qp.settings.max_iter_in) == (7, 9)


TIGHT_REFERENCE = QpSettings(
    eps_abs=1e-12, max_iter=10000, max_iter_in=1500, check_duality_gap=False
)
"""A cold reference solve.  The duality-gap check is for stale warm starts; at 1e-12 absolute it
does not converge on the weighted QP's cost (~1e2)."""


@pytest.mark.parametrize("run", ["krang_res", "krang_w", "planar_res"])
def test_closed_form_ticks_are_the_qp_optimum(run):
    """A tick solved in closed form (the optimum without the torque rows satisfies them) has the
    optimum of the whole QP: a cold proxsuite at eps_abs 1e-12 finds the same solution and no
    lower cost (recorded closed-loop observations, Krang 3-D and planar, both QPs).  The
    warm-started proxsuite of the recording (eps_abs 1e-9, verified) was up to 8.8e-3 off in
    mu on these planar ticks."""
    g = np.load(golden_ticks.GOLDEN)
    c = golden_ticks.controller(g, run)
    dt = c.config.control_period_s
    closed = worst = 0
    for obs in golden_ticks.observations(g, run, c.model.planar):
        tick = c.prepare(obs)
        out = c.step(obs, dt)
        if out.qp_solver != QP_CLOSED_FORM:
            continue
        closed += 1
        if isinstance(c, ResClfQpController):
            problem, x = c.build_problem(tick), out.mu
        else:
            problem, x = c.build_problem(tick, dt), out.q_ddot
        ref = QpWorkspace(problem.n_var, problem.n_in, TIGHT_REFERENCE).solve(problem).x

        def cost(v, p=problem):
            return 0.5 * v @ p.H @ v + p.g @ v

        assert cost(x) <= cost(ref) + 1e-12 * max(1.0, abs(cost(ref)))
        worst = max(worst, float(np.abs(x - ref).max()) / max(1.0, float(np.abs(ref).max())))
    print(f"\n{run}: {closed} closed-form ticks, worst relative difference {worst:.2e}")
    assert closed > 0 and worst <= 1e-9


def test_proxsuite_ticks_match_a_tight_reference():
    """Ticks at binding torque limits (the recorded tight-limit Krang run), solved by the
    warm-started proxsuite workspace (eps_abs 1e-9, duality-gap check), have mu within 1e-8 of a
    cold eps_abs 1e-12 solve of the same QP (6.9e-7 without the duality-gap check)."""
    g = np.load(golden_ticks.GOLDEN)
    c = golden_ticks.controller(g, "krang_relax")
    compared = worst = 0
    for obs in golden_ticks.observations(g, "krang_relax", c.model.planar):
        tick = c.prepare(obs)
        out = c.step(obs, c.config.control_period_s)
        if out.qp_solver != QP_PROXSUITE or out.status is not WbcStatus.OK:
            continue
        problem = c.build_problem(tick)
        try:
            ref = QpWorkspace(problem.n_var, problem.n_in, TIGHT_REFERENCE).solve(problem).x
        except NoSolutionFound:  # the tight reference itself did not converge on this tick
            continue
        compared += 1
        worst = max(worst, float(np.abs(out.mu - ref).max()))
    print(f"\nkrang_relax: {compared} proxsuite ticks compared, worst |mu - ref| {worst:.2e}")
    assert compared >= 10 and worst <= 1e-8
