"""Whole-body controllers of the low level: eq. (17), the RES-CLF-QP of eqs. (20)/(28) with the
relaxation of section V, and the weighted-QP baseline of [8].

All three share the task stack (:mod:`wip_wbc.tasks`), the torque limits and the QP workspace
(:mod:`wip_wbc.qp`) and expose ``step(observation, dt) -> WbcOutput``; they know nothing of
transport.  A controller with a QP builds it (``build_problem(tick, ...) -> QpProblem``) and then
solves it (``QpWorkspace.solve``, which raises :class:`~wip_wbc.qp.NoSolutionFound` carrying the
problem).  Modules:

* :mod:`~wip_wbc.controllers.interface`: what a tick takes and returns: :class:`Observation`,
  :class:`BalanceReference`, :class:`WbcOutput`, :class:`WbcStatus`, :class:`TickDiagnostics`;
* :mod:`~wip_wbc.controllers.base`: :class:`WholeBodyController` (model evaluation, task
  references, null-space posture, torque limits, output) and :class:`TickData`;
* :mod:`~wip_wbc.controllers.pseudo_inverse`: eq. (17);
* :mod:`~wip_wbc.controllers.res_clf_qp`: the RES-CLF-QP, eqs. (20)/(28), and its section-V
  relaxation;
* :mod:`~wip_wbc.controllers.weighted_qp`: the weighted QP of [8];
* :mod:`~wip_wbc.controllers.factory`: :func:`make_controller`, which also selects the tick's
  backend (``compiled``: :class:`wip_wbc.compiled.CompiledController`, or ``reference``: these
  Python classes).
"""

from wip_wbc.controllers.base import (
    BALANCE_TASK,
    TickData,
    WholeBodyController,
    build_task_stack,
    qp_settings,
)
from wip_wbc.controllers.factory import CONTROLLERS, make_controller
from wip_wbc.controllers.interface import (
    QP_CLOSED_FORM,
    QP_PROXSUITE,
    BalanceReference,
    Observation,
    TickDiagnostics,
    WbcOutput,
    WbcStatus,
    observation_is_finite,
)
from wip_wbc.controllers.pseudo_inverse import PseudoInverseController
from wip_wbc.controllers.res_clf_qp import ResClfQpController
from wip_wbc.controllers.weighted_qp import WeightedQpController

__all__ = [
    "BALANCE_TASK",
    "CONTROLLERS",
    "QP_CLOSED_FORM",
    "QP_PROXSUITE",
    "BalanceReference",
    "Observation",
    "PseudoInverseController",
    "ResClfQpController",
    "TickData",
    "TickDiagnostics",
    "WbcOutput",
    "WbcStatus",
    "WeightedQpController",
    "WholeBodyController",
    "build_task_stack",
    "make_controller",
    "observation_is_finite",
    "qp_settings",
]
