"""The planner node's worker (ROS-free): goals and replan requests in, one plan at a time out.

:class:`PlanScheduler` keeps the recent com states, takes each accepted request
(:meth:`~PlanScheduler.submit`; a newer one supersedes a waiting one, and stops a solve in
progress at its next DDP iteration) and plans it in its own thread, from the start state at the
request's **start stamp** T_s (``planner_node``'s module docstring: measured in lockstep,
predicted in realtime).  A plan that comes after the robot passed its start is planned again for
a later start, at most :data:`MAX_LATE_ATTEMPTS` times.  What goes out (the announced start, the
plan, a superseded or failed request, log lines) goes through :class:`PlannerHooks`, which the
node implements with its publishers and logger.
"""

from __future__ import annotations

import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from wip_msgs_py.values import ComState

from wip_planner.ddp import Abandoned, PlanningError
from wip_planner.plan_values import com_state_to_model
from wip_planner.planner import DdpPlanner, Plan
from wip_planner.replanning import NominalPlan, goal_state, plan_start_ns, predict_start

MAX_LATE_ATTEMPTS = 3
"""Plans in a row for one goal that may come too late for their start before one is published
anyway (the tracker then takes it over late)."""
MAX_LEAD_S = 10.0
"""Upper bound of the learned lead (realtime) [s]."""
LATE_MARGIN_NS = 50_000_000
"""Predicted start: a plan ready less than this before its start [ns] counts as late (it must
reach the tracker, which computes its gains, before the state at the start does)."""
REFERENCE_WAIT_S = 1.0
"""Wall seconds the worker waits for a com state at a sim-time goal stamp that is ahead of the
newest com state, before it plans from the newest."""


@dataclass(frozen=True)
class Request:
    """An accepted goal (or replan request) waiting to be planned."""

    goal: tuple[float, float, float]
    reason: str  # "goal" | "replan"
    reference_ns: int | None  # the state it refers to (None: no com state yet)
    start_ns: int  # T_s, the plan's t = 0
    received_s: float  # wall (monotonic) time it was accepted


class PlannerHooks(Protocol):
    """What the scheduler sends out (the node's publishers and logger)."""

    def publish_pending(self, start_ns: int) -> None:
        """Announce the start of the plan being made (0: none coming)."""

    def publish_plan(self, req: Request, plan: Plan, how: str, late_ns: int) -> None:
        """Publish ``plan`` for ``req`` (start state ``how``; ``late_ns`` past its start, 0 in
        time); called with the scheduler's lock held."""

    def superseded(self, req: Request) -> None:
        """``req`` was replaced by a newer goal before its plan was published."""

    def failed(self, req: Request, exc: PlanningError) -> None:
        """No plan for ``req`` (the old plan stays)."""

    def warn(self, text: str) -> None:
        """A warning line."""

    def error(self, text: str) -> None:
        """An error line."""


