"""Operational-space tasks of the low level (section III-B, eqs. 7-9 and 12-16, 22-23).

A task ``z_tau`` is a function of the body configuration ``q = [q1 ... qn]`` (eq. 4 coordinates,
wheels eliminated).  Every task exposes, for the current model evaluation (``ModelTerms``) and
``q_dot``:

* ``compute_error``      e = z - z^d                                   (eq. 16)
* ``compute_error_dot``  e_dot = J q_dot - z_dot^d                        (eq. 7)
* ``compute_jacobian``   J, so that e_ddot = J q_ddot + J_dot q_dot - z_ddot^d  (eq. 8)
* ``compute_jdot_qdot``  J_dot q_dot
* ``relative_degree``    gamma in {1, 2} (eqs. 14, 22, 23)

and ``evaluate`` bundles them into :class:`TaskTerms` in one pass (``fill`` writes them into the
stacked arrays of :class:`TaskStack`; the built-in tasks override it with one-pass closed forms,
the orientation task's log map and ``J_l^-1`` on 3-vectors).  Relative degree 2 tasks
(positions, orientations, the COM angle) have ``eta = [e; e_dot]``; a relative degree 1 task
has ``eta = [e]`` where ``e`` is already a velocity error and ``J q_ddot + J_dot q_dot`` its
derivative.  :class:`TaskStack` composes tasks into ``J_aug`` (eq. 17) without any change
elsewhere: a new task class only has to implement the four ``compute_*`` methods.

All quantities are expressed in frame 0 (axle midpoint, x along the heading, z up, not pitched).
"""

from __future__ import annotations

import functools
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


