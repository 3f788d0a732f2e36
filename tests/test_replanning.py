"""Planning while the robot moves (ROS-free cores): the plan's start, its start state, the goal
state, the tracker's switch at the start (``wip_planner.replanning``, ``PlanSchedule``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wip_msgs_py.geometry import tilt_of_wxyz, yaw_of_wxyz
from wip_planner.discrete import Rk4Dynamics
from wip_planner.params import WipParameters
from wip_planner.planner import DdpPlanner, PlannerSettings
from wip_planner.replanning import NominalPlan, goal_state, plan_start_ns, predict_start
from wip_tvlqr.tvlqr import BalanceTracker, PlanSchedule, TvlqrSettings, tvlqr_along_plan


def test_plan_start_is_the_next_knot_boundary_after_the_lead():
    assert plan_start_ns(4_000_000_000, 0.3, 0.1) == 4_300_000_000
    assert plan_start_ns(4_010_000_000, 0.3, 0.1) == 4_400_000_000
    assert plan_start_ns(4_000_000_001, 0.0, 0.1) == 4_100_000_000
    assert plan_start_ns(4_100_000_000, 0.0, 0.1) == 4_100_000_000


def test_tilt_and_yaw_of_goal_orientations():
    def q(yaw, pitch):
        cy, sy, cp, sp = (
            math.cos(yaw / 2),
            math.sin(yaw / 2),
            math.cos(pitch / 2),
            math.sin(pitch / 2),
        )
        return [cy * cp, -sy * sp, cy * sp, sy * cp]

    assert tilt_of_wxyz(q(0.3, 0.0)) == pytest.approx(0.0, abs=1e-12)
    assert tilt_of_wxyz(q(0.3, math.pi / 2)) == pytest.approx(math.pi / 2)
    assert tilt_of_wxyz(q(-2.0, 0.005)) == pytest.approx(0.005)
    assert yaw_of_wxyz(q(0.3, 0.005)) == pytest.approx(0.3)
    assert yaw_of_wxyz(-np.array(q(3.0, 0.0))) == pytest.approx(3.0)  # q and -q


def test_goal_state_continues_x_and_turns_the_short_way():
    """The goal heading is taken nearest the robot's (a goal yaw of 3.0 rad from a heading of
    -3.0 rad is a turn of 0.28 rad) and x continues from the start's x (no restart at 0)."""
    planner = DdpPlanner(WipParameters(), planar=False)
    X = np.array([12.0, -3.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0])
    G = goal_state(planner, X, (4.0, 6.0, 3.0))
    assert G[1] == pytest.approx(-3.0 - (2 * math.pi - 6.0))
    assert G[0] == pytest.approx(12.0 + 5.0) and (G[6], G[7]) == (4.0, 6.0)


def test_predicted_start_carries_the_deviation_along_the_nominal():
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=4.0), planar=False)
    plan = planner.plan(np.zeros(8), goal_state(planner, np.zeros(8), (1.0, 0.0, 0.0)))
    nominal = NominalPlan(plan, 2_000_000_000)
    dev = np.array([0.01, 0.002, -0.001, 0.0, 0.0, 0.0, 0.01, -0.003])
    X_then = plan.sample(1.0)[0] + dev
    X, u = predict_start(X_then, 3_000_000_000, 3_500_000_000, nominal, 2)
    np.testing.assert_allclose(X, plan.sample(1.5)[0] + dev, atol=1e-12)
    np.testing.assert_array_equal(u, plan.sample(1.5)[1])
    # a plan published to start later: before its start the nominal is the previous plan's
    later = nominal.then(plan, 4_000_000_000)
    X, _ = predict_start(X_then, 3_000_000_000, 3_500_000_000, later, 2)
    np.testing.assert_allclose(X, plan.sample(1.5)[0] + dev, atol=1e-12)
    X, _ = predict_start(X_then, 3_000_000_000, 4_200_000_000, later, 2)
    np.testing.assert_allclose(X, plan.sample(0.2)[0] + X_then - plan.sample(1.0)[0], atol=1e-12)
    # no nominal: station keeping, the robot stays where it is
    X, u = predict_start(X_then, 3_000_000_000, 3_500_000_000, None, 2)
    np.testing.assert_array_equal(X, X_then)
    np.testing.assert_array_equal(u, [0.0, 0.0])


