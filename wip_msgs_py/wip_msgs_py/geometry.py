"""Quaternions and SE(3) matrices in the cores' convention (ROS-free).

The cores use quaternions in ``(w, x, y, z)`` order (MuJoCo, Eigen's constructor order).  ROS
messages use ``(x, y, z, w)``; the one place that converts between the two is
:func:`wip_msgs_py.values.xyzw_to_wxyz` / :func:`~wip_msgs_py.values.wxyz_to_xyzw` (used by the
message conversions and by the serialized form, :mod:`wip_msgs_py.cdr`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_msgs_py.validation import InvalidQuaternionError, LengthMismatchError, finite_array

FloatArray = NDArray[np.float64]

UNIT_NORM_TOLERANCE = 1e-2
"""A quaternion whose norm differs from 1 by more than this is rejected, otherwise normalised."""


def normalized_wxyz(q_wxyz: ArrayLike, tolerance: float = UNIT_NORM_TOLERANCE) -> FloatArray:
    """Return the unit quaternion ``(w, x, y, z)``; reject non-finite, zero, far-from-unit ones."""
    q = finite_array("quaternion", q_wxyz, (4,))
    w, x, y, z = q.tolist()
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if abs(norm - 1.0) > tolerance:
        raise InvalidQuaternionError(f"quaternion norm {norm:.6g} is not 1 (wxyz={q.tolist()})")
    return q / norm


def quat_wxyz_to_matrix(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrix (3x3) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = normalized_wxyz(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat_wxyz(rotation: ArrayLike) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a 3x3 rotation matrix (Shepperd)."""
    R = finite_array("rotation matrix", rotation, (3, 3))
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise LengthMismatchError("rotation matrix is not orthonormal with det +1")
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    out = np.array(q)
    out /= np.linalg.norm(out)
    return out if out[0] >= 0 else -out


def se3_from_position_quat(position_m: ArrayLike, q_wxyz: ArrayLike) -> FloatArray:
    """Homogeneous 4x4 transform from a position [m] and a unit quaternion ``(w, x, y, z)``."""
    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_matrix(q_wxyz)
    T[:3, 3] = finite_array("position", position_m, (3,))
    return T


def se3_to_position_quat(transform: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(position [m], quaternion (w, x, y, z))`` of a homogeneous 4x4 transform."""
    T = finite_array("SE3 transform", transform, (4, 4))
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise LengthMismatchError(f"SE3 transform: last row must be [0 0 0 1], got {T[3]}")
    return T[:3, 3].copy(), matrix_to_quat_wxyz(T[:3, :3])


def yaw_of_wxyz(q_wxyz: ArrayLike) -> float:
    """Yaw (rotation about z, ZYX convention) of a unit quaternion ``(w, x, y, z)`` [rad]."""
    w, x, y, z = normalized_wxyz(q_wxyz)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def tilt_of_wxyz(q_wxyz: ArrayLike) -> float:
    """Angle [rad] between the rotated z axis of a unit quaternion ``(w, x, y, z)`` and z: 0 for
    a rotation about z alone (a heading), pi/2 for a rotation pitched or rolled by 90 deg."""
    _, x, y, _ = normalized_wxyz(q_wxyz)
    return float(math.acos(min(1.0, max(-1.0, 1.0 - 2.0 * (x * x + y * y)))))
