"""ROS 2 launch file mirroring ``bringup`` (for a full ROS 2 Jazzy install with ros2launch).

    ros2 launch wip_sim_bridge bringup.launch.py scenario:=reach mode:=lockstep \
        high_level:=tvlqr low_level:=res_clf_qp record:=/tmp/reach_bag namespace:=/robot1

Starts the same nodes as ``ros2 run wip_sim_bridge bringup`` with the same parameter files
(``config/<node>.yaml`` from the owning package's share) and the scenario's overrides (robot,
control period, initial pose, pushes, end time).  ``namespace`` puts every node, its topics and
the sim's clock under it, as ``bringup --namespace`` does.  What only ``bringup`` does: the
staged start (controllers first, the scenario's t = 0 goal and hand targets delivered before the
sim starts, so lockstep runs are reproducible), the progress display and the metrics summary.
Here the scenario's goals are sent by ``goal_publisher_node`` (at their sim times) once the
planner is up, and hand targets are not sent (use ``bringup`` for the reach scenarios).
"""

from __future__ import annotations

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "scenario": ("reach", "scenario name (config/scenarios) or path"),
    "robot": ("", "override the scenario's robot: krang | krang_planar"),
    "mode": ("lockstep", "sim stepping: lockstep | realtime"),
    "high_level": ("tvlqr", "tvlqr | mpc"),
    "low_level": ("res_clf_qp", "res_clf_qp | weighted_qp"),
    "duration": ("", "override the scenario's duration [sim s]"),
    "record": ("", "bag directory; empty: no recording"),
    "namespace": ("", "namespace of the whole stack, e.g. /robot1; empty: the root"),
    "realtime_priority": ("", "realtime: SCHED_FIFO priority of the control path; empty: 50"),
}


def _nodes(context: object) -> list:
    from wip_msgs_py.paths import config_path
    from wip_sim_bridge.bringup import (
        Options,
        node_parameters,
        parse_namespace,
        recorder_args,
        resolve,
    )

    from wip_msgs_py import names

    def arg(name: str) -> str:
        return LaunchConfiguration(name).perform(context)

    opts = Options(
        scenario=arg("scenario"),
        robot=arg("robot") or None,
        mode=arg("mode"),
        high_level=arg("high_level"),
        low_level=arg("low_level"),
        duration_s=float(arg("duration")) if arg("duration") else None,
        namespace=parse_namespace(arg("namespace")),
        realtime_priority=int(arg("realtime_priority")) if arg("realtime_priority") else None,
    )
    sc = resolve(opts)
    params = node_parameters(opts, sc)
    params["sim"].pop("wait_for_nodes", None)  # no bringup monitor here
    ns = opts.namespace or None
    clock = [(names.CLOCK, f"{opts.namespace}{names.CLOCK}")] if opts.namespace else []
    executables = {
        "sim": ("wip_sim_bridge", "sim_node", "sim.yaml"),
        "planner": ("wip_planner", "planner_node", "planner.yaml"),
        "tvlqr": ("wip_tvlqr", "tvlqr_node", "tvlqr.yaml"),
        "mpc": ("wip_tvlqr", "mpc_node", "mpc.yaml"),
        "wbc": ("wip_wbc", "wbc_node", "wbc.yaml"),
    }
    actions = []
    for role, overrides in params.items():
        package, executable, base = executables[role]
        actions.append(
            Node(
                package=package,
                executable=executable,
                name=None,
                namespace=ns,
                remappings=clock,
                output="screen",
                parameters=[str(config_path(base)), overrides],
                additional_env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"},
            )
        )
    if sc.goals:
        actions.append(
            Node(
                package="wip_sim_bridge",
                executable="goal_publisher_node",
                namespace=ns,
                remappings=clock,
                output="screen",
                parameters=[
                    {
                        "goal_x": [g.x for g in sc.goals],
                        "goal_y": [g.y for g in sc.goals],
                        "goal_yaw": [g.yaw for g in sc.goals],
                        "at_sim_times": [g.time_s for g in sc.goals],
                        "exit_when_done": True,
                    }
                ],
            )
        )
    if arg("record"):
        record = recorder_args(arg("record"), opts.namespace)
        actions.append(
            ExecuteProcess(cmd=["ros2", "run", "wip_msgs_py", "bag", *record], output="screen")
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    """The launch description (arguments, then the nodes of the resolved scenario)."""
    declared = [
        DeclareLaunchArgument(name, default_value=default, description=text)
        for name, (default, text) in ARGUMENTS.items()
    ]
    return LaunchDescription([*declared, OpaqueFunction(function=_nodes)])
