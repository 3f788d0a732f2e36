"""MPC baseline of reference [8]: receding-horizon box-DDP on the simplified model tracking a plan.

Every control period the DDP of ``wip_planner.ddp`` (the same solver, model, RK4 discretisation
and cost as the planner) is solved over ``horizon_steps`` steps of ``dt_s`` from the measured
state, tracking the plan X0(t + k dt), u0(t + k dt) with [8]'s MPC penalties; the first control
is applied.  The previous solution, shifted by one step, warm-starts the next.  After the plan's
final time the reference is the final state; ``done`` reports [8]'s exit test (speeds below
x_dot < 0.01 m/s, psi_dot < 0.03 rad/s, theta_dot < 0.03 rad/s after the plan's end).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from wip_planner.cost import TrackingCost
from wip_planner.ddp import BoxDdp, DdpOptions, DdpResult, PlanningError
from wip_planner.discrete import LaggedControlDynamics, Rk4Dynamics
from wip_planner.model import WipModel
from wip_planner.planner import Plan

FloatArray = NDArray[np.float64]

_PLANAR_FROM_3D = (6, 2, 3, 5)


@dataclass(frozen=True)
class MpcSettings:
    """[8]'s MPC settings (README), 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot,
    x0, y0]; planar uses the x0, theta, x_dot, theta_dot entries.  [8] gives no MPC control
    penalties; the DDP's (0.01 each, control and control change) are used."""

    horizon_steps: int = 10
    dt_s: float = 0.01
    state_weights: tuple[float, ...] = (0.0, 10.0, 10.0, 0.1, 0.1, 0.1, 10.0, 10.0)
    terminal_weights: tuple[float, ...] = (0.0, 1e5, 1e5, 1e4, 1e4, 1e4, 1e5, 1e5)
    control_weights: tuple[float, ...] = (0.01, 0.01)
    control_change_weights: tuple[float, ...] = (0.01, 0.01)
    u_max: tuple[float, ...] = (20.0, 200.0)
    max_iterations: int = 50
    tolerance: float = 1e-4
    exit_x_dot_mps: float = 0.01
    exit_psi_dot_radps: float = 0.03
    exit_theta_dot_radps: float = 0.03
    control_period_s: float = 0.01

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> MpcSettings:
        """Build from a dict (YAML); unknown keys raise ``KeyError``."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise KeyError(f"unknown MpcSettings keys: {sorted(unknown)}")
        out: dict[str, Any] = {}
        for key, value in values.items():
            if isinstance(value, list | tuple):
                out[key] = tuple(float(v) for v in value)
            elif key in ("horizon_steps", "max_iterations"):
                out[key] = int(value)
            else:
                out[key] = float(value)
        return cls(**out)


@dataclass
class MpcStepInfo:
    """Diagnostics of the last MPC step."""

    iterations: int = 0
    converged: bool = True
    cost: float = 0.0
    solve_time_s: float = 0.0
    failures: int = 0


class MpcController:
    """Receding-horizon DDP tracking a plan ([8]).

    Args:
        model: simplified model (planar or 3-D, as the plan).
        plan: the nominal trajectory to track.
        settings: MPC settings.
    """

    def __init__(self, model: WipModel, plan: Plan, settings: MpcSettings | None = None) -> None:
        self.model = model
        self.plan = plan
        self.settings = s = settings or MpcSettings()
        Q = np.asarray(s.state_weights, dtype=float)
        Qf = np.asarray(s.terminal_weights, dtype=float)
        R = np.asarray(s.control_weights, dtype=float)
        Rd = np.asarray(s.control_change_weights, dtype=float)
        if model.planar:
            idx = list(_PLANAR_FROM_3D)
            Q, Qf, R, Rd = Q[idx], Qf[idx], R[:1], Rd[:1]
        self._weights = (Q, Qf, R, Rd)
        self.u_max = np.asarray(s.u_max, dtype=float)[: model.nu]
        self.dynamics = LaggedControlDynamics(Rk4Dynamics(model, s.dt_s))
        self._options = DdpOptions(max_iterations=s.max_iterations, tolerance=s.tolerance)
        self._U_warm: FloatArray | None = None
        self._u_prev = np.zeros(model.nu)
        self.info = MpcStepInfo()
        self.last_solution: DdpResult | None = None

    def reset(self) -> None:
        """Forget the warm start and the previous control."""
        self._U_warm = None
        self._u_prev = np.zeros(self.model.nu)
        self.info = MpcStepInfo()
        self.last_solution = None

    def reference(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """Plan samples over the horizon: X_ref (H + 1, nx), u_ref (H, nu)."""
        H, h = self.settings.horizon_steps, self.settings.dt_s
        samples = [self.plan.sample(t_s + k * h) for k in range(H + 1)]
        X_ref = np.array([x for x, _ in samples])
        u_ref = np.array([u for _, u in samples[:H]])
        return X_ref, u_ref

    def control(self, t_s: float, X: ArrayLike) -> FloatArray:
        """One MPC step from state X at time t: the first control of the horizon's DDP."""
        t0 = time.perf_counter()
        Q, Qf, R, Rd = self._weights
        X = np.asarray(X, dtype=float)
        X_ref, u_ref = self.reference(t_s)
        cost = TrackingCost(Q, Qf, R, Rd, self.settings.dt_s, X_ref, u_ref)
        solver = BoxDdp(self.dynamics, cost, -self.u_max, self.u_max, self._options)
        H = self.settings.horizon_steps
        if self._U_warm is None:
            U0 = u_ref.copy()
        else:
            U0 = np.vstack([self._U_warm[1:], self._U_warm[-1:]])
        try:
            res = solver.solve(np.concatenate([X, self._u_prev]), U0, raise_on_failure=False)
        except PlanningError:
            self.info = MpcStepInfo(failures=self.info.failures + 1, converged=False)
            u = np.clip(u_ref[0], -self.u_max, self.u_max)
            self._U_warm = None
        else:
            u = res.U[0].copy()
            self._U_warm = res.U
            self.last_solution = res
            failures = self.info.failures + (0 if res.converged else 1)
            self.info = MpcStepInfo(
                iterations=res.iterations,
                converged=res.converged,
                cost=res.cost,
                failures=failures,
            )
        assert self._U_warm is None or self._U_warm.shape[0] == H
        self._u_prev = u
        self.info.solve_time_s = time.perf_counter() - t0
        return u

    def done(self, t_s: float, X: ArrayLike) -> bool:
        """[8]'s exit test: past the plan's end and speeds under the exit thresholds."""
        X = np.asarray(X, dtype=float)
        m, s = self.model, self.settings
        if t_s < self.plan.times_s[-1]:
            return False
        ok = abs(X[m.index("x_dot")]) < s.exit_x_dot_mps
        ok = ok and abs(X[m.index("theta_dot")]) < s.exit_theta_dot_radps
        if not m.planar:
            ok = ok and abs(X[m.index("psi_dot")]) < s.exit_psi_dot_radps
        return bool(ok)
