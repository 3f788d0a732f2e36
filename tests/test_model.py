"""Full-body model: API, eqs. (2)-(5), finite-difference checks of every Jacobian and drift."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from wip_msgs_py.state import FullState
from wip_wbc.model import FullBodyModel
from wip_wbc.projection import Projection, WipLayout

ROBOTS = ("krang", "krang_planar")


@pytest.fixture(scope="module", params=ROBOTS)
def model(request):
    return FullBodyModel.load(request.param)


def _state(model: FullBodyModel, seed: int) -> FullState:
    rng = np.random.default_rng(seed)
    lower = model.pin_model.lowerPositionLimit[model._body_q]
    upper = model.pin_model.upperPositionLimit[model._body_q]
    q = np.concatenate(([rng.uniform(-0.4, 0.4)], rng.uniform(0.8 * lower, 0.8 * upper)))
    nu = rng.uniform(-1.0, 1.0, model.nv)
    return FullState(
        x=0.3, psi=0.0 if model.planar else 0.7, x0=0.3, y0=0.0, q=q, nu=nu, planar=model.planar
    )


def _with(state: FullState, q: np.ndarray) -> FullState:
    return FullState(
        x=state.x, psi=state.psi, x0=state.x0, y0=state.y0, q=q, nu=state.nu, planar=state.planar
    )


def test_sizes_joint_names_and_wheel_geometry_match_the_description(model):
    n = 17 if model.robot == "krang" else 6
    assert model.n == n and model.nv == n + model.layout.n_base
    assert len(model.body_joint_names) == n - 1
    n_wheels = 1 if model.planar else 2
    assert model.actuated_joint_names[n_wheels:] == model.body_joint_names
    assert model.effort_limits.shape == (n - 1 + n_wheels,)
    assert model.wheel_radius == pytest.approx(0.275)
    if not model.planar:
        assert model.axle_track == pytest.approx(0.715)
        assert model.end_effectors == ("left_hand", "right_hand")


def test_actuation_matrix_is_eq2(model):
    terms = model.compute(model.create_data(), _state(model, 0))
    R, L = model.wheel_radius, model.axle_track
    nb = model.layout.n_base
    n_wheels = 1 if model.planar else 2
    expected = np.zeros((model.nv, n_wheels + model.n - 1))
    expected[0, :n_wheels] = 1.0 / R
    if not model.planar:
        expected[1, :2] = [-L / (2 * R), L / (2 * R)]
    expected[nb, :n_wheels] = -1.0
    expected[nb + 1 :, n_wheels:] = np.eye(model.n - 1)
    np.testing.assert_array_equal(terms.B, expected)


def test_mass_matrix_symmetric_positive(model):
    M = model.compute(model.create_data(), _state(model, 1)).M
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.linalg.eigvalsh(M).min() > 0.0


def test_dynamics_invariant_to_position_and_heading(model):
    data = model.create_data()
    state = _state(model, 2)
    moved = FullState(
        x=state.x + 5.0,
        psi=0.0 if model.planar else state.psi + 1.0,
        x0=state.x0 + 5.0,
        y0=state.y0 - (0.0 if model.planar else 2.0),
        q=state.q,
        nu=state.nu,
        planar=model.planar,
    )
    a, b = model.compute(data, state), model.compute(model.create_data(), moved)
    np.testing.assert_array_equal(a.M, b.M)
    np.testing.assert_array_equal(a.H, b.H)


def test_eq4_reproduces_eq1(model):
    """Solve eq. (1) for nu_dot; eq. (4) and the wheel map reproduce it; tau_from_gamma inverts."""
    data = model.create_data()
    rng = np.random.default_rng(3)
    for seed in range(5):
        state = _state(model, 10 + seed)
        tau = rng.uniform(-0.3, 0.3, model.effort_limits.shape) * model.effort_limits
        nb = model.layout.n_base
        R, L = model.wheel_radius, model.axle_track
        tau1 = -tau[:nb].sum()
        tau0 = 0.0 if model.planar else L / (2 * R) * (tau[1] - tau[0])
        gamma = np.concatenate(([tau1], tau[nb:]))
        terms = model.compute(data, state, tau0)
        nu_dot = np.linalg.solve(terms.M, terms.B @ tau - terms.H)
        rhs = np.concatenate(([-tau1 / R], [] if model.planar else [tau0], gamma))
        np.testing.assert_allclose(terms.B @ tau, rhs, atol=1e-9)  # eq. (3)
        q_ddot = nu_dot[nb:]
        np.testing.assert_allclose(terms.Mq @ q_ddot + terms.kappa_h, gamma, atol=1e-8)
        np.testing.assert_allclose(
            terms.wheel_acc_map @ q_ddot + terms.wheel_acc_offset, nu_dot[:nb], atol=1e-9
        )
        np.testing.assert_allclose(terms.tau_from_gamma(gamma, tau0), tau, atol=1e-9)


def _fd_second(f, q: np.ndarray, qd: np.ndarray, h: float = 1e-4) -> np.ndarray:
    return (f(q + h * qd) - 2.0 * f(q) + f(q - h * qd)) / (h * h)


def _rotation_log(model_terms_fn, q0, q1, name):
    a = model_terms_fn(q0).frames[name].pose_in_frame0[:3, :3]
    b = model_terms_fn(q1).frames[name].pose_in_frame0[:3, :3]
    return pin.log3(b @ a.T)  # world-frame rotation vector from a to b


def test_frame_jacobians_and_drift_match_finite_differences(model):
    data = model.create_data()
    state = _state(model, 4)

    def terms_at(q):
        return model.compute(data, _with(state, q))

    base = terms_at(state.q)
    h = 1e-6
    for name in model.end_effectors:
        frame = base.frames[name]
        J_fd = np.zeros((6, model.n))
        for i in range(model.n):
            dq = np.zeros(model.n)
            dq[i] = h
            plus, minus = terms_at(state.q + dq), terms_at(state.q - dq)
            J_fd[:3, i] = (
                plus.frames[name].pose_in_frame0[:3, 3] - minus.frames[name].pose_in_frame0[:3, 3]
            ) / (2 * h)
            J_fd[3:, i] = _rotation_log(terms_at, state.q - dq, state.q + dq, name) / (2 * h)
        np.testing.assert_allclose(frame.jacobian, J_fd, atol=1e-7)
        # drift: along q(t) = q + t q_dot (q_ddot = 0) the frame-0 position's second derivative
        qd = state.q_dot
        lin_fd = _fd_second(
            lambda q, name=name: terms_at(q).frames[name].pose_in_frame0[:3, 3], state.q, qd
        )
        step = 1e-5
        ang_fd = (
            terms_at(state.q + step * qd).frames[name].jacobian[3:] @ qd
            - terms_at(state.q - step * qd).frames[name].jacobian[3:] @ qd
        ) / (2 * step)
        np.testing.assert_allclose(frame.jdot_qdot[:3], lin_fd, atol=2e-5 * (1 + abs(lin_fd).max()))
        np.testing.assert_allclose(frame.jdot_qdot[3:], ang_fd, atol=1e-6 * (1 + abs(ang_fd).max()))


def test_theta_jacobian_and_drift_match_finite_differences(model):
    data = model.create_data()
    state = _state(model, 5)

    def theta(q):
        return model.compute(data, _with(state, q)).theta

    base = model.compute(data, state)
    assert base.theta == pytest.approx(np.arctan2(base.com_in_frame0[0], base.com_in_frame0[2]))
    h = 1e-6
    grad = np.array(
        [(theta(state.q + h * e) - theta(state.q - h * e)) / (2 * h) for e in np.eye(model.n)]
    )
    np.testing.assert_allclose(base.theta_jacobian, grad, atol=1e-8)
    drift = _fd_second(theta, state.q, state.q_dot)
    assert base.theta_jdot_qdot == pytest.approx(drift, abs=1e-5 * (1 + abs(drift)))


def test_com_angle_matches_computes_theta_and_theta_dot(model):
    data = model.create_data()
    for seed in range(5):
        state = _state(model, 20 + seed)
        terms = model.compute(data, state)
        theta, theta_dot = model.com_angle(model.create_data(), state)
        assert theta == pytest.approx(terms.theta, abs=1e-12)
        assert theta_dot == pytest.approx(
            float(terms.theta_jacobian @ state.q_dot), abs=1e-12 * (1 + abs(theta_dot))
        )


def test_lumped_body_matches_com(model):
    state = _state(model, 6)
    terms = model.compute(model.create_data(), state)
    lumped = model.lumped_body(state)
    total = lumped.body_mass + lumped.n_wheels * lumped.wheel_mass
    # wheels sit on the axle: the body COM scaled by its mass share is the whole-body COM
    np.testing.assert_allclose(
        lumped.com_in_frame0[[0, 2]] * lumped.body_mass / total,
        terms.com_in_frame0[[0, 2]],
        atol=1e-12,
    )
    inertia = lumped.inertia_about_com_in_frame0
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)
    assert np.linalg.eigvalsh(inertia).min() > 0.0
    assert lumped.wheel_spin_inertia > 0.0


def test_attached_payload_moves_mass_and_com():
    """A 2 kg point-like payload 0.1 m along a hand's z: the lumped body gains exactly its mass,
    and its COM moves to the mass-weighted mean with the payload's position in frame 0."""
    model = FullBodyModel.load("krang")  # a fresh model: attach_payload changes it
    state = _state(model, 7)
    before = model.lumped_body(state)
    hand = model.compute(model.create_data(), state).frames["left_hand"].pose_in_frame0
    com_in_hand, mass = np.array([0.0, 0.0, 0.1]), 2.0
    model.attach_payload("left_hand", mass, com_in_hand, 1e-4 * np.eye(3))
    after = model.lumped_body(state)
    assert after.body_mass == pytest.approx(before.body_mass + mass, abs=1e-12)
    payload_in_frame0 = hand[:3, :3] @ com_in_hand + hand[:3, 3]
    expected = (before.body_mass * before.com_in_frame0 + mass * payload_in_frame0) / (
        before.body_mass + mass
    )
    np.testing.assert_allclose(after.com_in_frame0, expected, atol=1e-12)
    with pytest.raises(ValueError):
        model.attach_payload("no_such_frame", 1.0, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError):
        model.attach_payload("left_hand", float("nan"), np.zeros(3), np.eye(3))


