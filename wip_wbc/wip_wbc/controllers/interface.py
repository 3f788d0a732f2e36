"""What a controller tick takes and returns: :class:`Observation` (state, balance command, hand
targets), :class:`BalanceReference`, :class:`WbcOutput` with its :class:`WbcStatus` and the lazily
computed :class:`TickDiagnostics`."""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from wip_msgs_py.state import FullState

if TYPE_CHECKING:  # pragma: no cover
    from wip_wbc.controllers.base import TickData
    from wip_wbc.limits import TorqueLimits

FloatArray = NDArray[np.float64]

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


def observation_is_finite(observation: Observation) -> bool:
    """True when the state (x, psi, q, nu) and the balance command are all finite."""
    s, b = observation.state, observation.balance
    values = (s.x, s.psi, b.theta, b.theta_dot, b.theta_ddot, b.tau0)
    return math.isfinite(float(np.add.reduce(s.nu)) + float(np.add.reduce(s.q)) + sum(values))
