"""Names fixed by the interface contract (``ARCHITECTURE.md``): topics, frames, virtual joints.

ROS-free: import freely from cores, tests and tools.  Message types and QoS live in
:mod:`wip_msgs_py.qos`; this module only holds strings.

Topic names are relative, as ROS convention has them: a node resolves ``joint_states`` in its
namespace, so ``--ros-args -r __ns:=/robot1`` moves every topic of the node to
``/robot1/joint_states`` (and without a namespace it is ``/joint_states``).  Only
:data:`CLOCK` is absolute: ``/clock`` is where ROS's sim-time clock lives (two independent sims
in one domain each remap it into their namespace, ``-r /clock:=/robot1/clock``; see
docs/namespaces_and_hosts.md).
:func:`resolve_topic` gives the absolute name a node in a namespace uses (bags, graph queries).

Node names follow one scheme, ``wip_<role>`` (:data:`SIM_NODE` ... :data:`BAG_PLAYER_NODE`);
the parameter files key their sections as ``/**/wip_<role>`` so they apply in any namespace.
"""

from __future__ import annotations

from typing import Final

# --- Topics (contract table) ------------------------------------------------------------------
JOINT_STATES: Final = "joint_states"
"""sensor_msgs/JointState, sim -> wbc, recorder."""
IMU: Final = "imu/data"
"""sensor_msgs/Imu in ``base_link``, sim -> wbc."""
ODOM: Final = "odom"
"""nav_msgs/Odometry (ground truth) ``odom`` -> ``base_link``, sim -> tests, viz."""
CLOCK: Final = "/clock"
"""rosgraph_msgs/Clock, sim -> all nodes running with ``use_sim_time``; absolute (ROS's clock)."""
ROBOT_DESCRIPTION: Final = "robot_description"
"""std_msgs/String (URDF), latched; relative, as robot_state_publisher publishes it."""
GOAL_POSE: Final = "goal_pose"
"""geometry_msgs/PoseStamped in ``odom`` -> planner."""
PLAN: Final = "wip/plan"
"""trajectory_msgs/JointTrajectory over :data:`PLAN_JOINTS`, latched, planner -> tvlqr."""
PLAN_PATH: Final = "wip/plan_path"
"""nav_msgs/Path, latched, planner -> viz."""
COM_STATE: Final = "wip/com_state"
"""sensor_msgs/JointState over :data:`COM_STATE_JOINTS`, wbc -> tvlqr, planner."""
BALANCE_COMMAND: Final = "wip/balance_command"
"""trajectory_msgs/JointTrajectory, one point over :data:`BALANCE_COMMAND_JOINTS`, tvlqr -> wbc."""
LEFT_HAND_TARGET: Final = "wbc/left_hand/target"
"""geometry_msgs/PoseStamped -> wbc."""
RIGHT_HAND_TARGET: Final = "wbc/right_hand/target"
"""geometry_msgs/PoseStamped -> wbc."""
EFFORT_COMMAND: Final = "wbc/effort_command"
"""sensor_msgs/JointState (names + effort, stamp = the state it answers), wbc -> sim."""
DIAGNOSTICS: Final = "diagnostics"
"""diagnostic_msgs/DiagnosticArray, every node; relative, so each robot's diagnostics stay with
its namespace (``diagnostic_updater`` writes the absolute ``/diagnostics``: un-namespaced, the
same topic)."""
MARKERS: Final = "wip/markers"
"""visualization_msgs/MarkerArray, wbc and tvlqr -> viz."""
REPLAN_REQUEST: Final = "wip/replan_request"
"""std_msgs/Header, tvlqr -> planner (extension of the contract): plan again from the com state
with this stamp (else the newest) to the current goal, sent when the state leaves the funnel."""
PLAN_PENDING: Final = "wip/plan_pending"
"""std_msgs/Header, latched, planner -> tvlqr, mpc (extension of the contract): a plan starting at
this stamp is being computed (stamp 0: none is); in lockstep the tracker holds the state at that
stamp until the plan is there."""

