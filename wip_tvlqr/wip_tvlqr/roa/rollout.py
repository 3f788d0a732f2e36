"""Batched RK4 of the TRUE closed loop (saturated TVLQR), to check certificates against."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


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
