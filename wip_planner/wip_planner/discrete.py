"""Discretisation of the simplified model: RK4 with zero-order-hold controls, and its Jacobians.

x_{k+1} = F(x_k, u_k) = x + h/6 (k1 + 2 k2 + 2 k3 + k4) of X_dot = f(X, u) (section II-B),
with the Jacobians F_x, F_u by the chain rule through the four stages, batched over knots.
An augmented variant carries the previous control in the state so that a control-change penalty
(reference [8]) is an ordinary stage cost.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_planner.model import WipModel

FloatArray = NDArray[np.float64]


class Rk4Dynamics:
    """x_{k+1} = F(x_k, u_k), classical RK4 over one step of ``dt_s``.

    Args:
        model: the continuous simplified model.
        dt_s: step length [s].
    """

    def __init__(self, model: WipModel, dt_s: float) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        self.model = model
        self.dt_s = float(dt_s)
        self.nx = model.nx
        self.nu = model.nu

    def step(self, x: Sequence[float], u: Sequence[float]) -> list[float]:
        """One step on plain floats (fast path for sequential rollouts)."""
        if self.model.planar:
            return self._step_planar(x, u)
        h = self.dt_s
        f = self.model.f_components
        k1 = f(x, u)
        k2 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True)], u)
        k3 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True)], u)
        k4 = f([xi + h * ki for xi, ki in zip(x, k3, strict=True)], u)
        h6 = h / 6.0
        return [
            xi + h6 * (a + 2.0 * b + 2.0 * c + d)
            for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
        ]

    def _step_planar(self, x: Sequence[float], u: Sequence[float]) -> list[float]:
        """RK4 of the planar f with the stages inlined (same arithmetic as ``f_components``)."""
        h = self.dt_s
        f = self.model.f_components
        x0, x1, x2, x3 = x
        _, _, a1, b1 = f(x, u)
        h2 = 0.5 * h
        _, _, a2, b2 = f((0.0, x1 + h2 * x3, x2 + h2 * a1, x3 + h2 * b1), u)
        _, _, a3, b3 = f((0.0, x1 + h2 * (x3 + h2 * b1), x2 + h2 * a2, x3 + h2 * b2), u)
        _, _, a4, b4 = f((0.0, x1 + h * (x3 + h2 * b2), x2 + h * a3, x3 + h * b3), u)
        h6 = h / 6.0
        # position derivatives of the stages are the stage velocities
        v1, v2, v3, v4 = x2, x2 + h2 * a1, x2 + h2 * a2, x2 + h * a3
        w1, w2, w3, w4 = x3, x3 + h2 * b1, x3 + h2 * b2, x3 + h * b3
        return [
            x0 + h6 * (v1 + 2.0 * v2 + 2.0 * v3 + v4),
            x1 + h6 * (w1 + 2.0 * w2 + 2.0 * w3 + w4),
            x2 + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            x3 + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
        ]

    def step_batch(self, X: ArrayLike, U: ArrayLike) -> FloatArray:
        """F(X, U) batched over leading dimensions."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        h, f = self.dt_s, self.model.f
        k1 = f(X, U)
        k2 = f(X + 0.5 * h * k1, U)
        k3 = f(X + 0.5 * h * k2, U)
        k4 = f(X + h * k3, U)
        return X + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def rollout(self, x0: ArrayLike, U: ArrayLike) -> FloatArray:
        """States X[0..N] from x0 under controls U[0..N-1] (shape (N, nu))."""
        U = np.asarray(U, dtype=float)
        xs = [list(np.asarray(x0, dtype=float))]
        for u in U.tolist():
            xs.append(self.step(xs[-1], u))
        return np.array(xs)

    def derivatives(self, X: ArrayLike, U: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(F_x, F_u) at every knot: X (N, nx), U (N, nu) -> (N, nx, nx), (N, nx, nu)."""
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        h, m = self.dt_s, self.model
        eye = np.eye(self.nx)
        k1 = m.f(X, U)
        A1, B1 = m.derivatives(X, U)
        X2 = X + 0.5 * h * k1
        k2 = m.f(X2, U)
        A2, B2 = m.derivatives(X2, U)
        X3 = X + 0.5 * h * k2
        k3 = m.f(X3, U)
        A3, B3 = m.derivatives(X3, U)
        X4 = X + h * k3
        A4, B4 = m.derivatives(X4, U)
        D1x, D1u = A1, B1
        D2x = A2 @ (eye + 0.5 * h * D1x)
        D2u = A2 @ (0.5 * h * D1u) + B2
        D3x = A3 @ (eye + 0.5 * h * D2x)
        D3u = A3 @ (0.5 * h * D2u) + B3
        D4x = A4 @ (eye + h * D3x)
        D4u = A4 @ (h * D3u) + B4
        Fx = eye + h / 6.0 * (D1x + 2.0 * D2x + 2.0 * D3x + D4x)
        Fu = h / 6.0 * (D1u + 2.0 * D2u + 2.0 * D3u + D4u)
        return Fx, Fu


class LaggedControlDynamics:
    """Augmented dynamics z = [x, u_prev]: z_{k+1} = [F(x_k, u_k), u_k].

    Lets the control-change penalty |u_k - u_{k-1}|^2 of reference [8] enter as a stage cost.
    """

    def __init__(self, inner: Rk4Dynamics) -> None:
        self.inner = inner
        self.dt_s = inner.dt_s
        self.nx = inner.nx + inner.nu
        self.nu = inner.nu
        self._n = inner.nx

    def step(self, z: Sequence[float], u: Sequence[float]) -> list[float]:
        """One step on plain floats."""
        return [*self.inner.step(z[: self._n], u), *u]

    def rollout(self, z0: ArrayLike, U: ArrayLike) -> FloatArray:
        """States z[0..N] from z0 under U (N, nu)."""
        U = np.asarray(U, dtype=float)
        zs = [list(np.asarray(z0, dtype=float))]
        for u in U.tolist():
            zs.append(self.step(zs[-1], u))
        return np.array(zs)

    def derivatives(self, Z: ArrayLike, U: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(F_z, F_u) batched: (N, nz, nz), (N, nz, nu)."""
        Z = np.asarray(Z, dtype=float)
        n, m = self._n, self.nu
        Fx, Fu = self.inner.derivatives(Z[..., :n], U)
        shape = Z.shape[:-1]
        Fz = np.zeros((*shape, self.nx, self.nx))
        Fz[..., :n, :n] = Fx
        Fzu = np.zeros((*shape, self.nx, m))
        Fzu[..., :n, :] = Fu
        Fzu[..., n:, :] = np.eye(m)
        return Fz, Fzu
