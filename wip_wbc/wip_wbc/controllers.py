"""Whole-body controllers of the low level: eq. (17), the RES-CLF-QP of eqs. (20)/(28) with the
relaxation of section V, and the weighted-QP baseline of [8].

All three share the task stack (:mod:`wip_wbc.tasks`), the torque limits and the QP workspace
(:mod:`wip_wbc.qp`) and expose ``step(observation, dt) -> WbcOutput``; they know nothing of
transport.

Redundancy (all controllers but the weighted QP, which resolves it by its posture and
regularisation weights): the operational-space acceleration uses the exact pseudo-inverse of
``J_aug`` and the remaining freedom is given to a posture task projected into the null space of
``J_aug``,

    q_ddot = J_aug^+ (z_ddot^des + mu - J_dot_aug q_dot) + N q_ddot^post,   N = I - J_aug^+ J_aug,

q_ddot^post = -Kp (q - q_nom) - Kd q_dot.  Because ``J_aug N = 0`` the posture term changes no task
acceleration, so eq. (18)/(19) still hold exactly and no task weight is introduced; the torque is
``Gamma = Mq q_ddot + kappa_h`` (eq. 4/20).

RES-CLF-QP solve ladder (every tick):

1. strict QP of eq. (28): min mu^T mu, every CLF decay row hard, torque limits hard -> ``OK``;
2. if (1) has no verified solution: relaxed QP (section V): the balance CLF row stays hard, each
   manipulation task in ``relaxation_priority`` gets a slack ``delta_k`` on its CLF row, and the
   null-space posture (lowest priority of all) gets a free null-space acceleration ``nu``
   (q_ddot += N nu); cost ``mu^T mu + sum_k p_k delta_k^2 + p_post |nu|^2`` with
   ``p_k = p_0 r^k`` (higher priority, larger penalty) and ``p_post = p_0 r^K``.  Since
   ``range(J^+) + range(N) = R^n`` this QP is feasible whenever some torque within the limits
   satisfies the balance CLF row -> ``RELAXED``;
3. if (2) fails too: ``ERROR`` with the defined safe output: the unconstrained torque of eq. (17)
   (mu = 0, same null-space posture) saturated actuator by actuator to the torque limits, or zero
   torque if that is not finite.  A non-finite observation (or a model evaluation that fails)
   gives ``ERROR`` with zero torque.  Every output torque is finite.
"""

from __future__ import annotations

import enum
import functools
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv
from wip_msgs_py.state import FullState

from wip_wbc.clf import ClfEvaluation, StackClf, StackClfEvaluation, TaskClf
from wip_wbc.config import TICK_BACKENDS, WbcConfig
from wip_wbc.qp import INF, NoSolutionFound, QpProblem, QpSettings, QpWorkspace, TorqueLimits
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

QP_CLOSED_FORM = "closed_form"
"""``WbcOutput.qp_solver`` of a tick whose QP optimum is known in closed form (no torque row
binds at it, see :meth:`ResClfQpController.min_norm_solution`)."""
QP_PROXSUITE = "proxsuite"
"""``WbcOutput.qp_solver`` of a tick solved (and verified) by the proxsuite workspace."""


class WbcStatus(enum.Enum):
    """Outcome of one controller tick."""

    OK = "ok"
    RELAXED = "relaxed"
    ERROR = "error"


@dataclass(frozen=True)
class BalanceReference:
    """What the balance task tracks: the high level's ``/wip/balance_command`` in the
    controller's terms (:class:`wip_msgs_py.values.BalanceCommand` is the message value: stamped
    and finite-checked; this one has no stamp, and a non-finite value makes the tick an ERROR).

    Attributes:
        theta, theta_dot, theta_ddot: COM-angle references [rad, rad/s, rad/s^2].
        tau0: spin torque of eq. (3) [N m] (0 for the planar robot).
    """

    theta: float = 0.0
    theta_dot: float = 0.0
    theta_ddot: float = 0.0
    tau0: float = 0.0

    def propagate(self, h: float) -> BalanceReference:
        """The reference ``h`` seconds after the command's stamp, theta_ddot (and tau0) held.

        A command answers the state at its stamp ``t_k`` with ``theta_k, theta_dot_k`` and
        ``theta_ddot``; inside the high-level period the low level follows

            theta_ref(t) = theta_k + theta_dot_k h + 1/2 theta_ddot h^2,
            theta_dot_ref(t) = theta_dot_k + theta_ddot h,        h = t - t_k,

        so that theta_ddot_ref is the second derivative of theta_ref and the balance task's
        error obeys the normal form of eq. (21).  ``h = 0`` returns the command unchanged.
        """
        if h == 0.0:
            return self
        return BalanceReference(
            theta=self.theta + h * self.theta_dot + 0.5 * h * h * self.theta_ddot,
            theta_dot=self.theta_dot + h * self.theta_ddot,
            theta_ddot=self.theta_ddot,
            tau0=self.tau0,
        )