# --- SO(3) helpers -------------------------------------------------------------------------------


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrix ``[v]x`` of a 3-vector."""
    x, y, z = np.asarray(v, dtype=float).tolist()
    return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))


Vec3 = tuple[float, float, float]


def _log3(rotation: FloatArray) -> Vec3:
    """Rotation vector of ``rotation`` as a 3-tuple (see :func:`log3`)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rotation.tolist()
    cos_t = min(1.0, max(-1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    theta = math.acos(cos_t)
    wx, wy, wz = r21 - r12, r02 - r20, r10 - r01
    if theta < _SMALL_ANGLE:
        k = 0.5 * (1.0 + theta * theta / 6.0)
        return k * wx, k * wy, k * wz
    if math.pi - theta < 1e-6:  # near pi: axis from the symmetric part
        B = 0.5 * (rotation + rotation.T) - cos_t * np.eye(3)
        j = int(np.argmax(np.diag(B)))
        axis = B[:, j] / math.sqrt(max(B[j, j], 1e-300))
        if axis @ np.array((wx, wy, wz)) < 0.0:
            axis = -axis
        x, y, z = (theta * axis / np.linalg.norm(axis)).tolist()
        return x, y, z
    k = theta / (2.0 * math.sin(theta))
    return k * wx, k * wy, k * wz


def _dot3(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def log3(rotation: FloatArray) -> FloatArray:
    """Rotation vector ``phi`` with ``exp([phi]x) = rotation`` (|phi| <= pi)."""
    return np.array(_log3(rotation))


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


def _jl_inv_rows(phi: Vec3, beta: float) -> tuple[Vec3, Vec3, Vec3]:
    """Rows of ``J_l^-1(phi) = I - 1/2 [phi]x + beta [phi]x^2``, with
    ``[phi]x^2 = phi phi^T - |phi|^2 I`` (closed form on the 3-vector)."""
    x, y, z = phi
    d = 1.0 - beta * (x * x + y * y + z * z)
    bxy, bxz, byz = beta * x * y, beta * x * z, beta * y * z
    return (
        (d + beta * x * x, bxy + 0.5 * z, bxz - 0.5 * y),
        (bxy - 0.5 * z, d + beta * y * y, byz + 0.5 * x),
        (bxz + 0.5 * y, byz - 0.5 * x, d + beta * z * z),
    )


def _jl_inv_dot_apply(
    phi: Vec3, phi_dot: Vec3, w: Vec3, beta: float, dbeta_over_theta: float
) -> Vec3:
    """``d/dt(J_l^-1(phi)) w`` along ``phi_dot``: with ``K = [phi]x``, ``Kd = [phi_dot]x``,
    ``-1/2 Kd w + (beta'/theta)(phi . phi_dot) K^2 w + beta (K Kd + Kd K) w``, where
    ``K^2 w = phi (phi . w) - |phi|^2 w``, ``Kd w = phi_dot x w``."""
    px, py, pz = phi
    dx, dy, dz = phi_dot
    wx, wy, wz = w
    pw = px * wx + py * wy + pz * wz
    pp = px * px + py * py + pz * pz
    g = dbeta_over_theta * (px * dx + py * dy + pz * dz)
    ax, ay, az = dy * wz - dz * wy, dz * wx - dx * wz, dx * wy - dy * wx  # Kd w
    cx, cy, cz = py * wz - pz * wy, pz * wx - px * wz, px * wy - py * wx  # K w
    # K Kd w + Kd K w = phi x a + phi_dot x c
    sx = py * az - pz * ay + dy * cz - dz * cy
    sy = pz * ax - px * az + dz * cx - dx * cz
    sz = px * ay - py * ax + dx * cy - dy * cx
    return (
        -0.5 * ax + g * (px * pw - pp * wx) + beta * sx,
        -0.5 * ay + g * (py * pw - pp * wy) + beta * sy,
        -0.5 * az + g * (pz * pw - pp * wz) + beta * sz,
    )


def left_jacobian_inverse(phi: FloatArray) -> FloatArray:
    """Inverse left Jacobian of SO(3): ``d/dt log(R R_d^T) = J_l^-1(phi) omega`` (omega in the
    axes the rotation ``R`` is expressed in)."""
    x, y, z = np.asarray(phi, dtype=float).tolist()
    return np.array(_jl_inv_rows((x, y, z), _beta(math.sqrt(x * x + y * y + z * z))[0]))


def left_jacobian_inverse_dot(phi: FloatArray, phi_dot: FloatArray) -> FloatArray:
    """Time derivative of :func:`left_jacobian_inverse` along ``phi_dot``."""
    x, y, z = np.asarray(phi, dtype=float).tolist()
    pd = tuple(np.asarray(phi_dot, dtype=float).tolist())
    beta, dbeta = _beta(math.sqrt(x * x + y * y + z * z))
    cols = [_jl_inv_dot_apply((x, y, z), pd, w, beta, dbeta) for w in np.eye(3).tolist()]
    return np.array(cols).T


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

    def fill(
        self,
        terms: ModelTerms,
        q_dot: FloatArray,
        rows: FloatArray,
        jacobian: FloatArray,
    ) -> None:
        """Write the task's columns of the stacked arrays of :class:`TaskStack`: ``rows``
        (4, m) = [e (eq. 16); e_dot = J q_dot - z_dot^d; J_dot q_dot (eq. 8); z_ddot^d], arriving
        zeroed, and ``jacobian`` (m, n) = J (eq. 7).  Generic version from the ``compute_*``
        methods; subclasses override it with a one-pass evaluation."""
        jacobian[:] = self.compute_jacobian(terms)
        rows[0] = self.compute_error(terms)
        rows[1] = jacobian @ q_dot - self.reference_velocity()
        rows[2] = self.compute_jdot_qdot(terms, q_dot)
        rows[3] = self.reference_acceleration()

    def evaluate(self, terms: ModelTerms, q_dot: FloatArray) -> TaskTerms:
        """All task quantities at once (:meth:`fill`), with z_ddot^des of eq. (16)."""
        rows, J = np.zeros((4, self.dim)), np.empty((self.dim, q_dot.shape[0]))
        self.fill(terms, q_dot, rows, J)
        e, e_dot, jdq, ref_acc = rows
        if self.relative_degree == 1:
            desired = ref_acc - self.kp * e
        else:
            desired = ref_acc - self.kp * e - self.kd * e_dot
        return TaskTerms(self.name, e, e_dot, J, jdq, ref_acc, desired, self.relative_degree)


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


class _FrameTask(Task):
    """A task on one frame (``ModelTerms.frames[frame]``) controlling some of its three axes."""

    def __init__(
        self, name: str, frame: str, kp: float, kd: float, axes: Sequence[int] | None
    ) -> None:
        super().__init__(name, kp, kd)
        self.frame = frame
        self.axes = _select(axes)
        self._rows = _rows(self.axes)

    @property
    def dim(self) -> int:
        """Number of controlled axes (position, or rotation-vector components)."""
        return len(self.axes)


class FramePositionTask(_FrameTask):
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
        super().__init__(name, frame, kp, kd, axes)
        self.target_position_m = np.zeros(3)
        self.set_target(target_position_m)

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

    def fill(
        self,
        terms: ModelTerms,
        q_dot: FloatArray,
        rows: FloatArray,
        jacobian: FloatArray,
    ) -> None:
        """e, e_dot, J, J_dot q_dot of the selected axes (static target: z_ddot^d = 0)."""
        ft = terms.frames[self.frame]
        r = self._rows
        np.subtract(ft.pose_in_frame0[r, 3], self.target_position_m[r], out=rows[0])
        jacobian[:] = ft.jacobian[r]
        np.dot(jacobian, q_dot, out=rows[1])
        rows[2] = ft.jdot_qdot[r]


class FrameOrientationTask(_FrameTask):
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
        super().__init__(name, frame, kp, kd, axes)
        self._all_axes = self.axes == [0, 1, 2]
        self.target_rotation = np.eye(3)
        self.set_target(target_rotation)

    def set_target(self, target_rotation: ArrayLike) -> None:
        """Set R_d (3x3, orthonormal, det +1) in frame 0."""
        R = np.asarray(target_rotation, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ValueError(f"{self.name}: target is not a finite rotation matrix")
        self.target_rotation = R.copy()

    def _log(self, terms: ModelTerms) -> Vec3:
        """phi = log(R R_d^T) as a 3-tuple."""
        return _log3(terms.frames[self.frame].pose_in_frame0[:3, :3] @ self.target_rotation.T)

    def compute_error(self, terms: ModelTerms) -> FloatArray:
        """log(R R_d^T) on the selected components [rad]."""
        return np.array(self._log(terms))[self._rows]

    def compute_jacobian(self, terms: ModelTerms) -> FloatArray:
        """J_l^-1(e) J_omega."""
        phi = self._log(terms)
        Jl_inv = np.array(_jl_inv_rows(phi, _beta(math.sqrt(_dot3(phi, phi)))[0]))
        return (Jl_inv @ terms.frames[self.frame].jacobian[3:])[self._rows]

    def compute_jdot_qdot(self, terms: ModelTerms, q_dot: FloatArray) -> FloatArray:
        """J_l^-1 (J_omega_dot q_dot) + d/dt(J_l^-1) omega."""
        return np.array(self._closed_form(terms, q_dot)[3])[self._rows]

    def _closed_form(
        self, terms: ModelTerms, q_dot: FloatArray
    ) -> tuple[Vec3, Vec3, tuple[Vec3, Vec3, Vec3], Vec3]:
        """phi = log(R R_d^T), phi_dot = J_l^-1 omega, the rows of J_l^-1(phi) and J_dot q_dot,
        on 3-vectors."""
        ft = terms.frames[self.frame]
        phi = _log3(ft.pose_in_frame0[:3, :3] @ self.target_rotation.T)
        px, py, pz = phi
        beta, dbeta_over_theta = _beta(math.sqrt(px * px + py * py + pz * pz))
        Jl_inv = r0, r1, r2 = _jl_inv_rows(phi, beta)
        wx, wy, wz = (ft.jacobian[3:] @ q_dot).tolist()
        omega = (wx, wy, wz)
        phi_dot = (
            r0[0] * wx + r0[1] * wy + r0[2] * wz,
            r1[0] * wx + r1[1] * wy + r1[2] * wz,
            r2[0] * wx + r2[1] * wy + r2[2] * wz,
        )
        dw = _jl_inv_dot_apply(phi, phi_dot, omega, beta, dbeta_over_theta)
        ax, ay, az = ft.jdot_qdot[3:].tolist()
        jdq = (
            r0[0] * ax + r0[1] * ay + r0[2] * az + dw[0],
            r1[0] * ax + r1[1] * ay + r1[2] * az + dw[1],
            r2[0] * ax + r2[1] * ay + r2[2] * az + dw[2],
        )
        return phi, phi_dot, Jl_inv, jdq

    def fill(
        self,
        terms: ModelTerms,
        q_dot: FloatArray,
        rows: FloatArray,
        jacobian: FloatArray,
    ) -> None:
        """e, e_dot, J, J_dot q_dot in one log map (static target: z_ddot^d = 0)."""
        phi, phi_dot, Jl_inv, jdq = self._closed_form(terms, q_dot)
        J_omega = terms.frames[self.frame].jacobian[3:]
        if self._all_axes:
            np.dot(np.array(Jl_inv), J_omega, out=jacobian)
            rows[:3] = phi, phi_dot, jdq
            return
        axes = self.axes
        np.dot(np.array([Jl_inv[a] for a in axes]), J_omega, out=jacobian)
        rows[:3] = [[phi[a] for a in axes], [phi_dot[a] for a in axes], [jdq[a] for a in axes]]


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
        if not math.isfinite(values[0] + values[1] + values[2]):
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

    def fill(
        self,
        terms: ModelTerms,
        q_dot: FloatArray,
        rows: FloatArray,
        jacobian: FloatArray,
    ) -> None:
        """theta - theta_ref, its rate error, d theta/d q, its drift and theta_ddot_ref."""
        jacobian[0] = terms.theta_jacobian
        rows[:, 0] = (
            terms.theta - self.theta_ref,
            float(terms.theta_jacobian @ q_dot) - self.theta_dot_ref,
            terms.theta_jdot_qdot,
            self.theta_ddot_ref,
        )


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
        self._slices: tuple[slice, ...] | None = None
        self._gains: list[tuple[float, float]] = []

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
        """Evaluate every task into the stacked J_aug, J_dot q_dot, e, e_dot (eqs. 7-8, 17)
        and z_ddot^des = z_ddot^d - Kp e - Kd e_dot (eq. 16; Kd unused for degree 1)."""
        if self._slices is None:
            slices, start = [], 0
            for t in self.tasks:
                slices.append(slice(start, start + t.dim))
                start += t.dim
            self._slices = tuple(slices)
            self._row_task = np.repeat(np.arange(len(self.tasks)), [t.dim for t in self.tasks])
            self._names = tuple(t.name for t in self.tasks)
            self._degrees = tuple(t.relative_degree for t in self.tasks)
        m, sl = self._row_task.shape[0], self._slices
        rows, J = np.zeros((4, m)), np.empty((m, q_dot.shape[0]))
        for t, s in zip(self.tasks, sl, strict=True):
            t.fill(terms, q_dot, rows[:, s], J[s])
        e, e_dot, jdq, ref_acc = rows
        gains = [(t.kp, t.kd if t.relative_degree == 2 else 0.0) for t in self.tasks]
        if gains != self._gains:
            self._gains = gains
            self._kp_kd = np.array(gains)[self._row_task].T.copy()
        kp, kd = self._kp_kd
        desired = ref_acc - kp * e - kd * e_dot
        return StackTerms(J, jdq, desired, sl, e, e_dot, ref_acc, self._names, self._degrees)
