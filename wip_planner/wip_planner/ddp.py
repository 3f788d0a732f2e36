"""Box-constrained DDP (iLQR, Gauss-Newton dynamics) used to solve eq. (6) and by the MPC of [8].

Backward pass: Q-function expansion with Levenberg-Marquardt regularisation of Q_uu; box limits
lo <= u <= hi handled as in Tassa et al. 2014 (box-DDP): the feed-forward step solves the box QP
min 0.5 du^T Q_uu du + Q_u^T du, and the feedback rows of clamped controls are zero.  Forward
pass: closed-loop rollout u = clip(u_bar + alpha k + K (z - z_bar)) with a backtracking line
search on the actual vs. expected cost reduction.  The second-order dynamics terms are dropped
(iLQR); with the quadratic costs used here this converges in few iterations and keeps the
backward pass to a handful of small matrix products per knot.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class PlanningError(RuntimeError):
    """The planner could not produce a valid plan; ``log`` holds the iteration log."""

    def __init__(self, message: str, log: list[dict[str, float]] | None = None) -> None:
        super().__init__(message)
        self.log = log or []


class NotConverged(PlanningError):  # noqa: N818 (name fixed by the interface contract)
    """DDP hit its iteration limit or could not make progress before meeting its tolerance."""


class Abandoned(PlanningError):  # noqa: N818 (what happened, not an error kind)
    """The caller's ``stop`` asked to end the solve (e.g. its goal was superseded)."""


class DiscreteDynamics(Protocol):
    """What the solver needs from a discrete model."""

    nx: int
    nu: int

    def step(self, x: list[float], u: list[float]) -> list[float]:
        """x_{k+1} on plain floats."""

    def derivatives(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Batched (F_x, F_u)."""


class StageCost(Protocol):
    """What the solver needs from a cost."""

    def total(self, Z: FloatArray, U: FloatArray) -> float:
        """Total cost of a trajectory."""

    def running_derivatives(
        self, Z: FloatArray, U: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Batched (l_z, l_u, l_zz, l_uu, l_uz)."""

    def terminal_derivatives(
        self, z_final: FloatArray, n_knots: int
    ) -> tuple[FloatArray, FloatArray]:
        """(V_z, V_zz) at the final state."""


@dataclass(frozen=True)
class DdpOptions:
    """Solver options.

    Attributes:
        max_iterations: iteration limit ([8]: 50).
        tolerance: converged when an accepted step lowers the cost by less than
            ``tolerance * cost`` (relative) or the expected reduction is below it.
        mu_init, mu_min, mu_max, mu_factor: Levenberg-Marquardt regularisation schedule.
        alphas: line-search step sizes, largest first.
        armijo: minimum ratio actual / expected reduction to accept a step.
    """

    max_iterations: int = 50
    tolerance: float = 1e-5
    mu_init: float = 1e-6
    mu_min: float = 1e-9
    mu_max: float = 1e8
    mu_factor: float = 10.0
    alphas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1, 0.03, 0.01)
    armijo: float = 1e-4


@dataclass
class DdpResult:
    """Solution: states Z (N + 1, nz), controls U (N, nu), feedback gains K (N, nu, nz) with
    u = U[k] + K[k] (z - Z[k]), feed-forward k (N, nu), total cost, iterations, log, time."""

    Z: FloatArray
    U: FloatArray
    K: FloatArray
    k: FloatArray
    cost: float
    iterations: int
    converged: bool
    log: list[dict[str, float]] = field(default_factory=list)
    solve_time_s: float = 0.0


