"""Taylor polynomial f^ of the closed-loop deviation dynamics (eqs. 29, 38), and its
restriction to a subset of the states."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_tvlqr.roa.lyapunov import basis_degree
from wip_tvlqr.sos import MonomialBasis

FloatArray = NDArray[np.float64]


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
    d = basis_degree(n, fhat.shape[1])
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
