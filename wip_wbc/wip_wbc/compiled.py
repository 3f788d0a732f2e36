"""The whole-body tick compiled: one C++ call (``wip_wbc._kernel``) per controller tick.

:class:`CompiledController` is a drop-in for the controllers of :mod:`wip_wbc.controllers`
(``step(observation, dt) -> WbcOutput``, ``set_hand_target``, ``hand_target``, the first-tick
latching of targets and posture, the status counting) whose tick is ``wip_wbc/src/``: the model
terms of eqs. (1)-(5) and (7)-(8) on Pinocchio, the tasks (7)-(16) and their stacking (17), the
CLFs (24)-(27), the controller's solve ladder (the closed-form optimum, the proxsuite QP with its
verification and the section-V relaxation for the RES-CLF-QP; the weighted QP of [8]; eq. 17) and
the torque mapping of eq. (3), on buffers allocated when it is built.

The Python controllers stay the readable reference, where each equation is found by its number,
and the oracle: ``tests/test_compiled.py`` holds the compiled torques to theirs.  Everything the
kernel is built from comes from them: the task stack, the CLF matrices (``StackClf``), the torque
limits, the relaxation penalties, the weights and the QP settings; the Pinocchio model is built
in C++ from the same URDF with the Python model's inertias (an attached payload included).

``make_controller(model, config)`` in :mod:`wip_wbc.controllers` builds this class when
``config.backend`` is ``"compiled"`` (the default), the reference when it is ``"reference"``.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from wip_msgs_py.state import FullState

import wip_wbc._kernel as _kernel
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import (
    BALANCE_TASK,
    CONTROLLERS,
    QP_CLOSED_FORM,
    QP_PROXSUITE,
    Observation,
    ResClfQpController,
    WbcOutput,
    WbcStatus,
    WeightedQpController,
    WholeBodyController,
    observation_is_finite,
    qp_settings,
)
from wip_wbc.limits import TorqueLimits
from wip_wbc.model import FullBodyModel
from wip_wbc.qp import Residuals
from wip_wbc.qp_backend import proxsuite
from wip_wbc.tasks import ComAngleTask, FrameOrientationTask, FramePositionTask, FrameTask

FloatArray = NDArray[np.float64]

_KINDS = {"pseudo_inverse": 0, "res_clf_qp": 1, "weighted_qp": 2}
_TASK_KINDS = {"balance": 0, "position": 1, "orientation": 2}
"""The kernel's code of each task kind it implements (``Task.kind``)."""
_BUILT_IN_TASKS = (ComAngleTask, FramePositionTask, FrameOrientationTask)
"""The task classes whose math the kernel mirrors (a subclass may change it: refused)."""
_STATUSES = (WbcStatus.OK, WbcStatus.RELAXED, WbcStatus.ERROR)
_SOLVERS = ("", QP_CLOSED_FORM, QP_PROXSUITE)
_QP_STATUS_NAMES = {
    **{int(v.value): k for k, v in proxsuite.proxqp.QPSolverOutput.__members__.items()},
    -1: "MU_INDEPENDENT_ROW_VIOLATED",
    -2: "NOT_RUN",
}


class CompiledDiagnostics:
    """The figures of :class:`wip_wbc.controllers.TickDiagnostics`, read from a copy of the
    kernel's output of one tick (computed there every tick, turned into dicts on first access).

    Attributes (read-only, cached): ``mu``, ``clf_V``, ``clf_margin``, ``task_errors``,
    ``active_limits``, ``theta_dot``, as in :class:`~wip_wbc.controllers.TickDiagnostics`.
    """

    def __init__(self, controller: CompiledController, out: FloatArray) -> None:
        """Keep the tick's output vector (a copy: no later tick changes it)."""
        self._c = controller
        self._out = out

    @functools.cached_property
    def mu(self) -> FloatArray:
        """mu_i = J_i q_ddot + J_dot_i q_dot - z_ddot^des_i (eq. 19)."""
        return self._out[self._c._sl_mu]

    @functools.cached_property
    def clf_V(self) -> dict[str, float]:
        """Per task V_eps."""
        return dict(zip(self._c._names, self._out[self._c._sl_V].tolist(), strict=True))

    @functools.cached_property
    def clf_margin(self) -> dict[str, float]:
        """Per task V_dot + c V at :attr:`mu`."""
        return dict(zip(self._c._names, self._out[self._c._sl_margin].tolist(), strict=True))

    @functools.cached_property
    def task_errors(self) -> dict[str, float]:
        """Per task |e|."""
        return dict(zip(self._c._names, self._out[self._c._sl_error].tolist(), strict=True))

    @functools.cached_property
    def active_limits(self) -> tuple[str, ...]:
        """Actuators at (or beyond) their torque limit."""
        assert self._c.limits is not None
        return self._c.limits.active(self._out[self._c._sl_tau])

    @functools.cached_property
    def theta_dot(self) -> float:
        """d theta/d q q_dot [rad/s]."""
        return float(self._out[self._c._i_theta_dot])