def box_qp(
    H: FloatArray, g: FloatArray, lo: FloatArray, hi: FloatArray, x0: FloatArray
) -> tuple[FloatArray, NDArray[np.bool_]]:
    """min 0.5 x^T H x + g^T x s.t. lo <= x <= hi by projected Newton (Tassa 2014, alg. 3).

    Returns the minimiser and the mask of the free (not clamped) coordinates.
    """
    n = g.shape[0]
    if n == 1:
        x = np.clip(-g / H[0, 0], lo, hi)
        free = np.array([lo[0] < x[0] < hi[0]])
        return x, free
    x = np.clip(x0, lo, hi)
    free = np.ones(n, dtype=bool)
    for _ in range(50):
        grad = g + H @ x
        clamped = ((x <= lo) & (grad > 0.0)) | ((x >= hi) & (grad < 0.0))
        free = ~clamped
        if not free.any():
            break
        Hf = H[np.ix_(free, free)]
        step = np.zeros(n)
        step[free] = -np.linalg.solve(Hf, grad[free])
        if np.max(np.abs(step)) < 1e-12:
            break
        value = 0.5 * x @ H @ x + g @ x
        alpha = 1.0
        while alpha > 1e-8:
            cand = np.clip(x + alpha * step, lo, hi)
            if 0.5 * cand @ H @ cand + g @ cand <= value + 1e-12:
                break
            alpha *= 0.5
        if np.max(np.abs(cand - x)) < 1e-12:
            x = cand
            break
        x = cand
    grad = g + H @ x
    free = ~(((x <= lo) & (grad > 0.0)) | ((x >= hi) & (grad < 0.0)))
    return x, free


