"""The task interface (section III-B, eqs. 7-16).

A task reads some rows ``y`` of the model's stacked outputs (``ModelTerms.jacobian_stack``: the
frames a task declares, then the COM angle of eq. 5) and is defined by

* ``compute_error``     e = z - z^d                                          (eq. 16),
* ``compute_map``       A, the map of the outputs' velocities: z_dot = A y_dot  (eq. 7),
* ``compute_adot_ydot`` A_dot y_dot (zero where A is constant),

from which ``compute_jacobian`` J = A J_y (eq. 7) and ``compute_jdot_qdot``
J_dot q_dot = A J_y_dot q_dot + A_dot y_dot (eq. 8) follow, and ``evaluate`` bundles them into
:class:`TaskTerms` with z_ddot^des of eq. (16).  The task is the virtual output
``y_v = z`` of eq. (13), its operational state ``[z, z_dot]`` that of eq. (12); with
``z_ddot = J q_ddot + J_dot q_dot`` and ``q_ddot`` from eq. (4) it has the input/output form of
eqs. (10)-(11) and (14), and the controllers invert it with J^+ (eq. 9, stacked: eq. 17).
Relative degree 2 tasks (positions, orientations, the COM angle) have ``eta = [e; e_dot]``
(eqs. 14, 21); a relative degree 1 task has ``eta = [e]`` where ``e`` is already a velocity
error and ``J q_ddot + J_dot q_dot`` its derivative.  A new task implements these three
methods, ``source_rows`` and ``dim``, and sets ``kind`` (the key of its gains, CLF weights and
weighted-QP weight in ``config/wbc.yaml``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # pragma: no cover - typing only
    from wip_wbc.model import ModelTerms

FloatArray = NDArray[np.float64]


@dataclass(slots=True)
class TaskTerms:
    """One task evaluated at one tick (all in frame 0, SI units).

    Attributes:
        name: task name.
        error: e (m,) [m | rad | rad/s].
        error_dot: e_dot (m,), J q_dot - z_dot^d (relative degree 2), unused for degree 1.
        jacobian: J (m, n) with respect to q_dot = [q1_dot ... qn_dot] (eq. 7).
        jdot_qdot: J_dot q_dot (m,) (eq. 8).
        ref_acc: z_ddot^d (m,) feed-forward of the desired task trajectory.
        desired_acc: z_ddot^des (m,) of eq. (16): ref_acc - Kp e - Kd e_dot.
        relative_degree: 1 or 2.
    """

    name: str
    error: FloatArray
    error_dot: FloatArray
    jacobian: FloatArray
    jdot_qdot: FloatArray
    ref_acc: FloatArray
    desired_acc: FloatArray
    relative_degree: int

    @property
    def dim(self) -> int:
        """Task dimension m."""
        return int(self.error.shape[0])

    @property
    def eta(self) -> FloatArray:
        """Normal-form state of eq. (21): [e; e_dot] (degree 2) or [e] (degree 1)."""
        if self.relative_degree == 1:
            return self.error
        return np.concatenate((self.error, self.error_dot))


class Task(ABC):
    """Base class of an operational-space task (eqs. 7-8, 12-16).

    Subclasses set ``kind`` and implement ``dim``, ``source_rows``, ``compute_error`` and
    ``compute_map`` (and ``compute_adot_ydot`` where A varies); ``frames`` names the frames
    they read.

    Args:
        name: unique task name (used in diagnostics, configuration and relaxation priorities).
        kp: proportional gain of eq. (16) [1/s^2] (degree 2) or [1/s] (degree 1).
        kd: derivative gain of eq. (16) [1/s] (ignored for degree 1).
    """

    kind: ClassVar[str]
    """Task kind: the fallback key of the task's parameters in ``config/wbc.yaml``."""
    relative_degree: ClassVar[int] = 2

    def __init__(self, name: str, kp: float, kd: float) -> None:
        self.name = name
        self.kp = float(kp)
        self.kd = float(kd)

    @property
    def frames(self) -> tuple[str, ...]:
        """Frames whose terms the task reads (the model evaluates them for the stack)."""
        return ()

    @property
    @abstractmethod
    def dim(self) -> int:
        """Task dimension m."""

    @abstractmethod
    def source_rows(self, terms: ModelTerms) -> slice:
        """The rows ``y`` of ``terms.jacobian_stack`` the task is a function of."""

    @abstractmethod
    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """e = z - z^d (eq. 16)."""

    @abstractmethod
    def compute_map(self, terms: ModelTerms) -> FloatArray:
        """A (m, k): z_dot = A y_dot, y_dot = J_y q_dot (eq. 7)."""

    def compute_adot_ydot(self, terms: ModelTerms, y_dot: FloatArray) -> FloatArray:
        """A_dot y_dot (m,) for the outputs' velocities ``y_dot``; zero for a constant A."""
        return np.zeros(self.dim)

    def compute_jacobian(self, terms: ModelTerms) -> FloatArray:
        """J = A J_y (m, n) of eq. (7)."""
        return self.compute_map(terms) @ terms.jacobian_stack[self.source_rows(terms)]

    def compute_jdot_qdot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """J_dot q_dot = A (J_y_dot q_dot) + A_dot y_dot (m,) of eq. (8)."""
        rows = self.source_rows(terms)
        y_dot = terms.jacobian_stack[rows] @ q_dot
        drift = terms.jdot_qdot_stack[rows]
        return self.compute_map(terms) @ drift + self.compute_adot_ydot(terms, y_dot)

    def reference_velocity(self) -> FloatArray:
        """z_dot^d; static targets by default."""
        return np.zeros(self.dim)

    def reference_acceleration(self) -> FloatArray:
        """z_ddot^d; static targets by default."""
        return np.zeros(self.dim)

    def compute_error_dot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """e_dot = J q_dot - z_dot^d (eq. 7)."""
        return self.compute_jacobian(terms) @ q_dot - self.reference_velocity()

    def evaluate(self, terms: ModelTerms, q_dot: FloatArray) -> TaskTerms:
        """All task quantities at once, with z_ddot^des of eq. (16)."""
        e, ref_acc = self.compute_error(terms), self.reference_acceleration()
        e_dot = self.compute_error_dot(terms, q_dot)
        if self.relative_degree == 1:
            desired = ref_acc - self.kp * e
        else:
            desired = ref_acc - self.kp * e - self.kd * e_dot
        return TaskTerms(
            self.name,
            e,
            e_dot,
            self.compute_jacobian(terms),
            self.compute_jdot_qdot(terms, q_dot),
            ref_acc,
            desired,
            self.relative_degree,
        )