@dataclass(frozen=True)
class Observation:
    """What the controller needs at one tick.

    Attributes:
        state: full state in the paper's coordinates.
        balance: balance command.
        hand_targets: end-effector name -> 4x4 target pose in frame 0; a missing hand keeps
            its previous target (the first tick latches the current pose).
    """

    state: FullState
    balance: BalanceReference = field(default_factory=BalanceReference)
    hand_targets: Mapping[str, FloatArray] = field(default_factory=dict)


class TickDiagnostics:
    """The diagnostic figures of one tick, computed on first access (the control path needs none
    of them: ``wbc_node`` reads them at its diagnostics rate, the closed-loop metrics every tick).

    Holds the tick's stacked task terms, CLF evaluation and the vectors the figures need (none
    of them modified by a later tick), not the whole tick.

    Attributes (all read-only, cached):
        mu: auxiliary input of eq. (19), ``J_aug q_ddot + J_dot q_dot - z_ddot^des`` (for the
            RES-CLF-QP the QP's mu up to round-off, for the others the implied one).
        clf_V: per task V_eps.
        clf_margin: per task predicted V_dot + c V at ``mu`` (<= 0: eq. 27 satisfied).
        task_errors: per task |e|.
        active_limits: actuators at their torque limit.
        theta_dot: eq.-(5) COM-angle rate ``d theta/d q q_dot`` [rad/s] at the observed state.
    """

    def __init__(
        self,
        names: tuple[str, ...],
        tick: TickData,
        q_ddot: FloatArray,
        tau: FloatArray,
        limits: TorqueLimits,
    ) -> None:
        """Keep what the figures are computed from (see the class docstring)."""
        self._names = names
        self._stack = tick.stack
        self._clf = tick.clf_stack
        self._theta_jacobian = tick.terms.theta_jacobian
        self._q_dot = tick.q_dot
        self._q_ddot = q_ddot
        self._tau = tau
        self._limits = limits

    @functools.cached_property
    def mu(self) -> FloatArray:
        """mu_i = J_i q_ddot + J_dot_i q_dot - z_ddot^des_i (eq. 19)."""
        st = self._stack
        return st.J_aug @ self._q_ddot + st.jdot_qdot_aug - st.desired_acc_aug

    @functools.cached_property
    def clf_V(self) -> dict[str, float]:
        """Per task V_eps."""
        return dict(zip(self._names, self._clf.V.tolist(), strict=True))

    @functools.cached_property
    def clf_margin(self) -> dict[str, float]:
        """Per task V_dot + c V at :attr:`mu`."""
        return dict(zip(self._names, self._clf.margins(self.mu).tolist(), strict=True))

    @functools.cached_property
    def task_errors(self) -> dict[str, float]:
        """Per task |e|."""
        e = self._stack.error_aug
        norms = np.sqrt(np.bincount(self._clf.task_of_mu, e * e, minlength=len(self._names)))
        return dict(zip(self._names, norms.tolist(), strict=True))

    @functools.cached_property
    def active_limits(self) -> tuple[str, ...]:
        """Actuators at (or beyond) their torque limit."""
        return self._limits.active(self._tau)

    @functools.cached_property
    def theta_dot(self) -> float:
        """d theta/d q q_dot [rad/s]."""
        return float(self._theta_jacobian @ self._q_dot)


