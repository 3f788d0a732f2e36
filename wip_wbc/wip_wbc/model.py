"""Full-body model of a WIP humanoid on Pinocchio, in the paper's coordinates (eqs. 1-5, 7-8).

Built at load time from ``config/robots/<robot>.urdf`` (the same description MuJoCo loads).

Tree: a composite root joint ``[PX, PY, RZ, RY]`` on ``base_link`` (planar ``[PX, RY]``) gives
``(x0, y0, psi, q1)``: the axle midpoint in the floor plane, the heading about z and the base
pitch about the axle; wheels are revolute children of the base (relative angles), body joints
follow.  :mod:`wip_wbc.projection` maps it onto ``nu``.

Conventions (all REP-103, SI units):

* frame 0 (section II-B): origin at the axle midpoint, x along the heading, z up, not pitched;
* ``q1``: base pitch from vertical, positive leaning forward (rotation about frame-0 +y);
  ``theta`` (eq. 5): angle from vertical of the axle-midpoint -> whole-body COM line, positive
  with the COM ahead of the axle (same sense as q1);
* ``x``: forward travel; ``psi``: counter-clockwise yaw; left wheel at +L/2 (frame-0 y);
* wheel angles: positive = rolling forward; a wheel torque acts on the wheel relative to the
  base (its reaction pitches the base backwards, eq. 2);
* ``tau = [tau_L, tau_R, tau_2 ... tau_n]`` (planar ``[tau_wheel, tau_2 ...]``),
  ``tau1 = -(tau_L + tau_R)``, ``tau0 = (L / 2R)(tau_R - tau_L)`` (the psi row of eq. 3; see
  :mod:`wip_wbc.projection` for the sign), ``Gamma = [tau1 ... tau_n]``;
* end effectors: the description's operational frames, the massless links on fixed joints
  (``left_hand``, ``right_hand``; planar ``hand``), in the order the description lists them;
* frame Jacobians (eq. 7) are in frame-0 axes, w.r.t. ``q_dot = [q1_dot ... qn_dot]`` only, rows
  ``[linear; angular]`` of the frame origin; ``jdot_qdot`` (eq. 8) is the classical
  acceleration (second time derivative of the frame-0 position, and angular acceleration) of
  the frame relative to frame 0 at ``q_ddot = 0``, so ``z_ddot = J q_ddot + jdot_qdot`` holds for
  the position in frame 0 (no omega x v term to add);
* wheel angles do not enter the dynamics (the wheels are axisymmetric in the description);
* ``Gamma_fric = 0`` (no joint friction is modelled).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from wip_msgs_py.paths import config_path
from wip_msgs_py.state import FloatArray, FullState

from wip_wbc.projection import Projection, WipLayout

THETA_ROWS = slice(-1, None)
"""The COM angle's row in ``ModelTerms.jacobian_stack`` and ``jdot_qdot_stack``: the last."""


def urdf_attribute(element: ET.Element, name: str, path: str = ".") -> str:
    """Attribute ``name`` of ``element``'s descendant at ``path`` (``.``: the element itself).

    Raises:
        ValueError: the description has no such element or attribute.
    """
    found = element.find(path)
    value = None if found is None else found.get(name)
    if value is None:
        raise ValueError(f"URDF: {element.tag} {dict(element.attrib)}: no {path}/@{name}")
    return value


def operational_frames(urdf_root: ET.Element) -> tuple[str, ...]:
    """The description's operational frames (end effectors): links without an inertial that a
    fixed joint attaches, in the order the description lists the links."""
    fixed = {urdf_attribute(j, "link", "child") for j in urdf_root.findall("joint[@type='fixed']")}
    return tuple(
        urdf_attribute(link, "name")
        for link in urdf_root.findall("link")
        if link.get("name") in fixed and link.find("inertial") is None
    )


def _index(indices: object) -> slice | NDArray[np.intp]:
    """``indices`` as a slice (a view, no fancy-index copy) when contiguous and increasing."""
    ind = np.asarray(indices, dtype=np.intp)
    if ind.size and np.array_equal(ind, np.arange(ind[0], ind[0] + ind.size)):
        return slice(int(ind[0]), int(ind[0]) + ind.size)
    return ind


