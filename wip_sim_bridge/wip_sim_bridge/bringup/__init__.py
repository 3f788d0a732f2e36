"""Bring the whole stack up for a scenario, show progress, stop every process, print the metrics.

``bringup --scenario reach`` starts ``sim_node``, ``planner_node``, ``tvlqr_node`` (or
``mpc_node``), ``wbc_node`` (and with ``--record DIR`` the bag recorder) as child processes of
this one, each with its YAML parameter file from ``config/`` plus the scenario's overrides
(written to ``<log dir>/params/``).  Children die with bringup whatever happens (SIGINT
cascade, then SIGTERM / SIGKILL; PDEATHSIG if bringup itself is killed): see
:mod:`wip_sim_bridge.bringup.supervisor`.

Start-up is staged so that a lockstep run of a scenario is reproducible: first every controller
(and the recorder), then -- once they are discovered -- the scenario's t = 0 events (the goal,
planned before the first state exists, and the hand targets), and only then the simulator.
Events later than t = 0 are published when ``/clock`` reaches them.  The run ends when the sim
clock reaches the scenario duration (or on SIGINT, a child exiting, a stall); then the children
are stopped and a summary of the run's metrics is printed (and written as JSON).

The summary (``summary.json``) is written whatever ends the run, a failure of bringup itself
included (its error is in ``failed``).

Metrics (from ``/wip/com_state``, ``/odom`` and ``/diagnostics``, stamps up to the duration):
final x (heading distance), final odom position, max |theta|, end-effector errors (frame 0,
measured from the sensor messages), falls, effort clamps, QP failures, watchdog trips, sim time
/ wall time.  Base pitch and end-effector errors are sampled every 0.1 s of sim time; theta at
every control period.  The CPU time of every process of the stack (each child, and bringup
itself as ``monitor``; ``/proc/<pid>/stat``) from the first step bringup sees to the end of the
run: per control period stepped (``cpu_us_per_period``) and in all per wall second
(``stack_cores``).

``--namespace /robot1`` puts the whole stack under ``/robot1``: every child and the monitor get
``-r __ns:=/robot1`` and the sim's clock with it (``-r /clock:=/robot1/clock``: this sim is the
robot's own, and a second robot's sim in the same domain must not drive its clock), and the
recorder records that namespace's topics only.  Two bringups with different namespaces run side
by side in one ROS domain.

Modules: :mod:`~wip_sim_bridge.bringup.options` (what to run, the command line),
:mod:`~wip_sim_bridge.bringup.children` (the children, their parameters and ROS arguments),
:mod:`~wip_sim_bridge.bringup.run` (one run, the entry point),
:mod:`~wip_sim_bridge.bringup.summary` (the run's metrics, expectations and summary),
:mod:`~wip_sim_bridge.bringup.hand_targets` (hand targets and their measured errors),
:mod:`~wip_sim_bridge.bringup.monitor_node` (the monitor that drives and watches a run),
:mod:`~wip_sim_bridge.bringup.supervisor` (child processes), :mod:`~wip_sim_bridge.bringup.scenario`
(the scenario files) and :mod:`~wip_sim_bridge.bringup.goal_publisher_node` (goals from the
command line, the launch file's goal source).  ``python -m wip_sim_bridge.bringup`` runs
:func:`main`.
"""

from wip_sim_bridge.bringup.children import (
    CHILD_ENV,
    NODE_MODULES,
    child_specs,
    high_level_period_s,
    namespace_ros_args,
    node_parameters,
    parse_namespace,
    recorder_args,
)
from wip_sim_bridge.bringup.hand_targets import (
    FRAME0_ID,
    HandErrorMeter,
    hand_target_message_factory,
)
from wip_sim_bridge.bringup.options import (
    HIGH_LEVELS,
    LOW_LEVELS,
    MODES,
    Options,
    build_parser,
    parse_options,
    resolve,
)
from wip_sim_bridge.bringup.run import main, run
from wip_sim_bridge.bringup.summary import (
    Metrics,
    MetricsCollector,
    check_expectations,
    format_summary,
)

__all__ = [
    "CHILD_ENV",
    "FRAME0_ID",
    "HIGH_LEVELS",
    "LOW_LEVELS",
    "MODES",
    "NODE_MODULES",
    "HandErrorMeter",
    "Metrics",
    "MetricsCollector",
    "Options",
    "build_parser",
    "check_expectations",
    "child_specs",
    "format_summary",
    "hand_target_message_factory",
    "high_level_period_s",
    "main",
    "namespace_ros_args",
    "node_parameters",
    "parse_namespace",
    "parse_options",
    "recorder_args",
    "resolve",
    "run",
]
