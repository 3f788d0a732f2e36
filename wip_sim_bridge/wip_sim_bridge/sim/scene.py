"""MuJoCo scene of a WIP robot, built from its URDF (the single description) with ``mujoco.MjSpec``.

The URDF (``config/robots/<robot>.urdf``) gives links, inertials, joints, limits and primitive
geometry; this module adds what the description does not hold: the floor, the root joint, the
wheel-ground contact, one motor per actuated joint, the IMU, and the scenario objects (tray,
cup).  Their parameters are defined here, once.

Root joint: the 3-D robot gets a free joint ``root`` on ``base_link``; the planar robot gets
``root_x`` (slide along world x), ``root_z`` (slide along z) and ``root_pitch`` (hinge about +y,
positive = leaning forward, same sense as the paper's q1), so it stays in the sagittal plane.

Wheel contact: the paper's model (eqs. 1-4) assumes a point contact rolling without slip.  Each
wheel keeps its URDF cylinder as a visual-only geom and gets a contact sphere of the wheel
radius at the wheel centre (``<wheel>_contact``): the sphere touches the floor exactly at the
point under the axle, as the cylinder's rolling line does at zero roll, but with one contact
point instead of two rim points 8 cm apart (which would resist yaw with a scrub torque the
model does not have).  Contact parameters (``ContactParams``): condim 3 (sliding friction, no
torsional/rolling resistance), friction 1.0, elliptic cone with impratio 10, solref
(0.005 s, 1.0) and solimp (0.99, 0.999, 0.001): stiff and critically damped at 1 ms steps,
static sinkage ~2 um, and a constraint violation under acceleration of about 1 % (the
regularisation (1 - d) / d of MuJoCo's soft constraints), which bounds how well MuJoCo's
accelerations match eq. (1).

Collision filtering: the floor collides with everything; the robot does not collide with
itself; the tray collides only with the cup; the cup collides with tray, floor and robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from wip_msgs_py.paths import config_path

ROBOTS = ("krang", "krang_planar")
PLANAR_ROOT_JOINTS = ("root_x", "root_z", "root_pitch")
FREE_ROOT_JOINT = "root"
IMU_SITE = "imu"
IMU_SENSORS = ("imu_quat", "imu_gyro", "imu_accel")

# [m] penetration of placed wheels (and of the cup on the tray): about the static one under the
# robot's weight, so that contacts are active from the first step
CONTACT_SINK = 2e-6
# collision bits: (contype, conaffinity)
_FLOOR_BITS = (1, 1)
_ROBOT_BITS = (2, 1)
_TRAY_BITS = (4, 4)
_CUP_BITS = (5, 5)

# Balanced default body poses (documented in config/robots/README.md).  Krang: waist 0.3 rad,
# torso 0, both hands 0.58 m ahead of the axle at 1.0 m height, 0.23 m either side, gripper
# (hand z) axes pointing forward and hand x axes up: a tray-carrying pose.
_KRANG_ARM_JOINTS = ("1", "2", "3", "4", "5", "6", "FT")
_KRANG_LEFT_ARM = (-0.10, -1.26, -0.47, -1.05, -0.36, 0.88, -0.87)
_KRANG_RIGHT_ARM = (-0.06, 1.90, -1.02, -0.95, -0.39, 0.81, -0.30)
DEFAULT_BODY_JOINTS: dict[str, dict[str, float]] = {
    "krang": {
        "JWaist": 0.3,
        "JTorso": 0.0,
        **{f"LJ{i}": v for i, v in zip(_KRANG_ARM_JOINTS, _KRANG_LEFT_ARM, strict=True)},
        **{f"RJ{i}": v for i, v in zip(_KRANG_ARM_JOINTS, _KRANG_RIGHT_ARM, strict=True)},
    },
    # the paper's planar initial state q(0) (section IV), q2..q6
    "krang_planar": dict(
        zip(
            ("JWaist", "JShoulder", "JElbow", "JWrist", "JFlange"),
            np.deg2rad([56.2, 138.7, -21.2, -21.2, -21.2]).tolist(),
            strict=True,
        )
    ),
}
WHEEL_JOINTS: dict[str, tuple[str, ...]] = {
    "krang": ("JLWheel", "JRWheel"),
    "krang_planar": ("JWheel",),
}


@dataclass(frozen=True)
class ContactParams:
    """Wheel/floor contact (see the module docstring for the choice)."""

    friction: float = 1.0
    solref: tuple[float, float] = (0.005, 1.0)  # (time constant [s], damping ratio)
    solimp: tuple[float, float, float, float, float] = (0.99, 0.999, 0.001, 0.5, 2.0)
    impratio: float = 10.0


@dataclass(frozen=True)
class TrayParams:
    """A thin box held fixed in the left hand, level in the default pose."""

    size: tuple[float, float, float] = (0.30, 0.30, 0.01)  # full extents [m]
    mass: float = 0.5  # [kg]
    # [m] tray centre ahead of the flange, along the gripper: the gripper box reaches 0.127 m,
    # so a cup of radius 0.04 at the centre starts 3.3 cm clear of it (at 0.15 it overlapped)
    offset_along_hand_z: float = 0.20
    friction: float = 0.8


@dataclass(frozen=True)
class CupParams:
    """A free cylinder resting on the tray centre."""

    radius: float = 0.04  # [m]
    height: float = 0.10  # [m]
    mass: float = 0.3  # [kg]
    friction: float = 0.8


@dataclass(frozen=True)
class SceneParams:
    """Everything the scene adds to the description."""

    contact: ContactParams = field(default_factory=ContactParams)
    tray: TrayParams = field(default_factory=TrayParams)
    cup: CupParams = field(default_factory=CupParams)
    floor_friction: float = 1.0


def urdf_text(robot: str) -> str:
    """The robot description (URDF text) of ``robot``."""
    if robot not in ROBOTS:
        raise ValueError(f"unknown robot {robot!r}; expected one of {ROBOTS}")
    return config_path("robots", f"{robot}.urdf").read_text()


def _wheel_radius(spec: mujoco.MjSpec, wheel_body: str) -> float:
    for geom in spec.body(wheel_body).geoms:
        if geom.type == mujoco.mjtGeom.mjGEOM_CYLINDER:
            return float(geom.size[0])
    raise ValueError(f"wheel body {wheel_body!r} has no cylinder geometry")


def _set_bits(geom: mujoco.MjsGeom, bits: tuple[int, int]) -> None:
    geom.contype, geom.conaffinity = bits


def actuated_joint_names(robot: str) -> tuple[str, ...]:
    """Order of the effort vector: wheels first, then body joints in URDF order."""
    spec = mujoco.MjSpec.from_string(urdf_text(robot))
    wheels = WHEEL_JOINTS[robot]
    body = tuple(j.name for j in spec.joints if j.name not in wheels)
    return wheels + body


def _load_spec(robot: str, physics_dt: float, params: SceneParams) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_string(urdf_text(robot))
    spec.modelname = robot
    spec.compiler.fusestatic = False
    spec.option.timestep = physics_dt
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = params.contact.impratio
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 1.0],
        friction=[params.floor_friction, 0.005, 0.0001],
        contype=_FLOOR_BITS[0],
        conaffinity=_FLOOR_BITS[1],
    )
    for geom in spec.geoms:
        if geom.name != "floor":
            _set_bits(geom, _ROBOT_BITS)
    return spec


def _add_wheel_contacts(spec: mujoco.MjSpec, robot: str, contact: ContactParams) -> float:
    radius = 0.0
    for joint_name in WHEEL_JOINTS[robot]:
        body = next(j.parent for j in spec.joints if j.name == joint_name)
        radius = _wheel_radius(spec, body.name)
        for geom in body.geoms:  # the cylinder stays as a visual
            geom.contype = geom.conaffinity = 0
            geom.group = 1
        body.add_geom(
            name=f"{body.name}_contact",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[radius, 0.0, 0.0],
            friction=[contact.friction, 0.0, 0.0],
            condim=3,
            priority=1,  # its friction/solref/solimp win over the floor's
            solref=list(contact.solref),
            solimp=list(contact.solimp),
            contype=_ROBOT_BITS[0],
            conaffinity=_ROBOT_BITS[1],
            group=3,
            mass=0.0,
        )
    return radius


def _add_root(spec: mujoco.MjSpec, robot: str, axle_height: float) -> None:
    base = spec.body("base_link")
    base.pos = [0.0, 0.0, axle_height]
    if robot == "krang_planar":
        slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
        for name, kind, axis in zip(
            PLANAR_ROOT_JOINTS,
            (slide, slide, hinge),
            ([1, 0, 0], [0, 0, 1], [0, 1, 0]),
            strict=True,
        ):
            base.add_joint(name=name, type=kind, axis=axis)
    else:
        base.add_freejoint(name=FREE_ROOT_JOINT)


def _add_actuators_and_imu(spec: mujoco.MjSpec, robot: str) -> None:
    for name in actuated_joint_names(robot):
        joint = spec.joint(name)
        # URDF effort limits become the joint's actuator force range in the MuJoCo import
        limit = float(joint.actfrcrange[1])
        spec.add_actuator(
            name=name,
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrllimited=True,
            ctrlrange=[-limit, limit],
            gainprm=[1.0] + [0.0] * 9,
        )
    spec.body("base_link").add_site(name=IMU_SITE, pos=[0.0, 0.0, 0.0])
    spec.add_sensor(
        name="imu_quat",
        type=mujoco.mjtSensor.mjSENS_FRAMEQUAT,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )
    spec.add_sensor(
        name="imu_gyro",
        type=mujoco.mjtSensor.mjSENS_GYRO,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )
    spec.add_sensor(
        name="imu_accel",
        type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname=IMU_SITE,
    )


def set_root_pose(
    model: mujoco.MjModel, data: mujoco.MjData, x0: float, y0: float, psi: float, pitch: float
) -> None:
    """Place the axle midpoint at (x0, y0) on the floor with heading ``psi`` and base ``pitch``."""
    axle_height = float(model.body("base_link").pos[2]) - CONTACT_SINK
    if model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE:
        data.qpos[0:7] = [x0, y0, axle_height, *_yaw_pitch_quat(psi, pitch)]
    else:
        # planar root: base body already at axle height; slides are offsets from it
        data.qpos[model.jnt_qposadr[model.joint("root_x").id]] = x0
        data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = -CONTACT_SINK
        data.qpos[model.jnt_qposadr[model.joint("root_pitch").id]] = pitch


def _yaw_pitch_quat(psi: float, pitch: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of Rz(psi) Ry(pitch)."""
    cz, sz = np.cos(0.5 * psi), np.sin(0.5 * psi)
    cy, sy = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    return np.array([cz * cy, -sz * sy, cz * sy, sz * cy])