@dataclass
class FrameTerms:
    """Operational-space terms of one frame (eqs. 7-8), all in frame 0.

    Attributes:
        pose_in_frame0: 4x4 homogeneous transform of the frame in frame 0.
        jacobian: 6 x n, ``[linear; angular]`` velocity of the frame origin w.r.t. ``q_dot``.
        jdot_qdot: 6, ``J_dot q_dot``: classical linear acceleration of the origin and angular
            acceleration, relative to frame 0, at ``q_ddot = 0``.
        rows: the frame's six rows in ``ModelTerms.jacobian_stack`` (``jacobian`` and
            ``jdot_qdot`` are views of them).
    """

    pose_in_frame0: FloatArray
    jacobian: FloatArray
    jdot_qdot: FloatArray
    rows: slice


def stack_frame_terms(
    poses_in_frame0: Sequence[tuple[str, FloatArray]],
    frame_jacobians: FloatArray,
    frame_jdot_qdots: FloatArray,
    theta_jacobian: FloatArray,
    theta_jdot_qdot: float,
) -> tuple[FloatArray, FloatArray, dict[str, FrameTerms]]:
    """``(jacobian_stack, jdot_qdot_stack, frames)`` of :class:`ModelTerms`.

    Args:
        poses_in_frame0: ``(name, 4x4 pose)`` of every frame, in stack order.
        frame_jacobians: (6 F, n), the frames' ``[linear; angular]`` Jacobians (eq. 7), stacked.
        frame_jdot_qdots: (6 F,), their ``J_dot q_dot`` (eq. 8).
        theta_jacobian: ``d theta / d q`` (n,) (eq. 5).
        theta_jdot_qdot: its drift ``theta_ddot - theta_jacobian @ q_ddot``.
    """
    jacobian_stack = np.concatenate((frame_jacobians, theta_jacobian[np.newaxis]))
    jdot_qdot_stack = np.concatenate((frame_jdot_qdots, (theta_jdot_qdot,)))
    frames = {}
    for k, (name, pose) in enumerate(poses_in_frame0):
        rows = slice(6 * k, 6 * k + 6)
        frames[name] = FrameTerms(pose, jacobian_stack[rows], jdot_qdot_stack[rows], rows)
    return jacobian_stack, jdot_qdot_stack, frames


@dataclass
class ModelTerms:
    """Everything the whole-body controller needs at one state.

    Attributes:
        M, H, B: eq. (1)-(2) in ``nu`` coordinates (``nv x nv``, ``nv``, ``nv x n_actuators``).
        Mq, kappa_h: eq. (4), ``Mq q_ddot + kappa_h = Gamma`` (``kappa_h`` includes tau0).
        wheel_acc_map, wheel_acc_offset: ``[x_ddot, psi_ddot] = map @ q_ddot + offset`` (planar
            ``[x_ddot]``), from eq. (3)'s x/psi rows.
        com_in_frame0: whole-body COM (wheels included) [m].
        theta: eq. (5) COM angle [rad]; theta_jacobian: ``d theta / d q`` (n,);
        theta_jdot_qdot: ``theta_ddot - theta_jacobian @ q_ddot`` [rad/s^2].
        frames: frame name -> :class:`FrameTerms`, the frames the data was created for.
        jacobian_stack: (6 F + 1, n), the Jacobians the tasks read (eq. 7): every frame's six
            rows (``FrameTerms.rows``), then ``theta_jacobian`` (rows :data:`THETA_ROWS`).
        jdot_qdot_stack: (6 F + 1,), their ``J_dot q_dot`` (eq. 8), in the same rows.
        wheel_radius, axle_track: R, L [m] (used by :meth:`tau_from_gamma`).
        planar: True for the planar robot.
    """

    M: FloatArray
    H: FloatArray
    B: FloatArray
    Mq: FloatArray
    kappa_h: FloatArray
    wheel_acc_map: FloatArray
    wheel_acc_offset: FloatArray
    com_in_frame0: FloatArray
    theta: float
    theta_jacobian: FloatArray
    theta_jdot_qdot: float
    frames: dict[str, FrameTerms]
    jacobian_stack: FloatArray
    jdot_qdot_stack: FloatArray
    wheel_radius: float
    axle_track: float
    planar: bool

    def tau_from_gamma(self, gamma: FloatArray, tau0: float) -> FloatArray:
        """Actuator torques ``[tau_L, tau_R, tau_2 ... tau_n]`` [N m] from Gamma and tau0 (eq. 3).

        ``tau_L + tau_R = -tau1`` and ``tau_R - tau_L = 2 R tau0 / L``; planar:
        ``tau_wheel = -tau1`` (tau0 unused).
        """
        gamma = np.asarray(gamma, dtype=float)
        if self.planar:
            return np.concatenate(([-gamma[0]], gamma[1:]))
        diff = 2.0 * self.wheel_radius * tau0 / self.axle_track
        return np.concatenate(([0.5 * (-gamma[0] - diff), 0.5 * (-gamma[0] + diff)], gamma[1:]))


