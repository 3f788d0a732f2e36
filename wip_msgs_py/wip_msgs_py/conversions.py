"""Conversions between ROS 2 messages and the cores' typed values (message side).

Every ``*_from_msg`` validates and raises a subclass of
:class:`wip_msgs_py.validation.InvalidInputError` on bad input; every ``*_to_msg`` takes an already
validated typed value, so no non-finite number is ever published.  Stamps are integer
nanoseconds of sim time.  The converters of the control-rate streams (``named_to_joint_state``,
``effort_command_msg``, ``imu_to_msg``) fill a given message (``out``) instead of building one:
a publisher may reuse its message, as ``publish`` serialises it before returning (building an
Imu costs 7.5 us here, filling one 1 us).  Quaternion order: ROS ``(x, y, z, w)`` <-> cores
``(w, x, y, z)`` is converted only in :func:`wip_msgs_py.values.xyzw_to_wxyz` /
:func:`~wip_msgs_py.values.wxyz_to_xyzw`, used here by :func:`quaternion_msg_to_wxyz` and
``_fill_quaternion`` (behind :func:`wxyz_to_quaternion_msg` and :func:`imu_to_msg`) and by the
serialized form, :mod:`wip_msgs_py.cdr`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Vector3
from nav_msgs.msg import Odometry, Path
from numpy.typing import ArrayLike
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from wip_msgs_py import names
from wip_msgs_py.geometry import normalized_wxyz
from wip_msgs_py.simtime import join_ns, ns_to_seconds, seconds_to_ns, split_ns
from wip_msgs_py.validation import (
    FloatArray,
    LengthMismatchError,
    NamedArrays,
    check_known,
    check_names,
    check_present,
    finite_array,
    require_frame,
)
from wip_msgs_py.values import (
    BalanceCommand,
    ComState,
    ImuReading,
    OdometryState,
    PoseValue,
    WipPlan,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)

# --- time ---------------------------------------------------------------------------------------


def ns_to_time_msg(t_ns: int) -> Time:
    """builtin_interfaces/Time of integer nanoseconds (exact)."""
    sec, nanosec = split_ns(t_ns)
    return Time(sec=sec, nanosec=nanosec)


def time_msg_to_ns(msg: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time (exact)."""
    return join_ns(msg.sec, msg.nanosec)


def seconds_to_time_msg(t_s: float) -> Time:
    """builtin_interfaces/Time of sim-time seconds, rounded once to the nearest ns."""
    return ns_to_time_msg(seconds_to_ns(t_s))


def time_msg_to_seconds(msg: Time) -> float:
    """Sim-time seconds of a builtin_interfaces/Time."""
    return ns_to_seconds(time_msg_to_ns(msg))


def ns_to_duration_msg(d_ns: int) -> Duration:
    """builtin_interfaces/Duration of integer nanoseconds (>= 0)."""
    if d_ns < 0:
        raise LengthMismatchError(f"duration must be >= 0 ns, got {d_ns}")
    sec, nanosec = split_ns(d_ns)
    return Duration(sec=sec, nanosec=nanosec)


def duration_msg_to_ns(msg: Duration) -> int:
    """Integer nanoseconds of a builtin_interfaces/Duration."""
    return join_ns(msg.sec, msg.nanosec)


def make_header(stamp_ns: int, frame_id: str = "") -> Header:
    """std_msgs/Header with an integer-ns stamp."""
    return Header(stamp=ns_to_time_msg(stamp_ns), frame_id=frame_id)


def clock_msg(t_ns: int) -> Clock:
    """rosgraph_msgs/Clock at integer nanoseconds."""
    return Clock(clock=ns_to_time_msg(t_ns))


# --- quaternions (component order changed by values.xyzw_to_wxyz / wxyz_to_xyzw) ---------------


def quaternion_msg_to_wxyz(msg: Quaternion) -> FloatArray:
    """ROS ``Quaternion(x, y, z, w)`` -> validated unit ``array([w, x, y, z])``."""
    return xyzw_to_wxyz(msg.x, msg.y, msg.z, msg.w)


