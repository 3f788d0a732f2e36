"""MuJoCo simulation of the same two-body WIP (wheels + one lumped body) built from WipParameters.

Used to cross-check the simplified model (section II-B) and to run the high level in closed
loop on a physics engine.  The tree mirrors the model: a free body carrying the axle midpoint
frame, its COM at (0, 0, d) in the body frame; two wheels on hinge joints about +y relative to
the body (left at +y), so a wheel motor torque acts on the wheel and its reaction on the body
as on Krang.  The wheels are spheres of radius R with explicit wheel inertias (single-point
rolling contact with friction on a plane; no constraint is imposed on rolling).

``InverseDynamicsLowLevel`` is the tiny low level the brief asks for: the wheel torques that
realise a commanded theta_ddot (plus a PD on the command's theta / theta_dot references) through
the two-body inverse dynamics ``WipModel.wheel_torques``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_planner.model import WipModel
from wip_planner.params import WipParameters
from wip_planner.simulate import ClosedLoopLog

FloatArray = NDArray[np.float64]


def build_mjcf(params: WipParameters, timestep_s: float = 0.001, friction: float = 1.0) -> str:
    """MJCF text of the two-body WIP on a floor."""
    p = params
    R, half = p.wheel_radius_m, 0.5 * p.axle_track_m
    inertia = (
        f"{p.body_inertia_roll_kgm2} {p.body_inertia_pitch_kgm2} {p.body_inertia_yaw_kgm2} "
        f"0 {p.body_inertia_xz_kgm2} 0"
    )
    wheel_inertia = (
        f"{p.wheel_inertia_diametral_kgm2} {p.wheel_inertia_axial_kgm2} "
        f"{p.wheel_inertia_diametral_kgm2}"
    )
    wheels = ""
    for side, y in (("left", half), ("right", -half)):
        wheels += f"""
      <body name="wheel_{side}" pos="0 {y} 0">
        <joint name="wheel_{side}" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="{p.wheel_mass_kg}" diaginertia="{wheel_inertia}"/>
        <geom type="sphere" size="{R}" friction="{friction} 0.005 0.0001" condim="3"/>
      </body>"""
    return f"""<mujoco model="two_body_wip">
  <option timestep="{timestep_s}" gravity="0 0 {-p.gravity_mps2}" integrator="implicitfast"
          cone="elliptic" impratio="10"/>
  <default><geom solref="0.004 1"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="100 100 0.1" friction="{friction} 0.005 0.0001"/>
    <body name="body" pos="0 0 {R}">
      <freejoint name="root"/>
      <inertial pos="0 0 {p.com_distance_m}" mass="{p.body_mass_kg}" fullinertia="{inertia}"/>
      {wheels}
    </body>
  </worldbody>
  <actuator>
    <motor name="tau_left" joint="wheel_left"/>
    <motor name="tau_right" joint="wheel_right"/>
  </actuator>
