"""ROS 2 node: TVLQR (section III-C, eqs. 29-36) along ``/wip/plan`` -> ``/wip/balance_command``.

Subscribes latched ``/wip/plan`` and ``/wip/com_state``.  On a new plan it linearises along it
and integrates the Riccati equation (``tvlqr_along_plan``).  It answers the first com state of
every control period (``control_period_s``, default 0.1 s; periods counted on the com state's
stamp, so in lockstep the state stamped exactly on each boundary is answered, deterministically)
with a one-point ``/wip/balance_command`` stamped with that state's stamp:
positions [theta(t)], velocities [theta_dot(t)] (the measured state answered: propagate them with
the commanded theta_ddot inside the period), accelerations [theta_ddot = u0 - K (X - X0)] and
effort [tau0] (the psi-row generalised force of eq. 3, > 0 turns left).  Before any plan and
after its final time it keeps station with the fixed-point LQR (``BalanceTracker``).  Bad input is
rejected with one log line per burst and a ``/diagnostics`` entry; nothing non-finite is
published.

``BalanceCommandNode`` is shared with ``mpc_node`` (the MPC baseline of [8]).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from wip_msgs_py.diagnostics import BurstLimiter, DiagLevel, make_array, make_status
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import spin_forever
from wip_msgs_py.validation import InvalidInputError
from wip_msgs_py.values import BalanceCommand
from wip_planner.model import WipModel
from wip_planner.params import WipParameters
from wip_planner.planner import Plan
from wip_planner.planner_node import com_state_to_model, declare_dataclass

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_tvlqr.tvlqr import BalanceTracker, TvlqrSettings, tvlqr_along_plan

Policy = Callable[[float, np.ndarray], np.ndarray]


class BalanceCommandNode(Node):
    """Common node body of the TVLQR and MPC nodes: plan in, com state in, balance command out.

    Subclasses implement ``make_policy(plan) -> policy(t, X) -> u``.
    """

    diag_name = names.DIAG_TVLQR
    diag_input_name = names.DIAG_TVLQR_INPUT

    def __init__(self, node_name: str, default_period_s: float, **node_kwargs: Any) -> None:
        super().__init__(node_name, **node_kwargs)
        self.planar = bool(self.declare_parameter("planar", False).value)
        period = float(self.declare_parameter("control_period_s", default_period_s).value)
        self.diag_period_s = float(self.declare_parameter("diagnostics_period_s", 1.0).value)
        if not period > 0.0:
            raise ValueError(f"control_period_s must be > 0, got {period}")
        self.period_ns = round(period * 1e9)
        params = WipParameters(**declare_dataclass(self, "wip", WipParameters()))
        self.model = WipModel(params, planar=self.planar)
        self.tvlqr_settings = TvlqrSettings(**declare_dataclass(self, "tvlqr", TvlqrSettings()))
        Q, _, R = self.tvlqr_settings.weights_for(self.model)
        self.tracker = BalanceTracker(self.model, Q, R, self.tvlqr_settings.u_max_for(self.model))
        self._plan_stamp_ns = 0
        self._last_period: int | None = None
        self._last_diag_ns: int | None = None
        self._answered = 0
        self._rejected = 0
        self._reject_log = BurstLimiter(1.0)
        self._pub_cmd = self.create_publisher(
            JointTrajectory, names.BALANCE_COMMAND, qos_for(names.BALANCE_COMMAND)
        )
        self._pub_diag = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS, qos_for(names.DIAGNOSTICS)
        )
        self.create_subscription(JointTrajectory, names.PLAN, self._on_plan, qos_for(names.PLAN))
        self.create_subscription(
            JointState, names.COM_STATE, self._on_com_state, qos_for(names.COM_STATE)
        )

    # ------------------------------------------------------------------ to override
    def make_policy(self, plan: Plan) -> Policy:
        """The plan-tracking policy (t since plan start [s], X) -> u."""
        raise NotImplementedError

    def extra_diag_values(self) -> dict[str, Any]:
        """Controller-specific diagnostics values."""
        return {}

    # ------------------------------------------------------------------ inputs
    def _reject(self, text: str, stamp_ns: int) -> None:
        self._rejected += 1
        suppressed = self._reject_log.event()
        if suppressed is not None:
            more = f" ({suppressed} more suppressed)" if suppressed else ""
            self.get_logger().error(text + more)
        self._pub_diag.publish(
            make_array(
                stamp_ns,
                [
                    make_status(
                        self.diag_input_name,
                        DiagLevel.ERROR,
                        text,
                        {"rejected_count": self._rejected},
                    )
                ],
            )
        )

    def _on_plan(self, msg: JointTrajectory) -> None:
        stamp = cv.time_msg_to_ns(msg.header.stamp)
        try:
            wplan = cv.plan_from_msg(msg)
            if wplan.planar != self.planar:
                raise InvalidInputError(
                    f"plan is {'planar' if wplan.planar else '3-D'}, node is "
                    f"{'planar' if self.planar else '3-D'}"
                )
            dt = np.diff(wplan.times_s)
            if dt.size == 0 or not np.allclose(dt, dt[0], rtol=1e-6, atol=1e-9):
                raise InvalidInputError("plan samples must be uniformly spaced (>= 2 samples)")
            if abs(wplan.times_s[0]) > 1e-9:
                raise InvalidInputError("plan must start at time_from_start 0")
        except InvalidInputError as exc:
            self._reject(f"plan rejected (previous plan kept): {exc}", stamp)
            return
        nu = self.model.nu
        plan = Plan(
            times_s=np.asarray(wplan.times_s, dtype=float),
            X=np.asarray(wplan.states, dtype=float),
            U=np.asarray(wplan.controls, dtype=float)[:-1],
            K_ddp=np.zeros((len(wplan) - 1, nu, self.model.nx + nu)),
            cost=float("nan"),
            iterations=0,
            planar=self.planar,
        )
        self.tracker.set_policy(self.make_policy(plan), float(plan.times_s[-1]), plan.X[-1])
        self._plan_stamp_ns = wplan.stamp_ns
        self.get_logger().info(
            f"plan received: {len(wplan)} samples, t_f {plan.times_s[-1]:.2f} s, "
            f"stamp {wplan.stamp_ns} ns"
        )

    def _on_com_state(self, msg: JointState) -> None:
        stamp = cv.time_msg_to_ns(msg.header.stamp)
        try:
            com = cv.com_state_from_msg(msg)
        except InvalidInputError as exc:
            self._reject(f"com state rejected: {exc}", stamp)
            return
        period = com.stamp_ns // self.period_ns
        if self._last_period is not None and period <= self._last_period:
            return
        self._last_period = period
        X = com_state_to_model(com, self.planar)
        t_plan = (com.stamp_ns - self._plan_stamp_ns) * 1e-9
        u, mode = self.tracker.control(t_plan, X)
        if not np.all(np.isfinite(u)):
            self._reject(f"controller returned a non-finite command {u}; not published", stamp)
            return
        theta_i = self.model.index("theta")
        theta_dot_i = self.model.index("theta_dot")
        cmd = BalanceCommand(
            stamp_ns=com.stamp_ns,
            theta_rad=float(X[theta_i]),
            theta_dot_rad_s=float(X[theta_dot_i]),
            theta_ddot_rad_s2=float(u[0]),
            tau0_nm=0.0 if self.planar else float(u[1]),
        )
        self._pub_cmd.publish(cv.balance_command_to_msg(cmd))
        self._answered += 1
        due = self._last_diag_ns is None or (
            com.stamp_ns - self._last_diag_ns >= round(self.diag_period_s * 1e9)
        )
        if due:
            self._last_diag_ns = com.stamp_ns
            values: dict[str, Any] = {
                "mode": mode,
                "t_plan_s": t_plan,
                "answered": self._answered,
                "theta_ddot": float(u[0]),
            }
            values.update(self.extra_diag_values())
            self._pub_diag.publish(
                make_array(com.stamp_ns, [make_status(self.diag_name, DiagLevel.OK, mode, values)])
            )


class TvlqrNode(BalanceCommandNode):
    """TVLQR along the plan (eqs. 29-36)."""

    def __init__(self, **node_kwargs: Any) -> None:
        """``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``context``, ``parameter_overrides``)."""
        super().__init__(names.TVLQR_NODE, default_period_s=0.1, **node_kwargs)
        self._gains_ms = float("nan")

    def make_policy(self, plan: Plan) -> Policy:
        """Gains along the plan (eq. 35); policy eq. 36."""
        t0 = time.perf_counter()
        gains = tvlqr_along_plan(self.model, plan, self.tvlqr_settings)
        self._gains_ms = (time.perf_counter() - t0) * 1e3
        return gains.control

    def extra_diag_values(self) -> dict[str, Any]:
        """Gain computation time of the current plan."""
        return {"gains_ms": self._gains_ms}


def parse_cli(prog: str, doc: str, yaml_name: str, argv: list[str]) -> argparse.Namespace:
    """``--help`` for the balance-command nodes (ROS arguments already removed)."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=doc.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="ROS parameters: planar, control_period_s, diagnostics_period_s, wip.*, tvlqr.* "
        f"(and mpc.* for mpc_node); load them with --ros-args --params-file config/{yaml_name}",
    )
    return parser.parse_args(argv[1:])


def run_node(factory: Callable[[], Node], args: list[str] | None) -> None:
    """rclpy.init, spin the node (spin_once loop), clean shutdown."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spin_forever(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def main(args: list[str] | None = None) -> None:
    """Run the TVLQR node until SIGINT / SIGTERM."""
    parse_cli(
        "tvlqr_node",
        __doc__,
        "tvlqr.yaml",
        remove_ros_args(args=sys.argv if args is None else args),
    )
    run_node(TvlqrNode, args)


if __name__ == "__main__":
    main()