@dataclass(frozen=True)
class LumpedBody:
    """The two-body simplified model of section II-B at one configuration.

    Attributes:
        body_mass: everything but the wheels [kg].
        com_in_frame0: body COM (wheels excluded) [m].
        inertia_about_com_in_frame0: body inertia about its COM, frame-0 axes [kg m^2].
        wheel_mass: mass of one wheel [kg]; n_wheels: 2 (3-D) or 1 (planar, lumped).
        wheel_spin_inertia: one wheel's inertia about the axle [kg m^2].
        wheel_diametral_inertia: one wheel's inertia about a diameter [kg m^2] (planar: the
            lumped wheel pair's about the roll axis, which the planar model does not use).
        wheel_radius, axle_track: R, L [m].
    """

    body_mass: float
    com_in_frame0: FloatArray
    inertia_about_com_in_frame0: FloatArray
    wheel_mass: float
    n_wheels: int
    wheel_spin_inertia: float
    wheel_diametral_inertia: float
    wheel_radius: float
    axle_track: float


class FullBodyData:
    """Work buffers for :meth:`FullBodyModel.compute` (one per thread), and the frames whose
    terms it evaluates."""

    def __init__(self, model: FullBodyModel, frames: Sequence[str]) -> None:
        """Allocate buffers sized for ``model`` and ``frames`` (names of its frames)."""
        pm = model.pin_model
        unknown = [f for f in frames if not pm.existFrame(f)]
        if unknown:
            raise ValueError(f"{model.robot}: unknown frames {unknown}")
        self.frame_ids = {name: pm.getFrameId(name) for name in frames}
        self.pin_data = model.pin_model.createData()
        self.q_full = pin.neutral(model.pin_model)  # root zeroed: the world is frame 0
        self.v_full = np.zeros(model.pin_model.nv)
        self.v_rel = np.zeros(model.pin_model.nv)
        self.a_zero = np.zeros(model.pin_model.nv)
        self.s_dot_nu = np.zeros(model.pin_model.nv)
        self.J_all = np.zeros((6 * len(self.frame_ids) + 3, model.pin_model.nv))


