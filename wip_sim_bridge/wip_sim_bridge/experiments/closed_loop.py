"""The in-process closed loop: MuJoCo simulator + estimator + whole-body controller + balance
reference, in lockstep (no DDS).  The one loop of the closed-loop tests, the benchmark and the
experiments (:class:`wip_sim_bridge.experiments.runner.Runner` drives it with the DDP plan's
TVLQR or MPC as the balance policy and logs the ground truth of every tick).

Each tick (:meth:`ClosedLoop.control`, then :meth:`ClosedLoop.advance`; :meth:`ClosedLoop.tick`
does both): read the sensors -> estimate the state (or take the ground truth) -> the balance
policy answers the simplified state -> new hand targets pass the target limits
(:class:`wip_wbc.targets.HandTargetFilter`, as in ``wbc_node``) -> ``controller.step`` -> the
ground truth of the tick (eq.-(5) COM angle, hand errors) -> apply the efforts -> advance the
physics by one control period.

The balance policy is any callable ``(SimplifiedState, t) -> BalanceReference``.  The default,
:class:`LqrStationKeeping`, is the infinite-horizon LQR of the simplified model at its fixed
point (``wip_planner`` model, ``scipy`` CARE) holding x and psi, sending a self-consistent
(theta_r, theta_dot_r, theta_ddot_r) reference (see the class).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from wip_msgs_py.state import FullState
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import (
    BalanceReference,
    Observation,
    WbcOutput,
    WholeBodyController,
    make_controller,
)
from wip_wbc.estimator import SimplifiedState, StateEstimator, simplified_state
from wip_wbc.model import FullBodyModel, ModelTerms
from wip_wbc.targets import HandTargetFilter, TargetLimitation, TargetLimits

from wip_sim_bridge.sim.simulator import SensorReadings, SimOptions, Simulator

FloatArray = NDArray[np.float64]
BalancePolicy = Callable[[SimplifiedState, float], BalanceReference]


class LqrStationKeeping:
    """Fixed-point LQR of the simplified model (station keeping at x_ref, psi_ref) that sends a
    self-consistent balance reference.

    u = -K (X - X_eq) is the LQR of the simplified model linearised at rest (``wip_planner``
    model, ``scipy`` CARE), evaluated on the measured simplified state.  Its theta_ddot is the
    acceleration of a reference COM angle that this object integrates itself with
    :meth:`BalanceReference.propagate` of its previous command (theta_ddot = u held),

        theta_r(t + h) = theta_r + h theta_dot_r + h^2/2 u,
        theta_dot_r(t + h) = theta_dot_r + h u,

    and the command is (theta_r, theta_dot_r, u).  So theta_ddot_ref really is the second
    derivative of theta_ref, the low level's error e = theta - theta_r obeys the normal form of
    eq. (21) exactly, and (with e -> 0) the simplified model sees theta_ddot = u.  The reference
    starts at (and is re-synchronised to, if it drifts more than ``resync_rad`` away) the measured
    theta, theta_dot.

    Args:
        model: full-body model (its lumped body at ``state0`` gives the simplified parameters).
        state0: configuration the simplified model is built at.
        x_ref, psi_ref: station [m, rad].
        Q: state weights on [x, psi, theta, x_dot, psi_dot, theta_dot] (planar: x, theta, x_dot,
            theta_dot entries).
        R: control weights on [theta_ddot, tau0].
        u_max: saturation of [theta_ddot, tau0].
        resync_rad: re-synchronisation threshold [rad].
    """

    def __init__(
        self,
        model: FullBodyModel,
        state0: FullState,
        x_ref: float = 0.0,
        psi_ref: float = 0.0,
        Q: tuple[float, ...] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0),
        R: tuple[float, float] = (1.0, 0.01),
        u_max: tuple[float, float] = (20.0, 200.0),
        resync_rad: float = 0.2,
    ) -> None:
        from wip_planner.model import WipModel
        from wip_planner.params import WipParameters

        params, _theta0 = WipParameters.from_lumped(model.lumped_body(state0))
        self.theta_eq = 0.0  # the fixed point: whole-body COM above the axle (eq. 5)
        self.planar = model.planar
        wm = WipModel(params, planar=self.planar)
        A, B = wm.derivatives(np.zeros(wm.nx), np.zeros(wm.nu))
        if self.planar:
            keep, Qd, Rd = [0, 1, 2, 3], np.array(Q)[[0, 2, 3, 5]], np.array(R[:1])
        else:
            keep, Qd, Rd = [0, 1, 2, 3, 4, 5], np.array(Q), np.array(R)
        A, B = A[np.ix_(keep, keep)], B[keep]
        S = scipy.linalg.solve_continuous_are(A, B, np.diag(Qd), np.diag(Rd))
        self.K = np.linalg.solve(np.diag(Rd), B.T @ S)
        self.closed_loop_poles = np.linalg.eigvals(A - B @ self.K)
        self.x_ref, self.psi_ref = float(x_ref), float(psi_ref)
        self.u_max = np.array(u_max[: B.shape[1]])
        self.resync_rad = float(resync_rad)
        self._last: tuple[float, BalanceReference] | None = None  # (t, command sent at t)

    def __call__(self, X: SimplifiedState, t: float) -> BalanceReference:
        """Command for the measured simplified state ``X`` at time ``t`` [s]."""
        if self.planar:
            dX = np.array([X.x - self.x_ref, X.theta - self.theta_eq, X.x_dot, X.theta_dot])
        else:
            dX = np.array(
                [
                    X.x - self.x_ref,
                    X.psi - self.psi_ref,
                    X.theta - self.theta_eq,
                    X.x_dot,
                    X.psi_dot,
                    X.theta_dot,
                ]
            )
        u = np.clip(-self.K @ dX, -self.u_max, self.u_max)
        theta_r, theta_dot_r = X.theta, X.theta_dot
        if self._last is not None:
            t_prev, previous = self._last
            ref = previous.propagate(t - t_prev)
            if abs(ref.theta - X.theta) <= self.resync_rad:
                theta_r, theta_dot_r = ref.theta, ref.theta_dot
        command = BalanceReference(
            theta=theta_r,
            theta_dot=theta_dot_r,
            theta_ddot=float(u[0]),
            tau0=0.0 if self.planar else float(u[1]),
        )
        self._last = (t, command)
        return command


@dataclass
class TickRecord:
    """What one closed-loop tick produced.

    Attributes:
        t: time of the state the tick answered [s].
        output: controller output.
        hand_errors_m: per end effector, |p - p_target| in frame 0 (ground truth) [m].
        theta: eq.-(5) COM angle of the true state [rad].
        x: true heading distance [m].
        clamps: simulator clamp count so far (after the tick's physics step).
        state: the state the controller was fed (estimate or ground truth).
        command: the balance reference the controller followed.
        truth: the true state of the tick (before its physics step).
    """

    t: float
    output: WbcOutput
    hand_errors_m: dict[str, float]
    theta: float
    x: float
    clamps: int
    state: FullState
    command: BalanceReference
    truth: FullState


@dataclass
class ClosedLoop:
    """Simulator + estimator + controller + balance reference, lockstep, in one process.

    Args:
        robot: "krang" | "krang_planar".
        config: controller parameters (``config.control_period_s`` is the lockstep period).
        balance: balance policy (default: :class:`LqrStationKeeping` at the start state).
        use_estimator: feed the controller the estimator's state (True) or the ground truth.
        physics_dt: MuJoCo step [s].
        initial_pitch_offset: added to the simulator's balanced base pitch at the start [rad].
        sim: an already built simulator of ``robot`` (a scenario's scene; its step is
            ``physics_dt``); by default the robot alone.
        model: the controllers' full-body model of ``robot`` (e.g. carrying a payload); by
            default loaded from its description.
    """

    robot: str
    config: WbcConfig = field(default_factory=WbcConfig)
    balance: BalancePolicy | None = None
    use_estimator: bool = True
    physics_dt: float = 0.001
    initial_pitch_offset: float = 0.0
    sim: Simulator = field(default=None)  # type: ignore[assignment]
    model: FullBodyModel = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.sim is None:
            self.sim = Simulator(SimOptions(robot=self.robot, physics_dt=self.physics_dt))
        if self.initial_pitch_offset:
            s = self.sim.full_state()
            q = s.q.copy()
            q[0] += self.initial_pitch_offset
            self.sim.set_full_state(FullState(s.x, s.psi, s.x0, s.y0, q, s.nu, s.planar))
        if self.model is None:
            self.model = FullBodyModel.load(self.robot)
        self._data = self.model.create_data()
        if tuple(self.sim.actuated_joint_names) != tuple(self.model.actuated_joint_names):
            raise RuntimeError("simulator and model disagree on the actuated joints")
        self.controller: WholeBodyController = make_controller(self.model, self.config)
        self.estimator = StateEstimator.for_model(self.model)
        truth = self.sim.full_state()
        if self.balance is None:
            self.balance = LqrStationKeeping(self.model, truth, x_ref=truth.x, psi_ref=truth.psi)
        self.substeps = round(self.config.control_period_s / self.physics_dt)
        if (
            self.substeps < 1
            or abs(self.substeps * self.physics_dt - self.config.control_period_s) > 1e-9
        ):
            raise ValueError("control period must be a multiple of physics_dt")
        self.hand_targets: dict[str, FloatArray] = {}
        """The targets requested so far (before the target limits)."""
        self.targets = HandTargetFilter(TargetLimits.from_config(self.config))
        self.limitations: list[TargetLimitation] = []
        """Every requested target the target limits changed, in order."""
        self.tick_times_s: list[float] = []
        """Wall time of each WBC tick, from the sensor readings to the torques (estimator + model
        + tasks + QP + output) [s]; the simulator's sensor pass is not in it."""
        self.truth_terms: ModelTerms | None = None
        """The full-body model (eqs. 1-5, frames in frame 0) at the true state of the last
        :meth:`control`, until the next one."""
        self.estimator.reset(truth.x, truth.x0, truth.y0)

    def observe(self, readings: SensorReadings | None = None) -> FullState:
        """State fed to the controller: estimate from the sensors (``readings``, default the
        simulator's now), or the ground truth."""
        if not self.use_estimator:
            return self.sim.full_state()
        if readings is None:
            readings = self.sim.read_sensors()
        return self.estimator.update_from_readings(readings).state

    def com_angle(self, state: FullState, tau0: float = 0.0) -> tuple[float, float]:
        """(theta, theta_dot) of eq. (5) at ``state``."""
        terms = self.model.compute(self._data, state, tau0)
        return terms.theta, float(terms.theta_jacobian @ state.q_dot)

    def control(
        self, hand_targets: Mapping[str, FloatArray] | None = None, t: float | None = None
    ) -> TickRecord:
        """The controller's answer to the state now, and the tick's ground truth; the physics
        does not move (:meth:`advance` applies the efforts).  ``hand_targets`` (new 4x4 targets
        in frame 0) are sent once, as a target message would be, pass the target limits, and
        are held by the controller; ``t``: the time of the state [s] (default the simulator's;
        the experiments count ticks, ``k * control_period``, as the nodes stamp their states)."""
        new_targets = dict(hand_targets or {})
        self.hand_targets.update(new_targets)
        t = self.sim.time_s if t is None else t
        # the simulator's sensor pass (its mj_forward) is the simulator's work, not the WBC's
        readings = self.sim.read_sensors() if self.use_estimator else None
        t0 = time.perf_counter()
        state = self.observe(readings)
        t1 = time.perf_counter()
        theta, theta_dot = self.com_angle(state)  # the high level's input (not timed)
        command = self.balance(simplified_state(state, theta, theta_dot), t)  # type: ignore[misc]
        if not self.targets.latched:  # the poses the controller latches on this first tick
            self.targets.latch(self.model.end_effector_poses(self._data, state))
        for ee, T in new_targets.items():
            limitation = self.targets.request(ee, T, t)
            if limitation is not None:
                self.limitations.append(limitation)
        references = self.targets.references(t)
        t2 = time.perf_counter()
        out = self.controller.step(
            Observation(state, command, references), self.config.control_period_s
        )
        # the WBC's tick: estimator + model + tasks + QP + output
        self.tick_times_s.append(t1 - t0 + time.perf_counter() - t2)
        truth = self.sim.full_state()
        terms = self.truth_terms = self.model.compute(self._data, truth, command.tau0)
        errors = {
            ee: float(
                np.linalg.norm(
                    terms.frames[ee].pose_in_frame0[:3, 3] - self.controller.hand_target(ee)[:3, 3]
                )
            )
            for ee in self.model.end_effectors
        }
        clamps = self.sim.clamp_count
        return TickRecord(t, out, errors, terms.theta, truth.x, clamps, state, command, truth)

    def advance(self, record: TickRecord) -> None:
        """Apply the efforts of ``record`` and advance the physics by one control period."""
        self.sim.apply_effort(record.output.tau)
        self.sim.step(self.substeps)
        record.clamps = self.sim.clamp_count

    def tick(self, hand_targets: Mapping[str, FloatArray] | None = None) -> TickRecord:
        """One control period (:meth:`control`, then :meth:`advance`)."""
        record = self.control(hand_targets)
        self.advance(record)
        return record

    def run(
        self,
        seconds: float,
        hand_targets: Mapping[str, FloatArray] | None = None,
        stop_on_fall: float = 1.0,
    ) -> list[TickRecord]:
        """Run ``seconds`` of simulated time; stops early when the base pitch or roll exceeds
        ``stop_on_fall`` [rad]."""
        records = []
        for k in range(round(seconds / self.config.control_period_s)):
            records.append(self.tick(hand_targets if k == 0 else None))
            if self.sim.fallen(stop_on_fall):
                break
        return records
