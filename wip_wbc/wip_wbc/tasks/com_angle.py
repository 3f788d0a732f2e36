"""The COM angle theta of eq. (5), the balance task."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from wip_wbc.model import THETA_ROWS
from wip_wbc.tasks.base import FloatArray, Task

if TYPE_CHECKING:  # pragma: no cover - typing only
    from wip_wbc.model import ModelTerms


class ComAngleTask(Task):
    """COM angle theta (eq. 5) tracking the high level's theta, theta_dot, theta_ddot refs.

    theta is one of the model's outputs (its Jacobian ``d theta / d q`` is the last row of
    ``ModelTerms.jacobian_stack``), so A = [1].  The high level's theta_ddot reference is the
    feed-forward z_ddot^d of eq. (16), theta_dot's is z_dot^d.
    """

    kind = "balance"
    _MAP = np.ones((1, 1))

    def __init__(self, name: str, kp: float, kd: float) -> None:
        super().__init__(name, kp, kd)
        self.theta_ref = 0.0
        self.theta_dot_ref = 0.0
        self.theta_ddot_ref = 0.0

    @property
    def dim(self) -> int:
        """Scalar task."""
        return 1

    def set_reference(self, theta: float, theta_dot: float, theta_ddot: float) -> None:
        """Set the balance references [rad, rad/s, rad/s^2]."""
        values = (float(theta), float(theta_dot), float(theta_ddot))
        if not math.isfinite(values[0] + values[1] + values[2]):
            raise ValueError(f"{self.name}: non-finite balance reference {values}")
        self.theta_ref, self.theta_dot_ref, self.theta_ddot_ref = values

    def reference_velocity(self) -> FloatArray:
        """theta_dot^ref."""
        return np.array([self.theta_dot_ref])

    def reference_acceleration(self) -> FloatArray:
        """theta_ddot^ref (feed-forward)."""
        return np.array([self.theta_ddot_ref])

    def source_rows(self, terms: ModelTerms) -> slice:
        """The COM angle's row."""
        return THETA_ROWS

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """theta - theta_ref [rad]."""
        return np.array([terms.theta - self.theta_ref])

    def compute_map(self, terms: ModelTerms) -> FloatArray:
        """[1]: the task is theta itself."""
        return self._MAP
