"""Closed loop with the MuJoCo simulator in lockstep (estimator in the loop): Krang 3-D and
planar, RES-CLF-QP and the weighted QP of [8].  Figures are printed with -s."""

import pytest
from wip_sim_bridge.experiments.wbc_scenarios import (
    push_recovered,
    scenario_push,
    scenario_standing,
    scenario_step,
)

ROBOTS = ["krang", "krang_planar"]
CONTROLLERS = ["res_clf_qp", "weighted_qp"]
COMBOS = [(r, c) for r in ROBOTS for c in CONTROLLERS]
# torque-limit scale at which the 10 cm step makes the limits bind transiently while the
# static pose stays holdable (found by a scan: 0.35 (3-D) / 0.43 (planar) can no longer hold it)
TIGHT_SCALE = {"krang": 0.36, "krang_planar": 0.46}
THETA_BOUND_RAD = 0.021  # standing starts 0.02 rad off balance


@pytest.fixture(scope="module", params=COMBOS, ids=[f"{r}-{c}" for r, c in COMBOS])
def combo(request):
    return request.param


@pytest.mark.slow  # 10 s of simulation per combination
def test_standing_10s_holds_both_hands(combo):
    robot, controller = combo
    s = scenario_standing(robot, controller, seconds=10.0, pitch_offset=0.02)
    print(
        f"\n{robot} {controller} standing: max hand drift {s.max_hand_error_m * 1e3:.3f} mm, "
        f"max |theta| {s.max_abs_theta:.4f} rad, statuses {s.status_counts}"
    )
    assert not s.fell
    assert s.max_hand_error_m < 0.01
    assert s.max_abs_theta < THETA_BOUND_RAD
    assert s.status_counts["error"] == 0 and s.clamps == 0


def test_left_hand_step_decays_at_clf_rate(combo):
    robot, controller = combo
    r = scenario_step(robot, controller, step_m=0.10, seconds=1.5)
    print(
        f"\n{robot} {controller} 10 cm step: promised rate {r.promised_rate:.3f} 1/s, measured "
        f"{r.measured_rate:.3f} 1/s, envelope excess {r.worst_excess:.3g}, final error "
        f"{r.final_error_m * 1e3:.3f} mm, orientation max {r.orientation_max_error_rad:.2e} "
        f"rad, other hand max {r.other_hand_max_error_m * 1e3:.3f} mm"
    )
    assert not r.summary.fell and r.summary.clamps == 0
    if controller == "res_clf_qp":
        # V(t) <= V(0) exp(-c t) over the whole run, and the mean rate is at least c
        assert r.worst_excess <= 1e-6
        assert r.measured_rate >= r.promised_rate
        assert r.final_error_m < 1e-3
        assert r.orientation_max_error_rad < 1e-3
        assert r.other_hand_max_error_m < 1e-3
    else:
        # the weighted QP trades the tasks against each other: it leaves the CLF envelope
        assert r.worst_excess > 1.0
        assert r.final_error_m < 0.02


def test_push_40n_recovered(combo):
    robot, controller = combo
    s = scenario_push(robot, controller, force_n=40.0, duration_s=0.2, seconds=3.0)
    print(
        f"\n{robot} {controller} 40 N push: fell {s.fell}, final hand error "
        f"{s.final_hand_error_m * 1e3:.3f} mm, max {s.max_hand_error_m * 1e3:.3f} mm, "
        f"max |theta| {s.max_abs_theta:.4f} rad"
    )
    assert push_recovered(s, tolerance_m=0.01)


def test_tight_torque_limits_bind_without_clamping(combo):
    robot, controller = combo
    r = scenario_step(robot, controller, torque_limit_scale=TIGHT_SCALE[robot])
    s = r.summary
    print(
        f"\n{robot} {controller} tight limits x{TIGHT_SCALE[robot]}: ticks at a limit "
        f"{s.limit_ticks}, clamps {s.clamps}, relaxation events {s.relaxation_events}, "
        f"statuses {s.status_counts}, CLF rows satisfied (QP) {s.clf_satisfied_fraction:.4f},"
        f" sampled decay {s.clf_measured_fraction:.4f}"
    )
    assert not s.fell
    assert s.clamps == 0
    if controller == "res_clf_qp":
        assert s.limit_ticks > 0
        assert s.clf_satisfied_fraction >= 0.99
        assert s.clf_measured_fraction >= 0.99