def wxyz_to_quaternion_msg(q_wxyz: ArrayLike) -> Quaternion:
    """Unit ``(w, x, y, z)`` -> ROS ``Quaternion(x, y, z, w)``."""
    msg = Quaternion()
    _fill_quaternion(msg, normalized_wxyz(q_wxyz))
    return msg


def _fill_quaternion(msg: Quaternion, unit_wxyz: FloatArray) -> None:
    """Set ``msg`` (x, y, z, w) from an already validated unit ``(w, x, y, z)`` array."""
    msg.x, msg.y, msg.z, msg.w = wxyz_to_xyzw(unit_wxyz)


def _fill_vector3(msg: Vector3, v: FloatArray) -> None:
    """Set ``msg`` from an already validated finite 3-vector."""
    msg.x, msg.y, msg.z = v.tolist()


def _vector3(v: ArrayLike) -> Vector3:
    msg = Vector3()
    _fill_vector3(msg, finite_array("vector", v, (3,)))
    return msg


def _xyz(msg: Vector3 | Point) -> list[float]:
    return [msg.x, msg.y, msg.z]


# --- JointState <-> NamedArrays ------------------------------------------------------------------


def joint_state_to_named(msg: JointState) -> NamedArrays:
    """sensor_msgs/JointState -> :class:`NamedArrays` (checks names, lengths, finiteness)."""
    return NamedArrays(
        tuple(msg.name),
        np.array(msg.position, dtype=float),
        np.array(msg.velocity, dtype=float),
        np.array(msg.effort, dtype=float),
        stamp_ns=time_msg_to_ns(msg.header.stamp),
        frame_id=msg.header.frame_id,
    )