def test_wrong_state_rejected(model):
    nb = model.layout.n_base
    bad = FullState(x=0, psi=0, x0=0, y0=0, q=np.zeros(3), nu=np.zeros(3 + nb), planar=model.planar)
    with pytest.raises(ValueError):
        model.compute(model.create_data(), bad)


def test_projection_on_a_two_body_wip_matches_the_textbook_model():
    """The same projection routine on a wheel + pendulum tree (the simplified model's tree)."""
    m_w, I_w, m_b, I_b, R, ell, g = 2.0, 0.05, 20.0, 1.5, 0.3, 0.6, 9.81
    tree = pin.Model()
    root = pin.JointModelComposite(pin.JointModelPX())
    root.addJoint(pin.JointModelRY())
    base = tree.addJoint(0, root, pin.SE3.Identity(), "root")
    tree.appendBodyToJoint(
        base, pin.Inertia(m_b, np.array([0, 0, ell]), np.eye(3) * I_b), pin.SE3.Identity()
    )
    wheel = tree.addJoint(base, pin.JointModelRY(), pin.SE3.Identity(), "wheel")
    tree.appendBodyToJoint(
        wheel, pin.Inertia(m_w, np.zeros(3), np.eye(3) * I_w), pin.SE3.Identity()
    )
    layout = WipLayout(
        nv_full=3,
        x0_index=0,
        y0_index=None,
        psi_index=None,
        pitch_index=1,
        wheel_indices=(2,),
        wheel_lateral_offsets=(0.0,),
        body_indices=(),
        wheel_radius=R,
    )
    projection = Projection(layout)
    data = tree.createData()
    theta, x_dot, theta_dot = 0.3, 0.4, -0.7
    nu = np.array([x_dot, theta_dot])
    q = np.array([0.0, theta, 0.0])
    M_full = pin.crba(tree, data, q)
    M_full = np.triu(M_full) + np.triu(M_full, 1).T
    h_full = pin.nonLinearEffects(tree, data, q, projection.S @ nu)
    block = projection.project(M_full, h_full, projection.s_dot_nu(nu, np.zeros(3)))
    M, H = block[:, :-1], block[:, -1]
    # textbook WIP (x, theta) with the wheel torque on the wheel relative to the body
    m_x = m_b + m_w + I_w / R**2
    M_ref = np.array(
        [
            [m_x, m_b * ell * np.cos(theta)],
            [m_b * ell * np.cos(theta), I_b + m_b * ell**2],
        ]
    )
    H_ref = np.array([-m_b * ell * np.sin(theta) * theta_dot**2, -m_b * g * ell * np.sin(theta)])
    np.testing.assert_allclose(M, M_ref, atol=1e-12)
    np.testing.assert_allclose(H, H_ref, atol=1e-12)
    np.testing.assert_allclose(projection.B, [[1 / R], [-1.0]])


