"""A synthetic stand-in for :class:`wip_wbc.model.FullBodyModel` (tests of the QP/CLF machinery).

A fixed-base Pinocchio tree (pitch, waist, torso, two 6-joint arms: n = 15) exposes the same
interface as the full-body model: ``Mq``, ``kappa_h``, frame terms of both hands in frame 0, the
COM angle theta = atan2(c_x, c_z) of the whole-body COM with its Jacobian and drift, and the
eq.-(3) map ``tau_from_gamma``.  Its dynamics are eq. (4) exactly (``Mq q_ddot + kappa_h =
Gamma``), so :func:`integrate` gives a perfect-model closed loop in which the CLF decay rates can
be checked without contact or discretisation effects of a physics engine.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from wip_msgs_py.state import FullState

from wip_wbc.model import FrameTerms, stack_frame_terms

FloatArray = NDArray[np.float64]


@dataclass
class SyntheticTerms:
    """Same fields as ``wip_wbc.model.ModelTerms`` that the controllers use."""

    Mq: FloatArray
    kappa_h: FloatArray
    theta: float
    theta_jacobian: FloatArray
    theta_jdot_qdot: float
    com_in_frame0: FloatArray
    frames: dict[str, FrameTerms]
    jacobian_stack: FloatArray
    jdot_qdot_stack: FloatArray
    wheel_radius: float
    axle_track: float
    q: FloatArray = field(default_factory=lambda: np.zeros(0))

    def tau_from_gamma(self, gamma: FloatArray, tau0: float) -> FloatArray:
        """[tau_L, tau_R, tau_2 ... tau_n] from Gamma and tau_0 (eq. 3 inverted)."""
        tau1 = gamma[0]
        k = self.wheel_radius / self.axle_track
        return np.concatenate(([-0.5 * tau1 + k * tau0, -0.5 * tau1 - k * tau0], gamma[1:]))


class SyntheticModel:
    """Fixed-base tree with the ``FullBodyModel`` interface (3-D flavour, two hands)."""

    planar = False
    end_effectors = ("left_hand", "right_hand")
    wheel_radius = 0.25
    axle_track = 0.7

    def __init__(self, effort_limit: float = 300.0, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        model = pin.Model()
        axes = {"x": pin.JointModelRX(), "y": pin.JointModelRY(), "z": pin.JointModelRZ()}
        names: list[str] = []

        def link(parent: int, name: str, axis: str, offset: tuple[float, float, float]) -> int:
            placement = pin.SE3(np.eye(3), np.array(offset))
            jid = model.addJoint(parent, axes[axis], placement, name)
            mass = float(rng.uniform(1.0, 4.0))
            com = np.array(offset) * 0.5 + rng.uniform(-0.02, 0.02, 3)
            inertia = pin.Inertia(mass, com, np.diag(rng.uniform(0.01, 0.05, 3)))
            model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
            names.append(name)
            return jid

        j = link(0, "pitch", "y", (0.0, 0.0, 0.0))
        j = link(j, "waist", "y", (0.0, 0.0, 0.5))
        torso = link(j, "torso", "z", (0.0, 0.0, 0.4))
        for side, sy in (("left", 1.0), ("right", -1.0)):
            a = link(torso, f"{side}_1", "z", (0.0, 0.25 * sy, 0.3))
            a = link(a, f"{side}_2", "y", (0.0, 0.05 * sy, 0.0))
            a = link(a, f"{side}_3", "x", (0.25, 0.0, 0.0))
            a = link(a, f"{side}_4", "y", (0.05, 0.0, 0.0))
            a = link(a, f"{side}_5", "x", (0.25, 0.0, 0.0))
            a = link(a, f"{side}_6", "y", (0.05, 0.0, 0.0))
            model.addFrame(
                pin.Frame(
                    f"{side}_hand",
                    a,
                    0,
                    pin.SE3(np.eye(3), np.array([0.1, 0.0, 0.0])),
                    pin.FrameType.OP_FRAME,
                )
            )
        self.pin_model = model
        self.n = model.nv
        self.nv = self.n + 2
        self.body_joint_names = tuple(names)
        self.actuated_joint_names = ("wheel_left", "wheel_right", *names[1:])
        self.effort_limits = np.full(self.n + 1, float(effort_limit))
        self._frame_ids = {ee: model.getFrameId(ee) for ee in self.end_effectors}
        # A stance with bent arms away from singularities.
        q = np.zeros(self.n)
        q[1] = 0.1
        for base, s in ((3, 1.0), (9, -1.0)):
            q[base : base + 6] = [0.3 * s, -0.4, 0.2 * s, 1.0, 0.1 * s, -0.5]
        self.q_stance = q

    def create_data(self, frames: Sequence[str] | None = None) -> pin.Data:
        """Pinocchio data; :meth:`compute` evaluates both hands whatever ``frames`` asks for
        (which must be among them)."""
        unknown = [f for f in frames or () if f not in self.end_effectors]
        if unknown:
            raise ValueError(f"synthetic model: unknown frames {unknown}")
        return self.pin_model.createData()

    def state(self, q: FloatArray, q_dot: FloatArray) -> FullState:
        """FullState with x = psi = 0 (fixed base)."""
        return FullState(0.0, 0.0, 0.0, 0.0, q, np.concatenate(([0.0, 0.0], q_dot)))

    def compute(self, data: pin.Data, state: FullState, tau0: float = 0.0) -> SyntheticTerms:
        """Model terms at ``state`` (``tau0`` does not act on this fixed-base tree)."""
        m = self.pin_model
        q, v = state.q, state.q_dot
        M = pin.crba(m, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        h = pin.nonLinearEffects(m, data, q, v)
        pin.forwardKinematics(m, data, q, v, np.zeros(self.n))
        pin.computeJointJacobians(m, data, q)
        pin.updateFramePlacements(m, data)
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        poses, jacobians, accelerations = [], [], []
        for ee, fid in self._frame_ids.items():
            acc = pin.getFrameClassicalAcceleration(m, data, fid, lwa)
            poses.append((ee, data.oMf[fid].homogeneous.copy()))
            jacobians.append(pin.getFrameJacobian(m, data, fid, lwa))
            accelerations.append(np.concatenate((acc.linear, acc.angular)))
        c = pin.centerOfMass(m, data, q, v, np.zeros(self.n))
        c_dot, c_acc = data.vcom[0].copy(), data.acom[0].copy()
        Jc = pin.jacobianCenterOfMass(m, data, q)
        x, z = c[0], c[2]
        r2 = x * x + z * z
        J_theta = (z * Jc[0] - x * Jc[2]) / r2
        num = z * c_dot[0] - x * c_dot[2]
        theta_jdq = (z * c_acc[0] - x * c_acc[2]) / r2 - 2.0 * num * (
            x * c_dot[0] + z * c_dot[2]
        ) / (r2 * r2)
        jacobian_stack, jdot_qdot_stack, frames = stack_frame_terms(
            poses, np.vstack(jacobians), np.concatenate(accelerations), J_theta, float(theta_jdq)
        )
        return SyntheticTerms(
            Mq=M,
            kappa_h=h,
            theta=float(np.arctan2(x, z)),
            theta_jacobian=jacobian_stack[-1],
            theta_jdot_qdot=float(theta_jdq),
            com_in_frame0=c.copy(),
            frames=frames,
            jacobian_stack=jacobian_stack,
            jdot_qdot_stack=jdot_qdot_stack,
            wheel_radius=self.wheel_radius,
            axle_track=self.axle_track,
            q=q.copy(),
        )


def integrate(
    model: SyntheticModel,
    data: pin.Data,
    q: FloatArray,
    q_dot: FloatArray,
    gamma: FloatArray,
    dt: float,
    substeps: int = 4,
) -> tuple[FloatArray, FloatArray]:
    """Advance eq. (4) ``Mq q_ddot + kappa_h = Gamma`` by ``dt`` with Gamma held (semi-implicit
    Euler, ``substeps`` sub-steps)."""
    h = dt / substeps
    for _ in range(substeps):
        a = pin.aba(model.pin_model, data, q, q_dot, gamma)
        q_dot = q_dot + h * a
        q = q + h * q_dot
    return q, q_dot
