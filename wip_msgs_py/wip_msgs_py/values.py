"""Typed, validated values that the message conversions produce and consume (ROS-free).

Each value is a frozen dataclass checked on construction (finite numbers, shapes, unit
quaternions), so a core that receives one never sees NaN, a wrong length or a bad quaternion.
Stamps are integer nanoseconds of sim time; quaternions are ``(w, x, y, z)``; vectors carry their
frame and unit in the field name or docstring.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_msgs_py import names
from wip_msgs_py.geometry import normalized_wxyz, se3_from_position_quat, se3_to_position_quat
from wip_msgs_py.validation import LengthMismatchError, finite_array, finite_scalar

FloatArray = NDArray[np.float64]


def _frozen(arr: FloatArray) -> FloatArray:
    arr.setflags(write=False)
    return arr


def _set(obj: object, name: str, value: object) -> None:
    """Store a checked field of a frozen dataclass (in ``__dict__``: faster than setattr)."""
    obj.__dict__[name] = value


# --- quaternion component order (the one place it changes) -------------------------------------


def wxyz_to_xyzw(unit_wxyz: FloatArray) -> tuple[float, float, float, float]:
    """ROS message components ``(x, y, z, w)`` of an already validated unit ``(w, x, y, z)``."""
    w, x, y, z = unit_wxyz.tolist()
    return x, y, z, w


def xyzw_to_wxyz(x: float, y: float, z: float, w: float) -> FloatArray:
    """Validated unit ``array([w, x, y, z])`` of ROS message components ``(x, y, z, w)``.

    Raises:
        NonFiniteValueError, InvalidQuaternionError: as
            :func:`~wip_msgs_py.geometry.normalized_wxyz`.
    """
    return normalized_wxyz([w, x, y, z])


def checked_imu_arrays(
    orientation_wxyz: ArrayLike,
    angular_velocity_rad_s: ArrayLike,
    linear_acceleration_m_s2: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The checks of :class:`ImuReading`, returning new (writable) float64 arrays.

    Returns:
        ``(unit quaternion (w, x, y, z), body rates [rad/s], specific force [m/s²])``.

    Raises:
        NonFiniteValueError, LengthMismatchError, InvalidQuaternionError.
    """
    return (
        normalized_wxyz(orientation_wxyz),
        finite_array("angular_velocity_rad_s", angular_velocity_rad_s, (3,)),
        finite_array("linear_acceleration_m_s2", linear_acceleration_m_s2, (3,)),
    )


@dataclass(frozen=True, eq=False)
class ImuReading:
    """One IMU sample.

    Attributes:
        stamp_ns: sim time [ns].
        frame_id: the sensor frame (``base_link`` for the sim).
        orientation_wxyz: orientation of ``frame_id`` in ``odom``, unit quaternion (w, x, y, z).
        angular_velocity_rad_s: body rates in ``frame_id`` [rad/s].
        linear_acceleration_m_s2: specific force in ``frame_id`` [m/s²] (includes -gravity).
    """

    stamp_ns: int
    frame_id: str
    orientation_wxyz: FloatArray
    angular_velocity_rad_s: FloatArray
    linear_acceleration_m_s2: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", int(self.stamp_ns))
        q, w, a = checked_imu_arrays(
            self.orientation_wxyz, self.angular_velocity_rad_s, self.linear_acceleration_m_s2
        )
        _set(self, "orientation_wxyz", _frozen(q))
        _set(self, "angular_velocity_rad_s", _frozen(w))
        _set(self, "linear_acceleration_m_s2", _frozen(a))


@dataclass(frozen=True, eq=False)
class OdometryState:
    """Pose and twist of ``child_frame_id`` in ``frame_id`` (REP-105: twist in the child frame).

    Attributes:
        stamp_ns: sim time [ns].
        frame_id: parent frame (``odom``).
        child_frame_id: body frame (``base_link``).
        position_m: position of the child origin in ``frame_id`` [m].
        orientation_wxyz: orientation of the child in ``frame_id`` (w, x, y, z).
        linear_velocity_m_s: linear velocity expressed in ``child_frame_id`` [m/s].
        angular_velocity_rad_s: angular velocity expressed in ``child_frame_id`` [rad/s].
    """

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    position_m: FloatArray
    orientation_wxyz: FloatArray
    linear_velocity_m_s: FloatArray
    angular_velocity_rad_s: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", int(self.stamp_ns))
        _set(self, "orientation_wxyz", _frozen(normalized_wxyz(self.orientation_wxyz)))
        for f in ("position_m", "linear_velocity_m_s", "angular_velocity_rad_s"):
            _set(self, f, _frozen(finite_array(f, getattr(self, f), (3,))))

    def as_matrix(self) -> FloatArray:
        """``T_frame_child``: homogeneous 4x4 transform of the child pose in ``frame_id``."""
        return se3_from_position_quat(self.position_m, self.orientation_wxyz)


