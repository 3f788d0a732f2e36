"""Simulator core: determinism, effort clamping, sensors against ground truth, scenario objects."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from wip_msgs_py.state import FullState
from wip_sim_bridge.sim.faults import SimulationDivergedError
from wip_sim_bridge.sim.scene import WHEEL_JOINTS, build_model, heading_and_pitch
from wip_sim_bridge.sim.simulator import SimOptions, Simulator
from wip_wbc.model import FullBodyModel

ROBOTS = ("krang", "krang_planar")


@pytest.fixture(scope="module", params=ROBOTS)
def sim(request):
    return Simulator(SimOptions(robot=request.param))


def _run(sim: Simulator, n_periods: int = 40) -> bytes:
    sim.reset()
    rng = np.random.default_rng(11)
    sim.apply_external_force("base_link", np.array([30.0, 5.0, 0.0]), 0.05)
    for _ in range(n_periods):
        sim.apply_effort(rng.uniform(-0.2, 0.2, sim.effort_limits.shape) * sim.effort_limits)
        sim.step(5)
    r = sim.read_sensors()
    return b"".join(
        a.tobytes()
        for a in (sim.data.qpos, sim.data.qvel, r.imu_linear_acceleration, r.imu_angular_velocity)
    )


def test_bit_for_bit_deterministic(sim):
    first = _run(sim)
    again = _run(sim)  # after reset, same object
    other = _run(Simulator(sim.options))  # fresh object
    assert first == again == other


def test_names_limits_match_model(sim):
    model = FullBodyModel.load(sim.options.robot)
    assert sim.actuated_joint_names == model.actuated_joint_names
    assert (
        sim.actuated_joint_names[: len(WHEEL_JOINTS[sim.options.robot])]
        == (WHEEL_JOINTS[sim.options.robot])
    )
    np.testing.assert_array_equal(sim.effort_limits, model.effort_limits)
    assert sim.read_sensors().joint_names == sim.actuated_joint_names
    assert "<robot" in sim.urdf_text


def test_effort_clamping_is_counted(sim):
    sim.reset()
    limits = sim.effort_limits
    effort = np.zeros_like(limits)
    effort[0] = 2.0 * limits[0]
    effort[-1] = -3.0 * limits[-1]
    effort[1] = limits[1]  # exactly at the limit: not clamped
    assert sim.apply_effort(effort) == 2
    assert sim.apply_effort(effort) == 2
    assert sim.clamp_count == 4
    applied = sim.read_sensors().joint_efforts
    assert applied[0] == limits[0] and applied[-1] == -limits[-1] and applied[1] == limits[1]
    np.testing.assert_array_equal(sim.data.ctrl, applied)
    assert sim.apply_effort(np.zeros_like(limits)) == 0 and sim.clamp_count == 4
    with pytest.raises(ValueError):
        sim.apply_effort(np.zeros(limits.shape[0] + 1))
    bad = np.zeros_like(limits)
    bad[2] = np.nan
    with pytest.raises(ValueError):
        sim.apply_effort(bad)
    assert sim.clamp_count == 4
    sim.reset()
    assert sim.clamp_count == 0 and sim.time_s == 0.0
    assert not sim.read_sensors().joint_efforts.any()


def test_apply_effort_checks_every_entry(sim):
    """Finite efforts are applied (clamped) however large, even when their sum overflows; one
    NaN or Inf among them is rejected (also +Inf with -Inf, whose sum is not Inf)."""
    sim.reset()
    limits = sim.effort_limits
    huge = np.full_like(limits, 1e308)
    huge[1] = -1e308
    assert sim.apply_effort(huge) == limits.shape[0]
    expected = limits.copy()
    expected[1] = -limits[1]
    np.testing.assert_array_equal(sim.read_sensors().joint_efforts, expected)
    for bad_values in ([np.inf], [-np.inf], [np.nan], [np.inf, -np.inf]):
        bad = np.zeros_like(limits)
        bad[: len(bad_values)] = bad_values
        with pytest.raises(ValueError, match="non-finite"):
            sim.apply_effort(bad)
    np.testing.assert_array_equal(sim.data.ctrl, expected)  # nothing applied
    sim.reset()


def test_read_sensors_copies_the_current_state(sim):
    """Readings hold the current MuJoCo state (joints by address, IMU sensors by name) in arrays
    of their own: stepping, or writing into one reading, changes no other."""
    sim.reset()
    m, d = sim.model, sim.data
    sim.apply_effort(0.1 * sim.effort_limits)
    sim.step(5)
    first = sim.read_sensors()
    ids = [m.joint(n).id for n in sim.actuated_joint_names]
    base = m.body("base_link").id

    def sensor(name: str) -> np.ndarray:
        s = m.sensor(name)
        return d.sensordata[s.adr[0] : s.adr[0] + s.dim[0]]

    np.testing.assert_array_equal(first.joint_positions, d.qpos[m.jnt_qposadr[ids]])
    np.testing.assert_array_equal(first.joint_velocities, d.qvel[m.jnt_dofadr[ids]])
    np.testing.assert_array_equal(first.joint_efforts, d.ctrl)
    np.testing.assert_array_equal(first.imu_orientation_wxyz, sensor("imu_quat"))
    np.testing.assert_array_equal(first.imu_angular_velocity, sensor("imu_gyro"))
    np.testing.assert_array_equal(first.imu_linear_acceleration, sensor("imu_accel"))
    np.testing.assert_array_equal(first.odom_position, d.xpos[base])
    np.testing.assert_array_equal(first.odom_orientation_wxyz, d.xquat[base])
    fields = [f for f in vars(first) if f not in ("time_s", "joint_names")]
    kept = {f: getattr(first, f).copy() for f in fields}
    sim.step(5)
    second = sim.read_sensors()
    for f in fields:
        np.testing.assert_array_equal(getattr(first, f), kept[f])
        getattr(first, f)[:] = np.nan
    again = sim.read_sensors()
    for f in fields:
        np.testing.assert_array_equal(getattr(again, f), getattr(second, f))
        assert np.isfinite(getattr(again, f)).all()
    assert np.isfinite(d.qpos).all() and np.isfinite(d.ctrl).all()
    sim.reset()


def test_default_pose_is_balanced(sim):
    sim.reset()
    model = FullBodyModel.load(sim.options.robot)
    theta = model.compute(model.create_data(), sim.full_state()).theta
    assert abs(theta) < 1e-9
    assert sim.full_state().x == 0.0 and not sim.fallen(1.0)


def test_imu_and_odometry_agree_with_ground_truth(sim):
    sim.reset()
    sim.apply_effort(0.1 * sim.effort_limits)
    sim.step(20)
    before = sim.read_sensors()
    rot = sim.data.xmat[sim.model.body("base_link").id].reshape(3, 3).copy()
    v_before = rot @ before.odom_linear_velocity
    sim.step(1)
    after = sim.read_sensors()
    v_after = sim.data.xmat[sim.model.body("base_link").id].reshape(3, 3) @ (
        after.odom_linear_velocity
    )
    assert after.time_s == pytest.approx(before.time_s + sim.options.physics_dt)
    np.testing.assert_allclose(after.imu_orientation_wxyz, after.odom_orientation_wxyz, atol=1e-12)
    np.testing.assert_allclose(after.imu_angular_velocity, after.odom_angular_velocity, atol=1e-12)
    # specific force: base-origin acceleration minus gravity, in the base frame (1-step FD)
    accel_world = (v_after - v_before) / sim.options.physics_dt
    expected = rot.T @ (accel_world - sim.model.opt.gravity)
    np.testing.assert_allclose(before.imu_linear_acceleration, expected, atol=0.05 * 9.81)
    # odometry: base_link origin at axle height (minus the static wheel sink)
    assert after.odom_position[2] == pytest.approx(sim.wheel_radius, abs=1e-4)
    state = sim.full_state()
    assert state.q[0] == pytest.approx(sim.base_pitch())
    np.testing.assert_allclose(
        state.q[1:], after.joint_positions[len(WHEEL_JOINTS[sim.options.robot]) :]
    )


def test_full_state_round_trip(sim):
    model = FullBodyModel.load(sim.options.robot)
    rng = np.random.default_rng(5)
    q = np.concatenate(([0.1], 0.2 * rng.standard_normal(model.n - 1)))
    nu = rng.uniform(-0.5, 0.5, model.nv)
    planar = model.planar
    state = FullState(
        x=1.5,
        psi=0.0 if planar else 0.8,
        x0=1.5,
        y0=0.0 if planar else -0.4,
        q=q,
        nu=nu,
        planar=planar,
    )
    sim.set_full_state(state)
    back = sim.full_state()
    assert back.x == pytest.approx(state.x, abs=1e-12)
    assert back.psi == pytest.approx(state.psi, abs=1e-12)
    np.testing.assert_allclose([back.x0, back.y0], [state.x0, state.y0], atol=1e-12)
    np.testing.assert_allclose(back.q, state.q, atol=1e-12)
    np.testing.assert_allclose(back.nu, state.nu, atol=1e-12)


def test_push_lasts_its_duration(sim):
    sim.reset()
    base = sim.model.body("base_link").id
    sim.apply_external_force("base_link", np.array([100.0, 0.0, 0.0]), 0.01)
    sim.step(3)
    assert sim.data.xfrc_applied[base, 0] == 100.0
    sim.step(7)  # 10 steps = 0.01 s: the push is over
    assert not sim.data.xfrc_applied.any()
    sim.reset()
    sim.apply_external_force("base_link", np.array([100.0, 0.0, 0.0]), 0.01)
    sim.step(25)  # one call spanning the push's end
    assert not sim.data.xfrc_applied.any() and sim.time_s == pytest.approx(0.025)
    with pytest.raises(ValueError):
        sim.apply_external_force("base_link", np.array([np.inf, 0, 0]), 0.1)


def test_fallen_detects_large_pitch(sim):
    model = FullBodyModel.load(sim.options.robot)
    sim.reset()
    state = sim.full_state()
    q = state.q.copy()
    q[0] = 1.2
    sim.set_full_state(
        FullState(x=0, psi=0, x0=0, y0=0, q=q, nu=np.zeros(model.nv), planar=model.planar)
    )
    assert sim.base_pitch() == pytest.approx(1.2)
    assert sim.fallen(1.0) and not sim.fallen(1.3)


def test_tray_level_and_cup_rests_on_it():
    sim = Simulator(SimOptions(robot="krang", cup=True))
    m, d = sim.model, sim.data
    tray_z_axis = d.xmat[m.body("tray").id].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(tray_z_axis, [0.0, 0.0, 1.0], atol=1e-9)
    tray_geom, cup_geom = m.geom("tray").id, m.geom("cup").id
    pairs = {tuple(sorted(c.geom)) for c in d.contact[: d.ncon]}
    assert tuple(sorted((tray_geom, cup_geom))) in pairs
    cup_height = d.xpos[m.body("cup").id][2] - d.site_xpos[m.site("tray_top").id][2]
    assert cup_height == pytest.approx(m.geom_size[cup_geom, 1], abs=2e-3)
    # the tray is the cup's only contact: it does not start inside the gripper
    cup_pairs = {p for p in pairs if cup_geom in p}
    assert cup_pairs == {tuple(sorted((tray_geom, cup_geom)))}, [
        m.geom(g).name for p in cup_pairs for g in p
    ]


def test_scene_contents():
    model = build_model("krang", physics_dt=0.002)
    assert model.opt.timestep == 0.002
    assert model.joint("root").type == mujoco.mjtJoint.mjJNT_FREE
    assert model.nu == 18 and model.actuator("JWaist").ctrlrange[1] == 600.0
    for name in ("imu_quat", "imu_gyro", "imu_accel"):
        assert model.sensor(name).dim[0] in (3, 4)
    assert not model.dof_damping.any() and not model.dof_frictionloss.any()
    planar = build_model("krang_planar")
    assert [planar.joint(i).name for i in range(3)] == ["root_x", "root_z", "root_pitch"]
    with pytest.raises(ValueError):
        build_model("nao")


def test_wheels_roll_without_slip(sim):
    """Driven and turning for 0.1 s: wheel odometry matches the base motion (no slip)."""
    sim.reset()
    n_wheels = len(WHEEL_JOINTS[sim.options.robot])
    effort = np.zeros_like(sim.effort_limits)
    effort[:n_wheels] = -0.3 * sim.effort_limits[:n_wheels]
    effort[n_wheels - 1] *= 0.5  # 3-D: turn as well
    sim.apply_effort(effort)
    R, track = sim.wheel_radius, FullBodyModel.load(sim.options.robot).axle_track
    worst = 0.0
    for _ in range(100):
        sim.step()
        state, wheels = sim.full_state(), sim.read_sensors().joint_velocities[:n_wheels]
        worst = max(worst, abs(R * (wheels.mean() + state.q_dot[0]) - state.x_dot))
        if n_wheels == 2:
            worst = max(worst, abs(R * (wheels[1] - wheels[0]) / track - state.psi_dot) * track / 2)
    assert state.x_dot < -0.1  # it really moves
    assert worst < 1e-4  # [m/s]


def test_sensors_fresh_after_reset_and_steps(sim):
    sim.reset()
    at_rest = sim.read_sensors()
    np.testing.assert_allclose(at_rest.imu_orientation_wxyz, at_rest.odom_orientation_wxyz)
    assert np.linalg.norm(at_rest.imu_linear_acceleration) > 1.0  # gravity is sensed
    sim.step(3)
    np.testing.assert_allclose(
        sim.read_sensors().imu_orientation_wxyz, sim.read_sensors().odom_orientation_wxyz
    )


def test_base_kinematics_follow_every_new_state(sim):
    """The base pose and velocity behind ``full_state``, ``read_sensors``, ``base_pitch`` and
    ``fallen`` (evaluated once per state) are those of a fresh ``mj_forward`` of the current
    ``qpos, qvel``, after a reset, steps and ``set_full_state``."""
    model = FullBodyModel.load(sim.options.robot)
    base = sim.model.body("base_link").id
    velocity = np.zeros(6)

    def check() -> None:
        d = mujoco.MjData(sim.model)
        d.qpos[:], d.qvel[:] = sim.data.qpos, sim.data.qvel
        mujoco.mj_forward(sim.model, d)
        psi, pitch, _ = heading_and_pitch(d.xmat[base].reshape(3, 3))
        mujoco.mj_objectVelocity(sim.model, d, mujoco.mjtObj.mjOBJ_XBODY, base, velocity, 1)
        readings = sim.read_sensors()
        assert sim.base_pitch() == pitch
        assert sim.fallen(abs(pitch) - 1e-9) and not sim.fallen(abs(pitch) + 1e-9)
        if not model.planar:
            state = sim.full_state()
            assert (state.psi, state.q[0]) == (psi, pitch)
        np.testing.assert_array_equal(readings.odom_position, d.xpos[base])
        np.testing.assert_array_equal(readings.odom_linear_velocity, velocity[3:])
        np.testing.assert_array_equal(readings.odom_angular_velocity, velocity[:3])

    sim.reset()
    check()
    sim.apply_effort(0.2 * sim.effort_limits)
    for _ in range(3):
        sim.step(7)
        check()
    q = sim.full_state().q.copy()
    q[0] = 0.4
    psi = 0.0 if model.planar else 0.3
    nu = np.full(model.nv, 0.1)
    sim.set_full_state(FullState(x=0.1, psi=psi, x0=0, y0=0, q=q, nu=nu, planar=model.planar))
    check()
    sim.reset()
    check()


def _moved_away(sim: Simulator) -> FullState:
    """The robot 3 m ahead and 1 m to the side of the start (3-D; planar 3 m), rolling: a pose
    that a reset to the start would visibly teleport it from."""
    sim.reset()
    s = sim.full_state()
    nu = s.nu.copy()
    nu[0] = 0.5
    planar = sim.options.robot == "krang_planar"
    moved = FullState(3.0, s.psi, 3.0, 0.0 if planar else 1.0, s.q, nu, planar)
    sim.set_full_state(moved)
    sim.step(10)
    return sim.full_state()


def test_divergence_stops_at_the_last_good_state_instead_of_teleporting(sim):
    """A 1e8 N push makes MuJoCo flag "Nan, Inf or huge value in QACC".  Its own reaction, a
    reset to the model's reference pose, would teleport the robot 3 m back and step on; the
    simulator instead raises, stays at the last good state, names the warning, joint and time,
    and refuses to step until reset."""
    before = _moved_away(sim)
    t_before = sim.time_s
    odom_before = sim.read_sensors().odom_position.copy()
    sim.apply_external_force("base_link", np.array([1e8, 0.0, 0.0]), 0.01)
    with pytest.raises(SimulationDivergedError, match="mjWARN_BADQACC") as info:
        sim.step(10)
    div = info.value.divergence
    assert sim.divergence is div
    assert div.warning == "mjWARN_BADQACC" and "Nan, Inf or huge value in QACC" in div.text
    # the physics step MuJoCo flagged, within the call; the state kept is the call's start
    assert t_before <= div.time_s < t_before + 0.01 and div.kept_time_s == t_before
    assert div.joint in {sim.model.joint(j).name for j in range(sim.model.njnt)}
    # the last good state, bit for bit: no teleport to the start, nothing non-finite
    assert sim.time_s == t_before
    np.testing.assert_array_equal(sim.read_sensors().odom_position, odom_before)
    after = sim.full_state()
    assert after.x0 == before.x0 and after.y0 == before.y0 and after.x0 > 2.9
    np.testing.assert_array_equal(after.nu, before.nu)
    with pytest.raises(SimulationDivergedError):
        sim.step(1)  # no stepping on from a diverged simulation
    assert sim.time_s == t_before
    sim.reset()
    assert sim.divergence is None
    sim.step(10)
    assert sim.time_s == pytest.approx(0.01)


def test_absurd_state_diverges_on_its_joint(sim):
    """A body joint spun at 1e11 rad/s (beyond MuJoCo's 1e10 bound): a bad qvel on that joint."""
    s = _moved_away(sim)
    nu = s.nu.copy()
    nu[-1] = 1e11
    sim.set_full_state(FullState(s.x, s.psi, s.x0, s.y0, s.q, nu, s.planar))
    with pytest.raises(SimulationDivergedError) as info:
        sim.step(5)
    div = info.value.divergence
    assert div.warning == "mjWARN_BADQVEL"
    assert div.joint == sim.actuated_joint_names[-1]
    assert div.dof == sim.model.joint(div.joint).dofadr[0]
    assert sim.full_state().nu[-1] == 1e11  # the state the call began with


def test_balance_model_matches_the_full_models_lumped_body(sim):
    """The fallback's two-body WIP from MuJoCo equals Pinocchio's lumped body of section II-B
    (the high level's simplified model) at the default pose and at a bent one: mass, COM
    distance and angle (eq. 5), pitch inertia about the axle, the wheels."""
    from wip_planner.params import WipParameters

    model = FullBodyModel.load(sim.options.robot)
    rng = np.random.default_rng(3)
    for bend in (0.0, 0.3):
        sim.reset()
        s = sim.full_state()
        q = s.q.copy()
        q[1:] += bend * rng.uniform(-1.0, 1.0, q.size - 1)
        sim.set_full_state(FullState(s.x, s.psi, s.x0, s.y0, q, s.nu, s.planar))
        state = sim.full_state()
        bm = sim.balance_model()
        params, theta = WipParameters.from_lumped(model.lumped_body(state))
        assert bm.body_mass_kg == pytest.approx(params.body_mass_kg, rel=1e-9)
        assert bm.com_distance_m == pytest.approx(params.com_distance_m, rel=1e-9)
        assert state.q[0] + bm.com_offset_rad == pytest.approx(theta, abs=1e-9)
        pitch_inertia = params.body_mass_kg * params.com_distance_m**2 + (
            params.body_inertia_pitch_kgm2
        )
        assert bm.pitch_inertia_kgm2 == pytest.approx(pitch_inertia, rel=1e-6)
        assert bm.wheel_mass_kg == pytest.approx(2 * params.wheel_mass_kg, rel=1e-9)
        assert bm.wheel_inertia_kgm2 == pytest.approx(2 * params.wheel_inertia_axial_kgm2, rel=1e-9)
        assert bm.wheel_radius_m == sim.wheel_radius
        assert bm.joint_inertia_kgm2.shape == (len(sim.actuated_joint_names) - sim.n_wheels,)
        assert np.all(bm.joint_inertia_kgm2 > 0.0)
