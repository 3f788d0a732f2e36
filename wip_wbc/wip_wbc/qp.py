"""QP building blocks shared by the RES-CLF-QP (eq. 28) and the weighted QP of [8].

* :class:`QpProblem`: ``min 1/2 x^T H x + g^T x  s.t.  l <= C x <= u`` with row labels, built
  separately from solving so tests can inspect it.
* :class:`QpWorkspace`: one proxsuite dense solver, built once and warm-started every tick, with
  its own solution check (primal feasibility, stationarity, complementarity) because the solver's
  status alone is not trusted; :class:`NoSolutionFound` carries the problem.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wip_wbc.qp_backend import proxsuite

FloatArray = NDArray[np.float64]

INF = 1e20
"""Bound used for one-sided rows (proxsuite treats |bound| >= 1e20 as infinite)."""

# ufunc reductions called directly: ndarray.max/min go through a Python wrapper each call
_max, _min = np.maximum.reduce, np.minimum.reduce

_STATUS_NAMES = {v: k for k, v in proxsuite.proxqp.QPSolverOutput.__members__.items()}


@dataclass
class QpProblem:
    """``min 1/2 x^T H x + g^T x  s.t.  l <= C x <= u``.

    Attributes:
        H: (n, n) symmetric positive (semi-)definite cost.
        g: (n,) linear cost.
        C: (k, n) inequality matrix.
        l, u: (k,) bounds (+-INF for one-sided rows).
        row_labels: one label per row of C (e.g. ``"clf:balance"``, ``"tau:LJ1"``).
        var_labels: one label per variable.
    """

    H: FloatArray
    g: FloatArray
    C: FloatArray
    l: FloatArray  # noqa: E741 - the QP literature name of the lower bound
    u: FloatArray
    row_labels: tuple[str, ...] = ()
    var_labels: tuple[str, ...] = ()

    @property
    def n_var(self) -> int:
        """Number of variables."""
        return int(self.H.shape[0])

    @property
    def n_in(self) -> int:
        """Number of inequality rows."""
        return int(self.C.shape[0])

    def max_finite_bound(self) -> float:
        """Largest ``|bound|`` below INF (0 if none) [the primal scale of the verification]."""
        b = np.abs(np.concatenate((self.l, self.u)))
        return float(_max(b, initial=0.0, where=b < INF))

    def is_finite(self) -> bool:
        """True when every entry is finite (bounds: no NaN, at most +-INF in magnitude)."""
        add = np.add.reduce  # ndarray.sum without its Python wrapper
        matrices = add(self.H, None) + add(self.C, None)
        return math.isfinite(float(matrices + add(self.g) + add(self.l) + add(self.u)))


@dataclass(frozen=True)
class Residuals:
    """Optimality residuals of a candidate QP solution (infinity norms).

    Attributes:
        primal: largest bound violation of ``C x``.
        dual: ``|H x + g + C^T z|``.
        complementarity: largest ``|z_i| * distance of row i to the bound z_i pushes on``.
        sign: largest multiplier with the wrong sign for its row's bound (inactive side).
    """

    primal: float
    dual: float
    complementarity: float
    sign: float


def residuals(
    problem: QpProblem,
    x: FloatArray,
    z: FloatArray,
    Hx: FloatArray | None = None,
    Ctz: FloatArray | None = None,
) -> Residuals:
    """KKT residuals of ``(x, z)``; proxsuite's sign convention: z > 0 on ``u``, z < 0 on ``l``.

    ``Hx`` and ``Ctz`` may be passed when already computed.
    """
    b = _KktBuffers(x.shape[0], z.shape[0])
    n = x.shape[0]
    b.terms[:n] = problem.H @ x if Hx is None else Hx
    b.terms[n : 2 * n] = problem.C.T @ z if Ctz is None else Ctz
    b.terms[2 * n : 3 * n] = problem.g
    return _kkt(problem, x, z, b)


class _KktBuffers:
    """Work arrays of :func:`_kkt` for ``n`` variables and ``k`` rows (allocated once)."""

    def __init__(self, n: int, k: int) -> None:
        # [H x, C^T z, g, H x + g + C^T z]: stationarity and (in absolute value) its scale
        self.terms = np.empty(4 * n)
        self.Cx = np.empty(k)
        self.d = np.empty(2 * k)  # [u - C x, C x - l]: the distances to the bounds
        self.w = np.empty(2 * k)
        self.bounds = np.empty(2 * k)  # [|u|; |l|] of the row-by-row complementarity check


def _kkt(problem: QpProblem, x: FloatArray, z: FloatArray, b: _KktBuffers) -> Residuals:
    """Residuals from ``b.terms[:3n] = [H x, C^T z, g]`` (filled by the caller), vectorised;
    leaves ``b.terms`` in absolute value (the dual scale of :meth:`QpWorkspace.check`)."""
    n, k = x.shape[0], z.shape[0]
    t = b.terms
    r = t[3 * n :]
    np.add(t[:n], t[2 * n : 3 * n], out=r)
    r += t[n : 2 * n]
    np.abs(t, out=t)
    dual = float(_max(r))
    if not k:
        return Residuals(0.0, dual, 0.0, 0.0)
    Cx, d, w = b.Cx, b.d, b.w
    np.dot(problem.C, x, out=Cx)
    np.subtract(problem.u, Cx, out=d[:k])
    np.subtract(Cx, problem.l, out=d[k:])
    primal = max(0.0, -float(_min(d)))
    # |z_i| times the distance to the bound it pushes on: z_i |u_i - C_i x| for z_i > 0,
    # -z_i |C_i x - l_i| for z_i < 0 (the other products are <= 0); a multiplier on an
    # infinite bound has a distance of ~INF: complementarity catches it too
    np.abs(d, out=w)
    np.minimum(w, INF, out=w)
    w[:k] *= z
    w[k:] *= z
    comp = max(0.0, float(_max(w[:k])), -float(_min(w[k:])))
    sign = 0.0
    if comp > 1e-3:
        on_inf = np.where(z > 0.0, problem.u >= INF, problem.l <= -INF)
        sign = float(np.abs(z[on_inf]).max(initial=0.0))
    return Residuals(primal, dual, comp, sign)


class NoSolutionFound(RuntimeError):  # noqa: N818 - name fixed by the project's style anchors
    """The QP has no verified solution (infeasible, not converged or failed verification).

    Attributes:
        problem: the QP that was solved.
        status: proxsuite status name.
        residuals: residuals of the last candidate (None when not computed).
    """

    def __init__(
        self, message: str, problem: QpProblem, status: str, res: Residuals | None = None
    ) -> None:
        super().__init__(message)
        self.problem = problem
        self.status = status
        self.residuals = res


@dataclass(frozen=True)
class QpSolution:
    """Verified QP solution.

    Attributes:
        x: primal solution.
        z: inequality multipliers (proxsuite convention).
        status: proxsuite status name.
        iterations: solver iterations (both tries when a cold retry was needed).
        solve_time_s: wall time of the solve call(s) [s].
        residuals: KKT residuals.
        cold_retry: True when the warm-started solution failed verification and a cold solve
            was needed.
    """

    x: FloatArray
    z: FloatArray
    status: str
    iterations: int
    solve_time_s: float
    residuals: Residuals
    cold_retry: bool = False


@dataclass
class QpSettings:
    """Solver settings (see the measured trap in the project notes: eps_abs <= 1e-7).

    Attributes:
        eps_abs: proxsuite absolute tolerance.
        eps_rel: proxsuite relative tolerance.
        max_iter: proxsuite's limit on its outer (proximal) iterations.
        max_iter_in: proxsuite's limit on the inner iterations of each outer one.
        check_duality_gap: also stop only when the duality gap is below ``eps_abs`` (and
            ``eps_rel``).  Without it proxsuite stops on the primal and dual residuals alone, and
            a warm start from the previous tick's solution passed in 0 iterations with a
            multiplier left on a row that had become inactive: on recorded ticks mu was 6.9e-7
            (binding torque limits) and 8.8e-3 (planar) from a cold eps_abs 1e-12 reference,
            3.7e-10 with the check.
        verify_primal_tol: accepted bound violation, relative to ``1 + max |bound|``.
        verify_dual_tol: accepted stationarity residual, relative to the size of the terms.
    """

    eps_abs: float = 1e-9
    eps_rel: float = 0.0
    # Every QP solved in the closed loops (benchmark, pushes up to 300 N, tight limits on both
    # robots) took <= 19 outer and <= 43 inner iterations in all; an undetected infeasible one
    # ran to proxsuite's limits instead (1000 outer: 80-600 ms, twice with the cold retry).
    max_iter: int = 50
    max_iter_in: int = 50
    check_duality_gap: bool = True
    verify_primal_tol: float = 1e-6
    verify_dual_tol: float = 1e-6


class QpWorkspace:
    """A proxsuite dense QP of fixed size, built once and warm-started every tick.

    Args:
        n_var: number of variables.
        n_in: number of inequality rows.
        settings: tolerances.
    """

    def __init__(self, n_var: int, n_in: int, settings: QpSettings | None = None) -> None:
        self.n_var, self.n_in = int(n_var), int(n_in)
        self.settings = settings or QpSettings()
        self._qp = proxsuite.proxqp.dense.QP(self.n_var, 0, self.n_in)
        s = self._qp.settings
        s.eps_abs = self.settings.eps_abs
        s.eps_rel = self.settings.eps_rel
        s.max_iter = self.settings.max_iter
        s.max_iter_in = self.settings.max_iter_in
        s.check_duality_gap = self.settings.check_duality_gap
        s.eps_duality_gap_abs = self.settings.eps_abs
        s.eps_duality_gap_rel = self.settings.eps_rel
        s.verbose = False
        s.compute_timings = False
        self._initialised = False
        self._warm = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._cold = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
        self._guess = self._cold
        self.solves = 0
        self.cold_retries = 0
        self._last_H: FloatArray | None = None
        self._last_g: FloatArray | None = None
        self._kkt_buffers = _KktBuffers(self.n_var, self.n_in)

    def reset(self) -> None:
        """Forget the warm start (next solve is cold)."""
        self._initialised = False

    def _run(self, p: QpProblem, warm: bool) -> tuple[FloatArray, FloatArray, str, int]:
        qp = self._qp
        if not self._initialised or not warm:
            qp.settings.initial_guess = self._guess = self._cold
            qp.init(p.H, p.g, None, None, p.C, p.l, p.u)
            self._initialised = True
            self._last_H = p.H
        else:
            if self._guess is not self._warm:  # a settings write costs a binding round trip
                qp.settings.initial_guess = self._guess = self._warm
            last = self._last_H
            # a fresh H (the weighted QP's) almost always differs in its first entry already
            same_H = p.H is last or (
                last is not None and p.H[0, 0] == last[0, 0] and np.array_equal(p.H, last)
            )
            same_g = p.g is self._last_g and not p.g.flags.writeable  # the constant cost
            qp.update(H=None if same_H else p.H, g=None if same_g else p.g, C=p.C, l=p.l, u=p.u)
        self._last_H, self._last_g = p.H, p.g
        qp.solve()
        r = qp.results
        info = r.info
        return r.x.copy(), r.z.copy(), _STATUS_NAMES[info.status], info.iter

    def check(self, problem: QpProblem, x: FloatArray, z: FloatArray) -> tuple[bool, Residuals]:
        """Verify a candidate: finite, primal feasible and KKT stationary within tolerance.

        Tolerances are relative: primal ``verify_primal_tol (1 + max finite |bound|)``, dual
        ``tol_d = verify_dual_tol (1 + max(|H x|, |g|, |C^T z|))``; complementarity row by row:
        each multiplier times its row's distance to the bound it pushes on within
        ``tol_d (1 + |that bound|)`` (1 for an infinite bound, so a multiplier on one is
        rejected).  Scaled by the largest bound instead (the torque limits, ~860), it accepted
        a stale warm start whose multiplier sat on a CLF row of bound ~1e-3 that had become
        inactive, mu 8.8e-3 from the optimum.
        """
        if not math.isfinite(float(np.add.reduce(x) + np.add.reduce(z))):
            return False, Residuals(np.inf, np.inf, np.inf, np.inf)
        n = x.shape[0]
        b = self._kkt_buffers
        terms = b.terms
        np.dot(problem.H, x, out=terms[:n])
        np.dot(problem.C.T, z, out=terms[n : 2 * n])
        terms[2 * n : 3 * n] = problem.g
        res = _kkt(problem, x, z, b)
        scale_p = 1.0 + problem.max_finite_bound()
        scale_d = 1.0 + float(_max(terms[: 3 * n]))  # max(|H x|, |C^T z|, |g|)
        tol_p = self.settings.verify_primal_tol * scale_p
        tol_d = self.settings.verify_dual_tol * scale_d
        ok = res.primal <= tol_p and res.dual <= tol_d and res.sign <= tol_d
        if ok and res.complementarity > tol_d:  # row by row, against each row's own bound
            k = z.shape[0]
            bound = b.bounds
            np.abs(problem.u, out=bound[:k])
            np.abs(problem.l, out=bound[k:])
            bound[bound >= INF] = 0.0
            bound += 1.0
            np.divide(b.w, bound, out=bound)  # the signed products of _kkt, scaled
            ok = max(float(_max(bound[:k])), -float(_min(bound[k:]))) <= tol_d
        return ok, res

    def solve(self, problem: QpProblem) -> QpSolution:
        """Solve warm-started, verify, retry cold once; raise :class:`NoSolutionFound`.

        The first solve, and the first after a rejected one, is cold and not retried.
        """
        if problem.n_var != self.n_var or problem.n_in != self.n_in:
            raise ValueError(
                f"problem size ({problem.n_var}, {problem.n_in}) != workspace "
                f"({self.n_var}, {self.n_in})"
            )
        if not problem.is_finite():
            raise NoSolutionFound("QP data not finite", problem, "NOT_RUN")
        t0 = time.perf_counter()
        self.solves += 1
        warm = self._initialised  # after a rejected solve the first run is cold already
        x, z, status, it = self._run(problem, warm=True)
        ok, res = self.check(problem, x, z)
        cold = False
        # a rejected warm start (including a warm-started PRIMAL_INFEASIBLE, seen false on
        # feasible problems) is retried cold once; a rejected cold run would only repeat itself
        if not ok and warm:
            cold = True
            self.cold_retries += 1
            x, z, status, it2 = self._run(problem, warm=False)
            it += it2
            ok, res = self.check(problem, x, z)
        dt = time.perf_counter() - t0
        if not ok or status not in ("PROXQP_SOLVED", "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE"):
            self._initialised = False  # never warm-start from a rejected iterate
            raise NoSolutionFound(
                f"QP not solved: status {status}, residuals {res}", problem, status, res
            )
        return QpSolution(x, z, status, it, dt, res, cold)