def test_end_effectors_come_from_the_description(tmp_path):
    """The end effectors are the description's massless links on fixed joints: a tool frame
    added to a description (here under another robot name) is one, with no code change; the
    data evaluates the frames it is created for, in their order."""
    from wip_msgs_py.paths import config_path

    urdf = config_path("robots", "krang.urdf").read_text()
    tool = (
        '  <link name="tool" />\n  <joint name="tool_joint" type="fixed">\n'
        '    <parent link="L6" />\n    <child link="tool" />\n'
        '    <origin xyz="0 0 0.1" rpy="0 0 0" />\n  </joint>\n'
    )
    path = tmp_path / "krang_with_tool.urdf"
    path.write_text(urdf.replace("</robot>", tool + "</robot>"))
    model = FullBodyModel("krang_with_tool", str(path))
    assert model.end_effectors == ("left_hand", "right_hand", "tool")
    state = _state(model, 3)
    assert list(model.compute(model.create_data(), state).frames) == list(model.end_effectors)
    terms = model.compute(model.create_data(("tool", "L6")), state)
    assert list(terms.frames) == ["tool", "L6"]
    assert terms.jacobian_stack.shape == (13, model.n)
    np.testing.assert_array_equal(terms.jacobian_stack[-1], terms.theta_jacobian)
    np.testing.assert_array_equal(terms.jacobian_stack[6:12], terms.frames["L6"].jacobian)
    with pytest.raises(ValueError):
        model.create_data(("no_such_frame",))
    with pytest.raises(ValueError):
        FullBodyModel.load("krang_with_tool")  # not a description of config/robots
