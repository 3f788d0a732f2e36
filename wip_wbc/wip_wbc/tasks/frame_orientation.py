"""Orientation of a frame in frame 0, error by the SO(3) log map (Pinocchio's ``log3``).

The inverse left Jacobian ``J_l^-1`` of SO(3) and its time derivative are the closed forms
below, not Pinocchio's ``Jlog3`` (``J_l^-1(log E) = Jlog3(E)^T``) and ``Hlog3``: in Pinocchio
4.1 ``Jlog3`` is off by up to 3e-9 between 1e-4 and 2e-3 rad (where held hands are) and
``Hlog3`` is NaN below ~1e-7 rad (every first tick: the targets are latched at the current
pose) and off by up to 1e-5 below 1e-2 rad (unit angular velocity); these closed forms agree
with 50-digit arithmetic to 1e-14 from 1e-6 to 3 rad (``tests/test_tasks.py`` checks them
against finite differences).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from wip_wbc.tasks.base import FloatArray, FrameTask

if TYPE_CHECKING:  # pragma: no cover - typing only
    from wip_wbc.model import ModelTerms

_SERIES_BELOW_RAD = 1e-2
_I3 = np.eye(3)


def _beta(theta: float) -> tuple[float, float]:
    """``beta(theta)`` of :func:`inverse_left_jacobian` and ``beta'(theta) / theta`` (their
    Taylor series below 1e-2 rad, where the closed forms cancel)."""
    if theta < _SERIES_BELOW_RAD:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, 1.0 / 360.0 + t2 / 7560.0
    s, c = math.sin(theta), math.cos(theta)
    beta = 1.0 / (theta * theta) - (1.0 + c) / (2.0 * theta * s)
    dbeta = -2.0 / theta**3 + (1.0 + c) * (theta + s) / (2.0 * theta * theta * s * s)
    return beta, dbeta / theta


def inverse_left_jacobian(phi: FloatArray) -> FloatArray:
    """``J_l^-1(phi) = I - 1/2 [phi]x + beta(|phi|) [phi]x^2``: ``d/dt log(E) = J_l^-1 omega``
    for ``E_dot = [omega]x E``."""
    K = pin.skew(phi)
    return _I3 - 0.5 * K + _beta(math.sqrt(phi @ phi))[0] * (K @ K)


def inverse_left_jacobian_dot(phi: FloatArray, phi_dot: FloatArray) -> FloatArray:
    """Time derivative of :func:`inverse_left_jacobian` along ``phi_dot``: with
    ``K = [phi]x``, ``Kd = [phi_dot]x``,
    ``-1/2 Kd + (beta' / theta)(phi . phi_dot) K^2 + beta (K Kd + Kd K)``."""
    K, Kd = pin.skew(phi), pin.skew(phi_dot)
    beta, dbeta_over_theta = _beta(math.sqrt(phi @ phi))
    return (
        -0.5 * Kd + (dbeta_over_theta * float(phi @ phi_dot)) * (K @ K) + beta * (K @ Kd + Kd @ K)
    )


class FrameOrientationTask(FrameTask):
    """Orientation ``R`` of a frame in frame 0: e = log(E), E = R R_d^T (frame-0 axes).

    With omega the frame's angular velocity in frame 0 (``R_dot = [omega]x R``, so
    ``E_dot = [omega]x E``), ``e_dot = J_l^-1(e) omega``: the map is ``A = J_l^-1(e)``, the
    inverse left Jacobian of SO(3), so J = J_l^-1(e) J_omega (eq. 7) and
    J_dot q_dot = J_l^-1(e) (J_omega_dot q_dot) + d/dt(J_l^-1(e)) omega (eq. 8), exact, no
    small-angle approximation.  e and J_l^-1(e) are computed once per model evaluation (model
    terms are not modified once computed).

    Args:
        name: task name.
        frame: key into ``ModelTerms.frames``.
        target_rotation: R_d, 3x3 rotation of the frame in frame 0.
        kp, kd: eq. (16) gains.
        axes: which components of the rotation vector the task controls (planar: ``(1,)``).
    """

    kind = "orientation"
    offset = 3

    def __init__(
        self,
        name: str,
        frame: str,
        target_rotation: ArrayLike,
        kp: float,
        kd: float,
        axes: Sequence[int] | None = None,
    ) -> None:
        super().__init__(name, frame, kp, kd, axes)
        self.target_rotation = np.eye(3)
        self._log_terms = (np.zeros(3), np.eye(3))
        self.set_target(target_rotation)

    def set_target(self, target_rotation: ArrayLike) -> None:
        """Set R_d (3x3, orthonormal, det +1) in frame 0."""
        R = np.asarray(target_rotation, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError(f"{self.name}: target is not a finite rotation matrix")
        self.target_rotation = R.copy()
        self._log_at: FloatArray | None = None

    def set_target_pose(self, pose_in_frame0: FloatArray) -> None:
        """Set R_d to the pose's rotation."""
        self.set_target(pose_in_frame0[:3, :3])

    def write_target_pose(self, pose_in_frame0: FloatArray) -> None:
        """Write R_d into the pose's rotation."""
        pose_in_frame0[:3, :3] = self.target_rotation

    def _log(self, terms: ModelTerms) -> tuple[FloatArray, FloatArray]:
        """phi = log(R R_d^T) (all three components) and J_l^-1(phi), computed once per model
        evaluation (the pose array) and target."""
        pose = terms.frames[self.frame].pose_in_frame0
        if self._log_at is not pose:
            phi = pin.log3(pose[:3, :3] @ self.target_rotation.T)
            self._log_at, self._log_terms = pose, (phi, inverse_left_jacobian(phi))
        return self._log_terms

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """log(R R_d^T) on the selected components [rad]."""
        return self._log(terms)[0][self.rows]

    def compute_map(self, terms: ModelTerms) -> FloatArray:
        """J_l^-1(e) on the selected components."""
        return self._log(terms)[1][self.rows]

    def compute_adot_ydot(self, terms: ModelTerms, y_dot: FloatArray) -> FloatArray:
        """d/dt(J_l^-1(e)) omega (``y_dot = omega``), with ``e_dot = J_l^-1(e) omega``."""
        phi, Jl_inv = self._log(terms)
        return (inverse_left_jacobian_dot(phi, Jl_inv @ y_dot) @ y_dot)[self.rows]
