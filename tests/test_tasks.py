"""Task errors, Jacobians and J_dot q_dot against finite differences (eqs. 7-8, 12-14)."""

import numpy as np
import pytest
from pinocchio import exp3, log3
from wip_wbc.synthetic import SyntheticModel
from wip_wbc.tasks import ComAngleTask, FrameOrientationTask, FramePositionTask, TaskStack
from wip_wbc.tasks.frame_orientation import inverse_left_jacobian, inverse_left_jacobian_dot

H = 1e-6


@pytest.fixture(scope="module")
def model():
    return SyntheticModel()


def _tasks(model, terms0):
    T = terms0.frames["left_hand"].pose_in_frame0
    R_target = exp3(np.array([0.3, -0.2, 0.5])) @ T[:3, :3]
    bal = ComAngleTask("balance", 10.0, 2.0)
    bal.set_reference(0.05, 0.1, -0.2)
    return [
        bal,
        FramePositionTask("lp", "left_hand", T[:3, 3] + [0.05, -0.02, 0.1], 10.0, 2.0),
        FrameOrientationTask("lo", "left_hand", R_target, 10.0, 2.0),
        FrameOrientationTask("ro_planar", "right_hand", np.eye(3), 10.0, 2.0, axes=(1,)),
        FramePositionTask("rp_xz", "right_hand", np.zeros(3), 10.0, 2.0, axes=(0, 2)),
    ]