@dataclass(frozen=True, eq=False)
class PoseValue:
    """A stamped pose (geometry_msgs/PoseStamped without ROS).

    Attributes:
        stamp_ns: sim time [ns].
        frame_id: frame the pose is expressed in.
        position_m: position [m] in ``frame_id``.
        orientation_wxyz: unit quaternion (w, x, y, z) in ``frame_id``.
    """

    stamp_ns: int
    frame_id: str
    position_m: FloatArray
    orientation_wxyz: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", int(self.stamp_ns))
        _set(self, "position_m", _frozen(finite_array("position_m", self.position_m, (3,))))
        _set(self, "orientation_wxyz", _frozen(normalized_wxyz(self.orientation_wxyz)))

    @classmethod
    def from_matrix(cls, stamp_ns: int, frame_id: str, transform: ArrayLike) -> PoseValue:
        """Build from a homogeneous 4x4 transform ``T_frame_pose``."""
        p, q = se3_to_position_quat(transform)
        return cls(stamp_ns, frame_id, p, q)

    def as_matrix(self) -> FloatArray:
        """Homogeneous 4x4 transform ``T_frame_pose``."""
        return se3_from_position_quat(self.position_m, self.orientation_wxyz)


@dataclass(frozen=True)
class BalanceCommand:
    """The one-point ``/wip/balance_command``: θ references and the spin torque τ0.

    Attributes:
        stamp_ns: sim time of the state this command answers [ns].
        theta_rad: θ reference [rad].
        theta_dot_rad_s: θ̇ reference [rad/s].
        theta_ddot_rad_s2: θ̈ reference (the TVLQR control u[0]) [rad/s²].
        tau0_nm: τ0 = (L / 2R)(τL − τR) (u[1]) [N m]; 0 for the planar robot.
    """

    stamp_ns: int
    theta_rad: float
    theta_dot_rad_s: float
    theta_ddot_rad_s2: float
    tau0_nm: float = 0.0

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", int(self.stamp_ns))
        for f in ("theta_rad", "theta_dot_rad_s", "theta_ddot_rad_s2", "tau0_nm"):
            _set(self, f, finite_scalar(f, getattr(self, f)))


@dataclass(frozen=True, eq=False)
class ComState:
    """The simplified-model state X of ``/wip/com_state``.

    ``state`` is ``X = [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0]`` (3-D,
    :data:`names.SIMPLIFIED_STATE`) or ``[x, theta, x_dot, theta_dot]`` (planar).  Units: m, rad,
    m/s, rad/s; ``x0, y0`` in ``odom``.
    """

    stamp_ns: int
    state: FloatArray
    planar: bool = False

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", int(self.stamp_ns))
        n = len(names.SIMPLIFIED_STATE_PLANAR if self.planar else names.SIMPLIFIED_STATE)
        _set(self, "state", _frozen(finite_array("com state X", self.state, (n,))))

    def _get(self, key: str) -> float:
        order = names.SIMPLIFIED_STATE_PLANAR if self.planar else names.SIMPLIFIED_STATE
        return float(self.state[order.index(key)]) if key in order else 0.0

    @property
    def x(self) -> float:
        """Heading distance [m]."""
        return self._get("x")

    @property
    def psi(self) -> float:
        """Heading [rad] (0 planar)."""
        return self._get("psi")

    @property
    def theta(self) -> float:
        """COM angle from vertical [rad]."""
        return self._get("theta")

    @property
    def x_dot(self) -> float:
        """Heading speed [m/s]."""
        return self._get("x_dot")

    @property
    def psi_dot(self) -> float:
        """Spin rate [rad/s] (0 planar)."""
        return self._get("psi_dot")

    @property
    def theta_dot(self) -> float:
        """COM angle rate [rad/s]."""
        return self._get("theta_dot")

    @property
    def x0(self) -> float:
        """Axle midpoint x in ``odom`` [m] (planar: equals ``x``)."""
        return self._get("x0") if not self.planar else self.x

    @property
    def y0(self) -> float:
        """Axle midpoint y in ``odom`` [m] (0 planar)."""
        return self._get("y0")


@dataclass(frozen=True, eq=False)
class WipPlan:
    """A simplified-model plan (``/wip/plan``): states and controls at sample times.

    Attributes:
        stamp_ns: sim time the plan starts at (header stamp) [ns].
        frame_id: frame of ``x0, y0`` (``odom``).
        times_s: sample times from ``stamp_ns`` [s], shape (N,), strictly increasing, >= 0.
        states: X at each sample, shape (N, 8) (3-D) or (N, 4) (planar), order
            :data:`names.SIMPLIFIED_STATE` / :data:`names.SIMPLIFIED_STATE_PLANAR`.
        controls: u applied from each sample on, shape (N, 2) or (N, 1); the last row is the
            planner's terminal control (pad it, e.g. with zeros).
        planar: True for the planar model.
    """

    stamp_ns: int
    frame_id: str
    times_s: FloatArray
    states: FloatArray
    controls: FloatArray
    planar: bool = False

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", int(self.stamp_ns))
        t = finite_array("plan times_s", self.times_s)
        if t.ndim != 1 or t.shape[0] < 1:
            raise LengthMismatchError(f"plan times_s: need a non-empty 1-D array, got {t.shape}")
        if t[0] < 0 or np.any(np.diff(t) <= 0):
            raise LengthMismatchError("plan times_s must be >= 0 and strictly increasing")
        n_x = len(names.SIMPLIFIED_STATE_PLANAR if self.planar else names.SIMPLIFIED_STATE)
        n_u = len(names.SIMPLIFIED_CONTROL_PLANAR if self.planar else names.SIMPLIFIED_CONTROL)
        n = t.shape[0]
        _set(self, "times_s", _frozen(t))
        _set(self, "states", _frozen(finite_array("plan states", self.states, (n, n_x))))
        _set(self, "controls", _frozen(finite_array("plan controls", self.controls, (n, n_u))))

    def __len__(self) -> int:
        return int(self.times_s.shape[0])
