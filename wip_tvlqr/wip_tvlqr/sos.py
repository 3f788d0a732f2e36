"""Small sum-of-squares (SOS) toolkit: dense polynomials, Gram maps and a Clarabel SDP back end.

This module is the numerical engine behind the region-of-attraction certificates of
:mod:`wip_tvlqr.roa` (paper sections III-C and V, eqs. (37)-(39)).  It deliberately stays small:

* polynomials in ``n`` variables are dense coefficient vectors over the graded-lexicographic list
  of all monomials of degree ``<= D`` (:class:`MonomialBasis`);
* a polynomial ``p`` is SOS iff ``p = m(x)^T G m(x)`` with ``G`` positive semidefinite, ``m`` a
  vector of monomials; :meth:`MonomialBasis.gram_map` gives the linear map from the entries of
  ``G`` (in Clarabel's scaled upper-triangular column-major order) to the coefficients of ``p``;
* :class:`SdpProblem` collects linear equalities and PSD blocks and solves
  ``min c^T z  s.t.  A z = b,  svec blocks of z PSD`` with Clarabel (already a cvxpy dependency
  of this project, so no new package is needed).

No symbolic algebra is used here; the Taylor expansion of the dynamics (eq. 38) lives in
:mod:`wip_tvlqr.roa`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache

import clarabel
import numpy as np
import scipy.sparse as sp

__all__ = [
    "MonomialBasis",
    "SdpProblem",
    "SdpResult",
    "monomials",
    "svec_index",
]

_SQRT2 = math.sqrt(2.0)


@lru_cache(maxsize=64)
def monomials(n: int, max_deg: int, min_deg: int = 0) -> tuple[tuple[int, ...], ...]:
    """All exponent tuples of ``n`` variables with ``min_deg <= degree <= max_deg``.

    Ordered by degree, then reverse-lexicographically (``x1`` before ``x2``), so the first
    entries are ``1, x1, ..., xn, x1^2, x1 x2, ...``.
    """
    out: list[tuple[int, ...]] = []
    for d in range(min_deg, max_deg + 1):
        for combo in itertools.combinations_with_replacement(range(n), d):
            e = [0] * n
            for i in combo:
                e[i] += 1
            out.append(tuple(e))
    return tuple(out)


def svec_index(k: int) -> list[tuple[int, int]]:
    """Entries ``(i, j)``, ``i <= j``, of a ``k x k`` symmetric matrix in Clarabel's order.

    Clarabel's ``PSDTriangleConeT`` takes the upper triangle column by column with the
    off-diagonal entries scaled by ``sqrt(2)``.
    """
    return [(i, j) for j in range(k) for i in range(j + 1)]


def svec_to_mat(v: np.ndarray, k: int) -> np.ndarray:
    """Symmetric matrix from its (unscaled) upper-triangular column-major entries."""
    G = np.zeros((k, k))
    for val, (i, j) in zip(v, svec_index(k), strict=True):
        G[i, j] = val
        G[j, i] = val
    return G


@lru_cache(maxsize=16)
def _product_table(n: int, max_deg: int) -> np.ndarray:
    """``table[i, j]`` = index of monomial_i * monomial_j (``-1`` beyond ``max_deg``)."""
    ms = monomials(n, max_deg)
    index = {m: i for i, m in enumerate(ms)}
    E = np.array(ms, dtype=np.int64).reshape(len(ms), n)
    table = np.full((len(ms), len(ms)), -1, dtype=np.int64)
    deg = E.sum(axis=1)
    for i in range(len(ms)):
        ok = np.nonzero(deg + deg[i] <= max_deg)[0]
        for j in ok:
            table[i, j] = index[tuple((E[i] + E[j]).tolist())]
    return table


@dataclass(frozen=True)
class MonomialBasis:
    """Dense coefficient space of polynomials in ``n`` variables with degree ``<= max_deg``."""

    n: int
    max_deg: int
    monos: tuple[tuple[int, ...], ...] = field(init=False, repr=False)
    index: dict[tuple[int, ...], int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Build the monomial list and its reverse index."""
        ms = monomials(self.n, self.max_deg)
        object.__setattr__(self, "monos", ms)
        object.__setattr__(self, "index", {m: i for i, m in enumerate(ms)})

    @property
    def size(self) -> int:
        """Number of monomials (length of a coefficient vector)."""
        return len(self.monos)

    def zeros(self) -> np.ndarray:
        """Coefficient vector of the zero polynomial."""
        return np.zeros(self.size)

    def from_dict(self, terms: dict[tuple[int, ...], float]) -> np.ndarray:
        """Coefficient vector from ``{exponent: coefficient}``; raises if a degree is too high."""
        c = self.zeros()
        for m, v in terms.items():
            c[self.index[m]] += v
        return c

    def quadratic(self, P: np.ndarray) -> np.ndarray:
        """Coefficients of ``x^T P x`` (P symmetrised)."""
        P = 0.5 * (np.asarray(P, float) + np.asarray(P, float).T)
        c = self.zeros()
        for i in range(self.n):
            for j in range(self.n):
                e = [0] * self.n
                e[i] += 1
                e[j] += 1
                c[self.index[tuple(e)]] += P[i, j]
        return c

    def linear(self, a: np.ndarray) -> np.ndarray:
        """Coefficients of ``a^T x``."""
        c = self.zeros()
        for i in range(self.n):
            e = [0] * self.n
            e[i] = 1
            c[self.index[tuple(e)]] += a[i]
        return c

    def constant(self, v: float) -> np.ndarray:
        """Coefficients of the constant polynomial ``v``."""
        c = self.zeros()
        c[0] = v
        return c

    def degree(self, c: np.ndarray, tol: float = 0.0) -> int:
        """Total degree of ``c`` (``-1`` for the zero polynomial)."""
        nz = np.nonzero(np.abs(c) > tol)[0]
        return max((sum(self.monos[i]) for i in nz), default=-1)

    def mul(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Product of two polynomials; raises ``ValueError`` if the result exceeds ``max_deg``."""
        ia = np.nonzero(a)[0]
        ib = np.nonzero(b)[0]
        c = self.zeros()
        if ia.size == 0 or ib.size == 0:
            return c
        idx = _product_table(self.n, self.max_deg)[np.ix_(ia, ib)]
        if np.any(idx < 0):
            raise ValueError("product exceeds the basis degree")
        np.add.at(c, idx.ravel(), np.outer(a[ia], b[ib]).ravel())
        return c

    def substitute_linear(self, c: np.ndarray, T: np.ndarray) -> np.ndarray:
        """Coefficients of ``q(z) = p(T z)`` (same degree; exact up to rounding)."""
        T = np.asarray(T, float)
        lin = [self.linear(T[i]) for i in range(self.n)]
        powers: list[list[np.ndarray]] = []
        for i in range(self.n):
            pw = [self.constant(1.0)]
            for _ in range(self.max_deg):
                pw.append(self.mul(pw[-1], lin[i]))
            powers.append(pw)
        out = self.zeros()
        for j in np.nonzero(c)[0]:
            term = self.constant(c[j])
            for i, e in enumerate(self.monos[j]):
                if e:
                    term = self.mul(term, powers[i][e])
            out += term
        return out

    def mul_matrix(self, p: np.ndarray, src: MonomialBasis) -> np.ndarray:
        """Matrix ``M`` with ``M @ q == coeffs(p * q)`` for ``q`` in the space ``src``."""
        M = np.zeros((self.size, src.size))
        ip = np.nonzero(p)[0]
        for j, mj in enumerate(src.monos):
            for i in ip:
                m = tuple(a + b for a, b in zip(self.monos[i], mj, strict=True))
                M[self.index[m], j] += p[i]
        return M

    def gram_map(self, basis: tuple[tuple[int, ...], ...]) -> np.ndarray:
        """Matrix mapping the unscaled svec entries of ``G`` to the coefficients of ``m^T G m``.

        ``m`` is the monomial vector ``basis``; entries are ordered as :func:`svec_index`.
        """
        k = len(basis)
        idx = svec_index(k)
        M = np.zeros((self.size, len(idx)))
        for col, (i, j) in enumerate(idx):
            m = tuple(a + b for a, b in zip(basis[i], basis[j], strict=True))
            M[self.index[m], col] += 1.0 if i == j else 2.0
        return M

    def evaluate(self, c: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Evaluate at points ``X`` of shape ``(n,)`` or ``(N, n)``."""
        X = np.atleast_2d(np.asarray(X, float))
        nz = np.nonzero(c)[0]
        out = np.zeros(X.shape[0])
        for i in nz:
            out += c[i] * np.prod(X ** np.asarray(self.monos[i]), axis=1)
        return out

    def jacobian_at_zero(self, c: np.ndarray) -> np.ndarray:
        """Gradient of the polynomial at the origin."""
        g = np.zeros(self.n)
        for i in range(self.n):
            e = [0] * self.n
            e[i] = 1
            g[i] = c[self.index[tuple(e)]]
        return g

    def quadratic_part(self, c: np.ndarray) -> np.ndarray:
        """Symmetric matrix ``P`` of the homogeneous degree-2 part ``x^T P x`` of ``c``."""
        P = np.zeros((self.n, self.n))
        for i in range(self.n):
            for j in range(i, self.n):
                e = [0] * self.n
                e[i] += 1
                e[j] += 1
                v = c[self.index[tuple(e)]]
                if i == j:
                    P[i, i] = v
                else:
                    P[i, j] = P[j, i] = 0.5 * v
        return P


@dataclass
class SdpResult:
    """Outcome of :meth:`SdpProblem.solve`."""

    status: str
    z: np.ndarray
    obj: float
    solve_time_s: float

    @property
    def ok(self) -> bool:
        """True for Clarabel's ``Solved`` (``AlmostSolved`` is reported but not trusted)."""
        return self.status == "Solved"


class SdpProblem:
    """``min c^T z`` subject to linear equalities, bounds ``z_i <= u_i`` and PSD svec blocks.

    Variables are allocated with :meth:`add_free` and :meth:`add_psd`; constraints are dense
    row blocks.  Solved by Clarabel with default (1e-8) tolerances; an "AlmostSolved" answer is
    retried without equilibration, then with 1e-7 tolerances (see :meth:`solve`).
    """

    def __init__(self) -> None:
        """Start an empty problem."""
        self.nv = 0
        self._psd: list[tuple[int, int]] = []  # (first index, k)
        self._eq_A: list[np.ndarray] = []
        self._eq_cols: list[np.ndarray] = []
        self._eq_b: list[np.ndarray] = []
        self._ub: list[tuple[int, float]] = []
        self.c: dict[int, float] = {}

    def add_free(self, k: int) -> np.ndarray:
        """Allocate ``k`` free scalar variables; returns their indices."""
        idx = np.arange(self.nv, self.nv + k)
        self.nv += k
        return idx

    def add_psd(self, k: int) -> np.ndarray:
        """Allocate a ``k x k`` PSD matrix as ``k(k+1)/2`` unscaled svec entries."""
        m = k * (k + 1) // 2
        idx = self.add_free(m)
        self._psd.append((int(idx[0]), k))
        return idx

    def add_eq(self, A: np.ndarray, cols: np.ndarray, b: np.ndarray) -> None:
        """Add ``A @ z[cols] == b`` (A dense, rows = equations)."""
        self._eq_A.append(np.asarray(A, float))
        self._eq_cols.append(np.asarray(cols, int))
        self._eq_b.append(np.asarray(b, float))

    def add_upper(self, i: int, ub: float) -> None:
        """Add the bound ``z_i <= ub``."""
        self._ub.append((int(i), float(ub)))

    def set_objective(self, coeffs: dict[int, float]) -> None:
        """Minimise ``sum coeffs[i] * z_i``."""
        self.c = dict(coeffs)

    def solve(self, verbose: bool = False) -> SdpResult:
        """Assemble ``A z + s = b`` with zero, nonnegative and PSD cones and call Clarabel."""
        rows, cols, vals, b = [], [], [], []
        r0 = 0
        for A, cidx, bb in zip(self._eq_A, self._eq_cols, self._eq_b, strict=True):
            rr, cc = np.nonzero(A)
            rows.append(rr + r0)
            cols.append(cidx[cc])
            vals.append(A[rr, cc])
            b.append(bb)
            r0 += A.shape[0]
        n_eq = r0
        for i, ub in self._ub:
            rows.append(np.array([r0]))
            cols.append(np.array([i]))
            vals.append(np.array([1.0]))
            b.append(np.array([ub]))
            r0 += 1
        cones: list[object] = []
        if n_eq:
            cones.append(clarabel.ZeroConeT(n_eq))
        if self._ub:
            cones.append(clarabel.NonnegativeConeT(len(self._ub)))
        for first, k in self._psd:
            m = k * (k + 1) // 2
            scale = np.array([1.0 if i == j else _SQRT2 for (i, j) in svec_index(k)])
            rows.append(np.arange(r0, r0 + m))
            cols.append(np.arange(first, first + m))
            vals.append(-scale)
            b.append(np.zeros(m))
            r0 += m
            cones.append(clarabel.PSDTriangleConeT(k))
        A = sp.csc_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(r0, self.nv),
        )
        q = np.zeros(self.nv)
        for i, v in self.c.items():
            q[i] = v
        P = sp.csc_matrix((self.nv, self.nv))
        bvec = np.concatenate(b)
        res = _clarabel(P, q, A, bvec, cones, verbose)
        # Clarabel's "AlmostSolved" occurs at isolated problem data (it disappears when the data
        # moves by 1e-12); retry without Ruiz equilibration, then with 1e-7 tolerances.
        for attempt in ({"equilibrate_enable": False}, _LOOSE):
            if res.status in ("Solved", "PrimalInfeasible", "DualInfeasible"):
                break
            retry = _clarabel(P, q, A, bvec, cones, verbose, **attempt)
            retry.solve_time_s += res.solve_time_s
            res = retry
        return res


_LOOSE = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}


def _clarabel(
    P: sp.csc_matrix,
    q: np.ndarray,
    A: sp.csc_matrix,
    b: np.ndarray,
    cones: list[object],
    verbose: bool,
    **overrides: float | bool,
) -> SdpResult:
    settings = clarabel.DefaultSettings()
    settings.verbose = verbose
    for key, value in overrides.items():
        setattr(settings, key, value)
    solver = clarabel.DefaultSolver(P, q, A, b, cones, settings)
    sol = solver.solve()
    z = np.asarray(sol.x, float)
    return SdpResult(str(sol.status), z, float(sol.obj_val), float(sol.solve_time))
