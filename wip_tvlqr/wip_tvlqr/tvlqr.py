"""Time-varying LQR along a plan (paper section III-C, eqs. 29-36) and a fixed-point LQR.

Along the nominal X0(t), u0(t) the deviation dynamics are linearised, A(t) = df/dX,
B(t) = df/du (eq. 31, ``WipModel.derivatives``).  The differential Riccati equation (eq. 34)

    -S_dot = A^T S + S A - S B R^-1 B^T S + Q,   S(t_f) = Q_f

is integrated backward exactly for A, B held at each sub-interval's midpoint: with the
Hamiltonian H = [[A, -B R^-1 B^T], [-Q, -A^T]] and Phi = expm(-H h),

    S(t) = (Phi_21 + Phi_22 S(t + h)) (Phi_11 + Phi_12 S(t + h))^-1

(the S = Y X^-1 solution of d/dt [X; Y] = H [X; Y]); all the matrix exponentials of a plan are
computed in one batched call.  Gains K(t) = R^-1 B(t)^T S(t) (eq. 35); policy
u = u0 - K (X - X0) (eq. 36).  S(t) is exposed for the region-of-attraction verification.

``BalanceTracker`` runs a plan's policy or station keeping; ``PlanSchedule`` switches it to a new
plan exactly at the plan's start stamp and reports each switch (``Handover``), so a plan made
ahead for the state the robot will be in is taken over there (``docs/goals_and_handover.md``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm, solve_continuous_are
from wip_planner.model import WipModel
from wip_planner.planner import Plan

FloatArray = NDArray[np.float64]

_PLANAR_FROM_3D = (6, 2, 3, 5)


@dataclass(frozen=True)
class TvlqrSettings:
    """TVLQR weights (eq. 32), in 3-D state order [x, psi, theta, x_dot, psi_dot, theta_dot, x0,
    y0] and controls [theta_ddot, tau0]; the planar model takes the x0, theta, x_dot, theta_dot
    entries (x0's weight goes to the planar x).

    Attributes:
        state_weights: diag(Q).
        terminal_weights: diag(Q_f).
        control_weights: diag(R).
        substeps: Riccati sub-intervals per plan interval (A, B at each midpoint).
        u_max: control saturation applied by the policy (None entries: no limit).
        control_period_s: how often the node answers com_state (zero-order hold).
    """

    state_weights: tuple[float, ...] = (0.0, 10.0, 10.0, 10.0, 1.0, 1.0, 30.0, 30.0)
    terminal_weights: tuple[float, ...] = (0.0, 100.0, 100.0, 100.0, 10.0, 10.0, 300.0, 300.0)
    control_weights: tuple[float, ...] = (1.0, 0.01)
    substeps: int = 1
    u_max: tuple[float, ...] = (20.0, 200.0)
    control_period_s: float = 0.1

    def weights_for(self, model: WipModel) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(Q, Q_f, R) as full matrices in the model's order."""
        Q = np.asarray(self.state_weights, dtype=float)
        Qf = np.asarray(self.terminal_weights, dtype=float)
        R = np.asarray(self.control_weights, dtype=float)
        if model.planar:
            idx = list(_PLANAR_FROM_3D)
            Q, Qf, R = Q[idx], Qf[idx], R[:1]
        return np.diag(Q), np.diag(Qf), np.diag(R)

    def u_max_for(self, model: WipModel) -> FloatArray:
        """Saturation in the model's control order."""
        return np.asarray(self.u_max, dtype=float)[: model.nu]

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TvlqrSettings:
        """Build from a dict (YAML); unknown keys raise ``KeyError``."""
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise KeyError(f"unknown TvlqrSettings keys: {sorted(unknown)}")
        out: dict[str, Any] = {}
        for key, value in values.items():
            if isinstance(value, list | tuple):
                out[key] = tuple(float(v) for v in value)
            elif key == "substeps":
                out[key] = int(value)
            else:
                out[key] = float(value)
        return cls(**out)


def riccati_backward(
    A: FloatArray, B: FloatArray, Q: FloatArray, R: FloatArray, Qf: FloatArray, h_s: ArrayLike
) -> FloatArray:
    """Integrate eq. (34) backward over intervals with A[i], B[i] constant on interval i.

    Args:
        A: (M, n, n) state Jacobians, one per interval.
        B: (M, n, m) control Jacobians.
        Q: (n, n) running state weight.
        R: (m, m) control weight.
        Qf: (n, n) terminal condition S(t_f).
        h_s: interval lengths, scalar or (M,).

    Returns:
        S at the M + 1 interval boundaries, shape (M + 1, n, n), S[M] = Qf.
    """
    M, n, _ = A.shape
    h = np.broadcast_to(np.asarray(h_s, dtype=float), (M,))
    G = B @ np.linalg.solve(R, np.swapaxes(B, 1, 2))
    H = np.zeros((M, 2 * n, 2 * n))
    H[:, :n, :n] = A
    H[:, :n, n:] = -G
    H[:, n:, :n] = -Q
    H[:, n:, n:] = -np.swapaxes(A, 1, 2)
    Phi = expm(-H * h[:, None, None])
    S = np.empty((M + 1, n, n))
    S[M] = Qf
    Sk = np.asarray(Qf, dtype=float)
    for i in range(M - 1, -1, -1):
        P = Phi[i]
        Xk = P[:n, :n] + P[:n, n:] @ Sk
        Yk = P[n:, :n] + P[n:, n:] @ Sk
        Sk = np.linalg.solve(Xk.T, Yk.T)
        Sk = 0.5 * (Sk + Sk.T)
        S[i] = Sk
    return S


@dataclass
class TvlqrGains:
    """TVLQR along a plan: S(t) and K(t) at the plan knots (and sub-knots).

    Attributes:
        times_s: (M + 1,) times of S and K.
        S: (M + 1, nx, nx) cost-to-go matrices (eq. 33).
        K: (M + 1, nu, nx) gains (eq. 35).
        X0: (M + 1, nx) nominal states; U0: (M + 1, nu) nominal controls (ZOH values).
        u_max: (nu,) saturation.
        hold: fixed-point LQR at the final state, used beyond t_f (K(t_f) = R^-1 B^T Q_f alone
            need not stabilise).
    """

    times_s: FloatArray
    S: FloatArray
    K: FloatArray
    X0: FloatArray
    U0: FloatArray
    u_max: FloatArray
    hold: FixedPointLqr | None = None

    def index(self, t_s: float) -> int:
        """Index of the knot at or before t (clamped to the plan)."""
        dt = self.times_s[1] - self.times_s[0]
        k = int(np.floor((t_s - self.times_s[0]) / dt + 1e-9))
        return min(max(k, 0), self.times_s.size - 1)

    def S_at(self, t_s: float) -> FloatArray:
        """S(t) linearly interpolated between knots (held beyond t_f)."""
        k = self.index(t_s)
        if k >= self.times_s.size - 1:
            return self.S[-1].copy()
        w = (t_s - self.times_s[k]) / (self.times_s[k + 1] - self.times_s[k])
        w = min(max(w, 0.0), 1.0)
        return (1.0 - w) * self.S[k] + w * self.S[k + 1]

    def nominal(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """(X0(t), u0(t)): X0 linear between knots, u0 held; beyond t_f: final state, u0 = 0."""
        k = self.index(t_s)
        if k >= self.times_s.size - 1:
            return self.X0[-1].copy(), np.zeros(self.U0.shape[1])
        w = (t_s - self.times_s[k]) / (self.times_s[k + 1] - self.times_s[k])
        w = min(max(w, 0.0), 1.0)
        return (1.0 - w) * self.X0[k] + w * self.X0[k + 1], self.U0[k].copy()

    def control(self, t_s: float, X: ArrayLike) -> FloatArray:
        """Policy of eq. (36): u = u0(t) - K(t) (X - X0(t)), saturated at u_max; beyond t_f the
        station-keeping LQR ``hold`` at the final state (if set)."""
        if self.hold is not None and t_s > self.times_s[-1]:
            return self.hold.control(X)
        X0, u0 = self.nominal(t_s)
        K = self.K[self.index(t_s)]
        u = u0 - K @ (np.asarray(X, dtype=float) - X0)
        return np.clip(u, -self.u_max, self.u_max)


def tvlqr_along_plan(
    model: WipModel, plan: Plan, settings: TvlqrSettings | None = None
) -> TvlqrGains:
    """Linearise along ``plan`` (eq. 31), integrate eq. (34), return S(t), K(t) (eq. 35).

    With ``substeps`` = s each plan interval is split in s pieces; S, K are returned at all
    N s + 1 sub-knots.
    """
    settings = settings or TvlqrSettings()
    Q, Qf, R = settings.weights_for(model)
    s = max(int(settings.substeps), 1)
    X, U = plan.X, plan.U
    N = U.shape[0]
    h = plan.dt_s / s
    frac = (np.arange(N * s) % s + 0.5) / s
    k_of = np.arange(N * s) // s
    X_mid = X[k_of] + frac[:, None] * (X[k_of + 1] - X[k_of])
    U_mid = U[k_of]
    A, B = model.derivatives(X_mid, U_mid)
    S = riccati_backward(A, B, Q, R, Qf, h)
    fr_knot = (np.arange(N * s + 1) % s) / s
    k_knot = np.minimum(np.arange(N * s + 1) // s, N)
    k_next = np.minimum(k_knot + 1, N)
    X_knot = X[k_knot] + fr_knot[:, None] * (X[k_next] - X[k_knot])
    U_knot = np.vstack([U, U[-1:]])[k_knot]
    _, B_knot = model.derivatives(X_knot, U_knot)
    K = np.linalg.solve(R, np.swapaxes(B_knot, 1, 2) @ S)
    u_max = settings.u_max_for(model)
    hold = station_keeping_lqr(model, Q, R, u_max)
    hold.X_eq = hold_point(model, X[-1])
    return TvlqrGains(
        times_s=plan.times_s[0] + np.arange(N * s + 1) * h,
        S=S,
        K=K,
        X0=X_knot,
        U0=U_knot,
        u_max=u_max,
        hold=hold,
    )


@dataclass
class FixedPointLqr:
    """Infinite-horizon LQR at a fixed point: u = u_eq - K (X - X_eq) (station keeping).

    Attributes:
        K: (nu, nx) gain (zero columns for the states left out); S: (nx, nx) CARE solution
        (zero rows/columns for the states left out); X_eq, u_eq: the fixed point.
    """

    K: FloatArray
    S: FloatArray
    X_eq: FloatArray
    u_eq: FloatArray
    u_max: FloatArray

    def control(self, X: ArrayLike) -> FloatArray:
        """u = u_eq - K (X - X_eq), saturated."""
        u = self.u_eq - self.K @ (np.asarray(X, dtype=float) - self.X_eq)
        return np.clip(u, -self.u_max, self.u_max)


def lqr_fixed_point(
    model: WipModel,
    X_eq: ArrayLike,
    u_eq: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    states: ArrayLike | None = None,
    u_max: ArrayLike | None = None,
) -> FixedPointLqr:
    """Continuous LQR at (X_eq, u_eq) by ``scipy.linalg.solve_continuous_are``.

    Args:
        model: simplified model.
        X_eq: fixed-point state (f(X_eq, u_eq) must vanish in the kept rows).
        u_eq: fixed-point control.
        Q: (nx, nx) or diag (nx,).
        R: (nu, nu) or diag (nu,).
        states: indices kept in the LQR (default: planar all; 3-D [x, psi, theta, x_dot,
            psi_dot, theta_dot], because x0, y0 duplicate x and are uncontrollable at rest).
        u_max: saturation (default: none).
    """
    X_eq = np.asarray(X_eq, dtype=float)
    u_eq = np.asarray(u_eq, dtype=float)
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    Q = np.diag(Q) if Q.ndim == 1 else Q
    R = np.diag(R) if R.ndim == 1 else R
    if states is None:
        keep = np.arange(model.nx) if model.planar else np.arange(6)
    else:
        keep = np.asarray(states, dtype=int)
    A, B = model.derivatives(X_eq, u_eq)
    Ar, Br, Qr = A[np.ix_(keep, keep)], B[keep], Q[np.ix_(keep, keep)]
    Sr = solve_continuous_are(Ar, Br, Qr, R)
    K = np.zeros((model.nu, model.nx))
    K[:, keep] = np.linalg.solve(R, Br.T @ Sr)
    S = np.zeros((model.nx, model.nx))
    S[np.ix_(keep, keep)] = Sr
    umax = np.full(model.nu, np.inf) if u_max is None else np.asarray(u_max, dtype=float)
    return FixedPointLqr(K=K, S=S, X_eq=X_eq, u_eq=u_eq, u_max=umax)


def station_keeping_lqr(
    model: WipModel, Q: FloatArray, R: FloatArray, u_max: ArrayLike
) -> FixedPointLqr:
    """Fixed-point LQR at rest (upright) with the TVLQR weights; in 3-D the heading distance x
    takes the x0 weight (x0, y0 are left out of the fixed-point LQR).  Its gain does not depend
    on the position or heading held; set ``X_eq`` (``hold_point``) to choose them.  The CARE
    solution is cached per (parameters, weights, limits): scipy's CARE costs ~10 ms."""
    Q = np.asarray(Q, dtype=float)
    R = np.asarray(R, dtype=float)
    u_max = np.asarray(u_max, dtype=float)
    key = (model.params, model.planar, Q.tobytes(), R.tobytes(), u_max.tobytes())
    cached = _STATION_KEEPING_CACHE.get(key)
    if cached is None:
        Qh = np.array(Q, dtype=float)
        if not model.planar:
            Qh[0, 0] = max(Qh[0, 0], Qh[6, 6])
        cached = lqr_fixed_point(model, np.zeros(model.nx), np.zeros(model.nu), Qh, R, u_max=u_max)
        _STATION_KEEPING_CACHE[key] = cached
    return replace(cached, X_eq=cached.X_eq.copy())


_STATION_KEEPING_CACHE: dict[tuple, FixedPointLqr] = {}


def hold_point(model: WipModel, X: ArrayLike) -> FloatArray:
    """X's position (x, and psi, x0, y0 in 3-D), upright and at rest."""
    X = np.asarray(X, dtype=float)
    hold = np.zeros(model.nx)
    for name in ["x"] if model.planar else ["x", "psi", "x0", "y0"]:
        hold[model.index(name)] = X[model.index(name)]
    return hold


class BalanceTracker:
    """What the balance-command nodes run: a plan policy while the plan lasts, station keeping
    otherwise.

    Before any plan: the fixed-point LQR holds the first state seen (its position, upright, at
    rest).  With a plan: ``policy(t, X)`` (TVLQR eq. 36 or the MPC) for 0 <= t <= t_f, then
    the LQR holds the plan's final state.  The hold LQR uses the given Q, R; in 3-D the heading
    distance x takes the x0 weight (x0, y0 are left out of the fixed-point LQR, see
    ``lqr_fixed_point``).

    Args:
        model: simplified model.
        Q: (nx, nx) state weight; R: (nu, nu) control weight (e.g. ``TvlqrSettings.weights_for``).
        u_max: saturation (nu,).
    """

    def __init__(self, model: WipModel, Q: FloatArray, R: FloatArray, u_max: ArrayLike) -> None:
        self.model = model
        self._lqr = station_keeping_lqr(model, Q, R, u_max)
        self._hold: FloatArray | None = None
        self._policy: Callable[[float, FloatArray], FloatArray] | None = None
        self._t_final_s = 0.0

    @property
    def has_plan(self) -> bool:
        """True once a plan policy is set."""
        return self._policy is not None

    @property
    def hold_point(self) -> FloatArray | None:
        """The state station keeping holds (None before the first state or plan)."""
        return None if self._hold is None else self._hold.copy()

    def hold_at(self, X: ArrayLike) -> None:
        """Station keeping at X's position and heading (upright, at rest)."""
        self._hold = hold_point(self.model, X)

    def set_policy(
        self,
        policy: Callable[[float, FloatArray], FloatArray],
        t_final_s: float,
        X_final: ArrayLike,
    ) -> None:
        """Track ``policy`` until ``t_final_s`` (plan time), then hold ``X_final``."""
        self._policy = policy
        self._t_final_s = float(t_final_s)
        self.hold_at(X_final)

    def control(self, t_plan_s: float, X: ArrayLike) -> tuple[FloatArray, str]:
        """(u, mode) with mode ``"track"`` or ``"hold"``; t_plan_s is time since the plan start."""
        X = np.asarray(X, dtype=float)
        if self._policy is not None and 0.0 <= t_plan_s <= self._t_final_s:
            return np.asarray(self._policy(t_plan_s, X), dtype=float), "track"
        if self._hold is None:
            self.hold_at(X)
        assert self._hold is not None
        lqr = self._lqr
        return np.clip(-lqr.K @ (X - self._hold), -lqr.u_max, lqr.u_max), "hold"


Policy = Callable[[float, FloatArray], FloatArray]


@dataclass(frozen=True)
class Handover:
    """One switch of a :class:`PlanSchedule` to a new plan.

    Attributes:
        stamp_ns: the state answered first along the new plan [ns].
        plan_stamp_ns: the new plan's start stamp (its t = 0) [ns].
        u_before: what the previous policy (plan or station keeping) commands for that state.
        u_after: what the new plan's policy commands for it.
        reference_jump: the new plan's nominal state minus the previous reference (plan nominal
            or station-keeping point) at ``stamp_ns``.
    """

    stamp_ns: int
    plan_stamp_ns: int
    u_before: FloatArray
    u_after: FloatArray
    reference_jump: FloatArray

    @property
    def late_s(self) -> float:
        """How long after the plan's start the switch happened [s] (0: exactly at it)."""
        return (self.stamp_ns - self.plan_stamp_ns) * 1e-9

    @property
    def command_jump(self) -> FloatArray:
        """u_after - u_before: the step the switch adds to the command."""
        return self.u_after - self.u_before


class PlanSchedule:
    """A :class:`BalanceTracker`, the plan it follows and the next plan, switched in at its start.

    A plan is offered with its start stamp (its t = 0, integer ns); the tracker keeps following
    the current plan (or station keeping) until the first state stamped at or after that start,
    then follows the new one, so in lockstep the switch happens exactly at the plan's start, from
    the state it was planned from.  A plan offered after its start has passed is switched in at
    the next state (late; :attr:`Handover.late_s`).  Each switch is reported as a
    :class:`Handover`: the command and reference steps it causes.
    """

    def __init__(self, tracker: BalanceTracker) -> None:
        """Schedule plans for ``tracker``."""
        self.tracker = tracker
        self.plan: Plan | None = None
        """The plan followed now (None: station keeping before any plan)."""
        self.stamp_ns = 0
        """Start stamp of :attr:`plan` [ns]."""
        self._next: tuple[Plan, int, Policy] | None = None

    @property
    def next_stamp_ns(self) -> int | None:
        """Start stamp of the plan waiting for its start (None: none)."""
        return None if self._next is None else self._next[1]

    def offer(self, plan: Plan, stamp_ns: int, policy: Policy) -> None:
        """Follow ``policy`` along ``plan`` from ``stamp_ns`` on (replaces a plan offered before
        whose start has not come)."""
        self._next = (plan, int(stamp_ns), policy)

    def t_plan_s(self, stamp_ns: int) -> float:
        """Time since the current plan's start [s]."""
        return (stamp_ns - self.stamp_ns) * 1e-9

    def reference(self, stamp_ns: int) -> FloatArray | None:
        """The state followed at ``stamp_ns``: the plan's nominal within it, else the
        station-keeping point (None before the first state)."""
        t = self.t_plan_s(stamp_ns)
        if self.plan is not None and 0.0 <= t <= float(self.plan.times_s[-1]):
            return self.plan.sample(t)[0]
        return self.tracker.hold_point

    def control(
        self, stamp_ns: int, X: ArrayLike
    ) -> tuple[FloatArray, str, float, Handover | None]:
        """``(u, mode, t_plan_s, handover)`` for the state ``X`` stamped ``stamp_ns``; the
        handover is not None when this state switched to a new plan."""
        X = np.asarray(X, dtype=float)
        handover = None
        if self._next is not None and stamp_ns >= self._next[1]:
            plan, start_ns, policy = self._next
            self._next = None
            u_before, _ = self.tracker.control(self.t_plan_s(stamp_ns), X)
            ref_before = self.reference(stamp_ns)
            self.tracker.set_policy(policy, float(plan.times_s[-1]), plan.X[-1])
            self.plan, self.stamp_ns = plan, start_ns
            ref_after = self.reference(stamp_ns)
            jump = (
                ref_after - ref_before
                if ref_after is not None and ref_before is not None
                else np.zeros_like(X)
            )
            handover = Handover(stamp_ns, start_ns, u_before, u_before, jump)
        t_plan = self.t_plan_s(stamp_ns)
        u, mode = self.tracker.control(t_plan, X)
        if handover is not None:
            handover = replace(handover, u_after=u.copy())
        return u, mode, t_plan, handover