class PlanScheduler:
    """Plans every accepted request in a worker thread; see the module docstring.

    Args:
        planner: the DDP planner.
        hooks: where plans, announcements and reports go.
        lead_s: ``plan_lead_s``, sim time from a request's reference to its plan's start [s].
        start_wait_s: > 0 (lockstep): wait up to this many wall seconds for the com state at
            the start and plan from it; 0 (realtime): plan from the state predicted there.
        history: com states kept for replan requests naming an older one.
        nice: niceness added to the worker thread (Linux), so that DDP yields the CPU.
    """

    def __init__(
        self,
        planner: DdpPlanner,
        hooks: PlannerHooks,
        lead_s: float,
        start_wait_s: float,
        history: int,
        nice: int,
    ) -> None:
        self.planner = planner
        self.planar = planner.model.planar
        self.lead_s = lead_s
        self.start_wait_s = start_wait_s
        self.nice = nice
        self._hooks = hooks
        self._com: ComState | None = None
        self._recent: deque[ComState] = deque(maxlen=max(history, 1))
        self.goal: tuple[float, float, float] | None = None
        """The goal of the last plan published (replan requests plan to it)."""
        self._nominal: NominalPlan | None = None  # the last plan published and its start
        self._learned_lead_s = 0.0
        self.counts = {"solves": 0, "solves_abandoned": 0, "late_replans": 0}
        """Solves since the start (also on the node's ``/diagnostics``)."""
        # worker state, guarded by _lock
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._request: Request | None = None  # accepted, not yet taken by the worker
        self._busy: Request | None = None  # being planned
        self._closing = False
        self._com_waiters = 0  # worker calls in _wait_for_com: only they need a com state's wake-up
        self._worker = threading.Thread(target=self._work, name="ddp-planner", daemon=True)
        self._worker.start()

    # --- inputs (the node's executor) ---------------------------------------------------------
    @property
    def com(self) -> ComState | None:
        """The newest com state."""
        return self._com

    def on_com_state(self, com: ComState) -> None:
        """An admitted com state; it wakes the worker only while the worker waits for one (an
        idle worker waits for a request: waking it at every state cost the idle planner about a
        quarter of its CPU)."""
        with self._wake:
            self._com = com
            self._recent.append(com)
            if self._com_waiters:
                self._wake.notify_all()

    def goal_in_progress(self) -> bool:
        """A goal (not a replan) is waiting or being planned."""
        with self._lock:
            waiting = (self._request, self._busy)
        return any(r is not None and r.reason == "goal" for r in waiting)

    def submit(
        self, goal: tuple[float, float, float], reason: str, stamp_ns: int | None, now_ns: int
    ) -> None:
        """Hand a request to the worker (superseding a waiting one) and announce its start.

        The reference time is ``stamp_ns`` when given and not after the newest com state, else
        the newest com state's stamp; the start is ``plan_lead_s`` (or the learned lead) later,
        counted from the newest com state if the start would not be after it.
        Before any com state the plan starts at ``now_ns`` (the node's clock).
        """
        with self._wake:
            com = self._com
            if com is None:
                reference, start = None, now_ns
            else:
                reference = com.stamp_ns if stamp_ns is None else min(stamp_ns, com.stamp_ns)
                dt = self.planner.settings.dt_s
                start = plan_start_ns(reference, self._lead(), dt)
                if start <= com.stamp_ns:  # an old reference: the lead counts from the newest
                    start = plan_start_ns(com.stamp_ns, self._lead(), dt)
            old = self._request
            self._request = Request(goal, reason, reference, start, time.monotonic())
            if reference is not None:
                self._hooks.publish_pending(start)
            self._wake.notify_all()
        if old is not None and old.reason == "goal":
            self._hooks.superseded(old)

    def close(self) -> None:
        """Stop the worker (a DDP solve in progress finishes first, up to 10 s)."""
        with self._wake:
            self._closing = True
            self._wake.notify_all()
        self._worker.join(timeout=10.0)

    def _lead(self) -> float:
        """The lead of a new plan's start [s]: ``plan_lead_s``, or (predicted start) more when
        the last plan's latency asks for it."""
        return self.lead_s if self.start_wait_s > 0 else max(self.lead_s, self._learned_lead_s)

    # --- worker thread ------------------------------------------------------------------------
    def _work(self) -> None:
        """Plan the newest request, publish its plan, repeat."""
        self._lower_priority()
        while True:
            with self._wake:
                while self._request is None and not self._closing:
                    self._wake.wait()
                req = self._request
                if self._closing or req is None:
                    return
                self._request = None
                self._busy = req
            try:
                self._serve(req)
            except Exception as exc:  # never let the worker die: report and go on
                self._hooks.error(f"planning failed unexpectedly: {type(exc).__name__}: {exc}")
            finally:
                with self._lock:
                    self._busy = None

    def _lower_priority(self) -> None:
        if self.nice <= 0 or not hasattr(os, "setpriority"):
            return
        try:
            tid = threading.get_native_id()
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + self.nice)
        except OSError as exc:
            self._hooks.warn(f"planning thread priority unchanged: {exc}")

    def _newer(self) -> bool:
        with self._lock:
            return self._request is not None or self._closing

    def _start_state(self, req: Request) -> tuple[np.ndarray, np.ndarray, str] | None:
        """``(X(T_s), u_prev, how)`` of the request's plan; None when superseded meanwhile."""
        nu = self.planner.model.nu
        if req.reference_ns is None:
            return np.zeros(self.planner.model.nx), np.zeros(nu), "initial"
        if self.start_wait_s > 0:
            com = self._wait_for_com(req.start_ns, self.start_wait_s)
            if com is None:
                return None
            if com.stamp_ns == req.start_ns:
                nominal = self._nominal
                u_prev = nominal.at(req.start_ns)[1] if nominal is not None else np.zeros(nu)
                return com_state_to_model(com, self.planar), u_prev, "measured"
        com = self._wait_for_com(req.reference_ns, REFERENCE_WAIT_S)
        if com is None:
            return None
        with self._lock:
            before = [c for c in self._recent if c.stamp_ns <= req.reference_ns]
        ref = before[-1] if before else com
        X, u_prev = predict_start(
            com_state_to_model(ref, self.planar), ref.stamp_ns, req.start_ns, self._nominal, nu
        )
        return X, u_prev, "predicted"

    def _wait_for_com(self, stamp_ns: int, timeout_s: float) -> ComState | None:
        """The first com state at or after ``stamp_ns`` (waiting up to ``timeout_s`` wall
        seconds; then the newest); None when a newer request came or the scheduler closes."""
        deadline = time.monotonic() + timeout_s
        with self._wake:
            while True:
                if self._request is not None or self._closing:
                    return None
                after = [c for c in self._recent if c.stamp_ns >= stamp_ns]
                if after:
                    return after[0]
                left = deadline - time.monotonic()
                if left <= 0.0:
                    return self._com
                self._com_waiters += 1
                try:
                    self._wake.wait(min(left, 0.1))
                finally:
                    self._com_waiters -= 1

    def _serve(self, req: Request) -> None:
        """Plan ``req`` (again, for a later start, while too late for its start), publish."""
        for attempt in range(MAX_LATE_ATTEMPTS + 1):
            start = self._start_state(req)
            if start is None:
                self._drop(req)
                return
            X_init, u_prev, how = start
            try:
                plan = self.planner.plan(
                    X_init,
                    goal_state(self.planner, X_init, req.goal),
                    u_prev=u_prev,
                    stop=self._newer,
                )
            except Abandoned:
                self.counts["solves_abandoned"] += 1
                self._drop(req)
                return
            except PlanningError as exc:
                self._fail(req, exc)
                return
            self.counts["solves"] += 1
            with self._wake:
                superseded = self._request is not None or self._closing
                if not superseded:
                    self._learn_latency(req, how)
                    late_ns = self._late_ns(req, how)
                    if late_ns is None or attempt == MAX_LATE_ATTEMPTS:
                        self._publish(req, plan, how, late_ns or 0)
                        return
                    req = self._later(req)
            if superseded:
                self._drop(req)
                return
            self._hooks.warn(
                f"the plan for goal ({req.goal[0]:.3f}, {req.goal[1]:.3f}) came after the "
                f"robot passed its start ({plan.solve_time_s * 1e3:.0f} ms, {plan.iterations} "
                f"iterations): planning again from t = {req.start_ns * 1e-9:.3f} s"
            )

    def _learn_latency(self, req: Request, how: str) -> None:
        """Predicted start: the next leads are 1.5 times this plan's latency in sim time (from
        its reference state to the newest state now), at least ``plan_lead_s``."""
        if how == "predicted" and self._com is not None and req.reference_ns is not None:
            latency_s = (self._com.stamp_ns - req.reference_ns) * 1e-9
            self._learned_lead_s = min(1.5 * latency_s, MAX_LEAD_S)

    def _late_ns(self, req: Request, how: str) -> int | None:
        """How far the newest com state is past the start (None: the plan is in time).  Measured
        start: the tracker holds the start state, so late means past it; predicted: the tracker
        answers the start state as it comes, so coming within ``LATE_MARGIN_NS`` of it is late.
        An initial plan (from rest, made before any com state) is late by the same rules once
        com states came during its solve: it is planned again from the robot's state, or the
        tracker would take it over late, its reference far ahead of the robot."""
        com = self._com
        if com is None:
            return None  # an initial plan made before the robot's state came: in time
        if how == "measured" or (how == "initial" and self.start_wait_s > 0):
            late = com.stamp_ns > req.start_ns
        else:  # predicted, or an initial plan while the state came and moved on (realtime)
            late = com.stamp_ns + LATE_MARGIN_NS >= req.start_ns
        return com.stamp_ns - req.start_ns if late else None

    def _later(self, req: Request) -> Request:
        """``req`` planned again for a start the lead after the newest state (lock held;
        predicted: the lead learned from this plan's latency).  Measured: the plan came late
        because the loop did not wait at its start (the announcement reached the tracker after
        the start state), so the new announcement needs the same lead to get there in time."""
        assert self._com is not None
        newest = self._com.stamp_ns
        start = plan_start_ns(newest, self._lead(), self.planner.settings.dt_s)
        self._hooks.publish_pending(start)
        self.counts["late_replans"] += 1
        return Request(req.goal, req.reason, newest, start, req.received_s)

    def _drop(self, req: Request) -> None:
        """A newer request replaced ``req`` while it was being planned."""
        if req.reason == "goal" and not self._closing:
            self._hooks.superseded(req)

    def _fail(self, req: Request, exc: PlanningError) -> None:
        with self._wake:
            if self._request is None and req.reference_ns is not None:
                self._hooks.publish_pending(0)  # none coming
        self._hooks.failed(req, exc)

    def _publish(self, req: Request, plan: Plan, how: str, late_ns: int) -> None:
        """Publish ``plan`` (start ``req.start_ns``); called with the lock held."""
        self._busy = None  # published: a replan request from now on is for this plan
        self._hooks.publish_plan(req, plan, how, late_ns)
        nominal = self._nominal
        self._nominal = (
            NominalPlan(plan, req.start_ns) if nominal is None else nominal.then(plan, req.start_ns)
        )
        if req.reason == "goal":
            self.goal = req.goal