def test_log_exp_and_inverse_left_jacobian():
    """Pinocchio's log3/exp3 and the orientation task's J_l^-1 and its derivative against finite
    differences, at random angles and at the small ones a held hand has (0: targets latched at
    the current pose)."""
    rng = np.random.default_rng(1)
    angles = [*rng.uniform(0.0, 3.0, 20), 0.0, 1e-4, 1e-3]
    for angle in angles:
        axis = rng.normal(size=3)
        phi = axis / np.linalg.norm(axis) * angle
        np.testing.assert_allclose(log3(exp3(phi)), phi, atol=1e-9)
        # d/dt log(exp(phi(t))) along a rotation with angular velocity w (left): R_dot = [w] R
        w = rng.normal(size=3)
        R = exp3(phi)
        fd = (log3(exp3(H * w) @ R) - log3(exp3(-H * w) @ R)) / (2 * H)
        np.testing.assert_allclose(inverse_left_jacobian(phi) @ w, fd, atol=1e-6)
        phi_dot = rng.normal(size=3)
        fd_dot = (
            inverse_left_jacobian(phi + H * phi_dot) - inverse_left_jacobian(phi - H * phi_dot)
        ) / (2 * H)
        np.testing.assert_allclose(inverse_left_jacobian_dot(phi, phi_dot), fd_dot, atol=1e-6)
    # small-angle branch
    phi = np.array([1e-5, -2e-5, 3e-6])
    np.testing.assert_allclose(log3(exp3(phi)), phi, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_task_jacobians_match_finite_differences(model, seed):
    rng = np.random.default_rng(seed)
    data = model.create_data()
    q = model.q_stance + rng.uniform(-0.3, 0.3, model.n)
    v = rng.normal(size=model.n)
    terms = model.compute(data, model.state(q, v))
    for task in _tasks(model, terms):
        tt = task.evaluate(model.compute(data, model.state(q, v)), v)
        assert tt.jacobian.shape == (task.dim, model.n) and tt.relative_degree == 2
        # J: e(q + h dq) - e(q - h dq) / 2h = J dq, column by column
        J_fd = np.zeros_like(tt.jacobian)
        for i in range(model.n):
            dq = np.zeros(model.n)
            dq[i] = H
            ep = task.compute_error(model.compute(data, model.state(q + dq, v)))
            em = task.compute_error(model.compute(data, model.state(q - dq, v)))
            J_fd[:, i] = (ep - em) / (2 * H)
        np.testing.assert_allclose(tt.jacobian, J_fd, atol=1e-6, err_msg=task.name)
        # e_dot = J v - z_dot^d
        np.testing.assert_allclose(tt.error_dot, J_fd @ v - task.reference_velocity(), atol=1e-6)
        # J_dot q_dot: d/dt (J(q) v) along q(t) = q + t v with q_ddot = 0
        tp = task.evaluate(model.compute(data, model.state(q + H * v, v)), v)
        tm = task.evaluate(model.compute(data, model.state(q - H * v, v)), v)
        fd = (tp.jacobian @ v - tm.jacobian @ v) / (2 * H)
        np.testing.assert_allclose(tt.jdot_qdot, fd, atol=1e-5, err_msg=task.name)
        # eq. (16)
        np.testing.assert_allclose(
            tt.desired_acc, tt.ref_acc - task.kp * tt.error - task.kd * tt.error_dot
        )


def test_stack_composes_j_aug(model):
    data = model.create_data()
    v = np.linspace(-1, 1, model.n)
    terms = model.compute(data, model.state(model.q_stance, v))
    tasks = _tasks(model, terms)
    stack = TaskStack(tasks)
    st = stack.evaluate(terms, v)
    assert st.dim == sum(t.dim for t in tasks) == 1 + 3 + 3 + 1 + 2
    for tt, sl in zip(st.tasks, st.slices, strict=True):
        np.testing.assert_array_equal(st.J_aug[sl], tt.jacobian)
        np.testing.assert_array_equal(st.jdot_qdot_aug[sl], tt.jdot_qdot)
    with pytest.raises(ValueError):
        TaskStack([tasks[0], tasks[0]])


def test_bad_targets_rejected(model):
    task = FramePositionTask("p", "left_hand", np.zeros(3), 1.0, 1.0)
    with pytest.raises(ValueError):
        task.set_target([0.0, np.nan, 0.0])
    with pytest.raises(ValueError):
        FrameOrientationTask("o", "left_hand", 2 * np.eye(3), 1.0, 1.0)
    with pytest.raises(ValueError):
        FramePositionTask("p", "left_hand", np.zeros(3), 1.0, 1.0, axes=(0, 3))
    bal = ComAngleTask("b", 1.0, 1.0)
    with pytest.raises(ValueError):
        bal.set_reference(0.0, np.inf, 0.0)


@pytest.mark.parametrize("robot", ["krang", "krang_planar"])
def test_task_jacobians_on_full_body_model(robot):
    """Same finite-difference checks on the project's Krang models (tasks built by the
    controllers' stack builder: balance, each hand's position and orientation)."""
    from wip_msgs_py.state import FullState
    from wip_sim_bridge.sim.simulator import SimOptions, Simulator
    from wip_wbc.config import WbcConfig
    from wip_wbc.controllers import build_task_stack
    from wip_wbc.model import FullBodyModel

    model = FullBodyModel.load(robot)
    data = model.create_data()
    s0 = Simulator(SimOptions(robot=robot)).full_state()
    rng = np.random.default_rng(4)
    q = s0.q + rng.uniform(-0.1, 0.1, model.n)
    v = rng.normal(size=model.n) * 0.5
    nb = 1 if model.planar else 2

    def state(qq):
        return FullState(0.0, 0.0, 0.0, 0.0, qq, np.concatenate((np.zeros(nb), v)), model.planar)

    stack = build_task_stack(model, WbcConfig())
    terms = model.compute(data, state(q))
    for ee in model.end_effectors:
        T = terms.frames[ee].pose_in_frame0.copy()
        for t in stack:
            if getattr(t, "frame", None) == ee and hasattr(t, "target_rotation"):
                t.set_target(exp3(np.array([0.2, -0.1, 0.3])) @ T[:3, :3])
            elif getattr(t, "frame", None) == ee:
                t.set_target(T[:3, 3] + 0.05)
    stack["balance"].set_reference(0.02, 0.1, 0.0)
    for task in stack:
        tt = task.evaluate(model.compute(data, state(q)), v)
        J_fd = np.zeros_like(tt.jacobian)
        for i in range(model.n):
            dq = np.zeros(model.n)
            dq[i] = H
            ep = task.compute_error(model.compute(data, state(q + dq)))
            em = task.compute_error(model.compute(data, state(q - dq)))
            J_fd[:, i] = (ep - em) / (2 * H)
        np.testing.assert_allclose(tt.jacobian, J_fd, atol=2e-6, err_msg=task.name)
        tp = task.evaluate(model.compute(data, state(q + H * v)), v)
        tm = task.evaluate(model.compute(data, state(q - H * v)), v)
        fd = (tp.jacobian @ v - tm.jacobian @ v) / (2 * H)
        np.testing.assert_allclose(tt.jdot_qdot, fd, atol=1e-5, err_msg=task.name)


def test_controller_evaluates_the_frames_its_stack_declares():
    """A stack declares the frames its tasks read; the controller's model data evaluates those
    (here a frame that is no end effector, the left forearm link L5), latches their targets at
    the first tick and sets and reads a frame's target through the tasks on it."""
    from wip_msgs_py.state import FullState
    from wip_sim_bridge.sim.simulator import SimOptions, Simulator
    from wip_wbc.config import WbcConfig
    from wip_wbc.controllers import Observation, PseudoInverseController, WbcStatus
    from wip_wbc.model import FullBodyModel

    model = FullBodyModel.load("krang")
    stack = TaskStack(
        [
            ComAngleTask("balance", 100.0, 20.0),
            FramePositionTask("elbow_position", "L5", np.zeros(3), 100.0, 20.0),
            FrameOrientationTask("elbow_orientation", "L5", np.eye(3), 100.0, 20.0),
        ]
    )
    assert stack.frames == ("L5",)
    assert [t.name for t in stack.frame_tasks("L5")] == ["elbow_position", "elbow_orientation"]
    controller = PseudoInverseController(model, WbcConfig(controller="pseudo_inverse"), stack)
    s = Simulator(SimOptions(robot="krang")).full_state()
    state = FullState(s.x, s.psi, s.x0, s.y0, s.q, np.zeros_like(s.nu), s.planar)
    out = controller.step(Observation(state), 0.002)
    assert out.status is WbcStatus.OK, out.message
    pose = model.compute(model.create_data(("L5",)), state).frames["L5"].pose_in_frame0
    np.testing.assert_allclose(controller.hand_target("L5"), pose, atol=1e-15)
    np.testing.assert_allclose(out.task_errors["elbow_position"], 0.0, atol=1e-15)
    target = pose.copy()
    target[:3, 3] += [0.05, 0.0, -0.02]
    controller.set_hand_target("L5", target)
    np.testing.assert_array_equal(controller.hand_target("L5"), target)
    out = controller.step(Observation(state), 0.002)
    assert out.task_errors["elbow_position"] == pytest.approx(np.hypot(0.05, 0.02), rel=1e-12)