ALL_TOPICS: Final[tuple[str, ...]] = (
    JOINT_STATES,
    IMU,
    ODOM,
    CLOCK,
    ROBOT_DESCRIPTION,
    GOAL_POSE,
    PLAN,
    PLAN_PATH,
    COM_STATE,
    BALANCE_COMMAND,
    LEFT_HAND_TARGET,
    RIGHT_HAND_TARGET,
    EFFORT_COMMAND,
    DIAGNOSTICS,
    MARKERS,
    REPLAN_REQUEST,
    PLAN_PENDING,
)

TOPIC_TYPE_NAMES: Final[dict[str, str]] = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    IMU: "sensor_msgs/msg/Imu",
    ODOM: "nav_msgs/msg/Odometry",
    CLOCK: "rosgraph_msgs/msg/Clock",
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
    GOAL_POSE: "geometry_msgs/msg/PoseStamped",
    PLAN: "trajectory_msgs/msg/JointTrajectory",
    PLAN_PATH: "nav_msgs/msg/Path",
    COM_STATE: "sensor_msgs/msg/JointState",
    BALANCE_COMMAND: "trajectory_msgs/msg/JointTrajectory",
    LEFT_HAND_TARGET: "geometry_msgs/msg/PoseStamped",
    RIGHT_HAND_TARGET: "geometry_msgs/msg/PoseStamped",
    EFFORT_COMMAND: "sensor_msgs/msg/JointState",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    MARKERS: "visualization_msgs/msg/MarkerArray",
    REPLAN_REQUEST: "std_msgs/msg/Header",
    PLAN_PENDING: "std_msgs/msg/Header",
}
"""ROS 2 type name (``pkg/msg/Type``) of every contract topic; the bag tools use these."""

# --- Frames (REP-103 / REP-105) ----------------------------------------------------------------
ODOM_FRAME: Final = "odom"
"""World-fixed odometry frame; the sim's ground truth origin."""
BASE_LINK_FRAME: Final = "base_link"
"""Body frame of the wheeled base (x forward, y left, z up); the IMU frame."""
MAP_FRAME: Final = "map"
"""Reserved; not used by the simulation (goals are in ``odom``)."""

# --- Virtual joints of the simplified model ----------------------------------------------------
X: Final = "x"
"""Heading distance travelled [m]."""
PSI: Final = "psi"
"""Spin / heading (yaw) [rad]."""
THETA: Final = "theta"
"""Angle from vertical of the axle-midpoint -> whole-body COM line (eq. 5) [rad]."""
X0: Final = "x0"
"""World (``odom``) x of the axle midpoint [m]."""
Y0: Final = "y0"
"""World (``odom``) y of the axle midpoint [m]."""

COM_STATE_JOINTS: Final[tuple[str, ...]] = (X, PSI, THETA, X0, Y0)
"""Joint names of ``/wip/com_state`` (3-D robot)."""
COM_STATE_JOINTS_PLANAR: Final[tuple[str, ...]] = (X, THETA)
"""Joint names of ``/wip/com_state`` for the planar robot (no ``psi``, no ``x0, y0``)."""
PLAN_JOINTS: Final[tuple[str, ...]] = (X, PSI, THETA, X0, Y0)
"""Joint names of ``/wip/plan`` (3-D robot): ``x, psi, theta`` then ``x0, y0``."""
PLAN_JOINTS_PLANAR: Final[tuple[str, ...]] = (X, THETA)
"""Joint names of ``/wip/plan`` for the planar robot."""
BALANCE_COMMAND_JOINTS: Final[tuple[str, ...]] = (THETA,)
"""Joint names of ``/wip/balance_command``: one virtual joint ``theta``; its one point carries
θ (positions), θ̇ (velocities), θ̈ (accelerations) references and τ0 [N m] as effort."""

SIMPLIFIED_STATE: Final[tuple[str, ...]] = (
    "x",
    "psi",
    "theta",
    "x_dot",
    "psi_dot",
    "theta_dot",
    "x0",
    "y0",
)
"""Order of the simplified model state X (3-D)."""
SIMPLIFIED_STATE_PLANAR: Final[tuple[str, ...]] = ("x", "theta", "x_dot", "theta_dot")
"""Order of the simplified model state X (planar)."""
SIMPLIFIED_CONTROL: Final[tuple[str, ...]] = ("theta_ddot", "tau0")
"""Order of the simplified model controls u (3-D); planar: ``("theta_ddot",)``."""
SIMPLIFIED_CONTROL_PLANAR: Final[tuple[str, ...]] = ("theta_ddot",)
"""Order of the simplified model controls u (planar)."""