class FullBodyModel:
    """Pinocchio model of a WIP robot and its projection onto the paper's coordinates."""

    def __init__(self, robot: str, urdf_path: str) -> None:
        """Build from a URDF; use :meth:`load` for the project's robots."""
        self.robot = robot
        self.urdf_path = str(urdf_path)
        self.planar = robot == "krang_planar"
        root = ET.parse(urdf_path).getroot()
        movable = [j for j in root.findall("joint") if j.get("type") in ("revolute", "continuous")]
        wheels = [j for j in movable if j.get("type") == "continuous"]
        self.body_joint_names: tuple[str, ...] = tuple(
            urdf_attribute(j, "name") for j in movable if j.get("type") == "revolute"
        )
        self.actuated_joint_names: tuple[str, ...] = (
            *(urdf_attribute(j, "name") for j in wheels),
            *self.body_joint_names,
        )
        wheel_y = [float(urdf_attribute(j, "xyz", "origin").split()[1]) for j in wheels]
        wheel_link = urdf_attribute(wheels[0], "link", "child")
        cylinder = f"link[@name='{wheel_link}']/collision/geometry/cylinder"
        self.wheel_radius = float(urdf_attribute(root, "radius", cylinder))
        self.axle_track = float(max(wheel_y) - min(wheel_y)) if len(wheels) > 1 else 0.0
        self.end_effectors: tuple[str, ...] = operational_frames(root)

        if self.planar:
            root_joint = pin.JointModelComposite(pin.JointModelPX())
        else:
            root_joint = pin.JointModelComposite(pin.JointModelPX())
            root_joint.addJoint(pin.JointModelPY())
            root_joint.addJoint(pin.JointModelRZ())
        root_joint.addJoint(pin.JointModelRY())
        self.pin_model = pin.buildModelFromUrdf(urdf_path, root_joint)
        pm = self.pin_model
        pm.gravity = pin.Motion(np.array([0.0, 0.0, -9.81, 0.0, 0.0, 0.0]))
        n_root = 2 if self.planar else 4

        def v_index(name: str) -> int:
            return int(pm.idx_vs[pm.getJointId(name)])

        self._wheel_v = tuple(v_index(urdf_attribute(j, "name")) for j in wheels)
        self._body_v = tuple(v_index(n) for n in self.body_joint_names)
        self._body_q = np.array([pm.idx_qs[pm.getJointId(n)] for n in self.body_joint_names])
        self.layout = WipLayout(
            nv_full=pm.nv,
            x0_index=0,
            y0_index=None if self.planar else 1,
            psi_index=None if self.planar else 2,
            pitch_index=n_root - 1,
            wheel_indices=self._wheel_v,
            wheel_lateral_offsets=tuple(wheel_y),
            body_indices=self._body_v,
            wheel_radius=self.wheel_radius,
        )
        self.n = self.layout.n
        self.nv = self.layout.nv
        self._projection = Projection(self.layout)
        self._q_cols = np.array([n_root - 1, *self._body_v])  # q_dot columns of v
        self._body_q_index = _index(self._body_q)
        self._body_v_index = _index(self._body_v)
        self._pitch_index, self._n_base = self.layout.pitch_index, self.layout.n_base
        self.effort_limits: FloatArray = np.array(
            [pm.effortLimit[i] for i in (*self._wheel_v, *self._body_v)]
        )
        self._lower = np.tril(np.ones((pm.nv, pm.nv), dtype=bool), -1)
        self._wheel_joints = {pm.getJointId(j.get("name")) for j in wheels}

    @classmethod
    def load(cls, robot: str) -> FullBodyModel:
        """Load ``config/robots/<robot>.urdf`` ("krang" or "krang_planar")."""
        robots = sorted(p.stem for p in config_path("robots").glob("*.urdf"))
        if robot not in robots:
            raise ValueError(f"unknown robot {robot!r}; expected one of {tuple(robots)}")
        return cls(robot, str(config_path("robots", f"{robot}.urdf")))

    def attach_payload(
        self,
        frame: str,
        mass_kg: float,
        com_in_frame_m: FloatArray,
        inertia_about_com_in_frame_kgm2: FloatArray,
    ) -> None:
        """Add a rigid payload (a tray carried in a hand, a tool) to the body carrying ``frame``.

        ``com_in_frame_m`` and the 3x3 ``inertia_about_com_in_frame_kgm2`` are expressed in
        ``frame``.  Every term of :meth:`compute` (eqs. 1-5) and :meth:`lumped_body` then
        includes it.  Data from :meth:`create_data` stays valid (inertias live in the model).
        """
        com = np.asarray(com_in_frame_m, dtype=float).reshape(3)
        inertia = np.asarray(inertia_about_com_in_frame_kgm2, dtype=float).reshape(3, 3)
        if not (mass_kg > 0.0 and np.all(np.isfinite(com)) and np.all(np.isfinite(inertia))):
            raise ValueError(f"payload on {frame!r}: need a positive mass and finite values")
        pm = self.pin_model
        if not pm.existFrame(frame):
            raise ValueError(f"unknown frame {frame!r}")
        f = pm.frames[pm.getFrameId(frame)]
        payload = pin.Inertia(float(mass_kg), com, inertia)
        pm.inertias[f.parentJoint] = pm.inertias[f.parentJoint] + f.placement.act(payload)

    def create_data(self, frames: Sequence[str] | None = None) -> FullBodyData:
        """Buffers for :meth:`compute`, which then evaluates the terms of ``frames`` (default:
        the end effectors; a task stack asks for ``TaskStack.frames``)."""
        return FullBodyData(self, self.end_effectors if frames is None else tuple(frames))

    def _check(self, state: FullState) -> None:
        if state.planar != self.planar or state.q.shape[0] != self.n:
            raise ValueError(
                f"{self.robot}: expected a {'planar ' if self.planar else ''}state with "
                f"{self.n} joint coordinates, got planar={state.planar}, len(q)={state.q.shape[0]}"
            )

    def _fill(self, data: FullBodyData, state: FullState) -> None:
        """Set ``q_full`` (root zeroed except q1), ``v_full = S nu`` and ``v_rel``."""
        self._check(state)
        q = state.q
        pitch, n_base = self._pitch_index, self._n_base
        data.q_full[pitch] = q[0]
        data.q_full[self._body_q_index] = q[1:]
        nu = state.nu
        np.dot(self._projection.S, nu, out=data.v_full)
        data.v_rel[pitch] = nu[n_base]  # root and wheel entries stay zero
        data.v_rel[self._body_v_index] = nu[n_base + 1 :]

    def compute(self, data: FullBodyData, state: FullState, tau0: float = 0.0) -> ModelTerms:
        """All model terms at ``state`` (eqs. 1-5, 7-8); ``tau0`` enters ``kappa_h`` (eq. 4).

        The dynamics are evaluated with ``x0 = y0 = psi = 0``: the projected terms do not depend
        on them (translation/heading symmetry), and then the Pinocchio world *is* frame 0.
        """
        self._fill(data, state)
        pm, pd = self.pin_model, data.pin_data
        q, proj = data.q_full, self._projection
        # eq. (1): M_full, h_full at v = S nu (S at psi = 0), projected
        M_full = pin.crba(pm, pd, q)  # upper triangle only
        np.copyto(M_full, M_full.T, where=self._lower)
        h_full = pin.nonLinearEffects(pm, pd, q, data.v_full)
        block = proj.project(M_full, h_full, proj.s_dot_nu(state.nu, data.s_dot_nu))
        elim = proj.eliminate_wheels(block, tau0)
        # kinematics relative to frame 0: root fixed, q_ddot = 0
        pin.forwardKinematics(pm, pd, q, data.v_rel, data.a_zero)
        pin.computeJointJacobians(pm, pd)
        pin.updateFramePlacements(pm, pd)
        # eq. (5): theta = atan2(c_x, c_z) of the whole-body COM in frame 0
        pin.centerOfMass(pm, pd, pin.KinematicLevel.ACCELERATION, True)
        # every frame Jacobian and the COM one stacked, their q_dot columns taken at once
        J_all = data.J_all
        lwa = pin.LOCAL_WORLD_ALIGNED
        n_frames = len(data.frame_ids)
        accelerations = np.empty(6 * n_frames)
        for k, fid in enumerate(data.frame_ids.values()):
            J_all[6 * k : 6 * k + 6] = pin.getFrameJacobian(pm, pd, fid, lwa)
            accelerations[6 * k : 6 * k + 6] = pin.getFrameClassicalAcceleration(
                pm, pd, fid, lwa
            ).vector
        J_all[-3:] = pin.jacobianCenterOfMass(pm, pd, False)
        J = J_all[:, self._q_cols]
        com = pd.com[0].copy()  # as updated by jacobianCenterOfMass
        (cx, _, cz), (vx, _, vz) = com.tolist(), pd.vcom[0].tolist()
        ax, _, az = pd.acom[0].tolist()
        rho2 = cx * cx + cz * cz
        theta_jac = (cz / rho2) * J[-3] - (cx / rho2) * J[-1]
        theta_dot = (cz * vx - cx * vz) / rho2
        theta_jdot_qdot = (cz * ax - cx * az - 2.0 * theta_dot * (cx * vx + cz * vz)) / rho2
        poses = [(name, pd.oMf[fid].homogeneous) for name, fid in data.frame_ids.items()]
        jacobian_stack, jdot_qdot_stack, frames = stack_frame_terms(
            poses, J[:-3], accelerations, theta_jac, theta_jdot_qdot
        )
        return ModelTerms(
            M=block[:, :-1],
            H=block[:, -1],
            B=proj.B,
            Mq=elim.Mq,
            kappa_h=elim.kappa_h,
            wheel_acc_map=elim.wheel_acc_map,
            wheel_acc_offset=elim.wheel_acc_offset,
            com_in_frame0=com,
            theta=math.atan2(cx, cz),
            theta_jacobian=jacobian_stack[-1],
            theta_jdot_qdot=theta_jdot_qdot,
            frames=frames,
            jacobian_stack=jacobian_stack,
            jdot_qdot_stack=jdot_qdot_stack,
            wheel_radius=self.wheel_radius,
            axle_track=self.axle_track,
            planar=self.planar,
        )

    def end_effector_poses(self, data: FullBodyData, state: FullState) -> dict[str, FloatArray]:
        """4x4 pose in frame 0 at ``state`` of every frame ``data`` evaluates (the end effectors
        by default: :meth:`create_data`), as :meth:`compute`'s ``pose_in_frame0``, from forward
        kinematics alone."""
        self._fill(data, state)
        pin.framesForwardKinematics(self.pin_model, data.pin_data, data.q_full)
        return {
            name: data.pin_data.oMf[fid].homogeneous.copy() for name, fid in data.frame_ids.items()
        }

    def com_angle(self, data: FullBodyData, state: FullState) -> tuple[float, float]:
        """``(theta [rad], theta_dot [rad/s])`` of eq. (5) at ``state``: the high level's input.

        The same values as :meth:`compute`'s ``theta`` and ``theta_jacobian @ q_dot``, from one
        centre-of-mass pass (position and velocity) instead of every model term.
        """
        self._fill(data, state)
        pd = data.pin_data
        pin.centerOfMass(self.pin_model, pd, data.q_full, data.v_rel, False)
        (cx, _, cz), (vx, _, vz) = pd.com[0].tolist(), pd.vcom[0].tolist()
        return math.atan2(cx, cz), (cz * vx - cx * vz) / (cx * cx + cz * cz)

    def lumped_body(self, state: FullState) -> LumpedBody:
        """Section II-B two-body model: body (all but the wheels) and wheels, at ``state``."""
        data = self.create_data()
        self._fill(data, state)
        pm, pd = self.pin_model, data.pin_data
        pin.forwardKinematics(pm, pd, data.q_full)
        body = pin.Inertia.Zero()
        for joint in range(1, pm.njoints):
            if joint not in self._wheel_joints:
                body += pd.oMi[joint].act(pm.inertias[joint])
        wheel = pm.inertias[next(iter(self._wheel_joints))]
        axle, diameter = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
        return LumpedBody(
            body_mass=float(body.mass),
            com_in_frame0=body.lever.copy(),
            inertia_about_com_in_frame0=body.inertia.copy(),
            wheel_mass=float(wheel.mass),
            n_wheels=len(self._wheel_joints),
            wheel_spin_inertia=float(axle @ wheel.inertia @ axle),
            wheel_diametral_inertia=float(diameter @ wheel.inertia @ diameter),
            wheel_radius=self.wheel_radius,
            axle_track=self.axle_track,
        )
