"""Planning while the robot moves: when a new plan starts, from which state (ROS-free).

A goal that arrives while the robot runs (standing, or tracking an earlier plan) cannot be
planned from the state it arrives in: DDP takes a while (about a second of wall time here), and
the robot moves on meanwhile.  So the new plan (eq. 6) is planned for a **start stamp** T_s in
the future, and the tracker switches to it exactly at T_s (``wip_tvlqr.tvlqr.PlanSchedule``):

* T_s = the first multiple of the plan's knot spacing at or after ``reference + lead``
  (:func:`plan_start_ns`): a boundary of the TVLQR (0.1 s) and MPC (0.01 s) periods;
* its start state X(T_s) is either **measured** (lockstep: the tracker holds its answer at T_s
  until the plan is there, so the planner waits for the com state stamped T_s and plans from
  it) or **predicted** (realtime: :func:`predict_start`, the deviation from the nominal the
  tracker follows carried from the reference state to T_s);
* x, the heading distance, is a running coordinate: the plan continues it from the start state,
  and the goal's x is the start's x plus the straight-line distance (:func:`goal_state`), so the
  station keeping after the plan holds a consistent x;
* the goal heading is taken nearest the start heading (a goal yaw of 3.0 rad from a heading of
  -3.0 rad is a turn of 0.28 rad, not of 6.0).

See ``docs/goals_and_handover.md`` for the design and the measured hand-over.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_planner.planner import DdpPlanner, Plan

FloatArray = NDArray[np.float64]


def plan_start_ns(reference_ns: int, lead_s: float, dt_s: float) -> int:
    """The first multiple of ``dt_s`` at or after ``reference_ns + lead_s`` [ns] (exact ints)."""
    quantum = round(dt_s * 1e9)
    if quantum <= 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    t = reference_ns + round(lead_s * 1e9)
    return -(-t // quantum) * quantum


@dataclass(frozen=True)
class NominalPlan:
    """A published plan and its start stamp: the nominal the tracker follows from the stamp on,
    and before it the nominal it replaces (``previous``)."""

    plan: Plan
    stamp_ns: int
    previous: NominalPlan | None = None

    def then(self, plan: Plan, stamp_ns: int) -> NominalPlan:
        """The nominal once ``plan`` is followed from ``stamp_ns`` on (this one before)."""
        return NominalPlan(plan, stamp_ns, replace(self, previous=None))

    def at(self, t_ns: int) -> tuple[FloatArray, FloatArray]:
        """(X0(t), u0(t)): before the start the previous nominal's (or the plan's first state),
        then ``Plan.sample`` (after the end its final state and a zero control)."""
        if t_ns < self.stamp_ns and self.previous is not None:
            return self.previous.at(t_ns)
        return self.plan.sample((t_ns - self.stamp_ns) * 1e-9)


def predict_start(
    X_measured: ArrayLike,
    measured_ns: int,
    start_ns: int,
    nominal: NominalPlan | None,
    nu: int,
) -> tuple[FloatArray, FloatArray]:
    """``(X(T_s), u_prev)``: the state predicted at ``start_ns`` and the control before it.

    The tracker keeps the robot near its nominal, so the deviation measured at ``measured_ns``
    is carried to the start: X(T_s) = X0(T_s) + (X_measured - X0(t_measured)), u_prev = u0(T_s).
    Without a nominal (station keeping before any plan) the robot stays where it is:
    X(T_s) = X_measured, u_prev = 0 (``nu`` controls).
    """
    X = np.asarray(X_measured, dtype=float)
    if nominal is None:
        return X.copy(), np.zeros(nu)
    X_then, _ = nominal.at(measured_ns)
    X_start, u_start = nominal.at(start_ns)
    return X_start + (X - X_then), u_start


def goal_state(
    planner: DdpPlanner, X_start: ArrayLike, goal: tuple[float, float, float]
) -> FloatArray:
    """X_des of eq. (6) for ``goal`` = (x, y, yaw) in odom, planned from ``X_start``.

    Planar: [x_goal, 0, 0, 0] (x is the world position).  3-D: x (no weight: a running
    coordinate) aimed at the start's x plus the straight-line distance, yaw unwrapped to the
    heading nearest the start's psi, x0, y0 the goal position.
    """
    X0 = np.asarray(X_start, dtype=float)
    px, py, yaw = goal
    if planner.model.planar:
        return planner.goal_state(px)
    psi = float(X0[1])
    yaw_near = psi + math.remainder(yaw - psi, math.tau)
    X_goal = planner.goal_state(X0[0] + math.hypot(px - X0[6], py - X0[7]), py, yaw_near)
    X_goal[6] = px
    return X_goal
