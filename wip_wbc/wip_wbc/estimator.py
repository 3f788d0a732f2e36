"""State estimator: joint encoders + base IMU -> FullState (nu of eq. 1) and the simplified state.

Only what the real robot has is used: joint positions/velocities (wheels relative to the base,
body joints) and the base IMU (orientation, gyro).  Conventions match the simulator and model:

* IMU orientation R (base_link in odom): axle a = R e_y, up u = R e_z;
  heading psi = atan2(-a_x, a_y) (**psi from the IMU yaw**, i.e. the attitude filter's
  gyro-integrated heading; on hardware without a magnetometer it drifts slowly), heading
  h = (cos psi, sin psi, 0), base pitch q1 = atan2(u . h, u_z) (positive leaning forward).
* Rates from the gyro (base frame): omega_w = R omega; psi_dot = omega_w . e_z,
  q1_dot = omega_w . l with the lateral axis l = (-sin psi, cos psi, 0).
* Wheel odometry (rolling without slip, wheels measured relative to the base, so their absolute
  rotation is phi + q1): x = R (mean(phi) + q1) - x_start, x_dot = R (mean(phi_dot) + q1_dot).
  The differential wheel odometry psi_dot_odo = R (phi_dot_R - phi_dot_L) / L is also reported
  (:attr:`EstimatorOutput.psi_dot_wheels`) as a slip check; the IMU value is the one used.
* (x0, y0): integration of x_dot (cos psi, sin psi) over the message stamps (trapezoidal).

Planar robot: no psi; q1 is the IMU pitch about y and x uses the single (lumped) wheel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from wip_msgs_py.state import FullState

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimplifiedState:
    """Simplified-model state of section II-B (eq. 5 theta from the full configuration).

    Attributes:
        x, psi, theta: [m, rad, rad]; x_dot, psi_dot, theta_dot: rates; x0, y0: axle midpoint
        in odom [m].
    """

    x: float
    psi: float
    theta: float
    x_dot: float
    psi_dot: float
    theta_dot: float
    x0: float
    y0: float

    def as_vector(self, planar: bool) -> FloatArray:
        """X = [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0] (planar [x, theta, x_dot,
        theta_dot])."""
        if planar:
            return np.array([self.x, self.theta, self.x_dot, self.theta_dot])
        return np.array(
            [
                self.x,
                self.psi,
                self.theta,
                self.x_dot,
                self.psi_dot,
                self.theta_dot,
                self.x0,
                self.y0,
            ]
        )


@dataclass(frozen=True)
class EstimatorOutput:
    """One estimate.

    Attributes:
        state: full state.
        psi_dot_wheels: differential wheel odometry yaw rate [rad/s] (0 planar).
    """

    state: FullState
    psi_dot_wheels: float


class StateEstimator:
    """Encoders + IMU -> FullState.

    Args:
        wheel_joint_names: wheel joints (left, right; planar one).
        body_joint_names: body joints q2 ... qn in model order.
        wheel_radius: R [m].
        axle_track: L [m] (0 planar).
        planar: planar robot.
    """

    def __init__(
        self,
        wheel_joint_names: Sequence[str],
        body_joint_names: Sequence[str],
        wheel_radius: float,
        axle_track: float,
        planar: bool,
    ) -> None:
        self.wheel_joint_names = tuple(wheel_joint_names)
        self.body_joint_names = tuple(body_joint_names)
        self.wheel_radius = float(wheel_radius)
        self.axle_track = float(axle_track)
        self.planar = bool(planar)
        self._index: dict[str, int] | None = None
        self._names_seen: tuple[str, ...] = ()
        self.reset()

    @classmethod
    def for_model(cls, model: object) -> StateEstimator:
        """Estimator for a ``FullBodyModel`` (wheels = actuated joints not in the body list)."""
        body = tuple(model.body_joint_names)  # type: ignore[attr-defined]
        wheels = tuple(n for n in model.actuated_joint_names if n not in body)  # type: ignore[attr-defined]
        return cls(wheels, body, model.wheel_radius, model.axle_track, model.planar)  # type: ignore[attr-defined]

    def reset(self, x: float = 0.0, x0: float = 0.0, y0: float = 0.0) -> None:
        """Next update sets x (and starts integrating x0, y0) from these values."""
        self._x_start = float(x)
        self._x_offset: float | None = None
        self._x0, self._y0 = float(x0), float(y0)
        self._last: tuple[float, float, float, float] | None = None  # t, x_dot, cos, sin psi

    def _lookup(self, names: Sequence[str]) -> dict[str, int]:
        if self._index is not None and names is self._names_seen:  # the usual case
            return self._index
        names = tuple(names)
        if self._index is None or names != self._names_seen:
            index = {n: i for i, n in enumerate(names)}
            missing = [
                n for n in (*self.wheel_joint_names, *self.body_joint_names) if n not in index
            ]
            if missing:
                raise ValueError(f"joint states lack joints {missing}")
            self._index = index
            self._wheels = tuple(index[n] for n in self.wheel_joint_names)
            body = [index[n] for n in self.body_joint_names]
            # a slice (no fancy-index copy) when the body joints are contiguous and in order
            first = body[0] if body else 0
            self._body: slice | tuple[int, ...] = (
                slice(first, first + len(body))
                if body == list(range(first, first + len(body)))
                else tuple(body)
            )
        self._names_seen = names
        return self._index

    def update_from_readings(self, readings: Any) -> EstimatorOutput:
        """:meth:`update` from an object with the sensor fields of ``SensorReadings``
        (``time_s``, ``joint_names``, ``joint_positions``, ``joint_velocities``,
        ``imu_orientation_wxyz``, ``imu_angular_velocity``), e.g. the simulator's."""
        r = readings
        return self.update(
            r.time_s,
            r.joint_names,
            r.joint_positions,
            r.joint_velocities,
            r.imu_orientation_wxyz,
            r.imu_angular_velocity,
        )

    def update(
        self,
        time_s: float,
        joint_names: Sequence[str],
        joint_positions: ArrayLike,
        joint_velocities: ArrayLike,
        imu_orientation_wxyz: ArrayLike,
        imu_angular_velocity: ArrayLike,
    ) -> EstimatorOutput:
        """Estimate from one synchronised set of joint states and IMU data.

        Raises:
            ValueError: missing joints, wrong lengths or non-finite values.
        """
        pos = np.asarray(joint_positions, dtype=float)
        vel = np.asarray(joint_velocities, dtype=float)
        quat = np.asarray(imu_orientation_wxyz, dtype=float)
        gyro = np.asarray(imu_angular_velocity, dtype=float)
        if pos.shape != (len(joint_names),) or vel.shape != pos.shape:
            raise ValueError("joint positions/velocities do not match the joint names")
        if quat.shape != (4,) or gyro.shape != (3,):
            raise ValueError("IMU orientation must be 4 values (wxyz), angular velocity 3")
        pl, vl = pos.tolist(), vel.tolist()
        w, qx, qy, qz = quat.tolist()
        gx, gy, gz = gyro.tolist()
        total = sum(pl) + sum(vl) + (w + qx + qy + qz) + (gx + gy + gz)
        if not (math.isfinite(total) and math.isfinite(time_s)):
            raise ValueError("non-finite sensor value")
        norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
        if abs(norm - 1.0) > 1e-2:
            raise ValueError(f"IMU quaternion norm {norm:.4f} is not 1")
        w, qx, qy, qz = w / norm, qx / norm, qy / norm, qz / norm
        self._lookup(joint_names)
        # axle a = R e_y, up u = R e_z (columns of the rotation matrix)
        ax, ay = 2 * (qx * qy - w * qz), 1 - 2 * (qx * qx + qz * qz)
        ux, uy, uz = 2 * (qx * qz + w * qy), 2 * (qy * qz - w * qx), 1 - 2 * (qx * qx + qy * qy)
        # omega_w = R omega (first column of R: e_x image; a, u the others)
        ex, ey, ez = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy + w * qz), 2 * (qx * qz - w * qy)
        az = 2 * (qy * qz + w * qx)
        ox = ex * gx + ax * gy + ux * gz
        oy = ey * gx + ay * gy + uy * gz
        oz = ez * gx + az * gy + uz * gz
        if self.planar:
            psi, c, s = 0.0, 1.0, 0.0
        else:
            psi = math.atan2(-ax, ay)
            c, s = math.cos(psi), math.sin(psi)
        q1 = math.atan2(ux * c + uy * s, uz)
        q1_dot = -ox * s + oy * c
        psi_dot = 0.0 if self.planar else oz
        wheels = self._wheels
        phi = [pl[i] for i in wheels]
        phi_dot = [vl[i] for i in wheels]
        x_raw = self.wheel_radius * (sum(phi) / len(phi) + q1)
        if self._x_offset is None:
            self._x_offset = x_raw - self._x_start
        x = x_raw - self._x_offset
        x_dot = self.wheel_radius * (sum(phi_dot) / len(phi_dot) + q1_dot)
        psi_dot_wheels = 0.0
        if not self.planar and len(phi_dot) == 2 and self.axle_track > 0.0:
            psi_dot_wheels = self.wheel_radius * (phi_dot[1] - phi_dot[0]) / self.axle_track
        if self._last is not None:
            t_prev, xd_prev, c_prev, s_prev = self._last
            h = time_s - t_prev
            if h > 0.0:
                self._x0 += 0.5 * h * (xd_prev * c_prev + x_dot * c)
                self._y0 += 0.5 * h * (xd_prev * s_prev + x_dot * s)
        self._last = (float(time_s), x_dot, c, s)
        body = self._body
        if isinstance(body, slice):
            body_pos, body_vel = pl[body], vl[body]
        else:
            body_pos, body_vel = [pl[i] for i in body], [vl[i] for i in body]
        q = np.array([q1, *body_pos])
        nu = np.array(
            [x_dot, q1_dot, *body_vel] if self.planar else [x_dot, psi_dot, q1_dot, *body_vel]
        )
        x0 = x if self.planar else self._x0
        state = FullState(
            x=x,
            psi=psi,
            x0=x0,
            y0=0.0 if self.planar else self._y0,
            q=q,
            nu=nu,
            planar=self.planar,
        )
        return EstimatorOutput(state, psi_dot_wheels)


def simplified_state(state: FullState, theta: float, theta_dot: float) -> SimplifiedState:
    """Simplified state from the full state and the model's eq.-(5) theta, theta_dot."""
    return SimplifiedState(
        x=state.x,
        psi=state.psi,
        theta=float(theta),
        x_dot=state.x_dot,
        psi_dot=state.psi_dot,
        theta_dot=float(theta_dot),
        x0=state.x0,
        y0=state.y0,
    )
