"""The planner's worker without ROS (wip_planner.scheduler): requests in, plans and reports out."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from wip_msgs_py.values import ComState
from wip_planner.params import WipParameters
from wip_planner.planner import DdpPlanner, PlannerSettings
from wip_planner.scheduler import PlanScheduler, Request

S = 1_000_000_000


class Hooks:
    """Records what the scheduler sends out."""

    def __init__(self) -> None:
        self.pending: list[int] = []
        self.plans: list[tuple[Request, str, int]] = []
        self.replaced: list[Request] = []
        self.lines: list[str] = []
        self.published = threading.Event()

    def publish_pending(self, start_ns: int) -> None:
        self.pending.append(start_ns)

    def publish_plan(self, req, plan, how, late_ns) -> None:
        self.plans.append((req, how, late_ns))
        self.published.set()

    def superseded(self, req) -> None:
        self.replaced.append(req)

    def failed(self, req, exc) -> None:
        self.lines.append(f"failed: {exc}")

    def warn(self, text: str) -> None:
        self.lines.append(text)

    def error(self, text: str) -> None:
        self.lines.append(text)


@pytest.fixture
def planar():
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=4.0), planar=True)
    hooks = Hooks()
    scheduler = PlanScheduler(planner, hooks, lead_s=1.5, start_wait_s=0.0, history=10, nice=0)
    yield scheduler, hooks
    scheduler.close()


def test_a_goal_before_any_com_state_is_planned_from_rest_at_now(planar):
    scheduler, hooks = planar
    scheduler.submit((1.0, 0.0, 0.0), "goal", None, now_ns=7 * S)
    assert hooks.published.wait(60.0)
    ((req, how, late_ns),) = hooks.plans
    assert (req.start_ns, req.reference_ns, how, late_ns) == (7 * S, None, "initial", 0)
    assert hooks.pending == [] and scheduler.goal == (1.0, 0.0, 0.0)
    assert scheduler.counts["solves"] == 1


def test_a_predicted_start_lies_plan_lead_s_after_the_reference_and_is_announced(planar):
    scheduler, hooks = planar
    scheduler.on_com_state(ComState(2 * S, np.zeros(4), planar=True))
    scheduler.submit((0.5, 0.0, 0.0), "goal", 2 * S, now_ns=2 * S)
    assert hooks.pending == [2 * S + 1_500_000_000]  # announced at once
    assert hooks.published.wait(60.0)
    ((req, how, _),) = hooks.plans
    assert how == "predicted" and req.start_ns == hooks.pending[0]
    assert not scheduler.goal_in_progress()


def test_a_waiting_goal_is_superseded_by_a_newer_one_and_reported():
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=4.0), planar=True)
    hooks = Hooks()
    gate, entered = threading.Event(), threading.Event()
    original_plan = planner.plan

    def slow_plan(*args, **kwargs):
        entered.set()
        gate.wait(10.0)  # the first solve holds the worker while two more goals come
        return original_plan(*args, **kwargs)

    planner.plan = slow_plan  # type: ignore[method-assign]
    scheduler = PlanScheduler(planner, hooks, 1.5, 0.0, 10, 0)
    try:
        scheduler.on_com_state(ComState(S, np.zeros(4), planar=True))
        scheduler.submit((0.3, 0.0, 0.0), "goal", S, S)
        assert entered.wait(10.0)  # the worker took it and is solving
        scheduler.submit((0.4, 0.0, 0.0), "goal", S, S)  # waits behind the first solve
        scheduler.submit((0.5, 0.0, 0.0), "goal", S, S)  # replaces it before it is taken
        assert [r.goal for r in hooks.replaced] == [(0.4, 0.0, 0.0)]
        gate.set()
        deadline = time.monotonic() + 60.0
        while scheduler.goal != (0.5, 0.0, 0.0) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert scheduler.goal == (0.5, 0.0, 0.0)  # the latest goal wins
        # the first solve was stopped by the newer request (or superseded when it finished)
        published = [r.goal for r, _, _ in hooks.plans]
        assert published[-1] == (0.5, 0.0, 0.0) and (0.4, 0.0, 0.0) not in published
    finally:
        gate.set()
        scheduler.close()


def _scheduler(plan_hook=None, lead_s=0.3, start_wait_s=10.0) -> tuple[PlanScheduler, Hooks]:
    """A planar scheduler (default: measured starts, lockstep's ``start_wait_s`` > 0, lead
    0.3 s) whose planner calls ``plan_hook()`` before each solve."""
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=4.0), planar=True)
    if plan_hook is not None:
        original_plan = planner.plan

        def plan(*args, **kwargs):
            plan_hook()
            return original_plan(*args, **kwargs)

        planner.plan = plan  # type: ignore[method-assign]
    hooks = Hooks()
    return PlanScheduler(planner, hooks, lead_s, start_wait_s, 10, 0), hooks


def _com(stamp_ns: int) -> ComState:
    return ComState(stamp_ns, np.zeros(4), planar=True)


def test_a_goal_stamped_before_the_newest_state_starts_the_lead_after_it():
    """The announcement must reach the tracker before the loop reaches the start: an old
    stamp's start (0.2 + 0.3 s) has passed, so the lead counts from the newest state (1.0 s)."""
    scheduler, hooks = _scheduler()
    try:
        scheduler.on_com_state(_com(S))
        scheduler.submit((0.3, 0.0, 0.0), "goal", S // 5, S)
        assert hooks.pending == [1_300_000_000]
    finally:
        scheduler.close()


def test_a_measured_plan_that_came_late_is_planned_again_the_lead_after_the_newest_state():
    """The loop ran past the start while the plan was solved (the tracker got the announcement
    too late to hold the start state): the next start is 0.3 s after the newest state, not the
    newest state itself, which the loop has already passed by the time it is announced."""
    solves: list[int] = []

    def robot_runs_on() -> None:
        solves.append(1)
        if len(solves) == 1:
            scheduler.on_com_state(_com(1_600_000_000))

    scheduler, hooks = _scheduler(robot_runs_on)
    try:
        scheduler.on_com_state(_com(S))
        scheduler.submit((0.3, 0.0, 0.0), "goal", S, S)
        scheduler.on_com_state(_com(1_300_000_000))  # the start state: the first solve begins
        deadline = time.monotonic() + 60.0
        while len(hooks.pending) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert hooks.pending == [1_300_000_000, 1_900_000_000]
        scheduler.on_com_state(_com(1_900_000_000))
        assert hooks.published.wait(60.0)
        ((req, how, late_ns),) = hooks.plans
        assert (req.start_ns, how, late_ns) == (1_900_000_000, "measured", 0)
        assert scheduler.counts["late_replans"] == 1
    finally:
        scheduler.close()


def test_an_initial_plan_overtaken_by_the_robots_state_is_planned_again_from_it():
    """A goal before any com state is planned from rest at now (7 s); if com states come while
    it is solved (the robot runs: 7.5 s), that plan is late and would be taken over with its
    reference far ahead of the robot, so it is planned again from the robot's state, the lead
    (1.5 s) after it."""
    solves: list[int] = []

    def state_comes() -> None:
        solves.append(1)
        if len(solves) == 1:
            scheduler.on_com_state(_com(7_500_000_000))

    scheduler, hooks = _scheduler(state_comes, lead_s=1.5, start_wait_s=0.0)
    try:
        scheduler.submit((1.0, 0.0, 0.0), "goal", None, now_ns=7 * S)
        assert hooks.published.wait(60.0)
        ((req, how, late_ns),) = hooks.plans
        assert hooks.pending == [9 * S]
        assert (req.start_ns, req.reference_ns, how, late_ns) == (
            9 * S,
            7_500_000_000,
            "predicted",
            0,
        )
        assert scheduler.counts["late_replans"] == 1 and len(solves) == 2
    finally:
        scheduler.close()


class _CountingCondition(threading.Condition):
    """A Condition that counts its ``notify_all`` calls."""

    def __init__(self, lock=None) -> None:
        super().__init__(lock)
        self.notified = 0

    def notify_all(self) -> None:
        self.notified += 1
        super().notify_all()


def test_a_com_state_wakes_the_worker_only_while_it_waits_for_one(monkeypatch):
    """Idle, the worker waits for a request: 50 com states wake it 0 times.  Waiting for a
    plan's start state, it is woken by that state, and plans from it."""
    monkeypatch.setattr(threading, "Condition", _CountingCondition)
    scheduler, hooks = _scheduler()  # measured starts: the worker waits for the start state
    monkeypatch.undo()
    wake = scheduler._wake
    assert isinstance(wake, _CountingCondition)
    try:
        for k in range(50):
            scheduler.on_com_state(_com(k * S // 100))
        assert wake.notified == 0
        scheduler.submit((0.3, 0.0, 0.0), "goal", None, S)
        (start_ns,) = hooks.pending
        deadline = time.monotonic() + 30.0
        while not scheduler._com_waiters and time.monotonic() < deadline:
            time.sleep(0.001)
        assert scheduler._com_waiters == 1
        before = wake.notified
        scheduler.on_com_state(_com(start_ns))
        assert wake.notified == before + 1
        assert hooks.published.wait(60.0)
        ((req, how, _),) = hooks.plans
        assert (req.start_ns, how) == (start_ns, "measured")
    finally:
        scheduler.close()