def _stamp(header: Header, stamp_ns: int, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = split_ns(stamp_ns)
    header.frame_id = frame_id


def named_to_joint_state(
    named: NamedArrays, stamp_ns: int | None = None, out: JointState | None = None
) -> JointState:
    """:class:`NamedArrays` -> JointState, stamped ``stamp_ns`` (default ``named.stamp_ns``);
    filled into ``out`` when given."""
    msg = JointState() if out is None else out
    _stamp(msg.header, named.stamp_ns if stamp_ns is None else stamp_ns, named.frame_id)
    msg.name = list(named.names)
    msg.position = named.position.tolist()
    msg.velocity = named.velocity.tolist()
    msg.effort = named.effort.tolist()
    return msg


def effort_command_msg(
    stamp_ns: int,
    joint_names: Sequence[str],
    effort: ArrayLike,
    out: JointState | None = None,
) -> JointState:
    """``/wbc/effort_command``: names + effort [N m or N], stamped with the state it answers
    (filled into ``out`` when given)."""
    return named_to_joint_state(NamedArrays(tuple(joint_names), effort=effort), stamp_ns, out)


# --- Imu ------------------------------------------------------------------------------------------


def imu_to_msg(reading: ImuReading, out: Imu | None = None) -> Imu:
    """:class:`ImuReading` -> sensor_msgs/Imu (covariances zero: ground-truth sim sensor);
    filled into ``out`` (whose covariances must be zero) when given."""
    msg = Imu() if out is None else out
    _stamp(msg.header, reading.stamp_ns, reading.frame_id)
    _fill_quaternion(msg.orientation, reading.orientation_wxyz)
    _fill_vector3(msg.angular_velocity, reading.angular_velocity_rad_s)
    _fill_vector3(msg.linear_acceleration, reading.linear_acceleration_m_s2)
    return msg


def imu_from_msg(msg: Imu, expected_frame: str | None = names.BASE_LINK_FRAME) -> ImuReading:
    """sensor_msgs/Imu -> :class:`ImuReading`; WrongFrameError unless in ``expected_frame``."""
    if expected_frame is not None:
        require_frame("imu", msg.header.frame_id, expected_frame)
    return ImuReading(
        stamp_ns=time_msg_to_ns(msg.header.stamp),
        frame_id=msg.header.frame_id,
        orientation_wxyz=quaternion_msg_to_wxyz(msg.orientation),
        angular_velocity_rad_s=_xyz(msg.angular_velocity),
        linear_acceleration_m_s2=_xyz(msg.linear_acceleration),
    )


# --- Odometry -------------------------------------------------------------------------------------


def odometry_to_msg(odom: OdometryState) -> Odometry:
    """:class:`OdometryState` -> nav_msgs/Odometry (twist in the child frame)."""
    msg = Odometry()
    msg.header = make_header(odom.stamp_ns, odom.frame_id)
    msg.child_frame_id = odom.child_frame_id
    x, y, z = (float(c) for c in odom.position_m)
    msg.pose.pose = Pose(
        position=Point(x=x, y=y, z=z), orientation=wxyz_to_quaternion_msg(odom.orientation_wxyz)
    )
    msg.twist.twist.linear = _vector3(odom.linear_velocity_m_s)
    msg.twist.twist.angular = _vector3(odom.angular_velocity_rad_s)
    return msg


def odometry_from_msg(
    msg: Odometry,
    expected_frame: str | None = names.ODOM_FRAME,
    expected_child_frame: str | None = names.BASE_LINK_FRAME,
) -> OdometryState:
    """nav_msgs/Odometry -> :class:`OdometryState`, checking both frames."""
    if expected_frame is not None:
        require_frame("odometry", msg.header.frame_id, expected_frame)
    if expected_child_frame is not None:
        require_frame("odometry child", msg.child_frame_id, expected_child_frame)
    return OdometryState(
        stamp_ns=time_msg_to_ns(msg.header.stamp),
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
        position_m=_xyz(msg.pose.pose.position),
        orientation_wxyz=quaternion_msg_to_wxyz(msg.pose.pose.orientation),
        linear_velocity_m_s=_xyz(msg.twist.twist.linear),
        angular_velocity_rad_s=_xyz(msg.twist.twist.angular),
    )


# --- PoseStamped ----------------------------------------------------------------------------------


def pose_to_msg(pose: PoseValue) -> PoseStamped:
    """:class:`PoseValue` -> geometry_msgs/PoseStamped."""
    x, y, z = (float(c) for c in pose.position_m)
    return PoseStamped(
        header=make_header(pose.stamp_ns, pose.frame_id),
        pose=Pose(
            position=Point(x=x, y=y, z=z), orientation=wxyz_to_quaternion_msg(pose.orientation_wxyz)
        ),
    )


def pose_from_msg(msg: PoseStamped, expected_frame: str | None = None) -> PoseValue:
    """geometry_msgs/PoseStamped -> :class:`PoseValue`; WrongFrameError unless ``expected_frame``.

    ``.as_matrix()`` of the result is the 4x4 SE3 transform.
    """
    if expected_frame is not None:
        require_frame("pose", msg.header.frame_id, expected_frame)
    return PoseValue(
        stamp_ns=time_msg_to_ns(msg.header.stamp),
        frame_id=msg.header.frame_id,
        position_m=_xyz(msg.pose.position),
        orientation_wxyz=quaternion_msg_to_wxyz(msg.pose.orientation),
    )


# --- /wip/balance_command ---------------------------------------------------------------------


def balance_command_to_msg(cmd: BalanceCommand) -> JointTrajectory:
    """:class:`BalanceCommand` -> one-point JointTrajectory over ``["theta"]``.

    positions = [θ], velocities = [θ̇], accelerations = [θ̈], effort = [τ0], time_from_start 0.
    """
    msg = JointTrajectory()
    msg.header = make_header(cmd.stamp_ns)
    msg.joint_names = list(names.BALANCE_COMMAND_JOINTS)
    msg.points = [
        JointTrajectoryPoint(
            positions=[cmd.theta_rad],
            velocities=[cmd.theta_dot_rad_s],
            accelerations=[cmd.theta_ddot_rad_s2],
            effort=[cmd.tau0_nm],
            time_from_start=Duration(sec=0, nanosec=0),
        )
    ]
    return msg


def balance_command_from_msg(msg: JointTrajectory) -> BalanceCommand:
    """One-point JointTrajectory over ``["theta"]`` -> :class:`BalanceCommand`."""
    joint_names = check_names("balance command", msg.joint_names)
    check_known("balance command", joint_names, names.BALANCE_COMMAND_JOINTS)
    check_present("balance command", joint_names, names.BALANCE_COMMAND_JOINTS)
    if len(msg.points) != 1:
        raise LengthMismatchError(f"balance command: need exactly 1 point, got {len(msg.points)}")
    p = msg.points[0]
    fields = {}
    for f in ("positions", "velocities", "accelerations", "effort"):
        fields[f] = finite_array(f"balance command {f}", getattr(p, f), (1,))
    return BalanceCommand(
        stamp_ns=time_msg_to_ns(msg.header.stamp),
        theta_rad=fields["positions"][0],
        theta_dot_rad_s=fields["velocities"][0],
        theta_ddot_rad_s2=fields["accelerations"][0],
        tau0_nm=fields["effort"][0],
    )


# --- /wip/com_state ------------------------------------------------------------------------------


def com_state_named(com: ComState) -> NamedArrays:
    """:class:`ComState` -> the joints of its JointState: ``x, psi, theta, x0, y0`` (planar
    ``x, theta``), position = [x, ψ, θ, x0, y0], velocity = [ẋ, ψ̇, θ̇, ẋ cos ψ, ẋ sin ψ]
    (rolling without slip); no stamp (the message's is ``com.stamp_ns``)."""
    if com.planar:
        return NamedArrays(
            names.COM_STATE_JOINTS_PLANAR, [com.x, com.theta], [com.x_dot, com.theta_dot]
        )
    return NamedArrays(
        names.COM_STATE_JOINTS,
        [com.x, com.psi, com.theta, com.x0, com.y0],
        [
            com.x_dot,
            com.psi_dot,
            com.theta_dot,
            com.x_dot * np.cos(com.psi),
            com.x_dot * np.sin(com.psi),
        ],
    )


def com_state_to_msg(com: ComState) -> JointState:
    """:class:`ComState` -> JointState over :func:`com_state_named`'s joints, stamped
    ``com.stamp_ns``."""
    return named_to_joint_state(com_state_named(com), com.stamp_ns)


def com_state_from_msg(msg: JointState) -> ComState:
    """JointState over the com-state joints -> :class:`ComState` (planar if ``psi`` is absent)."""
    named = joint_state_to_named(msg)
    planar = names.PSI not in named
    order = names.COM_STATE_JOINTS_PLANAR if planar else names.COM_STATE_JOINTS
    r = named.reordered(order, allow_extra=False, require_fields=("position", "velocity"))
    p, v = r.position, r.velocity
    state = [p[0], p[1], v[0], v[1]] if planar else [p[0], p[1], p[2], v[0], v[1], v[2], p[3], p[4]]
    return ComState(stamp_ns=named.stamp_ns, state=state, planar=planar)


# --- /wip/plan ---------------------------------------------------------------------------------


def plan_to_msg(plan: WipPlan) -> JointTrajectory:
    """:class:`WipPlan` -> JointTrajectory over :data:`names.PLAN_JOINTS` (planar ``x, theta``).

    Point k at ``time_from_start = times_s[k]``: positions = [x, ψ, θ, x0, y0], velocities =
    [ẋ, ψ̇, θ̇, ẋ cos ψ, ẋ sin ψ], accelerations = θ̈ (u[0]) on ``theta``, 0 elsewhere, effort =
    τ0 (u[1]) on ``psi``, 0 elsewhere.  Planar: positions [x, θ], velocities [ẋ, θ̇],
    accelerations [0, θ̈], effort [0, 0].
    """
    msg = JointTrajectory()
    msg.header = make_header(plan.stamp_ns, plan.frame_id)
    msg.joint_names = list(names.PLAN_JOINTS_PLANAR if plan.planar else names.PLAN_JOINTS)
    points = []
    for t_s, X, u in zip(plan.times_s, plan.states, plan.controls, strict=True):
        if plan.planar:
            pos, vel = [X[0], X[1]], [X[2], X[3]]
            acc, eff = [0.0, u[0]], [0.0, 0.0]
        else:
            c, s = np.cos(X[1]), np.sin(X[1])
            pos = [X[0], X[1], X[2], X[6], X[7]]
            vel = [X[3], X[4], X[5], X[3] * c, X[3] * s]
            acc = [0.0, 0.0, u[0], 0.0, 0.0]
            eff = [0.0, u[1], 0.0, 0.0, 0.0]
        points.append(
            JointTrajectoryPoint(
                positions=[float(a) for a in pos],
                velocities=[float(a) for a in vel],
                accelerations=[float(a) for a in acc],
                effort=[float(a) for a in eff],
                time_from_start=ns_to_duration_msg(seconds_to_ns(float(t_s))),
            )
        )
    msg.points = points
    return msg


def plan_path_msg(plan: WipPlan) -> Path:
    """:class:`WipPlan` -> nav_msgs/Path of the axle midpoint (x0, y0, heading ψ; planar: x, 0,
    0) at every sample, each pose stamped with its sample's time."""
    msg = Path()
    msg.header = make_header(plan.stamp_ns, plan.frame_id)
    for t_s, X in zip(plan.times_s, plan.states, strict=True):
        x0, y0, psi = (X[0], 0.0, 0.0) if plan.planar else (X[6], X[7], X[1])
        pose = PoseStamped()
        pose.header = make_header(plan.stamp_ns + seconds_to_ns(float(t_s)), plan.frame_id)
        pose.pose = Pose()
        pose.pose.position.x = float(x0)
        pose.pose.position.y = float(y0)
        pose.pose.orientation = wxyz_to_quaternion_msg([np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)])
        msg.poses.append(pose)
    return msg


