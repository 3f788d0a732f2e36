"""Robot descriptions: one URDF per robot, consistent with the reference and between loaders."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from wip_msgs_py.paths import config_path
from wip_msgs_py.state import FullState
from wip_sim_bridge.sim.scene import set_body_joints
from wip_wbc.model import FullBodyModel

# The shared/ folder sits beside the checkout (as in CI).
REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "krang_collision.urdf"
KRANG_JOINTS = (
    "JLWheel",
    "JRWheel",
    "JWaist",
    "JTorso",
    *(f"LJ{i}" for i in ("1", "2", "3", "4", "5", "6", "FT")),
    *(f"RJ{i}" for i in ("1", "2", "3", "4", "5", "6", "FT")),
)
PAPER_Q0 = np.deg2rad([-24.3, 56.2, 138.7, -21.2, -21.2, -21.2])


def _urdf(robot: str) -> ET.Element:
    return ET.parse(config_path("robots", f"{robot}.urdf")).getroot()


def _movable(root: ET.Element) -> list[ET.Element]:
    return [j for j in root.findall("joint") if j.get("type") != "fixed"]


def test_krang_keeps_the_reference_joints():
    names = tuple(j.get("name") for j in _movable(_urdf("krang")))
    assert names == KRANG_JOINTS
    root = _urdf("krang")
    children = {j.find("child").get("link") for j in root.findall("joint")}
    assert [lk.get("name") for lk in root.findall("link") if lk.get("name") not in children] == [
        "base_link"
    ]


@pytest.mark.parametrize("robot", ["krang", "krang_planar"])
def test_limits_are_documented_values_not_placeholders(robot):
    readme = config_path("robots", "README.md").read_text()
    for joint in _movable(_urdf(robot)):
        limit = joint.find("limit")
        effort, velocity = float(limit.get("effort")), float(limit.get("velocity"))
        assert 0.0 < effort < 1000.0 and velocity > 0.0
        assert joint.get("name") in readme


def test_base_link_origin_is_the_axle_midpoint():
    wheels = [j for j in _movable(_urdf("krang")) if j.get("type") == "continuous"]
    offsets = np.array([[float(v) for v in j.find("origin").get("xyz").split()] for j in wheels])
    np.testing.assert_allclose(offsets[:, [0, 2]], 0.0, atol=1e-12)
    assert offsets[0, 1] == pytest.approx(-offsets[1, 1]) and offsets[0, 1] > 0  # left at +y
    assert offsets[0, 1] - offsets[1, 1] == pytest.approx(0.354 + 0.361)  # reference track
    for j in wheels:
        np.testing.assert_allclose([float(v) for v in j.find("axis").get("xyz").split()], [0, 1, 0])


def test_wheels_are_axisymmetric():
    for link in ("LWheel", "RWheel"):
        inertia = _urdf("krang").find(f"link[@name='{link}']/inertial/inertia")
        values = {k: float(v) for k, v in inertia.attrib.items()}
        assert values["ixx"] == values["izz"]
        assert values["ixy"] == values["ixz"] == values["iyz"] == 0.0


def test_planar_lumps_the_whole_robot():
    mass = {
        r: sum(i.mass for i in FullBodyModel.load(r).pin_model.inertias)
        for r in ("krang", "krang_planar")
    }
    assert mass["krang_planar"] == pytest.approx(mass["krang"], rel=1e-12)
    assert mass["krang"] == pytest.approx(162.1576, abs=1e-3)  # reference minus two 0.1 g plates


def test_planar_paper_initial_pose_is_near_balanced():
    """Section IV's q(0) puts the COM near-above the axle (theta = 5.0 deg with our inertias)."""
    model = FullBodyModel.load("krang_planar")
    state = FullState(x=0, psi=0, x0=0, y0=0, q=PAPER_Q0, nu=np.zeros(7), planar=True)
    theta = model.compute(model.create_data(), state).theta
    print(f"theta at the paper's q(0): {np.degrees(theta):.2f} deg")
    assert abs(theta) < np.deg2rad(6.0)


def test_mujoco_and_pinocchio_read_the_same_description():
    """Kinematics and mass matrix of the fixed-base tree agree between the two loaders."""
    path = str(config_path("robots", "krang.urdf"))
    pm = pin.buildModelFromUrdf(path)
    pd = pm.createData()
    spec = mujoco.MjSpec.from_file(path)
    spec.compiler.fusestatic = False
    mm = spec.compile()
    md = mujoco.MjData(mm)
    rng = np.random.default_rng(0)
    names = [pm.names[j] for j in range(1, pm.njoints)]
    joints = dict(zip(names, rng.uniform(-1.0, 1.0, len(names)), strict=True))
    joints["JWaist"] = abs(joints["JWaist"])
    set_body_joints(mm, md, joints)
    mujoco.mj_forward(mm, md)
    q = pin.neutral(pm)
    for name, value in joints.items():
        jid = pm.getJointId(name)
        if pm.nqs[jid] == 2:
            q[pm.idx_qs[jid] : pm.idx_qs[jid] + 2] = [np.cos(value), np.sin(value)]
        else:
            q[pm.idx_qs[jid]] = value
    pin.framesForwardKinematics(pm, pd, q)
    for hand in ("left_hand", "right_hand"):
        np.testing.assert_allclose(
            md.xpos[mm.body(hand).id], pd.oMf[pm.getFrameId(hand)].translation, atol=1e-12
        )
    M_mj = np.zeros((mm.nv, mm.nv))
    mujoco.mj_fullM(mm, md, M_mj)
    M_pin = pin.crba(pm, pd, q)
    M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
    order = [mm.jnt_dofadr[mm.joint(n).id] for n in names]
    np.testing.assert_allclose(M_mj[np.ix_(order, order)], M_pin, atol=1e-10)


@pytest.mark.skipif(not REFERENCE.exists(), reason="reference description not available")
def test_descriptions_are_reproducible_from_the_reference(tmp_path):
    import importlib.util

    script = config_path("robots", "derive_descriptions.py")
    spec = importlib.util.spec_from_file_location("derive_descriptions", script)
    derive = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(derive)
    robot, _ = derive.derive_krang(ET.parse(REFERENCE).getroot())
    ET.indent(robot)
    text = ET.tostring(robot, encoding="unicode") + "\n"
    assert text == config_path("robots", "krang.urdf").read_text()
    planar = derive.derive_planar(text)
    ET.indent(planar)
    assert ET.tostring(planar, encoding="unicode") + "\n" == (
        config_path("robots", "krang_planar.urdf").read_text()
    )