def _select(axes: Sequence[int] | None) -> list[int]:
    sel = [0, 1, 2] if axes is None else [int(a) for a in axes]
    if not sel or any(a not in (0, 1, 2) for a in sel) or len(set(sel)) != len(sel):
        raise ValueError(f"axes must be distinct members of (0, 1, 2), got {axes}")
    return sel


def _rows(sel: list[int]) -> slice | list[int]:
    """A slice (a view, no copy) when the selected axes are contiguous and increasing."""
    if sel == list(range(sel[0], sel[-1] + 1)):
        return slice(sel[0], sel[-1] + 1)
    return sel


class FrameTask(Task):
    """A task on one frame (``ModelTerms.frames[frame]``) controlling some of the three axes of
    its position or its orientation (the frame's linear or angular rows, ``offset`` 0 or 3).

    Its target is a part of a 4x4 pose in frame 0: :meth:`set_target_pose` and
    :meth:`write_target_pose` let a caller set or read a frame's targets through every task on
    it.
    """

    offset: ClassVar[int]
    """First of the frame's six ``[linear; angular]`` rows the task reads (0 or 3)."""

    def __init__(
        self, name: str, frame: str, kp: float, kd: float, axes: Sequence[int] | None
    ) -> None:
        super().__init__(name, kp, kd)
        self.frame = frame
        self.axes = _select(axes)
        self.rows = _rows(self.axes)
        """The selected axes as an index (a slice where they are contiguous)."""
        self._selection = np.eye(3)[self.axes]

    @property
    def frames(self) -> tuple[str, ...]:
        """The task's frame."""
        return (self.frame,)

    @property
    def dim(self) -> int:
        """Number of controlled axes."""
        return len(self.axes)

    def source_rows(self, terms: ModelTerms) -> slice:
        """The frame's three linear (position) or angular (orientation) rows."""
        start = terms.frames[self.frame].rows.start + self.offset
        return slice(start, start + 3)

    @abstractmethod
    def set_target_pose(self, pose_in_frame0: FloatArray) -> None:
        """Set z^d from the task's part of a 4x4 pose in frame 0."""

    @abstractmethod
    def write_target_pose(self, pose_in_frame0: FloatArray) -> None:
        """Write z^d into the task's part of the 4x4 ``pose_in_frame0`` (in place)."""
