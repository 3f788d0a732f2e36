"""Operational-space tasks of the low level (section III-B, eqs. 7-9 and 12-16, 22-23).

A task ``z_tau`` is a function of the body configuration ``q = [q1 ... qn]`` (eq. 4 coordinates,
wheels eliminated).  Every task exposes, for the current model evaluation (``ModelTerms``) and
``q_dot``:

* ``compute_error``      e = z - z^d                                   (eq. 16)
* ``compute_error_dot``  e_dot = J q_dot - z_dot^d                        (eq. 7)
* ``compute_jacobian``   J, so that e_ddot = J q_ddot + J_dot q_dot - z_ddot^d  (eq. 8)
* ``compute_jdot_qdot``  J_dot q_dot
* ``relative_degree``    gamma in {1, 2} (eqs. 14, 22, 23)

and ``evaluate`` bundles them into :class:`TaskTerms` in one pass.  Relative degree 2 tasks
(positions, orientations, the COM angle) have ``eta = [e; e_dot]``; a relative degree 1 task
has ``eta = [e]`` where ``e`` is already a velocity error and ``J q_ddot + J_dot q_dot`` its
derivative.  :class:`TaskStack` composes tasks into ``J_aug`` (eq. 17) without any change
elsewhere: a new task class only has to implement the four ``compute_*`` methods.

All quantities are expressed in frame 0 (axle midpoint, x along the heading, z up, not pitched).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:  # pragma: no cover - typing only
    from wip_wbc.model import ModelTerms

FloatArray = NDArray[np.float64]

_SMALL_ANGLE = 1e-4
_I3 = np.eye(3)


# --- SO(3) helpers -------------------------------------------------------------------------------


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrix ``[v]x`` of a 3-vector."""
    x, y, z = np.asarray(v, dtype=float).tolist()
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


def log3(rotation: FloatArray) -> FloatArray:
    """Rotation vector ``phi`` with ``exp([phi]x) = rotation`` (|phi| <= pi)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    cos_t = min(1.0, max(-1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    theta = math.acos(cos_t)
    wx, wy, wz = r21 - r12, r02 - r20, r10 - r01
    if theta < _SMALL_ANGLE:
        k = 0.5 * (1.0 + theta * theta / 6.0)
        return np.array((k * wx, k * wy, k * wz))
    if math.pi - theta < 1e-6:  # near pi: axis from the symmetric part
        B = 0.5 * (rotation + rotation.T) - cos_t * np.eye(3)
        j = int(np.argmax(np.diag(B)))
        axis = B[:, j] / math.sqrt(max(B[j, j], 1e-300))
        if axis @ np.array((wx, wy, wz)) < 0.0:
            axis = -axis
        return theta * axis / np.linalg.norm(axis)
    k = theta / (2.0 * math.sin(theta))
    return np.array((k * wx, k * wy, k * wz))


def exp3(phi: ArrayLike) -> FloatArray:
    """Rotation matrix ``exp([phi]x)`` (Rodrigues)."""
    phi = np.asarray(phi, dtype=float)
    theta = float(np.linalg.norm(phi))
    K = skew(phi)
    if theta < _SMALL_ANGLE:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(theta) / theta * K + (1.0 - np.cos(theta)) / (theta * theta) * (K @ K)


def _beta(theta: float) -> tuple[float, float]:
    """``beta(theta)`` of ``J_l^-1 = I - 1/2 [e]x + beta [e]x^2`` and ``beta'(theta) / theta``."""
    if theta < 1e-2:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0, 1.0 / 360.0 + t2 / 7560.0
    s, c = math.sin(theta), math.cos(theta)
    beta = 1.0 / (theta * theta) - (1.0 + c) / (2.0 * theta * s)
    dbeta = -2.0 / theta**3 + (1.0 + c) * (theta + s) / (2.0 * theta * theta * s * s)
    return beta, dbeta / theta


