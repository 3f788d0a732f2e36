"""Quadratic tracking cost on the lagged-control state z = [X, u_prev] (eq. 6 / eq. 32 with [8]'s
penalties).

Stage k (k = 0..N-1), e = X_k - X_ref[k]:
    l_k = dt [ e^T W_k e + (u_k - u_ref[k])^T R (u_k - u_ref[k])
               + (u_k - u_prev)^T R_d (u_k - u_prev) ]
with W_k = diag(Q) except that the ``theta`` weight is multiplied by ``negative_theta_factor``
where ``penalised_theta_side * e_theta > 0`` (reference [8]'s extra penalty on negative theta;
[8]'s sign of theta is not documented, see ``PlannerSettings.penalised_theta_side``).
Terminal: l_N = e_N^T diag(Q_f) e_N.  Values and derivatives in separate methods.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


class TrackingCost:
    """Quadratic tracking cost with [8]'s control-change penalty and negative-theta factor.

    Args:
        state_weights: running diag(Q), shape (nx,).
        terminal_weights: diag(Q_f), shape (nx,).
        control_weights: diag(R), shape (nu,).
        control_change_weights: diag(R_d), shape (nu,).
        dt_s: knot spacing [s] (running terms are dt-weighted, an integral of eq. 32).
        X_ref: reference states, shape (N + 1, nx) (a single goal is broadcast).
        u_ref: reference controls, shape (N, nu) (default zeros).
        theta_index: index of theta in X (None: no asymmetric factor).
        negative_theta_factor: multiplier of the theta weight on the penalised side.
        penalised_theta_side: -1: factor where theta - theta_ref < 0; +1: where it is > 0.
    """

    def __init__(
        self,
        state_weights: ArrayLike,
        terminal_weights: ArrayLike,
        control_weights: ArrayLike,
        control_change_weights: ArrayLike,
        dt_s: float,
        X_ref: ArrayLike,
        u_ref: ArrayLike | None = None,
        theta_index: int | None = None,
        negative_theta_factor: float = 1.0,
        penalised_theta_side: float = -1.0,
    ) -> None:
        self.Q = np.asarray(state_weights, dtype=float)
        self.Qf = np.asarray(terminal_weights, dtype=float)
        self.R = np.asarray(control_weights, dtype=float)
        self.Rd = np.asarray(control_change_weights, dtype=float)
        self.nx = self.Q.shape[0]
        self.nu = self.R.shape[0]
        self.dt_s = float(dt_s)
        self.X_ref = np.asarray(X_ref, dtype=float)
        self.u_ref = None if u_ref is None else np.asarray(u_ref, dtype=float)
        self.theta_index = theta_index
        self.negative_theta_factor = float(negative_theta_factor)
        self.penalised_theta_side = float(penalised_theta_side)

    def _ref(self, n_knots: int) -> tuple[FloatArray, FloatArray]:
        X_ref = np.broadcast_to(self.X_ref, (n_knots + 1, self.nx))
        u_ref = (
            np.zeros((n_knots, self.nu))
            if self.u_ref is None
            else np.broadcast_to(self.u_ref, (n_knots, self.nu))
        )
        return X_ref, u_ref

    def _weights(self, e: FloatArray, base: FloatArray) -> FloatArray:
        W = np.broadcast_to(base, e.shape).copy()
        if self.theta_index is not None and self.negative_theta_factor != 1.0:
            i = self.theta_index
            W[..., i] = np.where(
                e[..., i] * self.penalised_theta_side > 0.0,
                base[i] * self.negative_theta_factor,
                base[i],
            )
        return W

    # ------------------------------------------------------------------ values
    def total(self, Z: ArrayLike, U: ArrayLike) -> float:
        """Sum of stage and terminal costs for Z (N + 1, nx + nu), U (N, nu); inf if not finite."""
        Z = np.asarray(Z, dtype=float)
        if not np.all(np.isfinite(Z)):
            return float("inf")
        U = np.asarray(U, dtype=float)
        N = U.shape[0]
        X_ref, u_ref = self._ref(N)
        n = self.nx
        e = Z[:, :n] - X_ref
        W = self._weights(e[:-1], self.Q)
        du = U - u_ref
        dd = U - Z[:-1, n:]
        with np.errstate(over="ignore", invalid="ignore"):  # diverged trial rollouts -> inf
            running = np.sum(W * e[:-1] ** 2) + np.sum(self.R * du**2) + np.sum(self.Rd * dd**2)
            Wf = self._weights(e[-1], self.Qf)
            total = float(self.dt_s * running + np.sum(Wf * e[-1] ** 2))
        return total if np.isfinite(total) else float("inf")

    # ------------------------------------------------------------------ derivatives
    def running_derivatives(
        self, Z: ArrayLike, U: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """(l_z, l_u, l_zz, l_uu, l_uz) at the N stage knots (Z has N + 1 rows)."""
        Z = np.asarray(Z, dtype=float)
        U = np.asarray(U, dtype=float)
        N = U.shape[0]
        X_ref, u_ref = self._ref(N)
        n, m, h = self.nx, self.nu, self.dt_s
        e = Z[:N, :n] - X_ref[:N]
        W = self._weights(e, self.Q)
        dd = U - Z[:N, n:]
        lz = np.zeros((N, n + m))
        lz[:, :n] = 2.0 * h * W * e
        lz[:, n:] = -2.0 * h * self.Rd * dd
        lu = 2.0 * h * (self.R * (U - u_ref) + self.Rd * dd)
        lzz = np.zeros((N, n + m, n + m))
        idx = np.arange(n)
        lzz[:, idx, idx] = 2.0 * h * W
        jdx = np.arange(n, n + m)
        lzz[:, jdx, jdx] = 2.0 * h * self.Rd
        luu = np.zeros((N, m, m))
        kdx = np.arange(m)
        luu[:, kdx, kdx] = 2.0 * h * (self.R + self.Rd)
        luz = np.zeros((N, m, n + m))
        luz[:, kdx, n + kdx] = -2.0 * h * self.Rd
        return lz, lu, lzz, luu, luz

    def terminal_derivatives(
        self, z_final: ArrayLike, n_knots: int
    ) -> tuple[FloatArray, FloatArray]:
        """(V_z, V_zz) of the terminal cost at z_N."""
        z = np.asarray(z_final, dtype=float)
        X_ref, _ = self._ref(n_knots)
        n, m = self.nx, self.nu
        e = z[:n] - X_ref[-1]
        Wf = self._weights(e, self.Qf)
        Vz = np.zeros(n + m)
        Vz[:n] = 2.0 * Wf * e
        Vzz = np.zeros((n + m, n + m))
        Vzz[np.arange(n), np.arange(n)] = 2.0 * Wf
        return Vz, Vzz
