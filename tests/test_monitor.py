"""Funnel monitor core (wip_tvlqr.monitor, eqs. 37-39): debounce/hysteresis, slice geometry, and
the in-process push experiment: a push throws the planar robot out of its certified funnel; the
fixed plan falls, the out-of-funnel replan arrives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wip_planner.discrete import Rk4Dynamics
from wip_planner.simulate import tracking_metrics
from wip_tvlqr.monitor import (
    FunnelMonitor,
    MonitorSettings,
    certify_tracking,
    ellipse_projection,
    knot_subset,
    slice_points,
    slice_states,
)
from wip_tvlqr.roa import Funnel
from wip_tvlqr.tvlqr import TvlqrSettings, tvlqr_along_plan

FALL_RAD = 1.0  # |theta| beyond this counts as a fall (experiments.yaml fall_pitch_rad)
PUSH_T_S = 5.0
PUSH_NS = -700.0  # horizontal impulse at the COM [N s] (backwards, against the motion)
STRIDE = 5  # certify every 5th knot (41 knots)


def _unit_funnel(rho: float = 1.0) -> Funnel:
    """Two knots, 2 states, S_bar = I, rho constant: margin = |X|^2 / rho."""
    return Funnel(
        t=np.array([0.0, 1.0]),
        X0=np.zeros((2, 2)),
        u0=np.zeros((2, 1)),
        K=np.zeros((2, 1, 2)),
        S_bar=np.stack([np.eye(2)] * 2),
        scale=1.0,
        rho=np.array([rho, rho]),
        rho_saturation=np.array([np.inf, np.inf]),
        limited_by=["sos", "terminal"],
    )


def test_debounce_hysteresis_and_one_event_per_crossing() -> None:
    mon = FunnelMonitor(
        _unit_funnel(), None, MonitorSettings(debounce_samples=2, clear_threshold=0.5)
    )
    # margins: 0.25, 1.21 (1 out), 0.25 (reset), 1.21, 1.44 (event), 0.81 (still out: >= 0.5),
    # 0.16, 0.16 (cleared after 2), 1.21, 1.21 (second event)
    radii = [0.5, 1.1, 0.5, 1.1, 1.2, 0.9, 0.4, 0.4, 1.1, 1.1]
    samples = [mon.update([r, 0.0], 0.5) for r in radii]
    assert [s.event for s in samples] == [0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
    assert [s.outside for s in samples] == [0, 0, 0, 0, 1, 1, 1, 0, 0, 1]
    assert [s.level for s in samples][4] == "WARN" and samples[7].level == "OK"
    assert samples[-1].events == 2 and mon.max_margin == pytest.approx(1.44)
    assert samples[1].margin == pytest.approx(1.21) and samples[1].phase == "funnel"
    assert mon.update([math.nan, 0.0], 0.5).margin == math.inf  # non-finite: out


def test_projection_is_the_shadow_of_the_ellipsoid() -> None:
    rng = np.random.default_rng(3)
    A = rng.normal(size=(4, 4))
    S = A @ A.T + 0.5 * np.eye(4)
    rho = 0.7
    pair = (1, 3)
    off = ellipse_projection(S, rho, pair, 64)
    assert off.shape == (65, 2) and np.allclose(off[0], off[-1])
    # each boundary point y is where the smallest V over the other coordinates equals rho
    P = np.linalg.inv(S)[np.ix_(pair, pair)]
    v_min = np.einsum("ni,ij,nj->n", off, np.linalg.inv(P), off)
    np.testing.assert_allclose(v_min, rho, rtol=1e-10)
    # support in coordinate 1: max over the ellipsoid of D_1 = sqrt(rho (S^-1)_11)
    assert off[:, 0].max() == pytest.approx(math.sqrt(rho * np.linalg.inv(S)[1, 1]), rel=2e-3)
    assert knot_subset(201, 10)[-3:] == [180, 190, 200] and knot_subset(12, 5) == [0, 5, 10, 11]
    assert knot_subset(201, 1) is None


@pytest.fixture(scope="module")
def planar(tmp_path_factory, planar_paper_plan):
    """Planar robot, 5 m in 20 s; TVLQR gains; funnel certified on every 5th knot."""
    planner, plan = planar_paper_plan
    model = planner.model
    X_goal = planner.goal_state(5.0)
    settings = TvlqrSettings()
    Q, _, R = settings.weights_for(model)
    gains = tvlqr_along_plan(model, plan, settings)
    cert = certify_tracking(
        model, gains, Q, R, knot_stride=STRIDE, directory=tmp_path_factory.mktemp("c")
    )
    print(
        f"\nfunnel: {cert.funnel.t.size} knots, rho {cert.funnel.rho.min():.4g}.."
        f"{cert.funnel.rho.max():.4g}, goal rho {cert.goal.rho:.4g}, {cert.solve_time_s:.1f} s"
    )
    return planner, model, X_goal, settings, gains, cert


def _com_impulse(model, X: np.ndarray, impulse_ns: float) -> np.ndarray:
    """Velocity jump of a horizontal impulse p at the body COM (planar two-body model):
    M(theta) [dx_dot, dtheta_dot] = p [1, d cos theta] (the COM velocity's x row)."""
    p = model.params
    m, d = p.body_mass_kg, p.com_distance_m
    c = math.cos(X[1])
    M = np.array(
        [
            [
                m + 2 * p.wheel_mass_kg + 2 * p.wheel_inertia_axial_kgm2 / p.wheel_radius_m**2,
                m * d * c,
            ],
            [m * d * c, m * d * d + p.body_inertia_pitch_kgm2],
        ]
    )
    dv = np.linalg.solve(M, impulse_ns * np.array([1.0, d * c]))
    return X + np.array([0.0, 0.0, dv[0], dv[1]])


def _run(planar, impulse_ns: float, replan: bool, t_final_s: float = 30.0) -> dict:
    """Closed loop at 0.1 s (TVLQR, ZOH) on the RK4 plant at 0.01 s; the monitor checks every
    control sample; on its event (replan=True) DDP plans again from the current state."""
    planner, model, X_goal, settings, gains, cert = planar
    plant = Rk4Dynamics(model, 0.01)
    mon = FunnelMonitor(cert.funnel, cert.goal, MonitorSettings(), nominal=gains.nominal)
    policy, t0, monitoring = gains, 0.0, True
    X = np.zeros(4)
    out: dict = {"events": 0, "replan_t": None, "push_margin": None, "fell_s": None}
    log_t, log_X = [], []
    max_margin_before = 0.0
    for i in range(round(t_final_s / 0.01) + 1):
        t = i * 0.01
        if i == round(PUSH_T_S / 0.01):
            X = _com_impulse(model, X, impulse_ns)
            out["push_dv"] = X[2:].copy() - log_X[-1][2:] if log_X else None
        if i % 10 == 0:
            if monitoring:
                s = mon.update(X, t - t0)
                if i < round(PUSH_T_S / 0.01):
                    max_margin_before = max(max_margin_before, s.margin)
                elif out["push_margin"] is None:
                    out["push_margin"] = s.margin
                if s.event:
                    out["events"] += 1
                    if replan:
                        new = planner.plan(X, X_goal)
                        policy, t0 = tvlqr_along_plan(model, new, settings), t
                        monitoring = False  # the new plan's funnel is not certified here
                        out["replan_t"] = t
            u = policy.control(t - t0, X)
        log_t.append(t)
        log_X.append(X.copy())
        if not np.all(np.isfinite(X)) or abs(X[1]) > FALL_RAD:
            out["fell_s"] = t
            break
        X = np.asarray(plant.step(X.tolist(), u.tolist()))
    T, Xs = np.array(log_t), np.array(log_X)
    out["max_theta"] = float(np.max(np.abs(Xs[:, 1])))
    out["max_margin_before_push"] = max_margin_before
    out["final"] = Xs[-1]
    met = tracking_metrics(T, Xs[:, 0], Xs[:, 1], Xs[:, 2], Xs[:, 3], 0 * T, 0 * T, 5.0)
    out["arrival_s"] = met.arrival_time_s if out["fell_s"] is None else math.nan
    return out


def test_unpushed_run_stays_inside_and_arrives(planar) -> None:
    r = _run(planar, 0.0, replan=True)
    print(
        f"\nno push: max margin {r['max_margin_before_push']:.3g}, arrival {r['arrival_s']:.2f} s"
    )
    assert r["events"] == 0 and r["replan_t"] is None and r["fell_s"] is None
    assert r["max_margin_before_push"] < 0.1
    assert r["arrival_s"] < 25.0


def test_push_out_of_funnel_fixed_plan_falls_replan_arrives(planar) -> None:
    fixed = _run(planar, PUSH_NS, replan=False)
    repl = _run(planar, PUSH_NS, replan=True)
    dv = repl["push_dv"]
    print(
        f"\npush {PUSH_NS:.0f} N s at the COM, t = {PUSH_T_S} s: dx_dot {dv[0]:.3f} m/s, "
        f"dtheta_dot {dv[1]:.3f} rad/s; margin before {repl['max_margin_before_push']:.3g}, "
        f"at push {repl['push_margin']:.4g}\n"
        f"fixed plan: fell at {fixed['fell_s']} s (max |theta| {fixed['max_theta']:.3f} rad), "
        f"arrival {fixed['arrival_s']}\n"
        f"replan at {repl['replan_t']} s: max |theta| {repl['max_theta']:.3f} rad, arrival "
        f"{repl['arrival_s']:.2f} s, final {np.round(repl['final'], 4)}"
    )
    for r in (fixed, repl):
        assert r["max_margin_before_push"] < 1.0  # inside the funnel until the push
        assert r["push_margin"] >= 1.0  # the push leaves the certified funnel
        assert r["events"] == 1
    # the fixed plan does not survive: it falls (or at least never arrives)
    assert fixed["fell_s"] is not None or math.isnan(fixed["arrival_s"]), fixed
    assert fixed["fell_s"] is not None and fixed["fell_s"] < PUSH_T_S + 2.0
    # the replan, requested by the debounced event one period after the push, arrives
    assert repl["replan_t"] == pytest.approx(PUSH_T_S + 0.1)
    assert repl["fell_s"] is None and repl["max_theta"] < FALL_RAD
    assert repl["arrival_s"] < 30.0
    assert abs(repl["final"][0] - 5.0) < 0.02


def test_slice_markers_follow_the_plan(planar) -> None:
    _, model, _, _, _, cert = planar
    f = cert.funnel
    k = f.t.size // 2
    X = slice_states(f, k, (0, 1), 24)
    assert X.shape == (25, 4)
    # other states at the nominal, the slice boundary on the projected ellipse
    np.testing.assert_allclose(X[:, 2:], np.tile(f.X0[k, 2:], (25, 1)))
    assert np.all(f.value(X, float(f.t[k])) >= f.rho[k] * (1 - 1e-9))
    pts = slice_points(model, X, ("x", "theta"))
    com = model.com_position(f.X0[k])
    assert pts.shape == (25, 3) and np.all(np.isfinite(pts))
    # the x extent of the drawn COM points is the funnel's support in x (eq. 37 projection)
    P = f.rho[k] * np.linalg.inv(f.S_bar[k])
    half = math.sqrt(P[0, 0])
    d = model.params.com_distance_m
    assert np.max(pts[:, 0]) - np.min(pts[:, 0]) <= 2 * (half + d * math.sqrt(P[1, 1])) + 1e-9
    assert np.max(pts[:, 0]) > com[0] and np.min(pts[:, 0]) < com[0]


def test_tvlqr_yaml_monitor_section_is_valid() -> None:
    from pathlib import Path

    from wip_planner.params import load_yaml_section

    config = Path(__file__).resolve().parents[1] / "config"
    raw = load_yaml_section(config / "tvlqr.yaml", "wip_tvlqr")["monitor"]
    s = MonitorSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})
    assert s.margin_threshold == 1.0 and s.debounce_samples == 2 and s.knot_stride == 10
    assert not s.enabled and s.marker_pair(planar=False) == ("x0", "y0")
    with pytest.raises(ValueError, match="clear_threshold"):
        MonitorSettings(clear_threshold=1.5)