def left_jacobian_inverse(phi: FloatArray) -> FloatArray:
    """Inverse left Jacobian of SO(3): ``d/dt log(R R_d^T) = J_l^-1(phi) omega`` (omega in the
    axes the rotation ``R`` is expressed in)."""
    K = skew(phi)
    beta, _ = _beta(math.sqrt(float(phi @ phi)))
    return _I3 - 0.5 * K + beta * (K @ K)


def left_jacobian_inverse_dot(phi: FloatArray, phi_dot: FloatArray) -> FloatArray:
    """Time derivative of :func:`left_jacobian_inverse` along ``phi_dot``."""
    K, Kd = skew(phi), skew(phi_dot)
    beta, dbeta_over_theta = _beta(math.sqrt(float(phi @ phi)))
    return -0.5 * Kd + dbeta_over_theta * float(phi @ phi_dot) * (K @ K) + beta * (K @ Kd + Kd @ K)


# --- Task interface ------------------------------------------------------------------------------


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

    Args:
        name: unique task name (used in diagnostics, configuration and relaxation priorities).
        kp: proportional gain of eq. (16) [1/s^2] (degree 2) or [1/s] (degree 1).
        kd: derivative gain of eq. (16) [1/s] (ignored for degree 1).
    """

    relative_degree: int = 2

    def __init__(self, name: str, kp: float, kd: float) -> None:
        self.name = name
        self.kp = float(kp)
        self.kd = float(kd)

    @property
    @abstractmethod
    def dim(self) -> int:
        """Task dimension m."""

    @abstractmethod
    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """e = z - z^d (eq. 16)."""

    @abstractmethod
    def compute_jacobian(self, terms: ModelTerms) -> FloatArray:
        """J (m, n) of eq. (7)."""

    @abstractmethod
    def compute_jdot_qdot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """J_dot q_dot (m,) of eq. (8)."""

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
        e = self.compute_error(terms)
        J = self.compute_jacobian(terms)
        e_dot = J @ q_dot - self.reference_velocity()
        return self._terms(e, e_dot, J, self.compute_jdot_qdot(terms, q_dot))

    def _terms(
        self, e: FloatArray, e_dot: FloatArray, J: FloatArray, jdot_qdot: FloatArray
    ) -> TaskTerms:
        ref = self.reference_acceleration()
        if self.relative_degree == 1:
            desired = ref - self.kp * e
        else:
            desired = ref - self.kp * e - self.kd * e_dot
        return TaskTerms(self.name, e, e_dot, J, jdot_qdot, ref, desired, self.relative_degree)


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


class FramePositionTask(Task):
    """Position of a frame origin in frame 0 (eqs. 7-8).

    Args:
        name: task name.
        frame: key into ``ModelTerms.frames`` (e.g. ``"left_hand"``).
        target_position_m: z^d in frame 0 [m] (3,).
        kp, kd: eq. (16) gains.
        axes: which of (x, y, z) the task controls (planar robot: ``(0, 2)``).
    """

    def __init__(
        self,
        name: str,
        frame: str,
        target_position_m: ArrayLike,
        kp: float,
        kd: float,
        axes: Sequence[int] | None = None,
    ) -> None:
        super().__init__(name, kp, kd)
        self.frame = frame
        self.axes = _select(axes)
        self._rows = _rows(self.axes)
        self.target_position_m = np.zeros(3)
        self.set_target(target_position_m)

    @property
    def dim(self) -> int:
        """Number of controlled axes."""
        return len(self.axes)

    def set_target(self, target_position_m: ArrayLike) -> None:
        """Set z^d [m] in frame 0."""
        t = np.asarray(target_position_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{self.name}: non-finite target position {t}")
        self.target_position_m = t.copy()

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """p - p^d on the selected axes [m]."""
        p = terms.frames[self.frame].pose_in_frame0[:3, 3]
        return (p - self.target_position_m)[self._rows]

    def compute_jacobian(self, terms: ModelTerms) -> FloatArray:
        """Linear rows of the frame Jacobian (frame-0 axes)."""
        return terms.frames[self.frame].jacobian[self._rows]

    def compute_jdot_qdot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """Classical linear acceleration drift of the frame origin."""
        return terms.frames[self.frame].jdot_qdot[self._rows]


class FrameOrientationTask(Task):
    """Orientation of a frame in frame 0, error by the SO(3) log map.

    e = log(R R_d^T) (frame-0 axes), e_dot = J_l^-1(e) omega, so J = J_l^-1(e) J_omega and
    J_dot q_dot = J_l^-1(e) (J_omega_dot q_dot) + d/dt(J_l^-1(e)) omega (exact, no small-angle
    approximation).

    Args:
        name: task name.
        frame: key into ``ModelTerms.frames``.
        target_rotation: R_d, 3x3 rotation of the frame in frame 0.
        kp, kd: eq. (16) gains.
        axes: which components of the rotation vector the task controls (planar: ``(1,)``).
    """

    def __init__(
        self,
        name: str,
        frame: str,
        target_rotation: ArrayLike,
        kp: float,
        kd: float,
        axes: Sequence[int] | None = None,
    ) -> None:
        super().__init__(name, kp, kd)
        self.frame = frame
        self.axes = _select(axes)
        self._rows = _rows(self.axes)
        self.target_rotation = np.eye(3)
        self.set_target(target_rotation)

    @property
    def dim(self) -> int:
        """Number of controlled rotation-vector components."""
        return len(self.axes)

    def set_target(self, target_rotation: ArrayLike) -> None:
        """Set R_d (3x3, orthonormal, det +1) in frame 0."""
        R = np.asarray(target_rotation, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError(f"{self.name}: target is not a finite rotation matrix")
        self.target_rotation = R.copy()

    def _full(self, terms: ModelTerms) -> tuple[FloatArray, FloatArray]:
        ft = terms.frames[self.frame]
        phi = log3(ft.pose_in_frame0[:3, :3] @ self.target_rotation.T)
        return phi, left_jacobian_inverse(phi)

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """log(R R_d^T) on the selected components [rad]."""
        return self._full(terms)[0][self._rows]

    def compute_jacobian(self, terms: ModelTerms) -> FloatArray:
        """J_l^-1(e) J_omega."""
        _, Jl_inv = self._full(terms)
        return (Jl_inv @ terms.frames[self.frame].jacobian[3:])[self._rows]

    def compute_jdot_qdot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """J_l^-1 (J_omega_dot q_dot) + d/dt(J_l^-1) omega."""
        return self._all(terms, q_dot)[3][self._rows]

    def _all(
        self, terms: ModelTerms, q_dot: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        ft = terms.frames[self.frame]
        phi = log3(ft.pose_in_frame0[:3, :3] @ self.target_rotation.T)
        K = skew(phi)
        K2 = K @ K
        beta, gamma = _beta(math.sqrt(float(phi @ phi)))
        Jl_inv = _I3 - 0.5 * K + beta * K2
        J_omega = ft.jacobian[3:]
        omega = J_omega @ q_dot
        phi_dot = Jl_inv @ omega
        Kd = skew(phi_dot)
        # d/dt J_l^-1 (see left_jacobian_inverse_dot), applied to omega
        dJ = -0.5 * Kd + (gamma * float(phi @ phi_dot)) * K2 + beta * (K @ Kd + Kd @ K)
        jdq = Jl_inv @ ft.jdot_qdot[3:] + dJ @ omega
        return phi, phi_dot, Jl_inv @ J_omega, jdq

    def evaluate(self, terms: ModelTerms, q_dot: FloatArray) -> TaskTerms:
        """All task quantities at once (one log map)."""
        phi, phi_dot, J, jdq = self._all(terms, q_dot)
        a = self._rows
        return self._terms(phi[a], phi_dot[a], J[a], jdq[a])


class ComAngleTask(Task):
    """COM angle theta (eq. 5) tracking the high level's theta, theta_dot, theta_ddot refs.

    The high level's theta_ddot reference is the feed-forward z_ddot^d of eq. (16).
    """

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
        if not all(np.isfinite(values)):
            raise ValueError(f"{self.name}: non-finite balance reference {values}")
        self.theta_ref, self.theta_dot_ref, self.theta_ddot_ref = values

    def reference_velocity(self) -> FloatArray:
        """theta_dot^ref."""
        return np.array([self.theta_dot_ref])

    def reference_acceleration(self) -> FloatArray:
        """theta_ddot^ref (feed-forward)."""
        return np.array([self.theta_ddot_ref])

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """theta - theta_ref [rad]."""
        return np.array([terms.theta - self.theta_ref])

    def compute_jacobian(self, terms: ModelTerms) -> FloatArray:
        """d theta / d q (1, n)."""
        return np.asarray(terms.theta_jacobian, dtype=float).reshape(1, -1)

    def compute_jdot_qdot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """d/dt(d theta/d q) q_dot."""
        return np.array([float(terms.theta_jdot_qdot)])


class PostureTask:
    """Joint posture q - q_nom (J = I, J_dot q_dot = 0), the redundancy-resolution task.

    Not part of ``J_aug``: the RES-CLF-QP and eq. (17) apply it in the null space of ``J_aug``,
    the weighted QP as a weighted cost block.

    Args:
        name: task name.
        q_nominal: nominal configuration [q1 ... qn] [rad].
        kp, kd: gains [1/s^2, 1/s].
    """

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


# --- Composition ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class StackTerms:
    """Tasks of a stack composed for eq. (17)/(20).

    Attributes:
        tasks: per-task terms, in stack order.
        J_aug: stacked Jacobian (m_total, n).
        jdot_qdot_aug: stacked J_dot q_dot (m_total,).
        desired_acc_aug: stacked z_ddot^des (m_total,).
        slices: row slice of each task in the stacked arrays.
        error_aug, error_dot_aug, ref_acc_aug: stacked e, e_dot, z_ddot^d (m_total,).
    """

    tasks: tuple[TaskTerms, ...]
    J_aug: FloatArray
    jdot_qdot_aug: FloatArray
    desired_acc_aug: FloatArray
    slices: tuple[slice, ...]
    error_aug: FloatArray
    error_dot_aug: FloatArray
    ref_acc_aug: FloatArray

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
        self._slices: tuple[slice, ...] | None = None

    def __getitem__(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(name)

    def __iter__(self) -> Any:
        return iter(self.tasks)

    def __len__(self) -> int:
        return len(self.tasks)

    @property
    def names(self) -> list[str]:
        """Task names in order."""
        return [t.name for t in self.tasks]

    @property
    def dim(self) -> int:
        """Total task dimension."""
        return sum(t.dim for t in self.tasks)

    def evaluate(self, terms: ModelTerms, q_dot: FloatArray) -> StackTerms:
        """Evaluate every task and stack J, J_dot q_dot and z_ddot^des."""
        evaluated = tuple(t.evaluate(terms, q_dot) for t in self.tasks)
        if self._slices is None:
            slices, start = [], 0
            for tt in evaluated:
                slices.append(slice(start, start + tt.dim))
                start += tt.dim
            self._slices = tuple(slices)
        return StackTerms(
            tasks=evaluated,
            J_aug=np.concatenate([tt.jacobian for tt in evaluated]),
            jdot_qdot_aug=np.concatenate([tt.jdot_qdot for tt in evaluated]),
            desired_acc_aug=np.concatenate([tt.desired_acc for tt in evaluated]),
            slices=self._slices,
            error_aug=np.concatenate([tt.error for tt in evaluated]),
            error_dot_aug=np.concatenate([tt.error_dot for tt in evaluated]),
            ref_acc_aug=np.concatenate([tt.ref_acc for tt in evaluated]),
        )
