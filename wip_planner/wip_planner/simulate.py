"""In-process closed loop of the simplified model (for tests and benchmarks, no ROS).

The controller is sampled every ``control_period_s`` (zero-order hold, as the TVLQR node answers
com_state at each period boundary); the plant is the continuous model integrated by RK4 at
``dt_sim_s``.  Also: tracking metrics and arrival time against [8]'s exit thresholds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_planner.discrete import Rk4Dynamics
from wip_planner.model import WipModel

FloatArray = NDArray[np.float64]
Controller = Callable[[float, FloatArray], FloatArray]


@dataclass
class ClosedLoopLog:
    """Samples at every plant step: times (T,), states (T, nx), controls held (T, nu)."""

    times_s: FloatArray
    X: FloatArray
    U: FloatArray


def simulate_simplified(
    model: WipModel,
    controller: Controller,
    X_init: ArrayLike,
    t_final_s: float,
    control_period_s: float = 0.1,
    dt_sim_s: float = 0.01,
) -> ClosedLoopLog:
    """Run controller + simplified model from X_init for t_final_s."""
    plant = Rk4Dynamics(model, dt_sim_s)
    n_steps = round(t_final_s / dt_sim_s)
    every = max(round(control_period_s / dt_sim_s), 1)
    x = list(np.asarray(X_init, dtype=float))
    times, xs, us = [], [], []
    u = np.zeros(model.nu)
    for i in range(n_steps + 1):
        t = i * dt_sim_s
        if i % every == 0:
            u = np.asarray(controller(t, np.asarray(x)), dtype=float)
        times.append(t)
        xs.append(list(x))
        us.append(u.copy())
        if i < n_steps:
            x = plant.step(x, u.tolist())
    return ClosedLoopLog(np.array(times), np.array(xs), np.array(us))


@dataclass
class TrackingMetrics:
    """Closed-loop figures of the planar task (section IV)."""

    arrival_time_s: float
    final_position_error_m: float
    final_x_dot_mps: float
    final_theta_dot_radps: float
    rms_x_error_m: float
    rms_theta_error_rad: float


def tracking_metrics(
    times_s: ArrayLike,
    x_m: ArrayLike,
    theta_rad: ArrayLike,
    x_dot_mps: ArrayLike,
    theta_dot_radps: ArrayLike,
    x_ref_m: ArrayLike,
    theta_ref_rad: ArrayLike,
    x_goal_m: float,
    position_tolerance_m: float = 0.02,
    x_dot_threshold_mps: float = 0.01,
    theta_dot_threshold_radps: float = 0.03,
) -> TrackingMetrics:
    """Arrival time (first time after which |x - goal| < tol and |x_dot|, |theta_dot| stay
    under [8]'s exit thresholds to the end; nan if never), final errors, RMS tracking errors."""
    t = np.asarray(times_s, dtype=float)
    x = np.asarray(x_m, dtype=float)
    xd = np.asarray(x_dot_mps, dtype=float)
    thd = np.asarray(theta_dot_radps, dtype=float)
    ok = (
        (np.abs(x - x_goal_m) < position_tolerance_m)
        & (np.abs(xd) < x_dot_threshold_mps)
        & (np.abs(thd) < theta_dot_threshold_radps)
    )
    if not ok[-1]:
        arrival = math.nan
    else:
        bad = np.nonzero(~ok)[0]
        arrival = float(t[0] if bad.size == 0 else t[min(bad[-1] + 1, t.size - 1)])
    ex = x - np.asarray(x_ref_m, dtype=float)
    eth = np.asarray(theta_rad, dtype=float) - np.asarray(theta_ref_rad, dtype=float)
    return TrackingMetrics(
        arrival_time_s=arrival,
        final_position_error_m=float(abs(x[-1] - x_goal_m)),
        final_x_dot_mps=float(abs(xd[-1])),
        final_theta_dot_radps=float(abs(thd[-1])),
        rms_x_error_m=float(np.sqrt(np.mean(ex**2))),
        rms_theta_error_rad=float(np.sqrt(np.mean(eth**2))),
    )