@dataclass(frozen=True)
class WbcOutput:
    """Result of one tick.

    Attributes:
        tau: actuator torques [N m], order ``model.actuated_joint_names``; always finite.
        gamma: Gamma = [tau_1 ... tau_n] of eq. (3) [N m].
        q_ddot: commanded body acceleration [rad/s^2].
        status: OK / RELAXED / ERROR.
        message: human-readable detail (empty when OK).
        slack: per relaxed task, the slack used.
        qp_iterations: solver iterations (0 without proxsuite).
        qp_time_s: wall time of the tick's solve ladder [s]: the closed form, and where it does
            not hold the QP build, proxsuite and its verification (and the relaxed QP).
        qp_solver: :data:`QP_CLOSED_FORM`, :data:`QP_PROXSUITE` or ``""`` (no QP: eq. 17, an
            ERROR output).
        tick_time_s: whole step wall time [s].
        theta: eq.-(5) COM angle [rad] at the observed state, from the tick's model evaluation
            (None when the model was not evaluated: non-finite observation or failed
            evaluation).
        com_in_frame0: whole-body COM at the observed state [m] (None likewise).
        diagnostics: the tick's :class:`TickDiagnostics` (None without a model evaluation);
            ``mu``, ``clf_V``, ``clf_margin``, ``task_errors``, ``active_limits`` and
            ``theta_dot`` read them (None / empty without).
    """

    tau: FloatArray
    gamma: FloatArray
    q_ddot: FloatArray
    status: WbcStatus
    message: str = ""
    slack: dict[str, float] = field(default_factory=dict)
    qp_iterations: int = 0
    qp_time_s: float = 0.0
    qp_solver: str = ""
    tick_time_s: float = 0.0
    theta: float | None = None
    com_in_frame0: FloatArray | None = None
    diagnostics: TickDiagnostics | None = None

    @property
    def mu(self) -> FloatArray | None:
        """Auxiliary input of eq. (19) (:attr:`TickDiagnostics.mu`)."""
        return None if self.diagnostics is None else self.diagnostics.mu

    @property
    def clf_V(self) -> dict[str, float]:
        """Per task V_eps."""
        return {} if self.diagnostics is None else self.diagnostics.clf_V

    @property
    def clf_margin(self) -> dict[str, float]:
        """Per task predicted V_dot + c V (<= 0: eq. 27 satisfied)."""
        return {} if self.diagnostics is None else self.diagnostics.clf_margin

    @property
    def task_errors(self) -> dict[str, float]:
        """Per task |e|."""
        return {} if self.diagnostics is None else self.diagnostics.task_errors

    @property
    def active_limits(self) -> tuple[str, ...]:
        """Actuators at their torque limit."""
        return () if self.diagnostics is None else self.diagnostics.active_limits

    @property
    def theta_dot(self) -> float | None:
        """d theta/d q q_dot at the observed state [rad/s]."""
        return None if self.diagnostics is None else self.diagnostics.theta_dot


class _ClfRows(NamedTuple):
    """The CLF rows of eq. (28) at one tick, per task (see ``ResClfQpController``).

    Attributes:
        norms2, norms: ``|L_G V|^2`` and ``|L_G V|``.
        ub: the bound, ``L_G V mu <= ub``.
        free: mu-independent rows (:meth:`StackClf.mu_independent`); any_free: one of them is.
        holds: their scalar condition ``0 <= ub`` (meaningful where ``free``).
    """

    norms2: FloatArray
    norms: FloatArray
    ub: FloatArray
    free: NDArray[np.bool_]
    any_free: bool
    holds: NDArray[np.bool_]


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


def observation_is_finite(observation: Observation) -> bool:
    """True when the state (x, psi, q, nu) and the balance command are all finite."""
    s, b = observation.state, observation.balance
    values = (s.x, s.psi, b.theta, b.theta_dot, b.theta_ddot, b.tau0)
    return math.isfinite(float(np.add.reduce(s.nu)) + float(np.add.reduce(s.q)) + sum(values))


def _qp_settings(config: WbcConfig) -> QpSettings:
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


class PseudoInverseController(WholeBodyController):
    """Eq. (17): Gamma = Mq J_aug^+ (z_ddot^des - J_dot q_dot) + kappa_h, no constraints."""

    name = "pseudo_inverse"

    def _control(self, tick: TickData, dt: float, t_start: float) -> WbcOutput:
        return self._output(tick, tick.q_ddot0, WbcStatus.OK, t_start, gamma=tick.gamma0)


