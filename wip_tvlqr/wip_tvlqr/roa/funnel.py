"""Funnel along a plan (LQR-trees): rho(t) piecewise linear between knots, certified backwards
from the goal ROA (eqs. 37-39 at every knot)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from wip_tvlqr.roa.fixed_point import GoalRoa
from wip_tvlqr.roa.lyapunov import (
    basis_degree,
    closed_loop_vdot,
    saturation_rho,
    symmetric_part,
    whiten,
)
from wip_tvlqr.roa.options import RoaOptions
from wip_tvlqr.roa.taylor import TaylorModel, restrict_polynomial
from wip_tvlqr.sos import MonomialBasis, SdpProblem, monomials

FloatArray = NDArray[np.float64]


@dataclass
class Funnel:
    """Certified funnel {Xbar^T Sbar(t) Xbar <= rho(t)} along a plan (eq. 37, LQR-trees).

    ``rho`` is piecewise linear between knots; ``S_bar`` is interpolated linearly (the same
    interpolation the live monitor should use).

    Attributes:
        t: knot times (M,).
        X0: nominal states (M, n).
        u0: nominal inputs (M, m).
        K: gains (M, m, n).
        S_bar: normalised Riccati solutions (M, n, n), ``S = scale * S_bar``.
        scale: normalisation constant.
        rho: certified levels (M,).
        rho_saturation: input-limit levels (M,) (inf without limits).
        limited_by: per knot, ``"sos"``, ``"saturation"`` or ``"terminal"``.
        solve_time_s: wall time of the certification.
        n_sdp: number of SDP solves.
        states: certified states (None: all); ``S_bar`` is over these, ``X0`` and ``K`` are
            full.
    """

    t: FloatArray
    X0: FloatArray
    u0: FloatArray
    K: FloatArray
    S_bar: FloatArray
    scale: float
    rho: FloatArray
    rho_saturation: FloatArray
    limited_by: list[str]
    solve_time_s: float = 0.0
    n_sdp: int = 0
    states: tuple[int, ...] | None = None

    def _interp(self, t: float) -> tuple[FloatArray, FloatArray, float]:
        t = float(np.clip(t, self.t[0], self.t[-1]))
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2))
        w = (t - self.t[k]) / (self.t[k + 1] - self.t[k])
        X0 = (1 - w) * self.X0[k] + w * self.X0[k + 1]
        S = (1 - w) * self.S_bar[k] + w * self.S_bar[k + 1]
        rho = (1 - w) * self.rho[k] + w * self.rho[k + 1]
        return X0, S, float(rho)

    def value(self, X: ArrayLike, t: float) -> FloatArray:
        """V~(X, t) = (X - X0(t))^T Sbar(t) (X - X0(t)), batched over rows of X."""
        X0, S, _ = self._interp(t)
        D = np.atleast_2d(np.asarray(X, float)) - X0
        if self.states is not None:
            D = D[:, list(self.states)]
        return np.einsum("ni,ij,nj->n", D, S, D)

    def rho_at(self, t: float) -> float:
        """rho(t), piecewise linear."""
        return self._interp(t)[2]

    def margin(self, X: ArrayLike, t: float) -> FloatArray:
        """V~(X, t) / rho(t): < 1 inside the certified funnel (the live-monitor quantity)."""
        return self.value(X, t) / self.rho_at(t)

    def to_npz(self, path: str | Path) -> None:
        """Write the funnel to an ``.npz`` file."""
        np.savez(
            path,
            t=self.t,
            X0=self.X0,
            u0=self.u0,
            K=self.K,
            S_bar=self.S_bar,
            scale=self.scale,
            rho=self.rho,
            rho_saturation=self.rho_saturation,
            limited_by=np.array(self.limited_by),
            solve_time_s=self.solve_time_s,
            n_sdp=self.n_sdp,
            states=np.array(self.states if self.states is not None else [], dtype=int),
        )

    @classmethod
    def from_npz(cls, path: str | Path) -> Funnel:
        """Read a funnel written by :meth:`to_npz`."""
        d = np.load(path, allow_pickle=False)
        return cls(
            t=d["t"],
            X0=d["X0"],
            u0=d["u0"],
            K=d["K"],
            S_bar=d["S_bar"],
            scale=float(d["scale"]),
            rho=d["rho"],
            rho_saturation=d["rho_saturation"],
            limited_by=[str(s) for s in d["limited_by"]],
            solve_time_s=float(d["solve_time_s"]),
            n_sdp=int(d["n_sdp"]),
            states=tuple(int(i) for i in d["states"]) if d["states"].size else None,
        )


class _KnotSos:
    """Knot problem: rho_dot - Vdot - g V + L (V - rho) = m^T G m with L free (LQR-trees)."""

    def __init__(
        self, S_bar: np.ndarray, S_bar_dot: np.ndarray, fhat: np.ndarray, opts: RoaOptions
    ):
        n = S_bar.shape[0]
        S_bar, fhat, S_bar_dot, _ = whiten(S_bar, fhat, S_bar_dot)
        d_f = basis_degree(n, fhat.shape[1])
        dl = opts.multiplier_degree
        deg = max(d_f + 1, dl + 2)
        deg += deg % 2
        self.basis, self.V, self.Vdot = closed_loop_vdot(S_bar, fhat, S_bar_dot, out_degree=deg)
        self.lb = MonomialBasis(n, dl)
        self.p_monos = monomials(n, deg // 2, 0)
        self.Gp = self.basis.gram_map(self.p_monos)
        self.LV = self.basis.mul_matrix(self.V, self.lb)
        self.L1 = self.basis.mul_matrix(self.basis.constant(1.0), self.lb)
        self.one = self.basis.constant(1.0)
        self.opts = opts
        self.n_sdp = 0

    def max_slack(self, rho: float, rho_dot: float) -> float:
        prob = SdpProblem()
        gp = prob.add_psd(len(self.p_monos))
        lc = prob.add_free(self.lb.size)
        g = prob.add_free(1)
        A = np.hstack([self.Gp, self.V[:, None], -(self.LV - rho * self.L1)])
        b = rho_dot * self.one - self.Vdot
        prob.add_eq(A, np.concatenate([gp, g, lc]), b)
        prob.add_upper(int(g[0]), 1e3)
        prob.set_objective({int(g[0]): -1.0})
        res = prob.solve()
        self.n_sdp += 1
        if not res.ok:
            return -math.inf
        return float(res.z[g[0]])

    def feasible(self, rho: float, rho_next: float, h: float) -> bool:
        return self.max_slack(rho, (rho_next - rho) / h) >= self.opts.eps


def _largest_level(
    slack: Callable[[float], float],
    guess: float,
    cap: float,
    rel_tol: float,
    max_evals: int = 40,
) -> float:
    """Largest rho <= cap with ``slack(rho) >= 0`` (to ``rel_tol``), for a decreasing slack.

    ``slack`` is ``gamma*(rho) - eps`` of a knot SDP (``-inf`` when the solver fails; a failed
    point is retried once at a 1e-7 perturbed rho).  Safeguarded regula falsi: secant steps
    from a bracket, nudged across the root so that both ends converge, bisection when the
    secant is not available.  The returned rho always has a solved SDP with ``slack >= 0``.
    """
    evals = 0

    def ev(r: float) -> float:
        nonlocal evals
        evals += 1
        v = slack(r)
        if not math.isfinite(v):
            evals += 1
            v = slack(r * (1.0 + 1e-7))
        return v if math.isfinite(v) else -math.inf

    lo = min(guess, cap)
    glo = ev(lo)
    hi, ghi = math.inf, -math.inf
    while glo < 0.0:  # walk down to a feasible level
        hi, ghi = lo, glo
        lo *= 0.5
        if lo < 1e-12 * guess or evals >= max_evals:
            return 0.0
        glo = ev(lo)
    if not math.isfinite(hi):  # walk up to an infeasible level (or the cap)
        step = 0.02
        while True:
            if lo >= cap:
                return cap
            trial = min(lo * (1.0 + step), cap)
            gt = ev(trial)
            if gt >= 0.0:
                # secant extrapolation of the root from (lo, glo), (trial, gt)
                if glo > gt:
                    est = trial + (trial - lo) * gt / (glo - gt)
                    step = max(min(est / trial - 1.0 + 0.5 * rel_tol, 4.0 * step + 0.5), 1e-3)
                else:
                    step *= 4.0
                lo, glo = trial, gt
                if evals >= max_evals:
                    return lo
            else:
                hi, ghi = trial, gt
                break
    side = 0
    while hi - lo > rel_tol * lo and evals < max_evals:
        w = hi - lo
        if math.isfinite(ghi) and glo > ghi:
            x = lo + w * glo / (glo - ghi)
            if side > 0:  # last two moves raised lo: aim just past the root
                x += 0.5 * rel_tol * lo
            elif side < 0:
                x -= 0.5 * rel_tol * lo
            x = min(max(x, lo + 0.01 * w), hi - 0.01 * w)
        else:
            x = lo + 0.5 * w
        gx = ev(x)
        if gx >= 0.0:
            lo, glo = x, gx
            side = side + 1 if side > 0 else 1
        else:
            hi, ghi = x, gx
            side = side - 1 if side < 0 else -1
    return lo


def terminal_rho(
    goal: GoalRoa,
    S_bar_final: ArrayLike,
    x_final: ArrayLike,
    final_states: Sequence[int] | None = None,
) -> float:
    """Largest r with {Xbar^T S_bar_final Xbar <= r} (centred at x_final) inside the goal ROA.

    Uses ``sqrt((y+d)^T Sg (y+d)) <= sqrt(y^T Sg y) + sqrt(d^T Sg d)`` for the centre offset
    ``d = x_final - x_goal`` (sound, exact when d = 0).  When the goal certifies fewer states
    (``goal.states``) than the final slice (``final_states``, default all of ``x_final``), the
    slice is projected onto them: its shadow is the ellipsoid ``inv(inv(Sf)[pos, pos])``.

    Args:
        goal: goal certificate.
        S_bar_final: final slice matrix over ``final_states``.
        x_final: final nominal state (full model state).
        final_states: indices of the slice's coordinates in the full state.
    """
    Sf = np.asarray(S_bar_final, float)
    x_final = np.asarray(x_final, float).ravel()
    F = list(range(x_final.size)) if final_states is None else [int(i) for i in final_states]
    G = list(goal.states) if goal.states is not None else list(range(goal.x_goal.size))
    if goal.states is None and goal.x_goal.size != x_final.size:
        raise ValueError("goal certificate and final slice have different dimensions")
    if not set(G) <= set(F):
        raise ValueError(f"goal states {G} are not all in the final slice states {F}")
    if G != F:
        pos = [F.index(g) for g in G]
        Sf = np.linalg.inv(np.linalg.inv(Sf)[np.ix_(pos, pos)])
    lam = float(sla.eigh(goal.S_bar, Sf, eigvals_only=True)[-1])
    d = x_final[G] - goal.x_goal
    off = math.sqrt(max(float(d @ goal.S_bar @ d), 0.0))
    root = math.sqrt(goal.rho) - off
    return 0.0 if root <= 0.0 else root * root / lam


def certify_funnel(
    model: TaylorModel,
    t: ArrayLike,
    X0: ArrayLike,
    u0: ArrayLike,
    K: ArrayLike,
    S: ArrayLike,
    S_dot: ArrayLike,
    rho_final: float,
    options: RoaOptions | None = None,
    scale: float | None = None,
    knots: Sequence[int] | None = None,
    progress: Callable[[int, float], None] | None = None,
    states: Sequence[int] | None = None,
) -> Funnel:
    """Certify a funnel along a plan, backwards from ``rho_final`` (LQR-trees, eqs. 37-39).

    Args:
        model: Taylor model of f.
        t: knot times (M,).
        X0: nominal states (M, n).
        u0: nominal inputs (M, m).
        K: TVLQR gains (M, m, n) (eq. 35).
        S: Riccati solutions (M, n, n) (eq. 34).
        S_dot: their time derivatives (M, n, n) (eq. 34, e.g. :func:`riccati_sdot`).
        rho_final: level at the last knot in units of ``S`` (i.e. of ``X^T S X``) - e.g.
            ``scale * terminal_rho(goal, S_bar[-1], X0[-1])``.
        options: SOS settings (``u_max`` adds the saturation cap at each knot).
        scale: normalisation ``S_bar = S / scale`` (default: median of the largest eigenvalues).
        knots: optional subset of knot indices (increasing, must end at M - 1) to certify; the
            funnel is then piecewise linear between those knots only (for quick checks).
        progress: optional callback ``(knot, rho_k)``.
        states: certify these states only (default all); ``S`` and ``S_dot`` are then given
            over them, while ``X0`` and ``K`` stay full.  The dropped states must not enter the
            kept rows of f^ (checked) nor the gains (columns checked to be zero), e.g. the
            wheel travel x of the 3-D WIP, which has no cost weight.

    Returns:
        the funnel on the chosen knots.
    """
    opts = options or RoaOptions()
    t0 = time.perf_counter()
    t = np.asarray(t, float)
    X0 = np.asarray(X0, float)
    u0 = np.asarray(u0, float).reshape(len(t), -1)
    K = np.asarray(K, float).reshape(len(t), u0.shape[1], X0.shape[1])
    S = symmetric_part(S)
    S_dot = np.asarray(S_dot, float)
    n_full = X0.shape[1]
    keep = list(range(n_full)) if states is None else [int(i) for i in states]
    if S.shape[1] != len(keep):
        raise ValueError(f"S is {S.shape[1]}x{S.shape[1]}, expected {len(keep)} states")
    dropped = [i for i in range(n_full) if i not in keep]
    if dropped and np.max(np.abs(K[:, :, dropped])) > 1e-9 * np.max(np.abs(K)):
        raise ValueError(f"gains use the dropped states {dropped}")
    Kk = K[:, :, keep]
    idx = list(range(len(t))) if knots is None else [int(k) for k in knots]
    if idx[-1] != len(t) - 1:
        raise ValueError("knots must end at the last knot")
    c = (
        float(scale)
        if scale is not None
        else float(np.median([np.linalg.eigvalsh(S[k])[-1] for k in idx]))
    )
    Sb = S[idx] / c
    Sbd = S_dot[idx] / c
    M = len(idx)
    rho = np.zeros(M)
    rho_sat = np.array([saturation_rho(Sb[j], Kk[k], u0[k], opts.u_max) for j, k in enumerate(idx)])
    limited: list[str] = ["terminal"] * M
    rho[-1] = min(rho_final / c, rho_sat[-1])
    if rho_sat[-1] < rho_final / c:
        limited[-1] = "saturation"
    n_sdp = 0
    ratio = 1.0
    for j in range(M - 2, -1, -1):
        k = idx[j]
        h = float(t[idx[j + 1]] - t[k])
        fhat = model.closed_loop(X0[k], u0[k], K[k])
        if dropped:
            fhat = restrict_polynomial(fhat, n_full, keep, check=True)
        prob = _KnotSos(Sb[j], Sbd[j], fhat, opts)
        rn = rho[j + 1]
        cap = min(rho_sat[j], opts.rho_max)

        def slack(r: float, prob: _KnotSos = prob, rn: float = rn, h: float = h) -> float:
            return prob.max_slack(r, (rn - r) / h) - opts.eps

        lo = _largest_level(
            slack,
            guess=rn * ratio,
            cap=cap,
            rel_tol=opts.rel_tol,
        )
        rho[j] = lo
        limited[j] = "saturation" if lo >= cap * (1.0 - opts.rel_tol) and cap < math.inf else "sos"
        if rn > 0.0 and lo > 0.0:
            ratio = lo / rn
        n_sdp += prob.n_sdp
        if progress is not None:
            progress(k, lo)
    return Funnel(
        t=t[idx].copy(),
        X0=X0[idx].copy(),
        u0=u0[idx].copy(),
        K=K[idx].copy(),
        S_bar=Sb,
        scale=c,
        rho=rho,
        rho_saturation=rho_sat,
        limited_by=limited,
        solve_time_s=time.perf_counter() - t0,
        n_sdp=n_sdp,
        states=None if not dropped else tuple(keep),
    )