def set_body_joints(model: mujoco.MjModel, data: mujoco.MjData, joints: dict[str, float]) -> None:
    """Set named joint positions [rad] in ``data.qpos``."""
    for name, value in joints.items():
        data.qpos[model.jnt_qposadr[model.joint(name).id]] = value


def heading_and_pitch(base_rotation: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Heading psi [rad], base pitch q1 [rad] and the unit heading vector from ``base_link``'s
    rotation in the world.

    The heading is ``y_base x z_world`` (the axle turned a quarter right), defined for any
    pitch; the pitch is the angle of the base z axis from vertical towards the heading
    (positive = leaning forward).
    """
    axle, up = base_rotation[:, 1], base_rotation[:, 2]
    psi = float(np.arctan2(-axle[0], axle[1]))
    heading = np.array([np.cos(psi), np.sin(psi), 0.0])
    return psi, float(np.arctan2(up @ heading, up[2])), heading


def com_angle(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Eq. (5) angle from vertical of the axle-midpoint -> whole-body COM line [rad].

    Needs ``mj_kinematics`` and ``mj_comPos`` on ``data``.  Measured in the heading frame:
    positive when the COM is ahead of the axle.
    """
    base = model.body("base_link").id
    com = data.subtree_com[base] - data.xpos[base]
    heading = heading_and_pitch(data.xmat[base].reshape(3, 3))[2]
    return float(np.arctan2(com @ heading, com[2]))


def balanced_pitch(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Base pitch [rad] putting the whole-body COM straight above the axle (eq. 5, theta = 0).

    The body joints are taken from ``data.qpos``; the root pose is overwritten.
    """
    from scipy.optimize import brentq

    def theta(pitch: float) -> float:
        set_root_pose(model, data, 0.0, 0.0, 0.0, pitch)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        return com_angle(model, data)

    return float(brentq(theta, -1.5, 1.5, xtol=1e-12))


def _level_tray_quat(model: mujoco.MjModel, robot: str) -> np.ndarray:
    """Tray orientation in the hand frame that makes it level in the default balanced pose."""
    data = mujoco.MjData(model)
    set_body_joints(model, data, DEFAULT_BODY_JOINTS[robot])
    set_root_pose(model, data, 0.0, 0.0, 0.0, balanced_pitch(model, data))
    mujoco.mj_kinematics(model, data)
    hand_rot = data.xmat[model.body(_tray_hand(robot)).id].reshape(3, 3)
    # world axes in the hand frame (heading 0 in the default pose)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, hand_rot.T.flatten())
    return quat


def _tray_hand(robot: str) -> str:
    return "hand" if robot == "krang_planar" else "left_hand"


def _add_tray_and_cup(
    spec: mujoco.MjSpec, robot: str, params: SceneParams, cup: bool
) -> mujoco.MjsBody:
    """Add the tray (in the hand, orientation set by the caller) and the cup; return the tray."""
    tray_p, cup_p = params.tray, params.cup
    hand = spec.body(_tray_hand(robot))
    tray = hand.add_body(name="tray", pos=[0.0, 0.0, tray_p.offset_along_hand_z])
    tray.add_geom(
        name="tray",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.5 * s for s in tray_p.size],
        mass=tray_p.mass,
        friction=[tray_p.friction, 0.005, 0.0001],
        contype=_TRAY_BITS[0],
        conaffinity=_TRAY_BITS[1],
    )
    tray.add_site(name="tray_top", pos=[0.0, 0.0, 0.5 * tray_p.size[2]])
    if not cup:
        return tray
    # the cup starts free in the world; Simulator.reset places it on the tray
    body = spec.worldbody.add_body(name="cup", pos=[0.0, 0.0, 2.0])
    body.add_freejoint(name="cup_root")
    body.add_geom(
        name="cup",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[cup_p.radius, 0.5 * cup_p.height, 0.0],
        mass=cup_p.mass,
        friction=[cup_p.friction, 0.005, 0.0001],
        contype=_CUP_BITS[0],
        conaffinity=_CUP_BITS[1],
    )
    return tray


def build_model(
    robot: str,
    *,
    tray: bool = False,
    cup: bool = False,
    physics_dt: float = 0.001,
    params: SceneParams | None = None,
) -> mujoco.MjModel:
    """Build the headless MuJoCo model of ``robot`` ("krang" or "krang_planar").

    Args:
        robot: description name in ``config/robots``.
        tray: add a tray fixed to the (left) hand, level in the default balanced pose.
        cup: add a free cup (placed on the tray by ``Simulator.reset``); implies ``tray``.
        physics_dt: MuJoCo time step [s].
        params: scene parameters; defaults documented on the dataclasses.
    """
    params = params or SceneParams()
    tray = tray or cup
    spec = _load_spec(robot, physics_dt, params)
    radius = _add_wheel_contacts(spec, robot, params.contact)
    _add_root(spec, robot, radius)
    _add_actuators_and_imu(spec, robot)
    if tray:
        # the tray's COM does not depend on its orientation: level it in the balanced pose
        # computed with the tray on board
        tray_body = _add_tray_and_cup(spec, robot, params, cup)
        tray_body.quat = _level_tray_quat(spec.compile(), robot)
    return spec.compile()
