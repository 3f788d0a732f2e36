"""Eq. (17): the operational-space torque at mu = 0 with the null-space posture, unconstrained."""

from __future__ import annotations

from wip_wbc.controllers.base import TickData, WholeBodyController
from wip_wbc.controllers.interface import WbcOutput, WbcStatus


class PseudoInverseController(WholeBodyController):
    """Eq. (17): Gamma = Mq J_aug^+ (z_ddot^des - J_dot q_dot) + kappa_h, no constraints."""

    name = "pseudo_inverse"

    def _control(self, tick: TickData, dt: float, t_start: float) -> WbcOutput:
        return self._output(tick, tick.q_ddot0, WbcStatus.OK, t_start, gamma=tick.gamma0)