class BoxDdp:
    """Box-DDP solver over a discrete model and a cost.

    Args:
        dynamics: discrete model (``step`` on floats, batched ``derivatives``).
        cost: stage/terminal cost (batched derivatives).
        u_min, u_max: box limits, shape (nu,).
        options: solver options.
    """

    def __init__(
        self,
        dynamics: DiscreteDynamics,
        cost: StageCost,
        u_min: ArrayLike,
        u_max: ArrayLike,
        options: DdpOptions | None = None,
    ) -> None:
        self.dynamics = dynamics
        self.cost = cost
        self.u_min = np.asarray(u_min, dtype=float)
        self.u_max = np.asarray(u_max, dtype=float)
        self.options = options or DdpOptions()

    # ------------------------------------------------------------------ passes
    def _backward(
        self, Z: FloatArray, U: FloatArray, mu: float
    ) -> tuple[FloatArray, FloatArray, float, float] | None:
        """Riccati-like sweep on the stacked Q-function [[Q_zz, Q_zu], [Q_uz, Q_uu]].

        With F = [F_z F_u] and l = [l_z; l_u]: [Q_z; Q_u] = l + F^T V_z and
        Q = L + F^T V_zz F, one product pair per knot (keeps numpy call overhead low).
        Returns None when Q_uu + mu I is not positive definite.
        """
        N, m = U.shape
        nz = Z.shape[1]
        Fz, Fu = self.dynamics.derivatives(Z[:N], U)
        lz, lu, lzz, luu, luz = self.cost.running_derivatives(Z, U)
        F = np.concatenate([Fz, Fu], axis=2)
        FT = np.ascontiguousarray(np.swapaxes(F, 1, 2))
        lq = np.concatenate([lz, lu], axis=1)
        L = np.zeros((N, nz + m, nz + m))
        L[:, :nz, :nz] = lzz
        L[:, nz:, nz:] = luu
        L[:, nz:, :nz] = luz
        L[:, :nz, nz:] = np.swapaxes(luz, 1, 2)
        Vx, Vxx = self.cost.terminal_derivatives(Z[N], N)
        K = np.zeros((N, m, nz))
        kff = np.zeros((N, m))
        dv1 = 0.0
        dv2 = 0.0
        reg = mu * np.eye(m)
        lo_all = (self.u_min - U).tolist()
        hi_all = (self.u_max - U).tolist()
        for t in range(N - 1, -1, -1):
            FtV = FT[t] @ Vxx
            QQ = L[t] + FtV @ F[t]
            q = lq[t] + FT[t] @ Vx
            Qx = q[:nz]
            Qxx = QQ[:nz, :nz]
            Qux = QQ[nz:, :nz]
            if m == 1:
                quu = QQ[nz, nz]
                h = quu + mu
                if h <= 0.0:
                    return None
                qu = q[nz]
                kk = -qu / h
                lo, hi = lo_all[t][0], hi_all[t][0]
                if lo < kk < hi:
                    Kt = Qux * (-1.0 / h)
                    K[t] = Kt
                    Vx = Qx + Kt[0] * (quu * kk + qu) + Qux[0] * kk
                    Vxx = Qxx + ((quu - 2.0 * h) / (h * h)) * (Qux.T @ Qux)
                else:
                    kk = min(max(kk, lo), hi)
                    Vx = Qx + Qux[0] * kk
                    Vxx = Qxx
                kff[t, 0] = kk
                dv1 += kk * qu
                dv2 += 0.5 * kk * kk * quu
                continue
            Quu = QQ[nz:, nz:]
            Qu = q[nz:]
            Quu_r = Quu + reg
            if np.linalg.eigvalsh(Quu_r)[0] <= 0.0:
                return None
            sol = np.linalg.solve(Quu_r, np.column_stack([Qu, Qux]))
            k_t = -sol[:, 0]
            lo, hi = np.asarray(lo_all[t]), np.asarray(hi_all[t])
            if np.all((k_t > lo) & (k_t < hi)):
                K_t = -sol[:, 1:]
            else:
                k_t, free = box_qp(Quu_r, Qu, lo, hi, np.clip(k_t, lo, hi))
                K_t = np.zeros((m, nz))
                if free.any():
                    K_t[free] = -np.linalg.solve(Quu_r[np.ix_(free, free)], Qux[free])
            K[t] = K_t
            kff[t] = k_t
            dv1 += float(k_t @ Qu)
            dv2 += float(0.5 * k_t @ Quu @ k_t)
            KtQuu = K_t.T @ Quu
            Vx = Qx + KtQuu @ k_t + K_t.T @ Qu + Qux.T @ k_t
            Vxx = Qxx + KtQuu @ K_t + K_t.T @ Qux + Qux.T @ K_t
            Vxx = 0.5 * (Vxx + Vxx.T)
        return K, kff, dv1, dv2

    def _forward(
        self, Z: FloatArray, U: FloatArray, K: FloatArray, kff: FloatArray, alpha: float
    ) -> tuple[FloatArray, FloatArray]:
        N, m = U.shape
        lo = self.u_min.tolist()
        hi = self.u_max.tolist()
        Zl = Z.tolist()
        Ul = (U + alpha * kff).tolist()
        Kl = K.tolist()
        z = Zl[0]
        zs = [z]
        us: list[list[float]] = []
        step = self.dynamics.step
        if m == 1:
            lo0, hi0 = lo[0], hi[0]
            for t in range(N):
                ui = Ul[t][0]
                for kij, a, b in zip(Kl[t][0], z, Zl[t], strict=True):
                    ui += kij * (a - b)
                u = [lo0 if ui < lo0 else (hi0 if ui > hi0 else ui)]
                try:
                    z = step(z, u)
                except (OverflowError, ValueError, ZeroDivisionError):
                    return np.full((N + 1, len(z)), np.inf), np.array(us + [u] * (N - t))
                zs.append(z)
                us.append(u)
            return np.array(zs), np.array(us)
        for t in range(N):
            dz = [a - b for a, b in zip(z, Zl[t], strict=True)]
            u = []
            for i in range(m):
                ui = Ul[t][i] + sum(kij * dzj for kij, dzj in zip(Kl[t][i], dz, strict=True))
                u.append(min(max(ui, lo[i]), hi[i]))
            try:
                z = step(z, u)
            except (OverflowError, ValueError, ZeroDivisionError):
                return np.full((N + 1, len(z)), np.inf), np.array(us + [u] * (N - t))
            zs.append(z)
            us.append(u)
        return np.array(zs), np.array(us)

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        z0: ArrayLike,
        U_init: ArrayLike,
        raise_on_failure: bool = True,
        stop: Callable[[], bool] | None = None,
    ) -> DdpResult:
        """Run DDP from z0 with the initial control guess U_init (N, nu).

        ``stop`` is asked before every iteration; True ends the solve.

        Raises:
            NotConverged: if the tolerance is not met within ``max_iterations`` (or no progress
                is possible) and ``raise_on_failure``; the exception carries the log.
            Abandoned: ``stop`` returned True.
            PlanningError: on a non-finite initial rollout.
        """
        t_start = time.perf_counter()
        opt = self.options
        U = np.clip(np.asarray(U_init, dtype=float), self.u_min, self.u_max)
        N, m = U.shape
        Z = self._rollout_open(np.asarray(z0, dtype=float), U)
        cost = self.cost.total(Z, U)
        if not np.isfinite(cost):
            raise PlanningError(f"initial rollout is not finite (cost {cost})")
        mu = opt.mu_init
        log: list[dict[str, float]] = []
        converged = False
        K = np.zeros((N, m, Z.shape[1]))
        kff = np.zeros((N, m))
        it = 0
        for it in range(1, opt.max_iterations + 1):
            if stop is not None and stop():
                raise Abandoned(f"solve stopped before iteration {it}", log)
            back = None
            while back is None:
                back = self._backward(Z, U, mu)
                if back is None:
                    mu = max(mu * opt.mu_factor, opt.mu_min)
                    if mu > opt.mu_max:
                        break
            if back is None:
                log.append({"iteration": it, "cost": cost, "mu": mu, "alpha": 0.0})
                break
            K, kff, dv1, dv2 = back
            expected_full = -(dv1 + dv2)
            if expected_full < opt.tolerance * max(abs(cost), 1e-12):
                converged = True
                log.append(
                    {
                        "iteration": it,
                        "cost": cost,
                        "mu": mu,
                        "alpha": 0.0,
                        "expected": expected_full,
                    }
                )
                break
            accepted = False
            for alpha in opt.alphas:
                Zn, Un = self._forward(Z, U, K, kff, alpha)
                cn = self.cost.total(Zn, Un)
                expected = -(alpha * dv1 + alpha * alpha * dv2)
                if np.isfinite(cn) and (cost - cn) > opt.armijo * expected and cn < cost:
                    accepted = True
                    break
            if accepted:
                rel = (cost - cn) / max(abs(cost), 1e-12)
                log.append(
                    {
                        "iteration": it,
                        "cost": cn,
                        "mu": mu,
                        "alpha": alpha,
                        "expected": expected,
                        "reduction": cost - cn,
                    }
                )
                Z, U, cost = Zn, Un, cn
                mu = max(mu / opt.mu_factor, opt.mu_min)
                if rel < opt.tolerance:
                    converged = True
                    break
            else:
                log.append({"iteration": it, "cost": cost, "mu": mu, "alpha": 0.0})
                mu = max(mu * opt.mu_factor, opt.mu_min)
                if mu > opt.mu_max:
                    break
        result = DdpResult(
            Z=Z,
            U=U,
            K=K,
            k=kff,
            cost=float(cost),
            iterations=it,
            converged=converged,
            log=log,
            solve_time_s=time.perf_counter() - t_start,
        )
        if not converged and raise_on_failure:
            raise NotConverged(
                f"DDP did not converge in {it} iterations (cost {cost:.6g}, mu {mu:.3g})", log
            )
        return result

    def _rollout_open(self, z0: FloatArray, U: FloatArray) -> FloatArray:
        zs = [z0.tolist()]
        for u in U.tolist():
            zs.append(self.dynamics.step(zs[-1], u))
        return np.array(zs)