def test_a_solve_stops_when_asked():
    from wip_planner.ddp import Abandoned

    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=4.0), planar=True)
    asked = []

    def stop() -> bool:
        asked.append(1)
        return len(asked) > 2

    with pytest.raises(Abandoned, match="before iteration 3"):
        planner.plan(np.zeros(4), planner.goal_state(1.0), stop=stop)


def _planar_setup():
    params = WipParameters()
    planner = DdpPlanner(params, PlannerSettings(final_time_s=8.0), planar=True)
    settings = TvlqrSettings()
    Q, _, R = settings.weights_for(planner.model)
    tracker = BalanceTracker(planner.model, Q, R, settings.u_max_for(planner.model))
    return planner, settings, PlanSchedule(tracker)


def test_schedule_switches_exactly_at_the_plan_start():
    """An offered plan is followed from its start stamp on, not before; the switch reports the
    command and reference steps it causes; a plan offered after its start is taken over late."""
    planner, settings, schedule = _planar_setup()
    model = planner.model
    X = np.zeros(4)
    _, mode, _, h = schedule.control(1_000_000_000, X)
    assert mode == "hold" and h is None
    plan = planner.plan(X, goal_state(planner, X, (1.0, 0.0, 0.0)))
    policy = tvlqr_along_plan(model, plan, settings).control
    schedule.offer(plan, 1_300_000_000, policy)
    for stamp in (1_100_000_000, 1_200_000_000):
        _, mode, _, h = schedule.control(stamp, X)
        assert mode == "hold" and h is None and schedule.next_stamp_ns == 1_300_000_000
    _, mode, t_plan, h = schedule.control(1_300_000_000, X)
    assert mode == "track" and t_plan == 0.0 and h is not None and h.late_s == 0.0
    assert h.u_after[0] == pytest.approx(plan.U[0, 0])  # X on the nominal: the feed-forward
    np.testing.assert_allclose(h.reference_jump, plan.X[0] - np.zeros(4), atol=1e-12)
    assert schedule.plan is plan and schedule.stamp_ns == 1_300_000_000
    # a second plan whose start has passed: taken over at the next state, late
    schedule.offer(plan, 1_350_000_000, policy)
    _, _, t_plan, h = schedule.control(1_400_000_000, X)
    assert h is not None and h.late_s == pytest.approx(0.05) and t_plan == pytest.approx(0.05)


def test_mid_run_goal_hand_over_on_the_simplified_model():
    """The simplified model driven by the schedule: standing, a goal at 2 s planned for a start
    1 s ahead: the command steps by the new plan's first control only, and the robot arrives.
    Planned from the state at 2 s and stamped 2 s, but taken over 1.5 s later (how a plan landed
    before the start was planned ahead), the command steps by more than the DDS tests allow."""

    def run(stale: bool) -> tuple[float, np.ndarray]:
        planner, settings, schedule = _planar_setup()
        plant = Rk4Dynamics(planner.model, 0.01)
        X, u_prev = np.zeros(4), np.zeros(1)
        steps, offer = [], None
        for k in range(141):
            stamp = k * 100_000_000
            if k == 20:
                start = stamp if stale else plan_start_ns(stamp, 1.0, 0.1)
                X0, _ = predict_start(X, stamp, start, None, 1)
                plan = planner.plan(X0, goal_state(planner, X0, (1.0, 0.0, 0.0)))
                offer = (plan, start, tvlqr_along_plan(planner.model, plan, settings).control)
            if offer is not None and k == (35 if stale else 20):
                schedule.offer(*offer)
                offer = None
            u, _, _, _ = schedule.control(stamp, X)
            steps.append(abs(u[0] - u_prev[0]))
            u_prev = u
            for _ in range(10):
                X = np.asarray(plant.step(X.tolist(), u.tolist()))
        return max(steps), X

    step, X = run(stale=False)
    stale_step, _ = run(stale=True)
    print(f"\nsimplified model: command step {step:.3f} rad/s^2 (stale start: {stale_step:.3f})")
    assert abs(X[0] - 1.0) < 0.01 and abs(X[1]) < 0.01
    assert step < 1.5 < stale_step  # the DDS tests' MAX_STEP
