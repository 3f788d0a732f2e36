"""Actuator torque limits as an object: the map of eq. (3) from Gamma to the actuators, the
bounds ``|tau_j| <= u_m,j``, and their forms the QPs (eq. 28, weighted QP of [8]) and the
controllers' closed-form checks need.

The actuators are ``tau = [tau_L, tau_R, tau_2 ... tau_n]`` (planar: ``[tau_wheel, tau_2 ...
tau_n]``); the controllers work on ``Gamma = [tau_1 ... tau_n]`` of eq. (3), so the wheel torques
are recovered from ``tau_1`` and ``tau_0`` (eq. 3 inverted): ``tau = T Gamma + t0 tau_0``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

_any = np.logical_or.reduce  # the ufunc reduction directly: ndarray.any goes through a wrapper


@dataclass
class TorqueLimits:
    """Actuator torque limits as QP inequalities (eq. 28, first two rows).

    ``tau = T Gamma + t0 tau_0`` maps Gamma = [tau_1 ... tau_n] and the spin torque tau_0 of
    eq. (3) to the actuators; the limits are ``|tau_j| <= u_m,j``.

    Attributes:
        gamma_to_tau: T (n_act, n).
        tau0_to_tau: t0 (n_act,).
        limits: u_m (n_act,) [N m].
        names: actuator names (n_act).
    """

    gamma_to_tau: FloatArray
    tau0_to_tau: FloatArray
    limits: FloatArray
    names: tuple[str, ...] = field(default_factory=tuple)

    @classmethod
    def from_tau_map(
        cls,
        tau_from_gamma: Callable[[FloatArray, float], FloatArray],
        n: int,
        limits: ArrayLike,
        names: Sequence[str],
        scale: float = 1.0,
    ) -> TorqueLimits:
        """Probe the (affine) eq.-(3) inverse ``tau_from_gamma(Gamma, tau_0)`` once.

        Args:
            tau_from_gamma: the model's map from (Gamma, tau_0) to actuator torques.
            n: len(Gamma).
            limits: u_m per actuator [N m].
            names: actuator names.
            scale: multiplies every limit (e.g. < 1 for a safety margin or a tight-limit test).
        """
        zero = np.asarray(tau_from_gamma(np.zeros(n), 0.0), dtype=float)
        cols = [np.asarray(tau_from_gamma(e, 0.0), dtype=float) - zero for e in np.eye(n)]
        T = np.column_stack(cols)
        t0 = np.asarray(tau_from_gamma(np.zeros(n), 1.0), dtype=float) - zero
        um = scale * np.asarray(limits, dtype=float)
        if um.shape != (T.shape[0],) or np.any(um <= 0.0):
            raise ValueError(f"limits must be {T.shape[0]} positive values, got {um}")
        return cls(T, t0, um, tuple(names))

    @property
    def n_act(self) -> int:
        """Number of actuators."""
        return int(self.limits.shape[0])

    def actuator_torques(self, gamma: FloatArray, tau0: float) -> FloatArray:
        """tau = T Gamma + t0 tau_0 [N m]."""
        tau = self.gamma_to_tau @ gamma
        if tau0 != 0.0:
            tau += self.tau0_to_tau * tau0
        return tau

    def inequalities(
        self, A_gamma: FloatArray, b_gamma: FloatArray, tau0: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Rows ``l <= C x <= u`` of ``|T (A_gamma x + b_gamma) + t0 tau_0| <= u_m``."""
        C = self.gamma_to_tau @ A_gamma
        offset = self.gamma_to_tau @ b_gamma + self.tau0_to_tau * tau0
        return C, -self.limits - offset, self.limits - offset

    def gamma_box(self, tau0: float) -> tuple[FloatArray, FloatArray] | None:
        """The limits as a box ``lo <= Gamma <= hi`` when every actuator depends on one Gamma
        component (true for eq. 3: tau_L, tau_R on tau_1 only, tau_j = tau_j otherwise).

        Returns None when T is not separable; an empty box has some ``lo > hi``.
        """
        T = self.gamma_to_tau
        n = T.shape[1]
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        offset = self.tau0_to_tau * tau0
        for row in range(T.shape[0]):
            nz = np.flatnonzero(T[row])
            if nz.size != 1:
                if nz.size == 0 and abs(offset[row]) <= self.limits[row]:
                    continue
                return None
            j, t = int(nz[0]), float(T[row, nz[0]])
            a = (-self.limits[row] - offset[row]) / t
            b = (self.limits[row] - offset[row]) / t
            lo[j], hi[j] = max(lo[j], min(a, b)), min(hi[j], max(a, b))
        return lo, hi

    def min_over_limits(self, c: FloatArray, tau0: float) -> float | None:
        """min of ``c @ Gamma`` over the torque limits (exact LP on the box), None if unknown;
        +inf if the limits themselves are infeasible."""
        box = self.gamma_box(tau0)
        if box is None:
            return None
        lo, hi = box
        if np.any(lo > hi):
            return float("inf")
        return float(np.sum(np.minimum(c * lo, c * hi)))

    def within(self, tau: FloatArray) -> bool:
        """True when every ``|tau_j| <= u_m,j`` (no tolerance)."""
        return not _any(np.abs(tau) > self.limits)

    def clip(self, tau: FloatArray) -> FloatArray:
        """Element-wise saturation of actuator torques."""
        return np.clip(tau, -self.limits, self.limits)

    def active(self, tau: FloatArray, rel_tol: float = 1e-6) -> tuple[str, ...]:
        """Names of actuators at (or beyond) their limit."""
        hit = np.abs(tau) >= self.limits * (1.0 - rel_tol)
        if not _any(hit):
            return ()
        return tuple(self.names[i] if i < len(self.names) else str(i) for i in np.flatnonzero(hit))