def plan_from_msg(msg: JointTrajectory, expected_frame: str | None = names.ODOM_FRAME) -> WipPlan:
    """JointTrajectory over the plan joints -> :class:`WipPlan` (planar if ``psi`` is absent).

    Joints are looked up by name; accelerations / effort may be empty (control read as 0).
    """
    if expected_frame is not None:
        require_frame("plan", msg.header.frame_id, expected_frame)
    joint_names = check_names("plan", msg.joint_names)
    planar = names.PSI not in joint_names
    order = names.PLAN_JOINTS_PLANAR if planar else names.PLAN_JOINTS
    check_known("plan", joint_names, order)
    check_present("plan", joint_names, order)
    idx = [joint_names.index(n) for n in order]
    n_j = len(joint_names)
    if not msg.points:
        raise LengthMismatchError("plan: no points")
    times, states, controls = [], [], []
    for k, p in enumerate(msg.points):
        pos = finite_array(f"plan point {k} positions", p.positions, (n_j,))[idx]
        vel = finite_array(f"plan point {k} velocities", p.velocities, (n_j,))[idx]
        acc = (
            finite_array(f"plan point {k} accelerations", p.accelerations, (n_j,))[idx]
            if len(p.accelerations)
            else np.zeros(len(order))
        )
        eff = (
            finite_array(f"plan point {k} effort", p.effort, (n_j,))[idx]
            if len(p.effort)
            else np.zeros(len(order))
        )
        times.append(ns_to_seconds(duration_msg_to_ns(p.time_from_start)))
        if planar:
            states.append([pos[0], pos[1], vel[0], vel[1]])
            controls.append([acc[1]])
        else:
            states.append([pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], pos[3], pos[4]])
            controls.append([acc[2], eff[1]])
    return WipPlan(
        stamp_ns=time_msg_to_ns(msg.header.stamp),
        frame_id=msg.header.frame_id,
        times_s=times,
        states=states,
        controls=controls,
        planar=planar,
    )
