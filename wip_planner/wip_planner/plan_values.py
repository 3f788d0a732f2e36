"""The planner core's arrays as the values the nodes exchange (ROS-free).

:class:`~wip_msgs_py.values.ComState` (the wbc's com state) to the simplified model's state X,
and a core :class:`~wip_planner.planner.Plan` to the :class:`~wip_msgs_py.values.WipPlan` that
``/wip/plan`` carries.
"""

from __future__ import annotations

import numpy as np
from wip_msgs_py.values import ComState, WipPlan

from wip_planner.planner import Plan


def com_state_to_model(com: ComState, planar: bool) -> np.ndarray:
    """The simplified-model state X (planar or 3-D) from a com state of either kind."""
    if planar:
        return np.array([com.x, com.theta, com.x_dot, com.theta_dot])
    return np.array(
        [com.x, com.psi, com.theta, com.x_dot, com.psi_dot, com.theta_dot, com.x0, com.y0]
    )


def plan_to_wip_plan(plan: Plan, stamp_ns: int, frame_id: str) -> WipPlan:
    """Core :class:`Plan` -> :class:`WipPlan` (controls padded with a zero last row)."""
    controls = np.vstack([plan.U, np.zeros((1, plan.U.shape[1]))])
    return WipPlan(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        times_s=plan.times_s,
        states=plan.X,
        controls=controls,
        planar=plan.planar,
    )
