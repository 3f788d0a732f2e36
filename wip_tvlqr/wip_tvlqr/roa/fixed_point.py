"""Region of attraction of a fixed point (goal, time-invariant LQR): eq. (39) by the bilinear
alternation of section V or by bisection."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_tvlqr.roa.lyapunov import (
    basis_degree,
    closed_loop_vdot,
    saturation_rho,
    symmetric_part,
    whiten,
)
from wip_tvlqr.roa.options import RoaOptions
from wip_tvlqr.sos import MonomialBasis, SdpProblem, monomials

FloatArray = NDArray[np.float64]


@dataclass
class GoalRoa:
    """Certified ROA estimate {Xbar^T Sbar Xbar <= rho} around a fixed point (eqs. 37-39).

    Attributes:
        x_goal: fixed point X0.
        u_goal: its input u0.
        K: LQR gain (u = u0 - K Xbar).
        S_bar: normalised Riccati solution, ``S = scale * S_bar``.
        scale: normalisation constant.
        rho: certified level (min of the SOS level and the saturation level).
        rho_sos: level certified by eq. (39) alone.
        rho_saturation: input-limit level (inf when limits are not accounted for).
        iterations: SDP solves used.
        history: rho after each alternation / bisection step.
        solve_time_s: wall time of the certification.
        multiplier_gram: Gram matrix of N at the certified rho.
        states: indices of the certified states in the model's full state (None: all); e.g.
            the first six of the 3-D WIP (x0, y0 are not regulated by the goal LQR).
    """

    x_goal: FloatArray
    u_goal: FloatArray
    K: FloatArray
    S_bar: FloatArray
    scale: float
    rho: float
    rho_sos: float
    rho_saturation: float
    iterations: int
    history: list[float] = field(default_factory=list)
    solve_time_s: float = 0.0
    multiplier_gram: FloatArray | None = None
    states: tuple[int, ...] | None = None

    def value(self, X: ArrayLike) -> FloatArray:
        """V~(X) = (X - x_goal)^T S_bar (X - x_goal), batched over rows.

        X may be given in the certified coordinates or as full model states (then the
        ``states`` entries are used).
        """
        X = np.atleast_2d(np.asarray(X, float))
        if X.shape[1] != self.x_goal.size and self.states is not None:
            X = X[:, list(self.states)]
        D = X - self.x_goal
        return np.einsum("ni,ij,nj->n", D, self.S_bar, D)

    def margin(self, X: ArrayLike) -> FloatArray:
        """V~(X) / rho: < 1 inside the certified set."""
        return self.value(X) / self.rho

    def contains(self, X: ArrayLike) -> NDArray[np.bool_]:
        """True where X lies in the certified set."""
        return self.margin(X) <= 1.0


class _FixedPointSos:
    """Fixed-point problem data for eq. (39): -Vdot - g V + N (V - rho) = m^T G m, N = n^T H n."""

    def __init__(self, S_bar: np.ndarray, fhat: np.ndarray, opts: RoaOptions) -> None:
        n = S_bar.shape[0]
        S_bar, fhat, _, _ = whiten(S_bar, fhat)
        d_f = basis_degree(n, fhat.shape[1])
        dn = opts.multiplier_degree
        deg = max(d_f + 1, dn + 2)
        deg += deg % 2
        self.basis, self.V, self.Vdot = closed_loop_vdot(S_bar, fhat, out_degree=deg)
        self.nb = MonomialBasis(n, dn)
        self.p_monos = monomials(n, deg // 2, 1)
        self.n_monos = monomials(n, dn // 2, 1)
        self.Gp = self.basis.gram_map(self.p_monos)  # svec(G) -> coeffs
        Gn = self.nb.gram_map(self.n_monos)  # svec(H) -> N coeffs (nb)
        self.Gn = Gn
        self.NV = self.basis.mul_matrix(self.V, self.nb) @ Gn  # svec(H) -> coeffs of N V
        self.N1 = self.basis.mul_matrix(self.basis.constant(1.0), self.nb) @ Gn  # -> N
        self.opts = opts
        self.iterations = 0
        self.recertified: np.ndarray | None = None

    def max_slack(self, rho: float) -> tuple[float, np.ndarray | None]:
        """Fix rho; find N maximising g. Returns (g*, svec(H)) or (-inf, None) on failure."""
        prob = SdpProblem()
        gp = prob.add_psd(len(self.p_monos))
        hn = prob.add_psd(len(self.n_monos))
        g = prob.add_free(1)
        # Gp gp + g V - (NV - rho N1) hn = -Vdot
        A = np.hstack([self.Gp, self.V[:, None], -(self.NV - rho * self.N1)])
        prob.add_eq(A, np.concatenate([gp, g, hn]), -self.Vdot)
        prob.add_upper(int(g[0]), 1e3)
        prob.set_objective({int(g[0]): -1.0})
        res = prob.solve()
        self.iterations += 1
        if not res.ok:
            return -math.inf, None
        return float(res.z[g[0]]), res.z[hn]

    def max_rho(self, hn: np.ndarray, rho_now: float = 0.0) -> float:
        """Fix N; maximise rho (linear SDP). Returns 0 on failure.

        An unsolved answer (``AlmostSolved``, ``InsufficientProgress``) is not trusted: the
        level is backed off (to ``value (1 - 10 rel_tol)``, then half way from ``rho_now``)
        and re-certified by :meth:`max_slack` with a fresh multiplier (``self.recertified``).
        """
        prob = SdpProblem()
        gp = prob.add_psd(len(self.p_monos))
        r = prob.add_free(1)
        Ncoef = self.N1 @ hn
        # Gp gp + rho N = -Vdot - eps V + N V
        A = np.hstack([self.Gp, Ncoef[:, None]])
        b = -self.Vdot - self.opts.eps * self.V + self.NV @ hn
        prob.add_eq(A, np.concatenate([gp, r]), b)
        prob.add_upper(int(r[0]), self.opts.rho_max)
        prob.set_objective({int(r[0]): -1.0})
        res = prob.solve()
        self.iterations += 1
        value = float(res.z[r[0]]) if res.z.size else 0.0
        if res.ok:
            return value
        if math.isfinite(value) and value > rho_now:
            for cand in (value * (1.0 - 10.0 * self.opts.rel_tol), 0.5 * (rho_now + value)):
                if cand <= rho_now:
                    continue
                g, hn_new = self.max_slack(cand)
                if hn_new is not None and g >= self.opts.eps:
                    self.recertified = hn_new
                    return cand
        return 0.0

    def feasible(self, rho: float) -> tuple[bool, np.ndarray | None]:
        g, hn = self.max_slack(rho)
        return g >= self.opts.eps, hn


def _sos_level_fixed_point(
    prob: _FixedPointSos, opts: RoaOptions, rho_start: float = 1.0
) -> tuple[float, list[float], np.ndarray | None]:
    """Largest certified rho for the fixed-point problem; (rho, history, Gram of N)."""
    history: list[float] = []
    rho = min(rho_start, opts.rho_max)
    ok, hn = prob.feasible(rho)
    while not ok:
        rho *= 0.25
        if rho < 1e-12:
            return 0.0, history, None
        ok, hn = prob.feasible(rho)
    history.append(rho)
    if opts.method == "alternation":
        for _ in range(opts.max_iter):
            assert hn is not None
            prob.recertified = None
            new = prob.max_rho(hn, rho)
            if prob.recertified is not None:  # certified by step B at `new` instead
                rho, hn = new, prob.recertified
                history.append(rho)
                continue
            if new <= rho * (1.0 + opts.rel_tol):
                rho = max(rho, new)
                history.append(rho)
                break
            # rho = new is certified by the fixed N (step A); step B looks for a better N,
            # first at the extrapolated level 2 new - rho (accepted when certified there).
            prev, rho = rho, new
            history.append(rho)
            if rho >= opts.rho_max:
                break
            if opts.extrapolate:
                trial = min(2.0 * rho - prev, opts.rho_max)
                g, hn_new = prob.max_slack(trial)
                if hn_new is not None and g >= opts.eps:
                    rho, hn = trial, hn_new
                    history.append(rho)
                    continue
            g, hn_new = prob.max_slack(rho)
            if hn_new is None or not g > 0.0:
                break
            hn = hn_new
        return rho, history, hn
    # bisection: bracket then halve
    lo, hn_lo = rho, hn
    hi = lo * 2.0
    while hi <= opts.rho_max:
        ok, h = prob.feasible(hi)
        if not ok:
            break
        lo, hn_lo, hi = hi, h, hi * 2.0
        history.append(lo)
    hi = min(hi, opts.rho_max)
    for _ in range(opts.max_iter):
        if hi - lo <= opts.rel_tol * lo:
            break
        mid = 0.5 * (lo + hi)
        ok, h = prob.feasible(mid)
        if ok:
            lo, hn_lo = mid, h
        else:
            hi = mid
        history.append(lo)
    return lo, history, hn_lo


def certify_fixed_point(
    fhat: np.ndarray,
    S: ArrayLike,
    K: ArrayLike,
    x_goal: ArrayLike,
    u_goal: ArrayLike,
    options: RoaOptions | None = None,
    scale: float | None = None,
) -> GoalRoa:
    """Certify {Xbar^T Sbar Xbar <= rho} around a fixed point (eq. 39, time-invariant LQR).

    Args:
        fhat: closed-loop Taylor polynomial (n, m) from :meth:`TaylorModel.closed_loop`.
        S: Riccati (Lyapunov) matrix, positive definite.
        K: LQR gain (for the saturation check and the result).
        x_goal: fixed point.
        u_goal: input at the fixed point.
        options: SOS settings.
        scale: normalisation ``S_bar = S / scale`` (default: largest eigenvalue of S).

    Returns:
        the certificate.
    """
    opts = options or RoaOptions()
    t0 = time.perf_counter()
    S = symmetric_part(S)
    c = float(scale) if scale is not None else float(np.linalg.eigvalsh(S)[-1])
    S_bar = S / c
    prob = _FixedPointSos(S_bar, np.asarray(fhat, float), opts)
    rho_sos, hist, hn = _sos_level_fixed_point(prob, opts)
    K = np.atleast_2d(np.asarray(K, float))
    rho_sat = saturation_rho(S_bar, K, u_goal, opts.u_max)
    gram = None
    if hn is not None:
        from wip_tvlqr.sos import svec_to_mat

        gram = svec_to_mat(hn, len(prob.n_monos))
    return GoalRoa(
        x_goal=np.asarray(x_goal, float).ravel().copy(),
        u_goal=np.atleast_1d(np.asarray(u_goal, float)).copy(),
        K=K.copy(),
        S_bar=S_bar,
        scale=c,
        rho=min(rho_sos, rho_sat),
        rho_sos=rho_sos,
        rho_saturation=rho_sat,
        iterations=prob.iterations,
        history=hist,
        solve_time_s=time.perf_counter() - t0,
        multiplier_gram=gram,
    )
