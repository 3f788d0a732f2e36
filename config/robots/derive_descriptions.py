"""Derive ``krang.urdf`` and ``krang_planar.urdf`` from the Georgia Tech reference description.

Provenance tool, run once by hand; the URDFs it writes are the single source that the Pinocchio
model and the MuJoCo scene load.  Usage::

    python config/robots/derive_descriptions.py /work/shared/reference/krang_collision.urdf

What it does (documented in ``config/robots/README.md``):

* re-expresses every link frame of the y-up reference in REP-103 (x forward, y left, z up):
  new link frame = old link frame rotated by ``C`` (``v_rep = C v_ref``), ``base_link`` origin
  moved to the axle midpoint; inertials, joint origins, axes and collision primitives keep
  their numbers, only the frame they are written in changes;
* makes the wheel inertia axisymmetric about the axle (the ``nu`` coordinates of the paper carry
  no wheel angle) and drops the two 0.1 g gripper plates (they carry a copy-pasted 0.1 kg m^2
  wheel inertia);
* replaces the placeholder effort/velocity limits by the table ``LIMITS``;
* lumps the two arms into one sagittal arm for the planar 7-DoF model of section IV.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

# v_rep = C @ v_ref: reference x (towards the right wheel) -> -y, y (up) -> z, z (back) -> -x.
C = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
WHEEL_JOINTS = ("JLWheel", "JRWheel")
DROPPED_LINKS = ("lgPlate1", "lgPlate2", "rgPlate1", "rgPlate2")
LINK_RENAME = {"Base": "base_link"}
# joint: (effort [N m], velocity [rad/s]); reasons in README.md.
LIMITS = {
    "JLWheel": (150.0, 12.0),
    "JRWheel": (150.0, 12.0),
    "JWaist": (600.0, 1.0),
    "JTorso": (150.0, 1.0),
    **{f"{s}J{i}": (200.0, 1.2) for s in "LR" for i in (1, 2)},
    **{f"{s}J{i}": (100.0, 1.5) for s in "LR" for i in (3, 4)},
    **{f"{s}J{i}": (40.0, 2.0) for s in "LR" for i in (5, 6)},
    **{f"{s}JFT": (15.0, 2.5) for s in "LR"},
}
HANDS = {"lGripper": "left_hand", "rGripper": "right_hand"}


def _vec(text: str | None) -> np.ndarray:
    return np.array([float(v) for v in (text or "0 0 0").split()])


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{0.0 if abs(v) < 5e-13 else float(np.round(v, 12)):.12g}" for v in values)


def _origin(elem: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    if elem is None:
        return np.eye(3), np.zeros(3)
    rpy = _vec(elem.get("rpy"))
    return pin.rpy.rpyToMatrix(*rpy), _vec(elem.get("xyz"))


def _inertia_matrix(elem: ET.Element) -> np.ndarray:
    g = {k: float(elem.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array(
        [
            [g["ixx"], g["ixy"], g["ixz"]],
            [g["ixy"], g["iyy"], g["iyz"]],
            [g["ixz"], g["iyz"], g["izz"]],
        ]
    )


def _inertial_xml(parent: ET.Element, mass: float, com: np.ndarray, inertia: np.ndarray) -> None:
    inertial = ET.SubElement(parent, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(com), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{mass:.12g}")
    ET.SubElement(
        inertial,
        "inertia",
        ixx=f"{inertia[0, 0]:.12g}",
        ixy=f"{inertia[0, 1]:.12g}",
        ixz=f"{inertia[0, 2]:.12g}",
        iyy=f"{inertia[1, 1]:.12g}",
        iyz=f"{inertia[1, 2]:.12g}",
        izz=f"{inertia[2, 2]:.12g}",
    )


def _geometry_xml(parent: ET.Element, tag: str, rot: np.ndarray, pos: np.ndarray, geom: ET.Element):
    shape = ET.SubElement(parent, tag)
    ET.SubElement(shape, "origin", xyz=_fmt(pos), rpy=_fmt(pin.rpy.matrixToRpy(rot)))
    g = ET.SubElement(shape, "geometry")
    g.append(geom)


def derive_krang(ref: ET.Element) -> tuple[ET.Element, np.ndarray]:
    """Return the REP-103 3-D description and the axle midpoint in the reference Base frame."""
    joints = {j.get("name"): j for j in ref.findall("joint")}
    axle_mid_ref = 0.5 * sum(_vec(joints[w].find("origin").get("xyz")) for w in WHEEL_JOINTS)
    robot = ET.Element("robot", name="krang")
    for link in ref.findall("link"):
        name = link.get("name")
        if name in DROPPED_LINKS:
            continue
        shift = axle_mid_ref if name == "Base" else np.zeros(3)
        out = ET.SubElement(robot, "link", name=LINK_RENAME.get(name, name))
        inertial = link.find("inertial")
        inertia = C @ _inertia_matrix(inertial.find("inertia")) @ C.T
        if name in ("LWheel", "RWheel"):  # axisymmetric about the axle (new y)
            transverse = 0.5 * (inertia[0, 0] + inertia[2, 2])
            inertia = np.diag([transverse, inertia[1, 1], transverse])
        com = C @ (_vec(inertial.find("origin").get("xyz")) - shift)
        _inertial_xml(out, float(inertial.find("mass").get("value")), com, inertia)
        collision = link.find("collision")
        rot, pos = _origin(collision.find("origin"))
        geom = collision.find("geometry")[0]
        for tag in ("visual", "collision"):
            _geometry_xml(out, tag, C @ rot, C @ (pos - shift), geom)
    for name, joint in joints.items():
        if joint.get("type") == "fixed":
            continue
        parent = joint.find("parent").get("link")
        shift = axle_mid_ref if parent == "Base" else np.zeros(3)
        rot, pos = _origin(joint.find("origin"))
        kind = "continuous" if name in WHEEL_JOINTS else "revolute"
        out = ET.SubElement(robot, "joint", name=name, type=kind)
        ET.SubElement(out, "parent", link=LINK_RENAME.get(parent, parent))
        ET.SubElement(out, "child", link=joint.find("child").get("link"))
        ET.SubElement(
            out, "origin", xyz=_fmt(C @ (pos - shift)), rpy=_fmt(pin.rpy.matrixToRpy(C @ rot @ C.T))
        )
        ET.SubElement(out, "axis", xyz=_fmt(C @ _vec(joint.find("axis").get("xyz"))))
        effort, velocity = LIMITS[name]
        limit = {"effort": f"{effort:g}", "velocity": f"{velocity:g}"}
        if kind == "revolute":
            lim = joint.find("limit")
            limit |= {"lower": lim.get("lower"), "upper": lim.get("upper")}
        ET.SubElement(out, "limit", **limit)
    for gripper, hand in HANDS.items():
        ET.SubElement(robot, "link", name=hand)
        fixed = ET.SubElement(robot, "joint", name=f"{hand}_joint", type="fixed")
        ET.SubElement(fixed, "parent", link=gripper)
        ET.SubElement(fixed, "child", link=hand)
        # at the flange, with the reference gripper frame's axes (z out along the gripper)
        ET.SubElement(fixed, "origin", xyz="0 0 0", rpy=_fmt(pin.rpy.matrixToRpy(C)))
    return robot, axle_mid_ref


# Planar model (section IV): serial chain base -q2-> trunk -q3-> upper arm -q4-> forearm -q5->
# wrist -q6-> gripper, every joint about +y, every link pointing straight up at q = 0.  Each
# segment: (planar joint, planar link, 3-D joint at its root, 3-D member links).  Arm members are
# taken from both arms ("{s}" = L / R, "{g}" = l / r).
PLANAR_CHAIN = (
    ("JWaist", "trunk", "JWaist", ("Spine", "Bracket")),
    ("JShoulder", "upper_arm", "{s}J1", ("{s}1", "{s}2")),
    ("JElbow", "forearm", "{s}J4", ("{s}3", "{s}4")),
    ("JWrist", "wrist", "{s}J6", ("{s}5", "{s}6")),
    ("JFlange", "gripper", "{s}JFT", ("{g}Gripper",)),
)
PLANAR_LIMITS = {  # planar joint: (3-D joint whose limits it takes, number of lumped joints)
    "JWheel": ("JLWheel", 2),
    "JWaist": ("JWaist", 1),
    "JShoulder": ("LJ1", 2),
    "JElbow": ("LJ4", 2),
    "JWrist": ("LJ6", 2),
    "JFlange": ("LJ6", 2),
}
PLANAR_RANGE = {"JWaist": (0.0, 2.7)}  # others: +-pi
PLANAR_LINK_THICKNESS = 0.1  # [m] visual/collision boxes of the planar links
PLANAR_GRIPPER_LENGTH = 0.2  # [m]
WHEEL_WIDTH_PLANAR = 0.08  # [m]


def derive_planar(krang_urdf: str) -> ET.Element:
    """Lump the 3-D description into the planar 7-DoF model.

    Each planar link's spatial inertia is the sum of its member links' inertias, expressed in a
    frame at the 3-D root joint of the segment with base_link axes, the zero configuration of
    ``krang.urdf`` (arms in T-pose) rotated about x by +-90 deg so that each arm points up
    (+z).  The result is made exactly sagittal (COM y and the y products of inertia set to 0);
    the lateral spread of the two arms stays in Ixx/Izz, which the planar motion never uses.
    Joint offsets are those of the left arm, with y dropped.
    """
    krang = ET.fromstring(krang_urdf)
    model = pin.buildModelFromXML(krang_urdf)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))

    def joint_position(name: str) -> np.ndarray:
        return data.oMi[model.getJointId(name)].translation

    def inertia_in(link: str, frame: pin.SE3) -> pin.Inertia:
        joint = model.frames[model.getFrameId(link, pin.BODY)].parentJoint
        return (frame.inverse() * data.oMi[joint]).act(model.inertias[joint])

    up = {"L": pin.rpy.rpyToMatrix(np.pi / 2, 0, 0), "R": pin.rpy.rpyToMatrix(-np.pi / 2, 0, 0)}
    robot = ET.Element("robot", name="krang_planar")
    links = {"base_link": model.inertias[0]}
    wheel_radius = float(
        krang.find("link[@name='LWheel']/collision/geometry/cylinder").get("radius")
    )
    wheel = inertia_in("LWheel", pin.SE3.Identity()) + inertia_in("RWheel", pin.SE3.Identity())
    links["wheel"] = pin.Inertia(wheel.mass, np.zeros(3), np.diag(np.diag(wheel.inertia)))
    joints = [("JWheel", "continuous", "base_link", "wheel", np.zeros(3))]
    shoulder = {side: joint_position(f"{side}J1") for side in "LR"}

    def arm_up(point: np.ndarray, side: str) -> np.ndarray:
        """Where ``point`` of the T-pose arm goes when the arm is rotated up about its shoulder."""
        return shoulder[side] + up[side] @ (point - shoulder[side])

    parent, parent_origin = "base_link", np.zeros(3)
    for joint, link, root, members in PLANAR_CHAIN:
        arm = "{s}" in root
        origin = arm_up(joint_position(root.format(s="L")), "L") if arm else joint_position(root)
        total = pin.Inertia.Zero()
        for side in ("L", "R") if arm else ("",):
            rotate = pin.SE3(up[side], np.zeros(3)) if arm else pin.SE3.Identity()
            root_frame = pin.SE3(np.eye(3), joint_position(root.format(s=side)))
            for member in members:
                total += rotate.act(inertia_in(member.format(s=side, g=side.lower()), root_frame))
        links[link] = total
        joints.append((joint, "revolute", parent, link, (origin - parent_origin) * (1, 0, 1)))
        parent, parent_origin = link, origin
    joints.append(("hand_joint", "fixed", "gripper", "hand", np.zeros(3)))
    lengths = {parent: offset for _, _, parent, _, offset in joints[1:]}
    for name, inertia in links.items():
        com = inertia.lever.copy()
        com[1] = 0.0
        matrix = inertia.inertia.copy()
        matrix[0, 1] = matrix[1, 0] = matrix[1, 2] = matrix[2, 1] = 0.0
        out = ET.SubElement(robot, "link", name=name)
        _inertial_xml(out, inertia.mass, com, matrix)
        if name == "wheel":
            rot, geom = pin.rpy.rpyToMatrix(np.pi / 2, 0, 0), ET.Element("cylinder")
            geom.attrib.update(radius=f"{wheel_radius:.12g}", length=f"{WHEEL_WIDTH_PLANAR:g}")
            center = np.zeros(3)
        else:  # a box from the joint to the next one
            extent = lengths.get(name, PLANAR_GRIPPER_LENGTH * np.array([0.0, 0.0, 1.0]))
            rot, center = np.eye(3), 0.5 * extent
            size = np.abs(extent) + PLANAR_LINK_THICKNESS
            geom = ET.Element("box", size=_fmt(size))
        for tag in ("visual", "collision"):
            _geometry_xml(out, tag, rot, center, geom)
    ET.SubElement(robot, "link", name="hand")
    for name, kind, parent, child, offset in joints:
        out = ET.SubElement(robot, "joint", name=name, type=kind)
        ET.SubElement(out, "parent", link=parent)
        ET.SubElement(out, "child", link=child)
        ET.SubElement(out, "origin", xyz=_fmt(offset), rpy="0 0 0")
        ET.SubElement(out, "axis", xyz="0 1 0")
        if kind == "fixed":
            continue
        source, count = PLANAR_LIMITS[name]
        effort, velocity = LIMITS[source]
        limit = {"effort": f"{count * effort:g}", "velocity": f"{velocity:g}"}
        if kind == "revolute":
            lower, upper = PLANAR_RANGE.get(name, (-np.pi, np.pi))
            limit |= {"lower": f"{lower:.6g}", "upper": f"{upper:.6g}"}
        ET.SubElement(out, "limit", **limit)
    return robot


def main(reference: Path) -> None:
    """Write ``krang.urdf`` and ``krang_planar.urdf`` next to this script."""
    here = Path(__file__).resolve().parent
    robot, _ = derive_krang(ET.parse(reference).getroot())
    ET.indent(robot)
    text = ET.tostring(robot, encoding="unicode")
    (here / "krang.urdf").write_text(text + "\n")
    planar = derive_planar(text)
    ET.indent(planar)
    (here / "krang_planar.urdf").write_text(ET.tostring(planar, encoding="unicode") + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
