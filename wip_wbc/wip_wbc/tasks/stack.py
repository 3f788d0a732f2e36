"""Tasks composed into ``J_aug`` (eq. 17)."""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wip_wbc.tasks.base import FloatArray, FrameTask, Task, TaskTerms

if TYPE_CHECKING:  # pragma: no cover - typing only
    from wip_wbc.model import ModelTerms


@dataclass(frozen=True)
class StackTerms:
    """Tasks of a stack composed for eq. (17)/(20).

    Attributes:
        J_aug: stacked Jacobian (m_total, n).
        jdot_qdot_aug: stacked J_dot q_dot (m_total,).
        desired_acc_aug: stacked z_ddot^des (m_total,).
        slices: row slice of each task in the stacked arrays.
        error_aug, error_dot_aug, ref_acc_aug: stacked e, e_dot, z_ddot^d (m_total,).
        names, relative_degrees: per task, in stack order.
        tasks: per-task terms (views of the stacked arrays), in stack order.
    """

    J_aug: FloatArray
    jdot_qdot_aug: FloatArray
    desired_acc_aug: FloatArray
    slices: tuple[slice, ...]
    error_aug: FloatArray
    error_dot_aug: FloatArray
    ref_acc_aug: FloatArray
    names: tuple[str, ...]
    relative_degrees: tuple[int, ...]

    @functools.cached_property
    def tasks(self) -> tuple[TaskTerms, ...]:
        """Per-task terms (views of the stacked arrays), in stack order."""
        return tuple(
            TaskTerms(
                name,
                self.error_aug[s],
                self.error_dot_aug[s],
                self.J_aug[s],
                self.jdot_qdot_aug[s],
                self.ref_acc_aug[s],
                self.desired_acc_aug[s],
                degree,
            )
            for name, s, degree in zip(self.names, self.slices, self.relative_degrees, strict=True)
        )

    @property
    def dim(self) -> int:
        """Total task dimension."""
        return int(self.J_aug.shape[0])


class TaskStack:
    """Ordered list of tasks composed into J_aug (eq. 17); names must be unique."""

    def __init__(self, tasks: Sequence[Task]) -> None:
        names = [t.name for t in tasks]
        if len(set(names)) != len(names):
            raise ValueError(f"task names must be unique, got {names}")
        self.tasks: list[Task] = list(tasks)
        starts = itertools.accumulate((t.dim for t in self.tasks), initial=0)
        self.slices = tuple(slice(a, b) for a, b in itertools.pairwise(starts))
        self._names = tuple(names)
        self._degrees = tuple(t.relative_degree for t in self.tasks)

    def __getitem__(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(name)

    def __iter__(self) -> Iterator[Task]:
        return iter(self.tasks)

    def __len__(self) -> int:
        return len(self.tasks)

    @property
    def names(self) -> list[str]:
        """Task names in order."""
        return list(self._names)

    @property
    def dim(self) -> int:
        """Total task dimension."""
        return sum(t.dim for t in self.tasks)

    @property
    def frames(self) -> tuple[str, ...]:
        """Every frame a task reads, in task order (what the model has to evaluate)."""
        return tuple(dict.fromkeys(f for t in self.tasks for f in t.frames))

    def frame_tasks(self, frame: str) -> list[FrameTask]:
        """The tasks on ``frame`` (its position and orientation tasks)."""
        return [t for t in self.tasks if isinstance(t, FrameTask) and t.frame == frame]

    def evaluate(self, terms: ModelTerms, q_dot: FloatArray) -> StackTerms:
        """Every task stacked (eqs. 7-8, 16-17), as one product with the model's stacked
        Jacobians ``J_y`` (``terms.jacobian_stack``): with ``A_aug`` the tasks' maps in their
        rows and columns,

            J_aug = A_aug J_y,   J_dot_aug q_dot = A_aug J_y_dot q_dot + [A_i_dot y_dot],
            e_dot_aug = A_aug y_dot - z_dot^d,   y_dot = J_y q_dot,

        and z_ddot^des = z_ddot^d - Kp e - Kd e_dot (eq. 16; Kd unused for degree 1)."""
        J_y = terms.jacobian_stack
        y_dot = J_y @ q_dot
        m = self.slices[-1].stop if self.slices else 0
        A = np.zeros((m, J_y.shape[0]))
        e, adot_ydot, ref_vel, ref_acc, kp, kd = np.empty((6, m))
        for t, s in zip(self.tasks, self.slices, strict=True):
            rows = t.source_rows(terms)
            A[s, rows] = t.compute_map(terms)
            adot_ydot[s] = t.compute_adot_ydot(terms, y_dot[rows])
            e[s] = t.compute_error(terms)
            ref_vel[s] = t.reference_velocity()
            ref_acc[s] = t.reference_acceleration()
            kp[s], kd[s] = t.kp, t.kd if t.relative_degree == 2 else 0.0
        J_aug = A @ J_y
        jdot_qdot = A @ terms.jdot_qdot_stack + adot_ydot
        e_dot = A @ y_dot - ref_vel
        desired = ref_acc - kp * e - kd * e_dot
        return StackTerms(
            J_aug, jdot_qdot, desired, self.slices, e, e_dot, ref_acc, self._names, self._degrees
        )