</mujoco>
"""


class TwoBodyWipSim:
    """MuJoCo two-body WIP; reads its state in the simplified model's coordinates.

    Args:
        params: physical parameters (the same as the simplified model's).
        timestep_s: MuJoCo step.
    """

    def __init__(self, params: WipParameters, timestep_s: float = 0.001) -> None:
        import mujoco

        self._mj = mujoco
        self.params = params
        self.mjmodel = mujoco.MjModel.from_xml_string(build_mjcf(params, timestep_s))
        self.data = mujoco.MjData(self.mjmodel)
        self.dt_s = timestep_s
        self._body = self.mjmodel.body("body").id
        self._x = 0.0
        self.reset()

    def reset(self, X_init: ArrayLike | None = None) -> None:
        """Set the 3-D state [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0] (default rest).

        The body starts with its axle at height R (zero penetration; the soft contact settles in
        a few ms).
        """
        mj = self._mj
        X = np.zeros(8) if X_init is None else np.asarray(X_init, dtype=float)
        x, psi, th, xd, psid, thd, x0, y0 = X
        d = self.data
        mj.mj_resetData(self.mjmodel, d)
        qw = np.zeros(4)
        q_yaw = np.array([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)])
        q_pitch = np.array([math.cos(th / 2), 0.0, math.sin(th / 2), 0.0])
        mj.mju_mulQuat(qw, q_yaw, q_pitch)
        d.qpos[:3] = [x0, y0, self.params.wheel_radius_m]
        d.qpos[3:7] = qw
        e1 = np.array([math.cos(psi), math.sin(psi), 0.0])
        d.qvel[:3] = xd * e1
        w_world = thd * np.array([-math.sin(psi), math.cos(psi), 0.0]) + np.array([0, 0, psid])
        rot = np.zeros(9)
        mj.mju_quat2Mat(rot, qw)
        d.qvel[3:6] = rot.reshape(3, 3).T @ w_world
        R, L = self.params.wheel_radius_m, self.params.axle_track_m
        d.qvel[6] = xd / R - L / (2 * R) * psid - thd
        d.qvel[7] = xd / R + L / (2 * R) * psid - thd
        mj.mj_forward(self.mjmodel, d)
        self._x = float(x)

    def state(self) -> FloatArray:
        """3-D simplified state read from MuJoCo: heading from the axle (body y) axis, theta =
        pitch of the COM line (body z) in (-pi, pi], x integrated from the heading speed."""
        d = self.data
        rot = d.xmat[self._body].reshape(3, 3)
        bz = rot[:, 2]
        psi = math.atan2(-rot[0, 1], rot[1, 1])
        e1 = np.array([math.cos(psi), math.sin(psi), 0.0])
        e2 = np.array([-math.sin(psi), math.cos(psi), 0.0])
        th = math.atan2(bz @ e1, bz[2])
        w_world = rot @ d.qvel[3:6]
        v = d.qvel[:3]
        return np.array([self._x, psi, th, v @ e1, w_world[2], w_world @ e2, d.qpos[0], d.qpos[1]])

    def step(self, tau_lr: ArrayLike) -> None:
        """Apply wheel torques [tau_L, tau_R] for one MuJoCo step."""
        d = self.data
        d.ctrl[:] = np.asarray(tau_lr, dtype=float)
        rot = d.xmat[self._body].reshape(3, 3)
        psi = math.atan2(-rot[0, 1], rot[1, 1])
        xd0 = d.qvel[0] * math.cos(psi) + d.qvel[1] * math.sin(psi)
        self._mj.mj_step(self.mjmodel, d)
        rot = d.xmat[self._body].reshape(3, 3)
        psi = math.atan2(-rot[0, 1], rot[1, 1])
        xd1 = d.qvel[0] * math.cos(psi) + d.qvel[1] * math.sin(psi)
        self._x += 0.5 * (xd0 + xd1) * self.dt_s


def to_planar(X3: FloatArray) -> FloatArray:
    """[x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0] -> planar [x, theta, x_dot, theta_dot]."""
    return X3[..., [0, 2, 3, 5]]


@dataclass
class InverseDynamicsLowLevel:
    """Wheel torques realising a balance command via the two-body inverse dynamics.

    theta_ddot_des = theta_ddot_cmd + kp (theta_ref(t) - theta) + kd (theta_dot_ref(t) - theta_dot)
    with theta_ref, theta_dot_ref propagated from the command time under theta_ddot_cmd
    (the command's own reference), then [tau_L, tau_R] = model.wheel_torques(X, [th_dd, tau0]),
    clipped to +-tau_max_nm (non-finite -> 0).
    """

    model3d: WipModel
    kp: float = 100.0
    kd: float = 20.0
    tau_max_nm: float = 1000.0

    def torques(
        self, X3: FloatArray, command: tuple[float, float, float, float], age_s: float
    ) -> FloatArray:
        """command = (theta_ref, theta_dot_ref, theta_ddot, tau0) issued ``age_s`` ago."""
        th_ref, thd_ref, thdd, tau0 = command
        th_r = th_ref + thd_ref * age_s + 0.5 * thdd * age_s**2
        thd_r = thd_ref + thdd * age_s
        u1 = thdd + self.kp * (th_r - X3[2]) + self.kd * (thd_r - X3[5])
        tau = self.model3d.wheel_torques(X3, np.array([u1, tau0]))
        tau = np.where(np.isfinite(tau), tau, 0.0)
        return np.clip(tau, -self.tau_max_nm, self.tau_max_nm)


def simulate_mujoco(
    sim: TwoBodyWipSim,
    controller: Callable[[float, FloatArray], FloatArray],
    X_init: ArrayLike,
    t_final_s: float,
    control_period_s: float = 0.1,
    planar: bool = True,
    low_level: InverseDynamicsLowLevel | None = None,
) -> ClosedLoopLog:
    """High-level controller (every control_period_s) + inverse-dynamics low level (every MuJoCo
    step) on the MuJoCo two-body WIP.  The controller sees the planar state if ``planar``.

    The balance command built from the controller output u at time t_c and the measured state:
    theta_ref = theta(t_c), theta_dot_ref = theta_dot(t_c), theta_ddot = u[0], tau0 = u[1] (0
    planar).  Logged states are in the controller's coordinates.
    """
    X_init = np.asarray(X_init, dtype=float)
    X3 = (
        X_init
        if X_init.shape[0] == 8
        else np.array([X_init[0], 0.0, X_init[1], X_init[2], 0.0, X_init[3], X_init[0], 0.0])
    )
    sim.reset(X3)
    ll = low_level or InverseDynamicsLowLevel(WipModel(sim.params, planar=False))
    n_steps = round(t_final_s / sim.dt_s)
    every = max(round(control_period_s / sim.dt_s), 1)
    times, xs, us = [], [], []
    command = (0.0, 0.0, 0.0, 0.0)
    t_cmd = 0.0
    u = np.zeros(1 if planar else 2)
    for i in range(n_steps + 1):
        t = i * sim.dt_s
        X3 = sim.state()
        Xc = to_planar(X3) if planar else X3
        if i % every == 0:
            u = np.asarray(controller(t, Xc), dtype=float)
            command = (X3[2], X3[5], float(u[0]), 0.0 if planar else float(u[1]))
            t_cmd = t
        times.append(t)
        xs.append(Xc)
        us.append(u.copy())
        if i < n_steps:
            sim.step(ll.torques(X3, command, t - t_cmd))
    return ClosedLoopLog(np.array(times), np.array(xs), np.array(us))
