"""The weighted-QP baseline of [8]: task errors, posture, speed and regularisation weighted in
one QP on q_ddot, under the same torque limits."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dposv

from wip_wbc.config import WbcConfig
from wip_wbc.controllers.base import TickData, WholeBodyController, qp_settings
from wip_wbc.controllers.interface import QP_PROXSUITE, WbcOutput, WbcStatus
from wip_wbc.qp import QpProblem, QpWorkspace
from wip_wbc.tasks import TaskStack

if TYPE_CHECKING:  # pragma: no cover
    from wip_wbc.model import FullBodyModel

FloatArray = NDArray[np.float64]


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
        self.workspace = QpWorkspace(model.n, n_act, qp_settings(c))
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
