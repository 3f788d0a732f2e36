"""The simplified WIP model (section II-B) against the full Pinocchio model it is lumped from.

With every body joint locked (q2 ... qn fixed, at rest) the full robot *is* the two-body system
of section II-B: a rigid body pitching about the axle on two wheels.  ``WipParameters.from_lumped``
re-parameterises the simplified model from that body at one configuration, so at that
configuration and any pitch, speeds and controls both models must agree:

* planar: x_ddot and the wheel torque for a given theta_ddot, exactly (to rounding);
* 3-D: the simplified model is planar-symmetric.  It drops the body's lateral COM offset c_y and
  the yz product of inertia about the axle, which couple yaw to x and to pitch.  So its mass
  matrix must equal the full one on (x, theta) exactly and on psi up to ``m c_y^2``, and the
  dropped couplings must be exactly ``-m c_y`` (x, psi) and ``I_yz - m c_y c_z`` (psi, pitch).
  Krang's start pose has c_y = 1.8 cm: its arms are not mirror images, and the description
  itself puts the body COM 0.7 cm to the left at the zero pose.

In closed loop the whole-body controller moves the body joints to realise theta_ddot while it
holds the hands, and the robot's x_ddot then differs from the lumped model's; see
``tests/test_mpc.py`` for what such a mismatch does to the MPC baseline.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from wip_msgs_py.state import FullState
from wip_planner.model import WipModel
from wip_planner.params import WipParameters
from wip_sim_bridge.sim.simulator import SimOptions, Simulator
from wip_wbc.model import FullBodyModel

N_STATES = 20


def _locked_state(
    model: FullBodyModel, rng: np.random.Generator, body: np.ndarray | None
) -> FullState:
    """Body joints at ``body`` (random within 80 % of their range when None) and at rest; random
    pitch, x_dot (psi_dot = 0) and q1_dot."""
    if body is None:
        pm = model.pin_model
        lower, upper = pm.lowerPositionLimit[model._body_q], pm.upperPositionLimit[model._body_q]
        body = rng.uniform(0.8 * lower, 0.8 * upper)
    q = np.concatenate(([rng.uniform(-0.3, 0.3)], body))
    nu = np.zeros(model.nv)
    nu[0] = rng.uniform(-1.0, 1.0)
    nu[model.layout.n_base] = rng.uniform(-0.5, 0.5)
    return FullState(x=0.0, psi=0.0, x0=0.0, y0=0.0, q=q, nu=nu, planar=model.planar)


def test_planar_simplified_model_is_the_full_model_with_body_joints_locked() -> None:
    model = FullBodyModel.load("krang_planar")
    data = model.create_data()
    rng = np.random.default_rng(3)
    for _ in range(N_STATES):
        state = _locked_state(model, rng, None)
        wip = WipModel(WipParameters.from_lumped(model.lumped_body(state))[0], planar=True)
        terms = model.compute(data, state)
        theta_ddot = rng.uniform(-5.0, 5.0)
        # full model: only q1 accelerates, by the amount that gives theta_ddot
        q_ddot = np.zeros(model.n)
        q_ddot[0] = (theta_ddot - terms.theta_jdot_qdot) / terms.theta_jacobian[0]
        x_ddot = float(terms.wheel_acc_map[0] @ q_ddot + terms.wheel_acc_offset[0])
        tau_wheel = -float(terms.Mq[0] @ q_ddot + terms.kappa_h[0])  # Gamma[0] = tau1
        X = np.array([0.0, terms.theta, state.nu[0], float(terms.theta_jacobian @ state.q_dot)])
        u = np.array([theta_ddot])
        expected = np.array([x_ddot, tau_wheel])
        got = np.array([wip.f(X, u)[2], np.sum(wip.wheel_torques(X, u))])
        np.testing.assert_allclose(got, expected, rtol=0.0, atol=1e-12 * np.abs(expected).max())


def _simplified_mass_matrix(wip: WipModel, theta: float) -> np.ndarray:
    """Mass matrix of the 3-D simplified model in (x, psi, theta) (its kinetic energy; the
    terms of ``WipModel``)."""
    s, c = math.sin(theta), math.cos(theta)
    i_psi = wip._i0 + wip._a1 * s * s - wip._ixz * 2.0 * s * c
    ac = wip._a * c
    return np.array([[wip._m_x, 0.0, ac], [0.0, i_psi, 0.0], [ac, 0.0, wip._j_theta]])


def test_3d_simplified_mass_matrix_is_the_locked_full_one_but_for_the_lateral_terms() -> None:
    model = FullBodyModel.load("krang")
    data = model.create_data()
    body = Simulator(SimOptions(robot="krang")).full_state().q[1:]
    rng = np.random.default_rng(4)
    for _ in range(N_STATES):
        state = _locked_state(model, rng, body)
        lumped = model.lumped_body(state)
        wip = WipModel(WipParameters.from_lumped(lumped)[0])
        terms = model.compute(data, state)
        assert terms.theta_jacobian[0] == pytest.approx(1.0, abs=1e-12)  # rigid: theta = q1 + c
        full = terms.M[:3, :3]  # (x, psi, q1)
        simplified = _simplified_mass_matrix(wip, terms.theta)
        m, (_, cy, cz) = lumped.body_mass, lumped.com_in_frame0
        dropped = np.array(
            [
                [0.0, -m * cy, 0.0],
                [-m * cy, m * cy * cy, lumped.inertia_about_com_in_frame0[1, 2] - m * cy * cz],
                [0.0, 0.0, 0.0],
            ]
        )
        dropped[2, 1] = dropped[1, 2]
        np.testing.assert_allclose(full, simplified + dropped, rtol=0.0, atol=1e-9 * full.max())
    print(
        f"krang start pose: c_y = {cy * 100:.2f} cm, -m c_y = {-m * cy:.3f} kg m, "
        f"psi-pitch coupling {dropped[1, 2]:.3f} kg m^2, M_psi_psi {full[1, 1]:.3f} kg m^2"
    )
