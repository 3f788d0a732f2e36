"""The Lyapunov candidate V~ = Xbar^T Sbar Xbar of eq. (37) and what the SOS programs need of
it: its derivative along f^ (eq. 38), the whitening change of variables, the Riccati S_dot
(eq. 34) and the input-limit level."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_tvlqr.sos import MonomialBasis, monomials

FloatArray = NDArray[np.float64]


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
    d_f = basis_degree(n, fhat.shape[1])
    deg = out_degree if out_degree is not None else d_f + 1
    basis = MonomialBasis(n, deg)
    fb = MonomialBasis(n, d_f)
    V = basis.quadratic(S)
    Vdot = basis.quadratic(np.asarray(S_dot, float)) if S_dot is not None else basis.zeros()
    for i in range(n):
        fi = np.zeros(basis.size)
        for j, m in enumerate(fb.monos):
            if fhat[i, j] != 0.0:
                fi[basis.index[m]] = fhat[i, j]
        Vdot += basis.mul(basis.linear(2.0 * S[i]), fi)
    return basis, V, Vdot


def symmetric_part(S: ArrayLike) -> NDArray[np.float64]:
    """``(S + S^T) / 2`` as float64, of a matrix or of a stack of matrices (last two axes)."""
    A = np.asarray(S, float)
    return 0.5 * (A + np.swapaxes(A, -1, -2))


@overload
def whiten(
    S: np.ndarray, fhat: np.ndarray, S_dot: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...
@overload
def whiten(
    S: np.ndarray, fhat: np.ndarray, S_dot: None = None
) -> tuple[np.ndarray, np.ndarray, None, np.ndarray]: ...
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
    fb = MonomialBasis(n, basis_degree(n, fhat.shape[1]))
    sub = np.array([fb.substitute_linear(fhat[i], T) for i in range(n)])
    g = Tinv @ sub
    Sd = None if S_dot is None else T @ S_dot @ T
    return np.eye(n), g, Sd, T


def basis_degree(n: int, size: int) -> int:
    """Degree of the full monomial basis in ``n`` variables that has ``size`` monomials."""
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
