"""Region-of-attraction (ROA) certificates by sum-of-squares (paper sections III-C and V).

Lyapunov candidate (eq. 37): ``V~(Xbar, t) = Xbar^T Sbar(t) Xbar`` with ``Sbar = S / c`` the
Riccati solution of eq. (34) (or of the algebraic Riccati equation at the goal) divided by one
positive constant ``c`` (kept in the result, so ``Xbar^T S Xbar = c V~``).

Its derivative along the closed loop (eq. 38) uses a Taylor polynomial ``f^`` of the deviation
dynamics (eq. 29) under the TVLQR law ``u = u0 - K Xbar`` (eq. 36):

    f^(Xbar) ~ f(X0 + Xbar, u0 - K Xbar) - f(X0, u0),
    dV~/dt = Xbar^T Sbar_dot Xbar + 2 Xbar^T Sbar f^(Xbar).

**At a fixed point** (goal, time-invariant LQR) the certified level is the largest ``rho`` with
(eq. 39)

    -dV~/dt - eps V~ + N(Xbar) (V~ - rho)  SOS,   N SOS,

found by the bilinear alternation of section V (fix ``rho``, find the multiplier ``N`` that
maximises the slack; fix ``N``, maximise ``rho`` - a linear SDP; repeat until ``rho`` stops
growing), or by bisection on ``rho`` (each step a convex feasibility SDP).  ``eps > 0`` makes
``dV~/dt < 0`` strict.

**Along a plan** (funnel, LQR-trees [Tedrake et al. 2010]) ``rho(t)`` is piecewise linear between
the knots and the invariance condition ``dV~/dt < rho_dot`` is imposed on the boundary
``V~ = rho`` at every knot ``k``:

    (rho_{k+1} - rho_k)/h_k - dV~_k/dt - eps V~_k + L_k(Xbar) (V~_k - rho_k)  SOS,  L_k free,

solved backwards from ``rho`` at the final knot (chosen so that the final funnel slice lies in the
goal ROA) with a bisection on each ``rho_k``.  The condition is checked at the knots only (as in
LQR-trees); between knots it is not certified.

**Input limits** ``|u_i| <= u_max_i``: the certified sets are additionally kept inside the
unsaturated region ``|u0_i - K_i Xbar| <= u_max_i`` (S-procedure on a linear function over an
ellipsoid, which is exact: ``max_{V~<=rho} |K_i Xbar| = sqrt(rho K_i Sbar^-1 K_i^T)``).  Any
sublevel set of a certified one is still invariant, so inside the reduced set the saturated and
unsaturated closed loops coincide and the certificate holds for the saturated controller.

The certificate is for the polynomial ``f^``, not for the true ``f``; tests check it against
simulations of the true model.  Results of :func:`certify_funnel` can be cached on disk
(:func:`cached_funnel`, used by :func:`certify_plan`).

Numerics: every SOS program is posed in whitened coordinates ``Xbar = S^-1/2 z`` (SOS is
invariant under invertible linear maps, the levels do not change, the SDPs are better
conditioned), solved by Clarabel (:mod:`wip_tvlqr.sos`); only ``Solved`` answers certify a level
(an unsolved maximisation is backed off and re-certified).  The certificates are floating-point
SDP solutions, not exact-arithmetic proofs.

Live monitor (not in this module): with ``funnel = certify_plan(...)[0]`` and
``goal = certify_goal(...)``, the margin of a state X at plan time t is
``funnel.margin(X, t)`` for ``t <= funnel.t[-1]`` and ``goal.margin(X)`` afterwards; values
``< 1`` are inside the certified set.  Between knots ``S_bar`` and ``rho`` are interpolated
linearly, ``X0`` too (as ``TvlqrGains.nominal``); the certificate itself holds at the knots.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from wip_tvlqr.sos import MonomialBasis, SdpProblem, monomials

FloatArray = NDArray[np.float64]

__all__ = [
    "Funnel",
    "GoalRoa",
    "RoaOptions",
    "TaylorModel",
    "cache_dir",
    "cached_funnel",
    "certify_fixed_point",
    "certify_funnel",
    "certify_goal",
    "certify_plan",
    "closed_loop_vdot",
    "options_meta",
    "plan_hash",
    "restrict_polynomial",
    "riccati_sdot",
    "rk4_closed_loop",
    "saturation_rho",
    "terminal_rho",
    "wip_taylor_model",
]

CACHE_VERSION = "roa-v1"


# ----------------------------------------------------------------------------- options
@dataclass(frozen=True)
class RoaOptions:
    """Settings of the SOS programs (eqs. 37-39).

    Attributes:
        taylor_degree: degree of the Taylor polynomial f^ (eq. 38); 3 is typical.
        multiplier_degree: degree of N (eq. 39) and of the funnel multipliers L_k (even).
        eps: strictness margin, ``-dV/dt >= eps V`` in the certified set.
        method: ``"alternation"`` (section V) or ``"bisection"`` for the fixed-point problem.
        rel_tol: relative tolerance on rho (alternation stop / bisection width).
        max_iter: iteration cap of the alternation or bisection.
        rho_max: upper cap on rho (a globally stable f^ would otherwise be unbounded).
        u_max: optional input bounds ``|u_i| <= u_max_i`` (None: not accounted for).
        extrapolate: in the alternation, try the fix-rho step at the extrapolated level
            ``2 rho_k - rho_{k-1}`` first (fewer iterations; the level is only accepted when
            certified there).
    """

    taylor_degree: int = 3
    multiplier_degree: int = 2
    eps: float = 1e-6
    method: str = "alternation"
    rel_tol: float = 1e-4
    max_iter: int = 60
    rho_max: float = 1e4
    u_max: tuple[float, ...] | None = None
    extrapolate: bool = True

    def __post_init__(self) -> None:
        """Validate the settings."""
        if self.multiplier_degree % 2 or self.multiplier_degree < 2:
            raise ValueError("multiplier_degree must be even and >= 2")
        if self.taylor_degree < 1:
            raise ValueError("taylor_degree must be >= 1")
        if self.method not in ("alternation", "bisection"):
            raise ValueError(f"unknown method {self.method!r}")


# ----------------------------------------------------------------------------- Taylor model
class TaylorModel:
    """Taylor polynomial f^ of a closed loop (eq. 38) from dynamics evaluable on sympy symbols.

    ``f_sym(X, u)`` must return the ``nx`` components of ``f`` for lists of sympy symbols (for
    the WIP: ``lambda X, u: model.f_components(X, u, ns=sympy)``).  Derivatives up to
    ``degree`` are taken symbolically once and compiled with ``sympy.lambdify``; afterwards
    :meth:`closed_loop` is purely numeric (fast at every knot of a plan).

    Args:
        f_sym: dynamics on sympy symbols.
        nx: number of states.
        nu: number of inputs.
        degree: Taylor degree (1..4).
    """

    def __init__(
        self, f_sym: Callable[[list[Any], list[Any]], Sequence[Any]], nx: int, nu: int, degree: int
    ) -> None:
        import sympy

        if not 1 <= degree <= 4:
            raise ValueError("degree must be in 1..4")
        self.nx, self.nu, self.degree = nx, nu, degree
        X = list(sympy.symbols(f"x0:{nx}", real=True))
        U = list(sympy.symbols(f"u0:{nu}", real=True))
        z = X + U
        f = [sympy.sympify(e) for e in f_sym(X, U)]
        if len(f) != nx:
            raise ValueError(f"f_sym returned {len(f)} components, expected {nx}")
        nz = nx + nu
        # unique derivatives d^k f_i / dz^alpha for |alpha| = k <= degree
        self._terms: list[tuple[int, tuple[int, ...]]] = []  # (i, multi-index as sorted vars)
        exprs: list[Any] = []
        for i in range(nx):
            cache: dict[tuple[int, ...], Any] = {(): f[i]}
            for k in range(1, degree + 1):
                for combo in _combos(nz, k):
                    parent = cache[combo[:-1]]
                    d = sympy.diff(parent, z[combo[-1]])
                    cache[combo] = d
                    self._terms.append((i, combo))
                    exprs.append(d)
        self._f0 = sympy.lambdify([z], f, modules="numpy", cse=True)
        self._d = sympy.lambdify([z], exprs, modules="numpy", cse=True)

    def f(self, X: ArrayLike, u: ArrayLike) -> FloatArray:
        """Numeric f(X, u) for one state (from the same symbolic expressions)."""
        z = np.concatenate([np.asarray(X, float).ravel(), np.asarray(u, float).ravel()])
        return np.asarray(self._f0(z), float)

    def closed_loop(self, X0: ArrayLike, u0: ArrayLike, K: ArrayLike) -> np.ndarray:
        """Coefficients of f^(Xbar) = T[f](X0 + Xbar, u0 - K Xbar) - f(X0, u0) (eqs. 29, 38).

        Returns:
            array (nx, basis.size) over ``MonomialBasis(nx, degree)``.
        """
        nx, nu = self.nx, self.nu
        K = np.asarray(K, float).reshape(nu, nx)
        z0 = np.concatenate([np.asarray(X0, float).ravel(), np.asarray(u0, float).ravel()])
        vals = np.broadcast_to(np.asarray(self._d(z0), dtype=float), (len(self._terms),))
        M = np.vstack([np.eye(nx), -K])  # dz = M Xbar
        basis = MonomialBasis(nx, self.degree)
        out = np.zeros((nx, basis.size))
        # Sum over ordered index tuples: term (1/k!) sum_{j1..jk} D_{j1..jk} dz_j1..dz_jk.
        # Each unique sorted combo appears k!/prod(mult!) times among ordered tuples.
        for (i, combo), v in zip(self._terms, vals, strict=True):
            if v == 0.0:
                continue
            k = len(combo)
            mult = math.factorial(k) / math.prod(math.factorial(combo.count(j)) for j in set(combo))
            coef = v * mult / math.factorial(k)
            # product of linear forms (M[j] . Xbar) over j in combo
            poly = basis.constant(coef)
            for j in combo:
                poly = basis.mul(poly, basis.linear(M[j]))
            out[i] += poly
        return out


def _combos(n: int, k: int) -> list[tuple[int, ...]]:
    """Sorted index tuples (j1 <= ... <= jk)."""
    import itertools

    return list(itertools.combinations_with_replacement(range(n), k))


# ----------------------------------------------------------------------------- helpers
def closed_loop_vdot(
    S: ArrayLike, fhat: np.ndarray, S_dot: ArrayLike | None = None, out_degree: int | None = None
) -> tuple[MonomialBasis, np.ndarray, np.ndarray]:
    """Coefficients of V = x^T S x and dV/dt = x^T S_dot x + 2 x^T S f^(x) (eq. 38).

    Args:
        S: (n, n) symmetric.
        fhat: (n, m) coefficients over ``MonomialBasis(n, d)``.
        S_dot: optional (n, n) time derivative of S.
        out_degree: degree of the returned coefficient space (default ``d + 1``).

    Returns:
        ``(basis, V, Vdot)``.
    """
    S = np.asarray(S, float)
    n = S.shape[0]
    d_f = _basis_degree(n, fhat.shape[1])
    deg = out_degree if out_degree is not None else d_f + 1
    basis = MonomialBasis(n, deg)
    fb = MonomialBasis(n, d_f)
    V = basis.quadratic(S)
    Vdot = basis.quadratic(S_dot) if S_dot is not None else basis.zeros()
    for i in range(n):
        fi = np.zeros(basis.size)
        for j, m in enumerate(fb.monos):
            if fhat[i, j] != 0.0:
                fi[basis.index[m]] = fhat[i, j]
        Vdot += basis.mul(basis.linear(2.0 * S[i]), fi)
    return basis, V, Vdot


def whiten(
    S: np.ndarray, fhat: np.ndarray, S_dot: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    """Change of variables ``Xbar = T z`` with ``T = S^-1/2``: V = z^T z.

    SOS certificates are invariant under invertible linear maps, so the certified levels are
    unchanged, but the SDPs are far better conditioned (the WIP's S spans 2-3 decades).

    Returns:
        ``(I, g, T S_dot T, T)`` with ``g(z) = T^-1 f^(T z)``.
    """
    w, U = np.linalg.eigh(0.5 * (S + S.T))
    if w[0] <= 0.0:
        raise ValueError(f"S must be positive definite (smallest eigenvalue {w[0]:.3g})")
    T = U @ np.diag(w**-0.5) @ U.T
    Tinv = U @ np.diag(w**0.5) @ U.T
    n = S.shape[0]
    fb = MonomialBasis(n, _basis_degree(n, fhat.shape[1]))
    sub = np.array([fb.substitute_linear(fhat[i], T) for i in range(n)])
    g = Tinv @ sub
    Sd = None if S_dot is None else T @ S_dot @ T
    return np.eye(n), g, Sd, T


def _basis_degree(n: int, size: int) -> int:
    for d in range(0, 12):
        if len(monomials(n, d)) == size:
            return d
    raise ValueError(f"{size} is not the size of a full monomial basis in {n} variables")


def riccati_sdot(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, S: ArrayLike
) -> FloatArray:
    """Right-hand side of the differential Riccati equation (eq. 34), batched over knots.

    ``S_dot = -(A^T S + S A - S B R^-1 B^T S + Q)``.
    """
    A, B, S = np.asarray(A, float), np.asarray(B, float), np.asarray(S, float)
    Q, R = np.asarray(Q, float), np.asarray(R, float)
    At = np.swapaxes(A, -1, -2)
    SB = S @ B
    Sd = -(At @ S + S @ A - SB @ np.linalg.solve(R, np.swapaxes(SB, -1, -2)) + Q)
    return 0.5 * (Sd + np.swapaxes(Sd, -1, -2))


def saturation_rho(
    S: ArrayLike, K: ArrayLike, u0: ArrayLike, u_max: Sequence[float] | None
) -> float:
    """Largest rho with {x^T S x <= rho} inside {|u0_i - K_i x| <= u_max_i for all i}.

    Exact: ``max_{x^T S x <= rho} K_i x = sqrt(rho K_i S^-1 K_i^T)``.  Returns ``inf`` when no
    bounds are given and ``0`` when the nominal input already violates a bound.
    """
    if u_max is None:
        return math.inf
    S = np.asarray(S, float)
    K = np.atleast_2d(np.asarray(K, float))
    u0 = np.atleast_1d(np.asarray(u0, float))
    Sinv = np.linalg.inv(S)
    best = math.inf
    for i, um in enumerate(u_max):
        room = float(um) - abs(float(u0[i]))
        if room <= 0.0:
            return 0.0
        g = float(K[i] @ Sinv @ K[i])
        if g > 0.0:
            best = min(best, room * room / g)
    return best


# ----------------------------------------------------------------------------- fixed point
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
        d_f = _basis_degree(n, fhat.shape[1])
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
    S = np.asarray(S, float)
    S = 0.5 * (S + S.T)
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


# ----------------------------------------------------------------------------- funnel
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
        d_f = _basis_degree(n, fhat.shape[1])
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
    S = np.asarray(S, float)
    S = 0.5 * (S + np.swapaxes(S, 1, 2))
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
        lo = _largest_level(
            lambda r, prob=prob, rn=rn, h=h: prob.max_slack(r, (rn - r) / h) - opts.eps,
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


# ----------------------------------------------------------------------------- cache
def cache_dir(directory: str | Path | None = None) -> Path:
    """Cache directory: argument, else ``$WIP_WBC_CACHE/roa``, else ``~/.cache/wip_wbc/roa``."""
    if directory is not None:
        return Path(directory)
    env = os.environ.get("WIP_WBC_CACHE")
    base = Path(env) if env else Path.home() / ".cache" / "wip_wbc"
    return base / "roa"


def plan_hash(*arrays: ArrayLike, meta: dict[str, Any] | None = None) -> str:
    """SHA-256 (hex, 16 chars) of arrays (dtype, shape, bytes) and a JSON-able dict."""
    h = hashlib.sha256(CACHE_VERSION.encode())
    for a in arrays:
        arr = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(arr.shape).encode())
        h.update(arr.tobytes())
    h.update(json.dumps(meta or {}, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def cached_funnel(
    compute: Callable[[], Funnel],
    key_arrays: Sequence[ArrayLike],
    key_meta: dict[str, Any],
    directory: str | Path | None = None,
) -> tuple[Funnel, bool]:
    """Load a funnel from ``<cache>/<hash>.npz`` or compute and store it.

    Args:
        compute: builds the funnel on a miss.
        key_arrays: arrays identifying the plan (t, X0, u0, K, S, ...).
        key_meta: model parameters, costs Q/R/Qf, RoaOptions (as dicts), anything else.
        directory: cache directory (see :func:`cache_dir`).

    Returns:
        ``(funnel, hit)``.
    """
    d = cache_dir(directory)
    path = d / f"{plan_hash(*key_arrays, meta=key_meta)}.npz"
    if path.exists():
        return Funnel.from_npz(path), True
    funnel = compute()
    d.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    funnel.to_npz(tmp)
    tmp.replace(path)
    return funnel, False


def options_meta(options: RoaOptions) -> dict[str, Any]:
    """RoaOptions as a JSON-able dict (for cache keys)."""
    return asdict(options)


# ----------------------------------------------------------------------------- simulation
def rk4_closed_loop(
    f: Callable[[FloatArray, FloatArray], FloatArray],
    x_ref: Callable[[float], tuple[FloatArray, FloatArray, FloatArray]],
    X_init: ArrayLike,
    t0: float,
    t1: float,
    dt: float,
    u_max: Sequence[float] | None = None,
    record: Sequence[float] | None = None,
) -> tuple[FloatArray, dict[float, FloatArray]]:
    """Batched RK4 of the true closed loop ``X_dot = f(X, sat(u0(t) - K(t)(X - X0(t))))``.

    Args:
        f: batched dynamics ``f(X (N, n), u (N, m)) -> (N, n)`` (the TRUE model, not f^).
        x_ref: ``t -> (X0(t), u0(t), K(t))``.
        X_init: initial states (N, n).
        t0: start time.
        t1: end time.
        dt: step.
        u_max: optional saturation bounds (clipping).
        record: times at which to store the states (nearest step).

    Returns:
        ``(X(t1), {time: X(time)})``; diverged rows turn into NaN/inf.
    """
    X = np.array(X_init, dtype=float, copy=True)
    steps = max(1, round((t1 - t0) / dt))
    h = (t1 - t0) / steps
    rec_steps = {round((r - t0) / h): r for r in (record or [])}
    out: dict[float, FloatArray] = {}
    um = None if u_max is None else np.asarray(u_max, float)

    def rhs(tt: float, XX: FloatArray) -> FloatArray:
        x0, uu, KK = x_ref(tt)
        u = uu[None, :] - (XX - x0[None, :]) @ KK.T
        if um is not None:
            u = np.clip(u, -um, um)
        return f(XX, u)

    with np.errstate(all="ignore"):
        for s in range(steps):
            if s in rec_steps:
                out[rec_steps[s]] = X.copy()
            tt = t0 + s * h
            k1 = rhs(tt, X)
            k2 = rhs(tt + 0.5 * h, X + 0.5 * h * k1)
            k3 = rhs(tt + 0.5 * h, X + 0.5 * h * k2)
            k4 = rhs(tt + h, X + h * k3)
            X = X + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            X[~np.isfinite(X).all(axis=1)] = np.nan
        if steps in rec_steps:
            out[rec_steps[steps]] = X.copy()
    return X, out


# ----------------------------------------------------------------------------- WIP adapters
def restrict_polynomial(
    fhat: np.ndarray, n: int, keep: Sequence[int], check: bool = False
) -> np.ndarray:
    """Rows ``keep`` of f^ with the other deviations set to zero, over the kept variables.

    Exact when the kept rows do not depend on the dropped states (e.g. x0, y0 of the 3-D WIP,
    which no other state equation and no gain column uses); ``check`` raises otherwise.

    Args:
        fhat: (n, m) coefficients over ``MonomialBasis(n, d)``.
        n: number of variables of ``fhat``.
        keep: kept variable indices.
        check: raise ``ValueError`` if a kept row has a term in a dropped variable.
    """
    keep = [int(i) for i in keep]
    d = _basis_degree(n, fhat.shape[1])
    full = MonomialBasis(n, d)
    red = MonomialBasis(len(keep), d)
    drop = [i for i in range(n) if i not in keep]
    out = np.zeros((len(keep), red.size))
    for j, m in enumerate(full.monos):
        if any(m[i] for i in drop):
            if check and np.any(np.abs(fhat[keep, j]) > 1e-9 * np.max(np.abs(fhat))):
                raise ValueError(f"kept rows depend on dropped states {drop} (monomial {m})")
            continue
        out[:, red.index[tuple(m[i] for i in keep)]] = fhat[keep, j]
    return out


_TAYLOR_CACHE: dict[tuple[Any, ...], TaylorModel] = {}


def wip_taylor_model(model: Any, degree: int = 3) -> TaylorModel:
    """TaylorModel of ``wip_planner.model.WipModel`` (``f_components`` on sympy), memoised."""
    import sympy

    key = (model.params, model.planar, degree)
    if key not in _TAYLOR_CACHE:
        _TAYLOR_CACHE[key] = TaylorModel(
            lambda X, u: model.f_components(X, u, ns=sympy), model.nx, model.nu, degree
        )
    return _TAYLOR_CACHE[key]


def _with_u_max(options: RoaOptions, u_max: ArrayLike | None, saturation: bool) -> RoaOptions:
    if not saturation:
        return RoaOptions(**{**asdict(options), "u_max": None})
    if options.u_max is not None or u_max is None:
        return options
    um = tuple(float(v) for v in np.atleast_1d(np.asarray(u_max, float)))
    if not all(math.isfinite(v) for v in um):
        return options
    return RoaOptions(**{**asdict(options), "u_max": um})


def certify_goal(
    model: Any,
    lqr: Any,
    options: RoaOptions | None = None,
    saturation: bool = True,
    states: Sequence[int] | None = None,
) -> GoalRoa:
    """Certified ROA of the WIP fixed-point LQR (``wip_tvlqr.tvlqr.FixedPointLqr``), eq. (39).

    Args:
        model: ``WipModel`` (planar or 3-D).
        lqr: ``FixedPointLqr`` with ``K``, ``S``, ``X_eq``, ``u_eq``, ``u_max``.
        options: SOS settings; ``u_max`` defaults to ``lqr.u_max`` when ``saturation``.
        saturation: account for ``|u| <= u_max`` (see module docstring).
        states: states of the certificate (default: those of the first six (3-D; planar: all)
            with a positive diagonal of ``lqr.S`` - x0, y0 are left out as in
            ``lqr_fixed_point``, and so is a state without cost weight such as the 3-D wheel
            travel x; the certificate then bounds those states only).

    Returns:
        the certificate, in the kept coordinates (``x_goal`` etc. are the kept entries).
    """
    opts = _with_u_max(options or RoaOptions(), lqr.u_max, saturation)
    n = model.nx
    S_full = np.asarray(lqr.S, float)
    if states is None:
        cand = range(n) if model.planar else range(6)
        dmax = float(np.max(np.diag(S_full)))
        keep = [i for i in cand if S_full[i, i] > 1e-12 * dmax]
    else:
        keep = [int(i) for i in states]
    dropped = [i for i in range(n) if i not in keep]
    Kf = np.asarray(lqr.K, float)
    if dropped and np.max(np.abs(Kf[:, dropped])) > 1e-9 * np.max(np.abs(Kf)):
        raise ValueError(f"the LQR gain uses the dropped states {dropped}")
    tm = wip_taylor_model(model, opts.taylor_degree)
    fhat = tm.closed_loop(lqr.X_eq, lqr.u_eq, lqr.K)
    if dropped:
        fhat = restrict_polynomial(fhat, n, keep, check=True)
    S = np.asarray(lqr.S, float)[np.ix_(keep, keep)]
    K = np.asarray(lqr.K, float)[:, keep]
    roa = certify_fixed_point(fhat, S, K, np.asarray(lqr.X_eq, float)[keep], lqr.u_eq, opts)
    roa.states = tuple(keep) if len(keep) != n else None
    return roa


def certify_plan(
    model: Any,
    gains: Any,
    Q: ArrayLike,
    R: ArrayLike,
    goal: GoalRoa,
    options: RoaOptions | None = None,
    saturation: bool = True,
    knots: Sequence[int] | None = None,
    rho_final: float | None = None,
    cache: bool = True,
    directory: str | Path | None = None,
    progress: Callable[[int, float], None] | None = None,
    states: Sequence[int] | None = None,
) -> tuple[Funnel, bool]:
    """Certified funnel along a TVLQR plan (``wip_tvlqr.tvlqr.TvlqrGains``), cached on disk.

    The final level makes the last funnel slice lie inside the goal ROA (:func:`terminal_rho`),
    unless ``rho_final`` (in units of ``X^T S X``) is given.  ``S_dot`` comes from eq. (34)
    with A, B at the knots.  The cache key hashes the plan (times, X0, u0), K, S, Q, R, the
    model parameters, the goal certificate and the options.

    Args:
        model: ``WipModel``.
        gains: ``TvlqrGains`` (times_s, S, K, X0, U0, u_max).
        Q: running state weight of eq. (32) (needed for S_dot).
        R: control weight of eq. (32).
        goal: certificate at the goal (from :func:`certify_goal`).
        options: SOS settings; ``u_max`` defaults to ``gains.u_max`` when ``saturation``.
        saturation: account for ``|u| <= u_max``.
        knots: optional subset of knot indices (ending at the last one).
        rho_final: optional terminal level instead of the goal containment.
        cache: use the on-disk cache.
        directory: cache directory (see :func:`cache_dir`).
        progress: optional callback ``(knot, rho_k)``.
        states: certified states (default: those with a positive diagonal of S at every knot;
            for the 3-D WIP this drops the unweighted wheel travel x).

    Returns:
        ``(funnel, cache_hit)``.
    """
    opts = _with_u_max(options or RoaOptions(), gains.u_max, saturation)
    Q = np.asarray(Q, float)
    R = np.asarray(R, float)
    X0 = np.asarray(gains.X0, float)
    U0 = np.asarray(gains.U0, float)
    S = np.asarray(gains.S, float)
    K = np.asarray(gains.K, float)
    t = np.asarray(gains.times_s, float)
    A, B = model.derivatives(X0, U0)
    S_dot = riccati_sdot(A, B, Q, R, S)
    n = X0.shape[1]
    if states is None:
        dS = np.min(np.diagonal(S, axis1=1, axis2=2), axis=0)
        keep = [i for i in range(n) if dS[i] > 1e-12 * float(np.max(dS))]
    else:
        keep = [int(i) for i in states]
    S = S[:, keep][:, :, keep]
    S_dot = S_dot[:, keep][:, :, keep]
    if rho_final is None:
        rho_f = goal.scale * terminal_rho(goal, S[-1] / goal.scale, X0[-1], final_states=keep)
    else:
        rho_f = float(rho_final)
    tm = wip_taylor_model(model, opts.taylor_degree)

    def compute() -> Funnel:
        return certify_funnel(
            tm,
            t,
            X0,
            U0,
            K,
            S,
            S_dot,
            rho_f,
            opts,
            knots=knots,
            progress=progress,
            states=None if len(keep) == n else keep,
        )

    if not cache:
        return compute(), False
    meta = {
        "params": model.params.as_dict()
        if hasattr(model.params, "as_dict")
        else repr(model.params),
        "planar": bool(model.planar),
        "options": options_meta(opts),
        "knots": None if knots is None else [int(k) for k in knots],
        "rho_final": rho_f,
        "states": keep,
    }
    return cached_funnel(compute, [t, X0, U0, K, S, Q, R], meta, directory)