def _rows_of(placement: pin.SE3) -> list[float]:
    return [*placement.rotation.reshape(-1).tolist(), *placement.translation.tolist()]


def model_spec(model: FullBodyModel, frames: Sequence[str]) -> _kernel.ModelSpec:
    """The kernel's description of ``model``: its joints (a composite root first, the URDF's
    joints after it), projection, the ``frames`` its tasks read and current inertias."""
    pm = model.pin_model
    if pm.joints[1].shortname() != "JointModelComposite":
        raise ValueError("the kernel expects FullBodyModel's composite root joint")
    s = _kernel.ModelSpec()
    s.planar = model.planar
    s.nq, s.nv_full = int(pm.nq), int(pm.nv)
    joints = range(2, pm.njoints)
    s.joint_names = [pm.names[k] for k in joints]
    s.joint_types = [pm.joints[k].shortname() for k in joints]
    s.joint_parents = [int(pm.parents[k]) for k in joints]
    s.joint_axes = np.array(
        [getattr(pm.joints[k].extract(), "axis", np.zeros(3)) for k in joints], dtype=float
    ).reshape(-1, 3)
    s.joint_placements = np.array([_rows_of(pm.jointPlacements[k]) for k in joints]).reshape(-1, 12)
    s.inertias = np.array(
        [
            [body.mass, *body.lever.tolist(), *np.asarray(body.inertia).reshape(-1).tolist()]
            for body in pm.inertias
        ]
    )
    s.gravity = np.array(pm.gravity.linear, dtype=float)
    s.q_neutral = pin.neutral(pm)
    lay = model.layout
    s.pitch_q = s.pitch_v = int(lay.pitch_index)  # the root's q and v indices coincide
    s.body_q = [int(i) for i in model._body_q]
    s.body_v = [int(i) for i in lay.body_indices]
    s.y0_index = -1 if lay.y0_index is None else int(lay.y0_index)
    s.n_base = int(lay.n_base)
    s.wheel_radius = float(model.wheel_radius)
    s.S = model._projection.S
    unknown = [f for f in frames if not pm.existFrame(f)]
    if unknown:
        raise ValueError(f"{model.robot}: unknown frames {unknown}")
    pin_frames = [pm.frames[pm.getFrameId(f)] for f in frames]
    s.ee_joints = [int(f.parentJoint) for f in pin_frames]
    s.ee_placements = np.array([_rows_of(f.placement) for f in pin_frames]).reshape(-1, 12)
    s.q_cols = [int(i) for i in model._q_cols]
    return s


