"""Position of a frame origin in frame 0 (eqs. 7-8)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from wip_wbc.tasks.base import FloatArray, FrameTask

if TYPE_CHECKING:  # pragma: no cover - typing only
    from wip_wbc.model import ModelTerms


class FramePositionTask(FrameTask):
    """Position ``p`` of a frame origin in frame 0: e = p - p^d on the selected axes, and
    z_dot = S v with S the axis selection and v the origin's velocity, so J = S J_v (eq. 7) and
    J_dot q_dot = S a (eq. 8), a the origin's classical acceleration.

    Args:
        name: task name.
        frame: key into ``ModelTerms.frames`` (e.g. ``"left_hand"``).
        target_position_m: z^d in frame 0 [m] (3,).
        kp, kd: eq. (16) gains.
        axes: which of (x, y, z) the task controls (planar robot: ``(0, 2)``).
    """

    kind = "position"
    offset = 0

    def __init__(
        self,
        name: str,
        frame: str,
        target_position_m: ArrayLike,
        kp: float,
        kd: float,
        axes: Sequence[int] | None = None,
    ) -> None:
        super().__init__(name, frame, kp, kd, axes)
        self.target_position_m = np.zeros(3)
        self.set_target(target_position_m)

    def set_target(self, target_position_m: ArrayLike) -> None:
        """Set z^d [m] in frame 0."""
        t = np.asarray(target_position_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{self.name}: non-finite target position {t}")
        self.target_position_m = t.copy()

    def set_target_pose(self, pose_in_frame0: FloatArray) -> None:
        """Set z^d to the pose's translation."""
        self.set_target(pose_in_frame0[:3, 3])

    def write_target_pose(self, pose_in_frame0: FloatArray) -> None:
        """Write z^d into the pose's translation."""
        pose_in_frame0[:3, 3] = self.target_position_m

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """p - p^d on the selected axes [m]."""
        p = terms.frames[self.frame].pose_in_frame0[:3, 3]
        return (p - self.target_position_m)[self.rows]

    def compute_map(self, terms: ModelTerms) -> FloatArray:
        """S, the selected rows of the 3x3 identity."""
        return self._selection