# --- Node names (``wip_<role>``) ----------------------------------------------------------------
SIM_NODE: Final = "wip_sim"
"""``sim_node``."""
PLANNER_NODE: Final = "wip_planner"
"""``planner_node``."""
TVLQR_NODE: Final = "wip_tvlqr"
"""``tvlqr_node``."""
MPC_NODE: Final = "wip_mpc"
"""``mpc_node``."""
WBC_NODE: Final = "wip_wbc"
"""``wbc_node``."""
GOAL_PUBLISHER_NODE: Final = "wip_goal_publisher"
"""``goal_publisher_node``."""
RESPONDER_NODE: Final = "wip_responder"
"""``responder_node``."""
RECORDER_NODE: Final = "wip_bag_recorder"
"""``bag record``."""
BAG_PLAYER_NODE: Final = "wip_bag_player"
"""``bag play``."""
MONITOR_NODE: Final = "wip_bringup"
"""``bringup``'s monitor (goals, hand targets, metrics)."""
MONITOR_STATE_NODE: Final = "wip_bringup_state"
"""bringup's sampler of the control-rate state topics (subscribed, drained in batches)."""


def params_file_key(node_name: str) -> str:
    """The section key of ``node_name`` in a ROS 2 parameter file that applies in any namespace
    (``/**/wip_sim``, the form of ``config/*.yaml``); a bare ``wip_sim`` key only matches the
    node in the root namespace."""
    return f"/**/{node_name}"


def params_file_keys(node_name: str) -> tuple[str, ...]:
    """Keys of a parameter file whose section applies to ``node_name`` (in the root namespace),
    most specific first: :func:`params_file_key`, ``wip_sim``, ``/wip_sim``, then ``/**``."""
    return (params_file_key(node_name), node_name, f"/{node_name}", "/**")


def resolve_topic(topic: str, namespace: str = "/") -> str:
    """The absolute name a node in ``namespace`` gives ``topic`` (no remapping): ``joint_states``
    in ``/robot1`` is ``/robot1/joint_states``; an absolute ``topic`` stays as it is."""
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


# --- Diagnostic status names (``"<node>: <component>"``) ------------------------------------
DIAG_SIM_STEPPING: Final = "wip_sim: stepping"
"""Mode, sim time, steps, waiting-for-command state."""
DIAG_SIM_FALL: Final = "wip_sim: fall detection"
"""OK while |base pitch| is within the limit, ERROR once fallen."""
DIAG_SIM_EFFORT_CLAMP: Final = "wip_sim: effort clamp"
"""OK without clamps, WARN when the last command was clamped; total clamp count."""
DIAG_SIM_EFFORT_INPUT: Final = "wip_sim: effort command input"
"""OK, or WARN with the count of rejected (malformed / non-finite / unknown joint) commands."""
DIAG_SIM_WATCHDOG: Final = "wip_sim: command watchdog"
"""realtime mode: WARN when no fresh command arrived within ``command_timeout``."""
DIAG_PLANNER: Final = "wip_planner: plan"
DIAG_PLANNER_INPUT: Final = "wip_planner: goal input"
DIAG_TVLQR: Final = "wip_tvlqr: tracking"
DIAG_TVLQR_INPUT: Final = "wip_tvlqr: input"
DIAG_WBC_QP: Final = "wip_wbc: qp"
DIAG_WBC_INPUT: Final = "wip_wbc: input"
DIAG_WBC_WATCHDOG: Final = "wip_wbc: watchdog"
DIAG_WBC_HIGH_LEVEL: Final = "wip_wbc: high level"
"""OK while balance commands are fresh; WARN while the newest is older than
``balance_timeout_s`` (the wbc holds theta = 0) or while it waits at a boundary that long."""
DIAG_WBC_TARGETS: Final = "wip_wbc: hand targets"
"""WARN while a hand's current target is limited (how far / how fast, ``wip_wbc.targets``)."""

HARDWARE_ID_SIM: Final = "mujoco"
"""``hardware_id`` of the simulator's diagnostics."""