class CompiledController(WholeBodyController):
    """The controller named by ``config.controller`` with the compiled tick (module docstring).

    Args:
        model: full-body model (eqs. 1-4); a payload must be attached before this is built.
        config: parameters.
        q_nominal: posture of the null-space task (default: the first observed q).

    Attributes:
        reference: the Python controller of the same kind and parameters this one was built
            from (never stepped here).
    """

    def __init__(
        self,
        model: FullBodyModel,
        config: WbcConfig | None = None,
        q_nominal: FloatArray | None = None,
    ) -> None:
        if not isinstance(model, FullBodyModel):
            raise TypeError(
                f"the compiled tick builds its Pinocchio model from a FullBodyModel's joints, "
                f"not from a {type(model).__name__}; use backend='reference'"
            )
        super().__init__(model, config, None, q_nominal)
        c = self.config
        self.name = c.controller
        self.reference = CONTROLLERS[c.controller](model, c, q_nominal=q_nominal)
        n = model.n
        zero = FullState(
            0.0, 0.0, 0.0, 0.0, np.zeros(n), np.zeros(n + (1 if model.planar else 2)), model.planar
        )
        limits = self._limits(model.compute(self.data, zero))
        frames = self.stack.frames
        self._ee_index = {ee: k for k, ee in enumerate(frames)}
        self._kernel = _kernel.Kernel(model_spec(model, frames), self._controller_spec(limits))
        self._out = self._kernel.out
        L = self._kernel.layout
        na, N = limits.n_act, len(self.stack)
        self._sl_tau = slice(L["tau"], L["tau"] + na)
        self._sl_gamma = slice(L["gamma"], L["gamma"] + n)
        self._sl_q_ddot = slice(L["q_ddot"], L["q_ddot"] + n)
        self._sl_com = slice(L["com"], L["com"] + 3)
        self._sl_scalars = slice(L["scalars"], L["scalars"] + L["n_scalars"])
        self._i_theta_dot = L["scalars"] + L["n_scalars"] - 1
        self._sl_V = slice(L["V"], L["V"] + N)
        self._sl_margin = slice(L["margin"], L["margin"] + N)
        self._sl_error = slice(L["task_error"], L["task_error"] + N)
        self._sl_mu = slice(L["mu"], L["mu"] + self.stack.dim)
        self._relaxed = tuple(getattr(self.reference, "relaxed_tasks", ()))
        self._sl_slack = slice(L["slack"], L["slack"] + len(self._relaxed))
        self._sl_residuals = slice(L["residuals"], L["residuals"] + 4)
        self._n, self._planar = n, model.planar

    def _controller_spec(self, limits: TorqueLimits) -> _kernel.ControllerSpec:
        """Everything the reference builds once, for the kernel."""
        c, ref = self.config, self.reference
        spec = _kernel.ControllerSpec()
        spec.kind = _KINDS[c.controller]
        tasks, row = [], 0
        for t in self.stack:
            ts = _kernel.TaskSpec()
            if t.kind not in _TASK_KINDS or not isinstance(t, _BUILT_IN_TASKS):
                raise TypeError(f"the compiled tick knows the built-in tasks only, not {t!r}")
            ts.kind = _TASK_KINDS[t.kind]
            if isinstance(t, FrameTask):
                ts.ee = self._ee_index[t.frame]
                ts.axes = list(t.axes)
            ts.row, ts.dim = row, t.dim
            row += t.dim
            tasks.append(ts)
        spec.tasks = tasks
        spec.m = self.stack.dim
        dims = [t.dim for t in self.stack]
        spec.kp = np.repeat([t.kp for t in self.stack], dims).astype(float)
        spec.kd = np.repeat(
            [t.kd if t.relative_degree == 2 else 0.0 for t in self.stack], dims
        ).astype(float)
        spec.posture_kp, spec.posture_kd = self.posture.kp, self.posture.kd
        spec.q_nominal = np.asarray(self.posture.q_nominal, dtype=float)
        spec.posture_latched = self._posture_latched
        spec.pinv_damping = c.pinv_damping
        sc = self.stack_clf
        spec.P, spec.LF, spec.PG2 = sc.P, sc.LF, sc.PG2
        spec.eta_index = sc.eta_index.tolist()
        spec.task_of_eta = sc.task_of_eta.tolist()
        spec.task_of_mu = sc.task_of_mu.tolist()
        spec.rates, spec.lgv_noise, spec.ub_noise = sc.rates, sc.lgv_noise, sc.ub_noise
        spec.gamma_k = sc.gamma_k
        spec.T, spec.t0, spec.limits = limits.gamma_to_tau, limits.tau0_to_tau, limits.limits
        names = self.stack.names
        if isinstance(ref, ResClfQpController):
            spec.balance_task = names.index(BALANCE_TASK)
            spec.relaxed_tasks = [names.index(t) for t in ref.relaxed_tasks]
            spec.relaxation_penalties = np.array(
                [ref.relaxation_penalties[t] for t in ref.relaxed_tasks], dtype=float
            )
            spec.posture_penalty = ref.posture_penalty
        if isinstance(ref, WeightedQpController):
            spec.task_weights = ref.task_weights
            spec.w_posture, spec.w_speed, spec.w_reg = ref.w_posture, ref.w_speed, ref.w_reg
        qs = qp_settings(c)
        spec.eps_abs, spec.eps_rel = qs.eps_abs, qs.eps_rel
        spec.max_iter, spec.max_iter_in = qs.max_iter, qs.max_iter_in
        spec.check_duality_gap = qs.check_duality_gap
        spec.verify_primal_tol, spec.verify_dual_tol = qs.verify_primal_tol, qs.verify_dual_tol
        return spec

    @property
    def relaxation_events(self) -> int:
        """Ticks whose strict QP had no verified solution (RES-CLF-QP)."""
        return int(self._kernel.relaxation_events)

    # --- references ----------------------------------------------------------------------------

    def set_hand_target(self, ee: str, pose_in_frame0: FloatArray) -> None:
        """Set the position and orientation targets of end effector ``ee`` (4x4 in frame 0)."""
        try:
            super().set_hand_target(ee, pose_in_frame0)
        finally:  # what the tasks hold, also when the orientation was refused after the position
            if ee in self._ee_index:
                T = self.hand_target(ee)
                self._kernel.set_target(self._ee_index[ee], T[:3, 3], T[:3, :3])

    def _sync_latched(self) -> None:
        """Take the targets and posture the kernel latched on its first model evaluation."""
        for ee, k in self._ee_index.items():
            WholeBodyController.set_hand_target(self, ee, self._kernel.target(k))
        self._targets_latched = True
        if not self._posture_latched:
            self.posture.q_nominal = self._kernel.q_nominal
            self._posture_latched = True

    # --- the tick ------------------------------------------------------------------------------

    def step(self, observation: Observation, dt: float) -> WbcOutput:
        """One control tick: torques answering ``observation``; ``dt`` is the control period [s]."""
        t_start = time.perf_counter()
        s, b = observation.state, observation.balance
        if s.planar is not self._planar or s.q.shape[0] != self._n or observation.hand_targets:
            if not observation_is_finite(observation):
                return self.zero_output(t_start, "non-finite observation")
            try:
                self.model._check(s)
                if not self._targets_latched:  # the first tick latches before it applies targets
                    self._kernel.latch(s.q, s.nu)
                    self._sync_latched()
                for ee, pose in observation.hand_targets.items():
                    self.set_hand_target(ee, pose)
            except ValueError as exc:
                return self.zero_output(t_start, f"{type(exc).__name__}: {exc}")
        status = self._kernel.tick(
            s.q, s.nu, s.x, s.psi, b.theta, b.theta_dot, b.theta_ddot, b.tau0, dt
        )
        if status < 0:
            return self.zero_output(t_start, "non-finite observation")
        if not self._targets_latched:
            self._sync_latched()
        bal = self._balance_task
        if bal is not None:
            bal.theta_ref, bal.theta_dot_ref, bal.theta_ddot_ref = (
                b.theta,
                b.theta_dot,
                b.theta_ddot,
            )
        out = self._out.copy()
        _, solver, iterations, strict, qp, message, non_finite, qp_time, theta, _ = out[
            self._sl_scalars
        ].tolist()
        wbc_status = _STATUSES[status]
        text = self._message(int(message), int(strict), int(qp), out) if message else ""
        if non_finite:
            text = (text + "; " if text else "") + "non-finite torque replaced by zero"
        slack = (
            dict(zip(self._relaxed, out[self._sl_slack].tolist(), strict=True))
            if wbc_status is WbcStatus.RELAXED
            else {}
        )
        self.ticks += 1
        self.status_counts[wbc_status] += 1
        # WbcOutput's frozen-dataclass __init__ sets its 13 fields through object.__setattr__
        # (4 us, an eighth of the tick); the same instance, its __dict__ filled at once
        result = object.__new__(WbcOutput)
        result.__dict__.update(
            tau=out[self._sl_tau],
            gamma=out[self._sl_gamma],
            q_ddot=out[self._sl_q_ddot],
            status=wbc_status,
            message=text,
            slack=slack,
            qp_iterations=int(iterations),
            qp_time_s=qp_time,
            qp_solver=_SOLVERS[int(solver)],
            tick_time_s=time.perf_counter() - t_start,
            theta=theta,
            com_in_frame0=out[self._sl_com],
            diagnostics=CompiledDiagnostics(self, out),
        )
        return result

    def _message(self, kind: int, strict: int, qp: int, out: FloatArray) -> str:
        """The reference's message of an output of message kind ``kind`` (kernel.hpp)."""
        s, r = _QP_STATUS_NAMES[strict], _QP_STATUS_NAMES[qp]
        if kind == 1:
            return f"strict QP: {s}"
        if kind == 2:
            return f"strict QP: {s}; balance CLF infeasible within torque limits"
        if kind == 3:
            return f"strict QP: {s}; relaxed QP: {r}"
        if kind == 4:
            if qp == -2:
                return "NoSolutionFound: QP data not finite"
            res = Residuals(*out[self._sl_residuals].tolist())
            return f"NoSolutionFound: QP not solved: status {r}, residuals {res}"
        return "LinAlgError: Singular matrix"
