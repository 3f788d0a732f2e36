"""Optimal motion planning of section III-A: eq. (6) solved by box-DDP with [8]'s penalties.

eq. (6) asks for min int u^T u dt subject to X_dot = f(X, u), X(t_f) = X_des, |u| <= u_max; as in
[8] (and section IV: "high value to the final step and nominal value to intermediate steps") the
terminal equality is a heavy terminal penalty, plus small running state penalties, control and
control-change penalties and a factor on negative theta.  The result is checked: a plan whose
final state misses the goal by more than ``goal_tolerance_m`` is an error, never returned.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_planner.cost import TrackingCost
from wip_planner.ddp import BoxDdp, DdpOptions, PlanningError
from wip_planner.discrete import LaggedControlDynamics, Rk4Dynamics
from wip_planner.model import WipModel
from wip_planner.params import WipParameters, load_yaml_section

FloatArray = NDArray[np.float64]

# 3-D order [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0]; planar takes
# [x <- x0's weight, theta, x_dot, theta_dot] (the planar x is the world position).
_PLANAR_FROM_3D = (6, 2, 3, 5)


@dataclass(frozen=True)
class PlannerSettings:
    """DDP planner settings; defaults are reference [8]'s (README, "46-mpc" configuration).

    Weights are given in 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0]
    and controls [theta_ddot, tau0]; the planar model uses the x0, theta, x_dot, theta_dot
    entries and theta_ddot.

    ``penalised_theta_side``: [8] multiplies the theta weight by ``negative_theta_factor`` for
    "negative theta" without documenting its sign of theta.  +1 (default) applies it where
    theta > 0, i.e. forward lean in this project's convention, assuming [8] counts forward lean
    negative; -1 applies it where theta < 0.  With -1 the 5 m plan overshoots to 5.21 m (braking
    needs backward lean) and arrives at 14.8 s; with +1 it approaches monotonically (8.9 s).
    """

    dt_s: float = 0.1
    final_time_s: float = 20.0
    state_weights: tuple[float, ...] = (0.0, 0.1, 1.0, 0.1, 0.1, 0.1, 0.1, 0.1)
    terminal_weights: tuple[float, ...] = (0.0, 1e4, 1e4, 1e4, 1e4, 1e4, 1e4, 1e4)
    control_weights: tuple[float, ...] = (0.01, 0.01)
    control_change_weights: tuple[float, ...] = (0.01, 0.01)
    negative_theta_factor: float = 100.0
    penalised_theta_side: float = 1.0
    u_max: tuple[float, ...] = (10.0, 100.0)
    max_iterations: int = 50
    tolerance: float = 1e-5
    goal_tolerance_m: float = 0.05
    max_goal_distance_m: float = 20.0

    @property
    def n_knots(self) -> int:
        """Number of control intervals N = t_f / dt (200 for [8]'s settings)."""
        return round(self.final_time_s / self.dt_s)

    def weights_for(self, model: WipModel) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(Q, Q_f, R, R_d) in the model's state/control order."""
        Q = np.asarray(self.state_weights, dtype=float)
        Qf = np.asarray(self.terminal_weights, dtype=float)
        R = np.asarray(self.control_weights, dtype=float)
        Rd = np.asarray(self.control_change_weights, dtype=float)
        if model.planar:
            idx = list(_PLANAR_FROM_3D)
            return Q[idx], Qf[idx], R[:1], Rd[:1]
        return Q, Qf, R, Rd

    def u_max_for(self, model: WipModel) -> FloatArray:
        """Control bounds in the model's control order."""
        return np.asarray(self.u_max, dtype=float)[: model.nu]

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> PlannerSettings:
        """Build from a dict (YAML section); unknown keys raise ``KeyError``."""
        known = {f.name: f for f in fields(cls)}
        unknown = set(values) - set(known)
        if unknown:
            raise KeyError(f"unknown PlannerSettings keys: {sorted(unknown)}")
        out: dict[str, Any] = {}
        for key, value in values.items():
            if isinstance(value, list | tuple):
                out[key] = tuple(float(v) for v in value)
            elif key == "max_iterations":
                out[key] = int(value)
            else:
                out[key] = float(value)
        return cls(**out)


@dataclass
class Plan:
    """A nominal trajectory X0(t), u0(t) of the simplified model with DDP's feedback gains.

    Attributes:
        times_s: knot times, shape (N + 1,), starting at 0.
        X: nominal states, shape (N + 1, nx).
        U: nominal controls on each interval (zero-order hold), shape (N, nu).
        K_ddp: DDP feedback gains on the augmented state [X, u_prev], shape (N, nu, nx + nu).
        cost: final DDP cost.
        iterations: DDP iterations used.
        log: per-iteration log (cost, regularisation, step size).
        solve_time_s: wall time of the DDP solve.
        planar: which model.
        state_names, control_names: component names.
    """

    times_s: FloatArray
    X: FloatArray
    U: FloatArray
    K_ddp: FloatArray
    cost: float
    iterations: int
    log: list[dict[str, float]] = field(default_factory=list)
    solve_time_s: float = 0.0
    planar: bool = True
    state_names: tuple[str, ...] = ()
    control_names: tuple[str, ...] = ()

    @property
    def dt_s(self) -> float:
        """Knot spacing."""
        return float(self.times_s[1] - self.times_s[0])

    def controls_at_knots(self) -> FloatArray:
        """u0 at every knot (N + 1, nu); the last knot repeats the last interval's control."""
        return np.vstack([self.U, self.U[-1:]])

    def sample(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """(X0(t), u0(t)): states linearly interpolated, controls held (zero-order hold).

        Beyond t_f the final state and a zero control are returned.
        """
        t = float(t_s)
        if t >= self.times_s[-1]:
            return self.X[-1].copy(), np.zeros(self.U.shape[1])
        t = max(t, 0.0)
        k = min(int(t / self.dt_s), self.U.shape[0] - 1)
        w = (t - self.times_s[k]) / self.dt_s
        return (1.0 - w) * self.X[k] + w * self.X[k + 1], self.U[k].copy()


class DdpPlanner:
    """Plans a trajectory of the simplified model to a goal (eq. 6).

    Args:
        params: physical parameters of the simplified model.
        settings: planner settings.
        planar: planar model if True.
    """

    def __init__(
        self, params: WipParameters, settings: PlannerSettings | None = None, planar: bool = True
    ) -> None:
        self.settings = settings or PlannerSettings()
        self.model = WipModel(params, planar=planar)
        self.dynamics = LaggedControlDynamics(Rk4Dynamics(self.model, self.settings.dt_s))
        self._guess_gains: dict[tuple, FloatArray] = {}

    def goal_state(
        self, x_goal_m: float, y_goal_m: float = 0.0, yaw_goal_rad: float = 0.0
    ) -> FloatArray:
        """X_des of eq. (6): planar [x, 0, 0, 0]; 3-D [x, yaw, 0, 0, 0, 0, x0, y0]."""
        if self.model.planar:
            return np.array([x_goal_m, 0.0, 0.0, 0.0])
        return np.array([x_goal_m, yaw_goal_rad, 0.0, 0.0, 0.0, 0.0, x_goal_m, y_goal_m])

    def plan(
        self,
        X_init: ArrayLike,
        X_goal: ArrayLike,
        U_init: ArrayLike | None = None,
        u_prev: ArrayLike | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> Plan:
        """Solve eq. (6) from X_init to X_goal.

        Args:
            X_init: initial state (nx,).
            X_goal: goal state (nx,) (see ``goal_state``).
            U_init: initial control guess (N, nu); zeros by default.
            u_prev: control applied before t = 0 (for the control-change penalty); zeros.
            stop: asked before every DDP iteration; True abandons the solve (``Abandoned``).

        Raises:
            PlanningError: non-finite input, goal beyond ``max_goal_distance_m``, or a final
                state that misses the goal by more than ``goal_tolerance_m``.
            NotConverged: DDP did not converge (carries the iteration log).
        """
        s = self.settings
        m = self.model
        X_init = np.asarray(X_init, dtype=float).reshape(m.nx)
        X_goal = np.asarray(X_goal, dtype=float).reshape(m.nx)
        self.check_goal(X_init, X_goal)
        pos = (0, 0) if m.planar else (6, 7)
        N = s.n_knots
        Q, Qf, R, Rd = s.weights_for(m)
        cost = TrackingCost(
            Q,
            Qf,
            R,
            Rd,
            s.dt_s,
            X_goal,
            theta_index=m.index("theta"),
            negative_theta_factor=s.negative_theta_factor,
            penalised_theta_side=s.penalised_theta_side,
        )
        u_max = s.u_max_for(m)
        solver = BoxDdp(
            self.dynamics,
            cost,
            -u_max,
            u_max,
            DdpOptions(max_iterations=s.max_iterations, tolerance=s.tolerance),
        )
        up = np.zeros(m.nu) if u_prev is None else np.asarray(u_prev, dtype=float)
        if U_init is None:
            U0 = self.initial_guess(X_init, X_goal, Q, R, u_max)
        else:
            U0 = np.asarray(U_init, dtype=float)
        res = solver.solve(np.concatenate([X_init, up]), U0, stop=stop)
        X = res.Z[:, : m.nx]
        if not np.all(np.isfinite(X)):
            raise PlanningError("DDP returned a non-finite trajectory", res.log)
        idx = [0] if m.planar else list(pos)
        miss = float(np.linalg.norm(X[-1, idx] - X_goal[idx]))
        if miss > s.goal_tolerance_m:
            raise PlanningError(
                f"plan ends {miss:.4f} m from the goal (goal_tolerance_m {s.goal_tolerance_m})",
                res.log,
            )
        return Plan(
            times_s=np.arange(N + 1, dtype=np.float64) * s.dt_s,
            X=X,
            U=res.U,
            K_ddp=res.K,
            cost=res.cost,
            iterations=res.iterations,
            log=res.log,
            solve_time_s=res.solve_time_s,
            planar=m.planar,
            state_names=m.state_names,
            control_names=m.control_names,
        )

    def check_goal(self, X_init: ArrayLike, X_goal: ArrayLike) -> None:
        """Raise ``PlanningError`` for non-finite states or a goal (axle-midpoint position) more
        than ``max_goal_distance_m`` from the initial state's."""
        m = self.model
        X_init = np.asarray(X_init, dtype=float).reshape(m.nx)
        X_goal = np.asarray(X_goal, dtype=float).reshape(m.nx)
        if not (np.all(np.isfinite(X_init)) and np.all(np.isfinite(X_goal))):
            raise PlanningError("non-finite initial or goal state")
        pos = [0] if m.planar else [6, 7]
        distance = float(np.linalg.norm(X_goal[pos] - X_init[pos]))
        limit = self.settings.max_goal_distance_m
        if distance > limit:
            raise PlanningError(f"goal {distance:.3f} m away exceeds max_goal_distance_m {limit}")

    def initial_guess(
        self,
        X_init: FloatArray,
        X_goal: FloatArray,
        Q: FloatArray,
        R: FloatArray,
        u_max: FloatArray,
    ) -> FloatArray:
        """Controls of a saturated discrete LQR regulating to the goal (DDP warm start).

        The unstable open-loop rollout of a zero guess over 20 s makes the first DDP iterations
        crawl; a stabilised rollout starts DDP near the optimum.  LQR on the RK4 map linearised
        at the goal with the running weights (x0, y0 and x weights raised to 1, y0 dropped in
        3-D because it is uncontrollable at rest); the position error fed to it is clipped to
        1 m so that far goals do not saturate the guess into a fall.
        """

        m = self.model
        inner = self.dynamics.inner
        key = (tuple(X_goal[1:6]) if not m.planar else (), tuple(Q), tuple(R))
        K = self._guess_gains.get(key)
        if K is None:
            K = self._guess_gain(X_goal, Q, R)
            self._guess_gains[key] = K
        x = X_init.tolist()
        U = np.zeros((self.settings.n_knots, m.nu))
        pos = [0] if m.planar else [0, 6, 7]
        for k in range(U.shape[0]):
            err = np.asarray(x) - X_goal
            err[pos] = np.clip(err[pos], -1.0, 1.0)  # carrot: at most 1 m of position error
            u = np.clip(-K @ err, -u_max, u_max)
            U[k] = u
            x = inner.step(x, u.tolist())
        return U

    def _guess_gain(self, X_goal: FloatArray, Q: FloatArray, R: FloatArray) -> FloatArray:
        """Discrete LQR gain of ``initial_guess`` (cached per goal heading and weights)."""
        from scipy.linalg import solve_discrete_are

        m = self.model
        A, B = self.dynamics.inner.derivatives(X_goal[None, :], np.zeros((1, m.nu)))
        A, B = A[0], B[0]
        Qg = np.maximum(Q, 1e-3)
        if m.planar:
            Qg[0] = max(Qg[0], 1.0)
            keep = np.arange(m.nx)
        else:
            Qg[6] = max(Qg[6], 1.0)
            keep = np.array([1, 2, 3, 4, 5, 6])
        Ar, Br = A[np.ix_(keep, keep)], B[keep]
        Rg = np.diag(np.maximum(R, 1e-3) * 10.0)
        P = solve_discrete_are(Ar, Br, np.diag(Qg[keep]), Rg)
        Kr = np.linalg.solve(Rg + Br.T @ P @ Br, Br.T @ P @ Ar)
        K = np.zeros((m.nu, m.nx))
        K[:, keep] = Kr
        return K


def load_parameters_yaml(
    path: str | Path, node_name: str = "wip_planner"
) -> tuple[WipParameters, PlannerSettings]:
    """(WipParameters, PlannerSettings) from the ``wip.*`` and ``ddp.*`` groups of a YAML file."""
    section = load_yaml_section(path, node_name)
    params = WipParameters.from_dict(section.get("wip", {}))
    settings = PlannerSettings.from_dict(section.get("ddp", {}))
    return params, settings
