"""The machinery the controllers share: model evaluation, task references, null-space posture,
torque limits, output.

Redundancy (all controllers but the weighted QP, which resolves it by its posture and
regularisation weights): the operational-space acceleration uses the exact pseudo-inverse of
``J_aug`` and the remaining freedom is given to a posture task projected into the null space of
``J_aug``,

    q_ddot = J_aug^+ (z_ddot^des + mu - J_dot_aug q_dot) + N q_ddot^post,   N = I - J_aug^+ J_aug,

q_ddot^post = -Kp (q - q_nom) - Kd q_dot.  Because ``J_aug N = 0`` the posture term changes no task
acceleration, so eq. (18)/(19) still hold exactly and no task weight is introduced; the torque is
``Gamma = Mq q_ddot + kappa_h`` (eq. 4/20).

Outputs of a failed tick: a non-finite observation (or a model evaluation that fails) gives
``ERROR`` with zero torque (:meth:`WholeBodyController.zero_output`); a controller whose solve
fails gives ``ERROR`` with the unconstrained torque of eq. (17) (mu = 0, same null-space posture)
saturated actuator by actuator to the torque limits (:meth:`WholeBodyController.safe_output`), or
zero torque if that is not finite.  Every output torque is finite.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

from wip_wbc.clf import ClfEvaluation, StackClf, StackClfEvaluation, TaskClf
from wip_wbc.config import WbcConfig
from wip_wbc.controllers.interface import (
    QP_CLOSED_FORM,
    Observation,
    TickDiagnostics,
    WbcOutput,
    WbcStatus,
    observation_is_finite,
)
from wip_wbc.limits import TorqueLimits
from wip_wbc.qp import NoSolutionFound, QpSettings
from wip_wbc.tasks import (
    ComAngleTask,
    FrameOrientationTask,
    FramePositionTask,
    PostureTask,
    StackTerms,
    Task,
    TaskStack,
)

if TYPE_CHECKING:  # pragma: no cover
    from wip_wbc.model import FullBodyModel, ModelTerms

FloatArray = NDArray[np.float64]

BALANCE_TASK = "balance"


@dataclass
class TickData:
    """Intermediate quantities of one tick (inspectable by tests).

    Attributes:
        terms: model evaluation.
        stack: evaluated tasks.
        q: body configuration [rad].
        q_dot: body velocity [rad/s].
        tau0: spin torque [N m].
        J_pinv: J_aug^+ (n, m).
        N: null-space projector I - J^+ J (n, n), computed on first use.
        q_ddot0: q_ddot at mu = 0 (eq. 17 plus null-space posture).
        clf_stack: every task's CLF evaluation as arrays (stack order).
        A_mu: Mq J^+ (n, m): d Gamma / d mu, computed on first use (the QP's torque rows).
        gamma0: Gamma at mu = 0, computed on first use.
    """

    terms: ModelTerms
    stack: StackTerms
    q: FloatArray
    q_dot: FloatArray
    tau0: float
    J_pinv: FloatArray
    q_ddot0: FloatArray
    clf_stack: StackClfEvaluation

    @functools.cached_property
    def A_mu(self) -> FloatArray:
        """Mq J^+: d Gamma / d mu."""
        return self.terms.Mq @ self.J_pinv

    @functools.cached_property
    def gamma0(self) -> FloatArray:
        """Gamma at mu = 0 (eq. 17 with the null-space posture)."""
        return self.terms.Mq @ self.q_ddot0 + self.terms.kappa_h

    @functools.cached_property
    def clf(self) -> list[ClfEvaluation]:
        """Per task CLF evaluation (stack order)."""
        return [self.clf_stack.task(i) for i in range(self.clf_stack.V.shape[0])]

    @functools.cached_property
    def N(self) -> FloatArray:
        """Null-space projector of J_aug."""
        J = self.stack.J_aug
        return np.eye(J.shape[1]) - self.J_pinv @ J


def build_task_stack(model: FullBodyModel, config: WbcConfig) -> TaskStack:
    """Balance task first, then position and orientation of every end effector.

    Planar robot: positions on (x, z), orientation about y.  Targets start at identity/zero and
    are latched to the current pose on the controller's first tick.
    """
    tasks: list[Task] = [ComAngleTask(BALANCE_TASK, *config.gain(BALANCE_TASK, "balance"))]
    pos_axes = (0, 2) if model.planar else None
    rot_axes = (1,) if model.planar else None
    for ee in model.end_effectors:
        name = f"{ee}_position"
        tasks.append(
            FramePositionTask(name, ee, np.zeros(3), *config.gain(name, "position"), axes=pos_axes)
        )
        name = f"{ee}_orientation"
        tasks.append(
            FrameOrientationTask(
                name, ee, np.eye(3), *config.gain(name, "orientation"), axes=rot_axes
            )
        )
    return TaskStack(tasks)


def qp_settings(config: WbcConfig) -> QpSettings:
    """The QP workspace's settings from the configuration (``qp_eps_abs``, ``qp_max_iter``,
    ``qp_max_iter_in``)."""
    return QpSettings(
        eps_abs=config.qp_eps_abs,
        max_iter=config.qp_max_iter,
        max_iter_in=config.qp_max_iter_in,
    )


class WholeBodyController:
    """Shared machinery: model evaluation, task references, null-space posture, limits, output.

    Args:
        model: full-body model (eqs. 1-4).
        config: parameters.
        stack: task stack (default :func:`build_task_stack`).
        q_nominal: posture of the null-space task (default: the first observed q).
    """

    name = "base"

    def __init__(
        self,
        model: FullBodyModel,
        config: WbcConfig | None = None,
        stack: TaskStack | None = None,
        q_nominal: FloatArray | None = None,
    ) -> None:
        self.model = model
        self.config = config or WbcConfig()
        self.stack = stack or build_task_stack(model, self.config)
        self.data = model.create_data(self.stack.frames)
        kp, kd = self.config.gain("posture", "posture")
        self.posture = PostureTask(
            "posture", np.zeros(model.n) if q_nominal is None else q_nominal, kp, kd
        )
        self._posture_latched = q_nominal is not None
        self._targets_latched = False
        self.clfs: list[TaskClf] = [
            TaskClf(
                t.dim,
                t.relative_degree,
                self._clf_q(t),
                self.config.epsilon,
            )
            for t in self.stack
        ]
        self.stack_clf = StackClf(self.clfs)
        self._names = tuple(self.stack.names)
        balance = next((t for t in self.stack if t.name == BALANCE_TASK), None)
        self._balance_task = balance if isinstance(balance, ComAngleTask) else None
        self.limits: TorqueLimits | None = None
        self.ticks = 0
        self.status_counts: dict[WbcStatus, int] = dict.fromkeys(WbcStatus, 0)

    def clf_rates(self) -> dict[str, float]:
        """Per task RES-CLF decay rate c = lambda_min(Q) / lambda_max(P) / eps [1/s]."""
        return {t.name: clf.rate for t, clf in zip(self.stack, self.clfs, strict=True)}

    def _clf_q(self, task: Task) -> list[float]:
        return self.config.q_of(task.name, task.kind)

    # --- references ----------------------------------------------------------------------------

    def set_hand_target(self, ee: str, pose_in_frame0: FloatArray) -> None:
        """Set the targets of the tasks on frame ``ee`` (an end effector: position and
        orientation) from a 4x4 pose in frame 0."""
        T = np.asarray(pose_in_frame0, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"target of {ee} must be a finite 4x4 pose, got {T.shape}")
        for t in self.stack.frame_tasks(ee):
            t.set_target_pose(T)

    def hand_target(self, ee: str) -> FloatArray:
        """Current 4x4 target of frame ``ee`` (an end effector) in frame 0, from its tasks."""
        T = np.eye(4)
        for t in self.stack.frame_tasks(ee):
            t.write_target_pose(T)
        return T

    def _update_references(self, terms: ModelTerms, obs: Observation) -> None:
        if not self._targets_latched:
            for frame in self.stack.frames:
                self.set_hand_target(frame, terms.frames[frame].pose_in_frame0)
            self._targets_latched = True
        if not self._posture_latched:
            self.posture.q_nominal = obs.state.q.copy()
            self._posture_latched = True
        for ee, pose in obs.hand_targets.items():
            self.set_hand_target(ee, pose)
        if self._balance_task is not None:
            b = obs.balance
            self._balance_task.set_reference(b.theta, b.theta_dot, b.theta_ddot)

    # --- shared computations -------------------------------------------------------------------

    def _limits(self, terms: ModelTerms) -> TorqueLimits:
        if self.limits is None:
            self.limits = TorqueLimits.from_tau_map(
                terms.tau_from_gamma,
                self.model.n,
                self.model.effort_limits,
                self.model.actuated_joint_names,
                self.config.torque_limit_scale,
            )
        return self.limits

    def posture_acceleration(self, q: FloatArray, q_dot: FloatArray) -> FloatArray:
        """q_ddot^post = -Kp (q - q_nom) - Kd q_dot (full n-vector)."""
        return self.posture.desired_acceleration(q, q_dot)

    def prepare(self, obs: Observation) -> TickData:
        """Model, tasks, pseudo-inverse, null space and CLF evaluations for one tick."""
        state = obs.state
        terms = self.model.compute(self.data, state, obs.balance.tau0)
        self._limits(terms)
        self._update_references(terms, obs)
        q_dot = state.q_dot
        st = self.stack.evaluate(terms, q_dot)
        J = st.J_aug
        J_pinv = self._pseudo_inverse(J)
        post = self.posture_acceleration(state.q, q_dot)
        # q_ddot0 = J^+ (z_ddot^des - J_dot q_dot) + N q_ddot^post, with N v = v - J^+ J v
        q_ddot0 = J_pinv @ (st.desired_acc_aug - st.jdot_qdot_aug - J @ post) + post
        evals = self.stack_clf.evaluate(
            st.error_aug, st.error_dot_aug, st.desired_acc_aug - st.ref_acc_aug
        )
        return TickData(terms, st, state.q, q_dot, obs.balance.tau0, J_pinv, q_ddot0, evals)

    def _pseudo_inverse(self, J: FloatArray) -> FloatArray:
        """``J^+ = J^T (J J^T + d I)^-1`` (d = ``pinv_damping``, 0: exact) by one Cholesky
        solve; ``numpy.linalg.pinv`` (SVD) when ``J J^T + d I`` is not numerically positive
        definite (J rank deficient)."""
        JJt = J @ J.T
        if self.config.pinv_damping > 0.0:
            JJt.flat[:: J.shape[0] + 1] += self.config.pinv_damping
        _, X, info = dposv(JJt, J)
        if info != 0:
            return np.linalg.pinv(J, rcond=1e-10)
        return X.T

    def _output(
        self,
        tick: TickData,
        q_ddot: FloatArray,
        status: WbcStatus,
        t_start: float,
        message: str = "",
        slack: dict[str, float] | None = None,
        qp_iterations: int = 0,
        qp_time_s: float = 0.0,
        gamma: FloatArray | None = None,
        clip: bool = False,
        tau: FloatArray | None = None,
        qp_solver: str = "",
    ) -> WbcOutput:
        limits = self._limits(tick.terms)
        if gamma is None:
            gamma = tick.terms.Mq @ q_ddot + tick.terms.kappa_h
        if tau is None:
            tau = limits.actuator_torques(gamma, tick.tau0)
        if clip:
            tau = limits.clip(tau)
        if not math.isfinite(float(np.add.reduce(tau)) + float(np.add.reduce(q_ddot))):
            tau = np.zeros(limits.n_act)
            gamma = np.zeros_like(gamma)
            q_ddot = np.zeros_like(q_ddot)
            status = WbcStatus.ERROR
            message = (message + "; " if message else "") + "non-finite torque replaced by zero"
        self.ticks += 1
        self.status_counts[status] += 1
        return WbcOutput(
            tau=tau,
            gamma=gamma,
            q_ddot=q_ddot,
            status=status,
            message=message,
            slack=slack or {},
            qp_iterations=qp_iterations,
            qp_time_s=qp_time_s,
            qp_solver=qp_solver,
            tick_time_s=time.perf_counter() - t_start,
            theta=float(tick.terms.theta),
            com_in_frame0=tick.terms.com_in_frame0,
            diagnostics=TickDiagnostics(self._names, tick, q_ddot, tau, limits),
        )

    def _closed_form_output(
        self, tick: TickData, q_ddot: FloatArray, t_start: float, t_solve: float
    ) -> WbcOutput | None:
        """The OK output of a QP optimum found without the torque rows, when its torques are
        within the limits (it is then the QP's optimum); None otherwise."""
        gamma = tick.terms.Mq @ q_ddot + tick.terms.kappa_h
        limits = self._limits(tick.terms)
        tau = limits.actuator_torques(gamma, tick.tau0)
        if not limits.within(tau):
            return None
        return self._output(
            tick,
            q_ddot,
            WbcStatus.OK,
            t_start,
            qp_time_s=time.perf_counter() - t_solve,
            gamma=gamma,
            tau=tau,
            qp_solver=QP_CLOSED_FORM,
        )

    def safe_output(self, tick: TickData, t_start: float, message: str) -> WbcOutput:
        """ERROR output: eq. (17) torque (mu = 0) saturated to the limits (zero if non-finite)."""
        return self._output(tick, tick.q_ddot0, WbcStatus.ERROR, t_start, message, clip=True)

    def step(self, observation: Observation, dt: float) -> WbcOutput:
        """One control tick: torques answering ``observation``; ``dt`` is the control period [s]."""
        t_start = time.perf_counter()
        if not observation_is_finite(observation):
            return self.zero_output(t_start, "non-finite observation")
        try:
            tick = self.prepare(observation)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return self.zero_output(t_start, f"{type(exc).__name__}: {exc}")
        try:
            return self._control(tick, dt, t_start)
        except (NoSolutionFound, np.linalg.LinAlgError) as exc:
            return self.safe_output(tick, t_start, f"{type(exc).__name__}: {exc}")

    def zero_output(self, t_start: float, message: str) -> WbcOutput:
        """ERROR output with zero torque (no usable state or model evaluation)."""
        self.ticks += 1
        self.status_counts[WbcStatus.ERROR] += 1
        n = self.model.n
        return WbcOutput(
            tau=np.zeros(len(self.model.actuated_joint_names)),
            gamma=np.zeros(n),
            q_ddot=np.zeros(n),
            status=WbcStatus.ERROR,
            message=message,
            tick_time_s=time.perf_counter() - t_start,
        )

    def _control(self, tick: TickData, dt: float, t_start: float) -> WbcOutput:
        raise NotImplementedError