class ResClfQpController(WholeBodyController):
    """RES-CLF-QP: eq. (20) with mu from eq. (28), relaxation of section V (module docstring)."""

    name = "res_clf_qp"

    def __init__(
        self,
        model: FullBodyModel,
        config: WbcConfig | None = None,
        stack: TaskStack | None = None,
        q_nominal: FloatArray | None = None,
    ) -> None:
        super().__init__(model, config, stack, q_nominal)
        names = self.stack.names
        self.relaxed_tasks = [n for n in self.config.relaxation_priority if n in names]
        if BALANCE_TASK not in names or BALANCE_TASK in self.relaxed_tasks:
            raise ValueError("the RES-CLF-QP needs a balance task, and it is never relaxed")
        c = self.config
        self.relaxation_penalties = {
            n: c.relaxation_penalty * c.relaxation_penalty_ratio**k
            for k, n in enumerate(self.relaxed_tasks)
        }
        self.posture_penalty = c.relaxation_penalty * c.relaxation_penalty_ratio ** len(
            self.relaxed_tasks
        )
        m, n_tasks = self.stack.dim, len(self.stack)
        n_act = len(model.actuated_joint_names)
        settings = _qp_settings(c)
        self.workspace = QpWorkspace(m, n_tasks + n_act, settings)
        self.relaxed_workspace = QpWorkspace(
            m + len(self.relaxed_tasks) + model.n, n_tasks + n_act, settings
        )
        self.relaxation_events = 0
        self._cost_cache: dict[
            bool, tuple[FloatArray, FloatArray, tuple[str, ...], tuple[str, ...]]
        ] = {}
        self.last_row_scale = np.ones(len(self.stack))
        self.last_violated_rows: tuple[str, ...] = ()
        self._mu_columns = np.arange(m)
        self._relaxed_rows = np.array([names.index(n) for n in self.relaxed_tasks], dtype=np.intp)

    def build_problem(self, tick: TickData, relaxed: bool = False) -> QpProblem:
        """QP of eq. (28) (``relaxed=False``) or its section-V relaxation (``relaxed=True``).

        Rows: one CLF decay row per task, scaled to unit norm (same feasible set; slacks are
        then in units of mu [m/s^2]), then ``|tau| <= u_m`` per actuator.  A row whose ``L_G V``
        is numerically zero (:meth:`StackClf.mu_independent`) does not depend on mu: it is
        checked as the scalar condition ``0 <= ub`` instead; satisfied, it is dropped (a free
        row); violated, its task is listed in ``last_violated_rows`` (the strict QP is then
        infeasible; in the relaxed QP the row is ``-delta <= ub`` on its slack, in V_dot units).
        """
        st = tick.stack
        m = st.dim
        n = tick.q.shape[0]
        n_slack = len(self.relaxed_tasks) if relaxed else 0
        nv = m + n_slack + (n if relaxed else 0)
        n_tasks = len(st.names)
        limits = self._limits(tick.terms)
        n_rows = n_tasks + limits.n_act
        C = np.zeros((n_rows, nv))
        lo = np.empty(n_rows)
        u = np.empty(n_rows)
        # torque rows: Gamma = gamma0 + Mq J^+ mu (+ Mq N nu, relaxed; slacks do not enter Gamma)
        T = limits.gamma_to_tau
        np.matmul(T, tick.A_mu, out=C[n_tasks:, :m])
        if relaxed:
            np.matmul(T, tick.terms.Mq @ tick.N, out=C[n_tasks:, m + n_slack :])
        offset = T @ tick.gamma0
        if tick.tau0 != 0.0:
            offset += limits.tau0_to_tau * tick.tau0
        np.subtract(-limits.limits, offset, out=lo[n_tasks:])
        np.subtract(limits.limits, offset, out=u[n_tasks:])
        # CLF rows of eq. (28), task i's L_G V on its own mu slice
        cs = tick.clf_stack
        lg, task_of_mu = cs.LgV, cs.task_of_mu
        clf_rows = self._clf_rows(tick)
        norms, ub, free = clf_rows.norms, clf_rows.ub, clf_rows.free
        if clf_rows.any_free:
            row_scale = np.ones(n_tasks)
            np.divide(1.0, norms, out=row_scale, where=~free)
        else:
            row_scale = 1.0 / norms
        self.last_row_scale = row_scale
        C[task_of_mu, self._mu_columns] = lg * row_scale[task_of_mu]
        lo[:n_tasks] = -INF
        np.multiply(ub, row_scale, out=u[:n_tasks])
        if clf_rows.any_free:  # scalar conditions: satisfied rows dropped, violated ones reported
            on_free = free[task_of_mu]
            C[task_of_mu[on_free], self._mu_columns[on_free]] = 0.0
            u[:n_tasks][free & clf_rows.holds] = INF
        if relaxed:
            C[self._relaxed_rows, m + np.arange(n_slack)] = -1.0
        H, g, rows, var_labels = self._cost_and_labels(relaxed, limits)
        return QpProblem(H, g, C, lo, u, rows, var_labels)

    def _clf_rows(self, tick: TickData) -> _ClfRows:
        """The CLF rows of eq. (28) at ``tick`` (see :meth:`build_problem`); sets
        ``last_violated_rows``."""
        cs = tick.clf_stack
        n_tasks = self.stack_clf.n_tasks
        norms2 = np.bincount(cs.task_of_mu, cs.LgV * cs.LgV, minlength=n_tasks)
        norms = np.sqrt(norms2)
        ub = cs.upper_bounds()
        free = self.stack_clf.mu_independent(cs, norms)
        any_free = bool(np.logical_or.reduce(free))
        holds = self.stack_clf.scalar_holds(cs, ub) if any_free else free
        self.last_violated_rows = (
            tuple(self._names[i] for i in np.flatnonzero(free & ~holds).tolist())
            if any_free
            else ()
        )
        return _ClfRows(norms2, norms, ub, free, any_free, holds)

    def min_norm_solution(self, tick: TickData) -> FloatArray | None:
        """The optimum of eq. (28) without its torque rows, in closed form; None when a
        mu-independent row is violated (the strict QP is infeasible).

        Cost ``mu^T mu`` and one decay row ``L_G V_i mu_i <= ub_i`` per task on its own slice
        ``mu_i``: the problem separates, and each ``mu_i`` is the projection of 0 onto its
        half-space, ``(ub_i / |L_G V_i|^2) L_G V_i`` when ``ub_i < 0`` and 0 otherwise (0 for a
        dropped mu-independent row).  When this mu also satisfies every torque row, it is the
        optimum of the whole QP (the QP's feasible set is a subset of this problem's), exactly.
        """
        rows = self._clf_rows(tick)
        if self.last_violated_rows:
            return None
        cs = tick.clf_stack
        if rows.any_free:
            scale = np.zeros(rows.ub.shape[0])
            np.divide(rows.ub, rows.norms2, out=scale, where=(rows.ub < 0.0) & ~rows.free)
        else:  # every |L_G V|^2 > 0
            scale = np.minimum(rows.ub, 0.0) / rows.norms2
        return cs.LgV * scale[cs.task_of_mu]

    def _cost_and_labels(
        self, relaxed: bool, limits: TorqueLimits
    ) -> tuple[FloatArray, FloatArray, tuple[str, ...], tuple[str, ...]]:
        """Constant cost (H, g = 0, read-only) and labels of the strict / relaxed QP (built
        once)."""
        key = bool(relaxed)
        if key not in self._cost_cache:
            m, n = self.stack.dim, self.model.n
            var_labels = [f"mu:{t.name}[{k}]" for t in self.stack for k in range(t.dim)]
            diag = [1.0] * m
            if relaxed:
                for name in self.relaxed_tasks:
                    diag.append(self.relaxation_penalties[name])
                    var_labels.append(f"slack:{name}")
                diag += [self.posture_penalty] * n
                var_labels += [f"nu[{i}]" for i in range(n)]
            rows = tuple(f"clf:{t.name}" for t in self.stack) + tuple(
                f"tau:{a}" for a in limits.names
            )
            H, g = np.diag(diag), np.zeros(len(diag))
            H.flags.writeable = g.flags.writeable = False
            self._cost_cache[key] = (H, g, rows, tuple(var_labels))
        return self._cost_cache[key]

    def balance_feasible(self, tick: TickData) -> bool:
        """Exact test of the relaxed QP's feasibility: is there a Gamma within the torque limits
        that satisfies the (hard) balance CLF row?  With every other direction free in the
        relaxed QP, that row and the limits are its only constraints.  The row is linear in
        Gamma through q_ddot = Mq^-1 (Gamma - kappa_h) and mu = J q_ddot + J_dot q_dot -
        z_ddot^des; the limits are a box in Gamma (eq. 3), so the test is a closed-form LP.
        Returns True (let the QP decide) when the limits are not a box.
        """
        limits = self._limits(tick.terms)
        i = self.stack.names.index(BALANCE_TASK)
        clf_rows = self._clf_rows(tick)
        if clf_rows.free[i]:  # no Gamma changes the row
            return bool(clf_rows.holds[i])
        tt, ev = tick.stack.tasks[i], tick.clf[i]
        row, ub = ev.constraint()
        W = np.linalg.solve(tick.terms.Mq.T, tt.jacobian.T @ row)  # c = row J Mq^-1
        q_ddot_free = -np.linalg.solve(tick.terms.Mq, tick.terms.kappa_h)
        offset = float(row @ (tt.jacobian @ q_ddot_free + tt.jdot_qdot - tt.desired_acc))
        best = limits.min_over_limits(W, tick.tau0)
        if best is None:
            return True
        return best + offset <= ub + 1e-9 * max(1.0, abs(ub))

    def _control(self, tick: TickData, dt: float, t_start: float) -> WbcOutput:
        t_solve = time.perf_counter()
        mu = self.min_norm_solution(tick)
        if mu is not None:  # the exact optimum when it satisfies the torque rows
            out = self._closed_form_output(tick, tick.q_ddot0 + tick.J_pinv @ mu, t_start, t_solve)
            if out is not None:
                return out
        m = tick.stack.dim
        problem = self.build_problem(tick, relaxed=False)
        try:
            if self.last_violated_rows:
                raise NoSolutionFound(
                    f"mu-independent CLF rows violated: {', '.join(self.last_violated_rows)}",
                    problem,
                    "MU_INDEPENDENT_ROW_VIOLATED",
                )
            sol = self.workspace.solve(problem)
            status, slack, message = WbcStatus.OK, {}, ""
        except NoSolutionFound as strict_exc:
            self.relaxation_events += 1
            if not self.balance_feasible(tick):
                return self.safe_output(
                    tick,
                    t_start,
                    f"strict QP: {strict_exc.status}; balance CLF infeasible within torque limits",
                )
            problem = self.build_problem(tick, relaxed=True)
            try:
                sol = self.relaxed_workspace.solve(problem)
            except NoSolutionFound as exc:
                return self.safe_output(
                    tick, t_start, f"strict QP: {strict_exc.status}; relaxed QP: {exc.status}"
                )
            # slack in V_dot units (undo the row scaling): V_dot + c V <= slack
            names = self.stack.names
            slack = {
                n: float(sol.x[m + k]) / self.last_row_scale[names.index(n)]
                for k, n in enumerate(self.relaxed_tasks)
            }
            status, message = WbcStatus.RELAXED, f"strict QP: {strict_exc.status}"
        mu = sol.x[:m]
        q_ddot = tick.q_ddot0 + tick.J_pinv @ mu
        if status is WbcStatus.RELAXED:
            q_ddot = q_ddot + tick.N @ sol.x[m + len(self.relaxed_tasks) :]
        gamma = tick.terms.Mq @ q_ddot + tick.terms.kappa_h
        return self._output(
            tick,
            q_ddot,
            status,
            t_start,
            message,
            slack=slack,
            qp_iterations=sol.iterations,
            qp_time_s=time.perf_counter() - t_solve,
            gamma=gamma,
            qp_solver=QP_PROXSUITE,
        )


