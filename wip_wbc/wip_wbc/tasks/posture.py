"""Joint posture, the redundancy-resolution task."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from wip_wbc.tasks.base import FloatArray


class PostureTask:
    """Joint posture q - q_nom (J = I, J_dot q_dot = 0), the redundancy-resolution task.

    Not part of ``J_aug`` (so not a :class:`~wip_wbc.tasks.base.Task` of the stack): the
    RES-CLF-QP and eq. (17) apply it in the null space of ``J_aug``, the weighted QP as a
    weighted cost block.

    Args:
        name: task name.
        q_nominal: nominal configuration [q1 ... qn] [rad].
        kp, kd: gains [1/s^2, 1/s].
    """

    kind = "posture"

    def __init__(self, name: str, q_nominal: ArrayLike, kp: float, kd: float) -> None:
        self.name = name
        self.q_nominal = np.asarray(q_nominal, dtype=float).copy()
        self.kp = float(kp)
        self.kd = float(kd)

    def compute_error(self, q: FloatArray) -> FloatArray:
        """q - q_nom [rad]."""
        return q - self.q_nominal

    def desired_acceleration(self, q: FloatArray, q_dot: FloatArray) -> FloatArray:
        """q_ddot^post = -Kp (q - q_nom) - Kd q_dot [rad/s^2]."""
        return -self.kp * (q - self.q_nominal) - self.kd * q_dot
