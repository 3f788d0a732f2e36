"""The RES-CLF-QP: eq. (20) with mu from the QP of eq. (28), and its section-V relaxation.

Solve ladder (every tick):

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

Before (1) the ladder tries the closed-form optimum of eq. (28) without its torque rows
(:meth:`ResClfQpController.min_norm_solution`): when its torques are within the limits it is the
QP's optimum, exactly, and no QP is solved.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from wip_wbc.config import WbcConfig
from wip_wbc.controllers.base import (
    BALANCE_TASK,
    TickData,
    WholeBodyController,
    qp_settings,
)
from wip_wbc.controllers.interface import QP_PROXSUITE, WbcOutput, WbcStatus
from wip_wbc.limits import TorqueLimits
from wip_wbc.qp import INF, NoSolutionFound, QpProblem, QpWorkspace
from wip_wbc.tasks import TaskStack

if TYPE_CHECKING:  # pragma: no cover
    from wip_wbc.model import FullBodyModel

FloatArray = NDArray[np.float64]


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
        settings = qp_settings(c)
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
