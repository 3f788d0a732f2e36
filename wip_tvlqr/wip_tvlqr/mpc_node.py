"""ROS 2 node: the MPC baseline of [8] along ``/wip/plan`` -> ``/wip/balance_command``.

Same inputs, outputs, stamping, station keeping and input checks as ``tvlqr_node`` (it is the
same ``BalanceCommandNode``); the plan-tracking policy is receding-horizon DDP
(``wip_tvlqr.mpc.MpcController``, 10 steps of 0.01 s) answering one com state per
``control_period_s`` (default 0.01 s).  Diagnostics add the MPC's iterations, solve time and the
count of steps that hit the iteration limit.
"""

from __future__ import annotations

from typing import Any

from wip_msgs_py.node_cli import declare_dataclass, user_args
from wip_msgs_py.sync_ros import run_node
from wip_planner.planner import Plan

from wip_msgs_py import names
from wip_tvlqr.balance_command_node import BalanceCommandNode, parse_cli
from wip_tvlqr.mpc import MpcController, MpcSettings
from wip_tvlqr.tvlqr import Policy


class MpcNode(BalanceCommandNode):
    """Receding-horizon DDP tracking the plan ([8])."""

    diag_name = f"{names.MPC_NODE}: tracking"
    diag_input_name = f"{names.MPC_NODE}: input"

    def __init__(self, **node_kwargs: Any) -> None:
        """``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``context``, ``parameter_overrides``)."""
        super().__init__(names.MPC_NODE, default_period_s=0.01, **node_kwargs)
        self.mpc_settings = MpcSettings(**declare_dataclass(self, "mpc", MpcSettings()))
        self._mpc: MpcController | None = None
        self._prepared: tuple[Plan, MpcController] | None = None

    def make_policy(self, plan: Plan) -> Policy:
        """A fresh MPC on the new plan (followed from the plan's start on)."""
        mpc = MpcController(self.model, plan, self.mpc_settings)
        self._prepared = (plan, mpc)
        return mpc.control

    def plan_installed(self, plan: Plan, stamp_ns: int) -> None:
        """The new plan's MPC reports from now on."""
        if self._prepared is not None and self._prepared[0] is plan:
            self._mpc = self._prepared[1]

    def extra_diag_values(self) -> dict[str, Any]:
        """MPC iterations, solve time and non-converged step count."""
        if self._mpc is None:
            return {}
        info = self._mpc.info
        return {
            "mpc_iterations": info.iterations,
            "mpc_solve_ms": info.solve_time_s * 1e3,
            "mpc_not_converged": info.failures,
        }


def main(args: list[str] | None = None) -> None:
    """Run the MPC node until SIGINT / SIGTERM."""
    parse_cli("mpc_node", __doc__, "mpc.yaml", user_args(args))
    run_node(MpcNode, args)


if __name__ == "__main__":
    main()
