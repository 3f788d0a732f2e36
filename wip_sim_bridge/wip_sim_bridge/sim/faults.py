"""Robot-side fault handling: the effort-command watchdog, the fallback balance controller and the
report of a diverged simulation.  No ROS, no MuJoCo: ``sim_node`` (the robot-side driver of the
simulated robot) and the in-process tests call these the same way.

Policy when the whole-body controller goes silent (realtime stepping, :class:`CommandWatchdog`):

1. ``ok``: the newest command is at most ``timeout`` old (state time - command stamp): applied.
2. ``hold`` (WARN): up to ``timeout + hold`` old: the last command is held, as motor drivers do
   through a short gap (one late packet must not change the torques).
3. ``fallback`` (ERROR): older: :class:`FallbackController` takes over, until a fresh command
   (at most ``timeout`` old) arrives; a stale one never clears it.

Zero torque is no fallback for a wheeled inverted pendulum: it falls within about half a second
(``docs/faults.md``).  Legged and wheeled robots keep the body rigid in their motor-level
firmware and balance on the wheels from the sensors the driver always has, IMU and encoders.
So does :class:`FallbackController`, at the servo rate (every physics step in the simulation):

* body joints: PD at the positions they had when it engaged, on top of the model's gravity and
  velocity terms b(q, nu): tau_j = b_j + I_j (w^2 (q_j,hold - q_j) - 2 zeta w q_dot_j), with
  I_j = 1 / (M^-1)_jj the inertia joint j moves with every other degree of freedom free (the
  smallest it sees, so no joint's PD is faster than w);
* wheels: with the body locked the robot is the two-body WIP of section II-B; linearised at
  theta = 0 (eq. 2 with the body locked, x and theta rows):

      [M_x  a ] [x_dd    ]   [0        ]   [1/R]
      [a    J ] [theta_dd] = [g a theta] + [-1 ] tau,   a = m d,  J = m d^2 + I_yy,

  and tau (the wheels' total torque) = -K (x - x_hold, theta, x_dot, theta_dot), K the discrete
  LQR for the servo period; x, x_dot from wheel odometry and theta = base pitch + the held
  pose's COM offset (eq. 5), so the robot brakes, rolls back to where the fallback engaged and
  stands there;
* heading (3-D): a critically damped PD on psi - psi_hold through the differential wheel torque
  (tau_R - tau_L = 2 R tau_0 / L, eq. 3).

Every torque is saturated at the description's effort limits.  The sensor side is the
low level's own :class:`wip_wbc.estimator.StateEstimator` (encoders + IMU -> x, psi, q, nu).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
import scipy.linalg
from wip_msgs_py.state import FloatArray
from wip_wbc.estimator import StateEstimator

# --- the command watchdog ------------------------------------------------------------------------


class WatchdogState(StrEnum):
    """State of :class:`CommandWatchdog`."""

    OK = "ok"
    HOLD = "hold"
    FALLBACK = "fallback"


class CommandWatchdog:
    """Effort-command watchdog of the realtime stepping (module docstring, steps 1-3).

    Args:
        timeout_ns: command age up to which a command is fresh [ns of sim time].
        hold_ns: how much longer the last command is held [ns].
    """

    def __init__(self, timeout_ns: int, hold_ns: int) -> None:
        if not (timeout_ns > 0 and hold_ns >= 0):
            raise ValueError("the watchdog needs timeout > 0 and hold >= 0")
        self.timeout_ns = int(timeout_ns)
        self.hold_ns = int(hold_ns)
        self.state = WatchdogState.OK
        self.hold_trips = 0
        """Transitions into ``hold``."""
        self.fallback_trips = 0
        """Transitions into ``fallback``."""
        self.fallback_steps = 0
        """Control periods stepped in ``fallback``."""

    def update(self, now_ns: int, command_stamp_ns: int) -> WatchdogState:
        """The state for the control period starting at ``now_ns`` [ns] with the newest command
        stamped ``command_stamp_ns`` [ns]; counts transitions and fallback periods."""
        age_ns = now_ns - command_stamp_ns
        if age_ns <= self.timeout_ns:
            state = WatchdogState.OK
        elif age_ns <= self.timeout_ns + self.hold_ns and self.state != WatchdogState.FALLBACK:
            state = WatchdogState.HOLD
        else:
            state = WatchdogState.FALLBACK
        if state != self.state:
            if state == WatchdogState.HOLD:
                self.hold_trips += 1
            elif state == WatchdogState.FALLBACK:
                self.fallback_trips += 1
        if state == WatchdogState.FALLBACK:
            self.fallback_steps += 1
        self.state = state
        return state


# --- the fallback controller ---------------------------------------------------------------------


@dataclass(frozen=True)
class BalanceModel:
    """The planar two-body WIP (section II-B) of the robot with its body joints locked at one
    pose, what :class:`FallbackController` balances (``Simulator.balance_model``).

    Attributes:
        body_mass_kg: m, everything but the wheels (a carried tray included).
        com_distance_m: d, axle midpoint to the body COM in the sagittal plane.
        com_offset_rad: theta - q1, the COM line's angle from the base z axis towards the
            heading (eq. 5's theta = base pitch + this while the body joints stay locked).
        pitch_inertia_kgm2: J = m d^2 + I_yy, the body's inertia about the axle.
        yaw_inertia_kgm2: the robot's inertia about the vertical through the axle midpoint.
        wheel_mass_kg: all wheels together.
        wheel_inertia_kgm2: all wheels together, about the axle.
        wheel_radius_m: R.
        axle_track_m: L (0 for the planar robot's lumped wheel pair).
        joint_inertia_kgm2: per body joint (the actuated joints after the wheels), I_j =
            1 / (M^-1)_jj of the joint-space inertia matrix M.
        gravity_mps2: g.
    """

    body_mass_kg: float
    com_distance_m: float
    com_offset_rad: float
    pitch_inertia_kgm2: float
    yaw_inertia_kgm2: float
    wheel_mass_kg: float
    wheel_inertia_kgm2: float
    wheel_radius_m: float
    axle_track_m: float
    joint_inertia_kgm2: FloatArray
    gravity_mps2: float


@dataclass(frozen=True)
class FallbackGains:
    """Tuning of :class:`FallbackController` (measured in ``docs/faults.md``).

    Attributes:
        max_x_m, max_theta_rad, max_x_dot_m_s, max_theta_dot_rad_s: Bryson's-rule scales of the
            wheel LQR's state weights, Q = diag(1 / max^2).
        max_torque_fraction: the LQR's torque scale, a fraction of the wheels' total limit.
        joint_bandwidth_rad_s: w of every body joint's PD.
        joint_damping_ratio: zeta of every body joint's PD.
        yaw_bandwidth_rad_s: bandwidth of the heading PD (critically damped).
    """

    max_x_m: float = 0.5
    max_theta_rad: float = 0.05
    max_x_dot_m_s: float = 0.5
    max_theta_dot_rad_s: float = 0.5
    max_torque_fraction: float = 0.5
    joint_bandwidth_rad_s: float = 30.0
    joint_damping_ratio: float = 1.0
    yaw_bandwidth_rad_s: float = 2.0


def wheel_balance_gain(
    model: BalanceModel, period_s: float, max_torque_nm: float, gains: FallbackGains
) -> FloatArray:
    """Discrete LQR gain K, shape (4,), of the locked-body WIP on (x, theta, x_dot, theta_dot)
    with the wheels' total torque [N m] as input, held over ``period_s`` (module docstring)."""
    R, g = model.wheel_radius_m, model.gravity_mps2
    a = model.body_mass_kg * model.com_distance_m
    m_x = model.body_mass_kg + model.wheel_mass_kg + model.wheel_inertia_kgm2 / R**2
    mass = np.array([[m_x, a], [a, model.pitch_inertia_kgm2]])
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2:, 1] = np.linalg.solve(mass, [0.0, g * a])
    B = np.zeros((4, 1))
    B[2:, 0] = np.linalg.solve(mass, [1.0 / R, -1.0])
    # zero-order hold: expm([[A, B], [0, 0]] period_s) = [[Ad, Bd], [0, I]]
    block = np.zeros((5, 5))
    block[:4, :4], block[:4, 4:] = A, B
    phi = scipy.linalg.expm(block * period_s)
    Ad, Bd = phi[:4, :4], phi[:4, 4:]
    scales = (gains.max_x_m, gains.max_theta_rad, gains.max_x_dot_m_s, gains.max_theta_dot_rad_s)
    Q = np.diag([1.0 / s**2 for s in scales])
    Rw = np.array([[1.0 / (gains.max_torque_fraction * max_torque_nm) ** 2]])
    S = scipy.linalg.solve_discrete_are(Ad, Bd, Q, Rw)
    return np.linalg.solve(Rw + Bd.T @ S @ Bd, Bd.T @ S @ Ad)[0]


@dataclass(frozen=True)
class _Hold:
    """What the fallback holds, latched when it engages."""

    model: BalanceModel
    K: FloatArray
    psi_rad: float
    body_positions: FloatArray


class FallbackController:
    """Rigid body, balance on the wheels (module docstring); :meth:`engage`, then
    :meth:`effort` every servo period.

    Args:
        joint_names: the actuated joints, wheels first (left, right; or the planar robot's one).
        n_wheels: how many of them are wheels.
        effort_limits: per actuated joint [N m].
        period_s: servo period (the zero-order hold the wheel LQR is designed for) [s].
        gains: tuning.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        n_wheels: int,
        effort_limits: FloatArray,
        period_s: float,
        gains: FallbackGains | None = None,
    ) -> None:
        if n_wheels not in (1, 2):
            raise ValueError(f"a WIP has one (lumped) or two wheels, got {n_wheels}")
        self.joint_names = tuple(joint_names)
        self.n_wheels = n_wheels
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self.period_s = float(period_s)
        self.gains = gains or FallbackGains()
        self._wheels = self.joint_names[:n_wheels]
        self._body = self.joint_names[n_wheels:]
        self._estimator: StateEstimator | None = None
        self._hold: _Hold | None = None

    @property
    def engaged(self) -> bool:
        """True after :meth:`engage`."""
        return self._hold is not None

    def engage(self, readings: Any, model: BalanceModel) -> None:
        """Latch the pose to hold (body joints, position, heading) at ``readings`` (the fields of
        ``Simulator.read_sensors``) and design the wheel LQR for ``model`` at that pose."""
        limit = float(np.sum(self.effort_limits[: self.n_wheels]))
        K = wheel_balance_gain(model, self.period_s, limit, self.gains)
        self._estimator = StateEstimator(
            self._wheels, self._body, model.wheel_radius_m, model.axle_track_m, self.n_wheels == 1
        )
        self._estimator.reset()  # x = 0 where it engages: the station
        state = self._estimator.update_from_readings(readings).state
        self._hold = _Hold(model, K, state.psi, state.q[1:].copy())

    def effort(self, readings: Any, bias_torques: FloatArray) -> FloatArray:
        """Efforts [N m] of the actuated joints at ``readings``; ``bias_torques``: the model's
        gravity and velocity terms at the actuated joints (``Simulator.bias_torques``)."""
        hold, estimator = self._hold, self._estimator
        if hold is None or estimator is None:
            raise RuntimeError("FallbackController.effort before engage")
        s = estimator.update_from_readings(readings).state
        planar, n = s.planar, self.n_wheels
        q1, q1_dot = float(s.q[0]), float(s.nu[1 if planar else 2])
        theta = q1 + hold.model.com_offset_rad
        torque = -float(hold.K @ (s.x, theta, float(s.nu[0]), q1_dot))
        tau = np.empty(self.effort_limits.shape)
        if n == 1:
            tau[0] = torque
        else:
            w = self.gains.yaw_bandwidth_rad_s
            error = math.remainder(s.psi - hold.psi_rad, math.tau)
            tau0 = -hold.model.yaw_inertia_kgm2 * (w * w * error + 2.0 * w * float(s.nu[1]))
            diff = 2.0 * hold.model.wheel_radius_m * tau0 / hold.model.axle_track_m
            tau[0], tau[1] = 0.5 * (torque - diff), 0.5 * (torque + diff)
        w, zeta = self.gains.joint_bandwidth_rad_s, self.gains.joint_damping_ratio
        body_q, body_q_dot = s.q[1:], s.nu[2 if planar else 3 :]
        pd = w * w * (hold.body_positions - body_q) - 2.0 * zeta * w * body_q_dot
        tau[n:] = np.asarray(bias_torques, dtype=float)[n:] + hold.model.joint_inertia_kgm2 * pd
        return np.minimum(np.maximum(tau, -self.effort_limits), self.effort_limits)


# --- divergence of the physics -------------------------------------------------------------------


@dataclass(frozen=True)
class Divergence:
    """The physics diverged in one ``Simulator.step`` call (MuJoCo flagged a NaN, an Inf or a
    value beyond 1e10 in qpos, qvel or qacc).

    Attributes:
        time_s: sim time of the state MuJoCo flagged (the start of the physics step whose check
            failed) [s].
        kept_time_s: sim time of the state the simulator stays in: where the call began, the
            last state anyone read [s].
        warning: MuJoCo's warning, e.g. ``"mjWARN_BADQACC"``.
        dof: the degree of freedom MuJoCo named; -1 when it named a qpos entry.
        joint: the joint of that entry.
        text: MuJoCo's warning text ("Nan, Inf or huge value in QACC at DOF 8. ...").
    """

    time_s: float
    kept_time_s: float
    warning: str
    dof: int
    joint: str
    text: str

    def describe(self) -> str:
        """One line: what diverged, where and when."""
        return (
            f"physics diverged at t={self.time_s:.4f} s: {self.warning} on joint "
            f"{self.joint!r}: {self.text} (state kept at t={self.kept_time_s:.4f} s)"
        )


class SimulationDivergedError(RuntimeError):
    """Raised by ``Simulator.step`` when the physics diverged (see :class:`Divergence`)."""

    def __init__(self, divergence: Divergence) -> None:
        super().__init__(divergence.describe())
        self.divergence = divergence