class WeightedQpController(WholeBodyController):
    """Weighted-QP baseline of [8] on q_ddot with the same torque limits.

    Cost (weights from the configuration)::

        sum_k w_k |J_k q_ddot + J_dot_k q_dot - z_ddot^des_k|^2        (balance, hand pos/ori)
        + w_post |q_ddot - q_ddot^post|^2 + w_speed |q_dot + dt q_ddot|^2 + w_reg |q_ddot|^2

    subject to |T (Mq q_ddot + kappa_h) + t0 tau_0| <= u_m.  On failure: the ERROR safe output.
    """

    name = "weighted_qp"

    def __init__(
        self,
        model: FullBodyModel,
        config: WbcConfig | None = None,
        stack: TaskStack | None = None,
        q_nominal: FloatArray | None = None,
    ) -> None:
        super().__init__(model, config, stack, q_nominal)
        c = self.config
        self.task_weights = np.concatenate(
            [np.full(t.dim, c.weight(t.name, t.kind)) for t in self.stack]
        )
        self.w_posture = c.weight("posture", "posture")
        self.w_speed = float(c.weights["speed"])
        self.w_reg = float(c.weights["regularization"])
        n_act = len(model.actuated_joint_names)
        self.workspace = QpWorkspace(model.n, n_act, _qp_settings(c))
        self._diagonal: tuple[float, FloatArray] | None = None  # (dt, its diagonal cost block)
        self._labels: tuple[tuple[str, ...], tuple[str, ...]] | None = None

    def cost(self, tick: TickData, dt: float) -> tuple[FloatArray, FloatArray]:
        """The weighted cost ``1/2 q_ddot^T H q_ddot + g^T q_ddot`` (class docstring, halved)."""
        st = tick.stack
        n = st.J_aug.shape[1]
        WJ = self.task_weights[:, None] * st.J_aug
        post = self.posture_acceleration(tick.q, tick.q_dot)
        if self._diagonal is None or self._diagonal[0] != dt:
            w = self.w_posture + self.w_speed * dt * dt + self.w_reg
            self._diagonal = (dt, w * np.eye(n))
        H = st.J_aug.T @ WJ + self._diagonal[1]
        g = (
            WJ.T @ (st.jdot_qdot_aug - st.desired_acc_aug)
            - self.w_posture * post
            + self.w_speed * dt * tick.q_dot
        )
        return H, g

    def build_problem(
        self, tick: TickData, dt: float, cost: tuple[FloatArray, FloatArray] | None = None
    ) -> QpProblem:
        """Weighted cost blocks (:meth:`cost`, or ``cost`` when given) and torque-limit rows
        (variables: q_ddot)."""
        H, g = self.cost(tick, dt) if cost is None else cost
        n = H.shape[0]
        limits = self._limits(tick.terms)
        C, lo, u = limits.inequalities(tick.terms.Mq, tick.terms.kappa_h, tick.tau0)
        if self._labels is None:
            rows = tuple(f"tau:{a}" for a in limits.names)
            self._labels = rows, tuple(f"q_ddot[{i}]" for i in range(n))
        return QpProblem(H, g, C, lo, u, *self._labels)

    def _control(self, tick: TickData, dt: float, t_start: float) -> WbcOutput:
        t_solve = time.perf_counter()
        H, g = self.cost(tick, dt)
        # the unconstrained minimiser -H^-1 g (H = J^T W J + w I is positive definite) is the
        # QP's optimum, exactly, when it satisfies every torque row
        _, q_ddot, info = dposv(H, -g)
        if info == 0:
            out = self._closed_form_output(tick, q_ddot, t_start, t_solve)
            if out is not None:
                return out
        sol = self.workspace.solve(self.build_problem(tick, dt, (H, g)))
        return self._output(
            tick,
            sol.x,
            WbcStatus.OK,
            t_start,
            qp_iterations=sol.iterations,
            qp_time_s=time.perf_counter() - t_solve,
            qp_solver=QP_PROXSUITE,
        )


CONTROLLERS: dict[str, type[WholeBodyController]] = {
    PseudoInverseController.name: PseudoInverseController,
    ResClfQpController.name: ResClfQpController,
    WeightedQpController.name: WeightedQpController,
}


def make_controller(
    model: FullBodyModel,
    config: WbcConfig,
    q_nominal: FloatArray | None = None,
    backend: str | None = None,
) -> WholeBodyController:
    """Controller named by ``config.controller``, its tick compiled
    (:class:`wip_wbc.compiled.CompiledController`) or this module's Python reference, as
    ``backend`` (default ``config.backend``) says: ``"compiled"`` | ``"reference"``."""
    backend = config.backend if backend is None else backend
    if backend == "compiled":
        from wip_wbc.compiled import CompiledController

        return CompiledController(model, config, q_nominal=q_nominal)
    if backend != "reference":
        raise ValueError(f"backend must be one of {TICK_BACKENDS}, got {backend!r}")
    return CONTROLLERS[config.controller](model, config, q_nominal=q_nominal)
