"""Full model (eqs. 1-3, Pinocchio) against the MuJoCo simulation of the same URDF.

Tolerances:

* accelerations: MuJoCo's wheel contact is a soft constraint with impedance d = 0.99
  (``scene.ContactParams``), so the no-slip and no-penetration accelerations are met only up to
  the regularisation ``(1 - d) / d`` of about 1 % of the constraint-space acceleration the
  contact has to cancel.  We require ``max |nu_dot_mj - nu_dot_model| <= 1e-2 (1 + max
  |nu_dot_model|)``; measured worst case over the 50 states is about 2e-3 (see report).
* energy: the Pinocchio model integrated with RK4 at 1 ms must conserve energy to 1e-6 J over
  0.3 s (measured 1e-9 .. 5e-7 J).  MuJoCo is run with its RK4 integrator so that what is
  measured is the contact model (rolling without slip does no work; soft-contact damping and
  slip would): drift below 2e-3 of the kinetic energy gained in the fall (measured ~5e-5).
  The simulator's default semi-implicit Euler at 1 ms drifts more (about 1 % on Krang, printed
  for the record).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from wip_msgs_py.state import FullState
from wip_sim_bridge.sim.simulator import SimOptions, Simulator
from wip_wbc.model import FullBodyModel

ROBOTS = ("krang", "krang_planar")
N_STATES = 50


def _random_state(rng: np.random.Generator, model: FullBodyModel, sim: Simulator) -> FullState:
    limits = np.array([sim.model.jnt_range[sim.model.joint(n).id] for n in model.body_joint_names])
    margin = 0.1 * (limits[:, 1] - limits[:, 0])
    q = np.concatenate(
        ([rng.uniform(-0.3, 0.3)], rng.uniform(limits[:, 0] + margin, limits[:, 1] - margin))
    )
    nu = rng.uniform(-0.5, 0.5, model.nv)
    x = rng.uniform(-1.0, 1.0)
    if model.planar:
        return FullState(x=x, psi=0.0, x0=x, y0=0.0, q=q, nu=nu, planar=True)
    psi, x0, y0 = rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1), rng.uniform(-1, 1)
    return FullState(x=x, psi=psi, x0=x0, y0=y0, q=q, nu=nu)


def _only_wheels_touch(sim: Simulator) -> bool:
    d, m = sim.data, sim.model
    names = [m.geom(d.contact[i].geom[1]).name for i in range(d.ncon)]
    return bool(names) and all(n.endswith("_contact") for n in names)


@pytest.mark.parametrize("robot", ROBOTS)
def test_accelerations_match_mujoco(robot):
    """eq. (1) nu_dot == MuJoCo's nu_dot in >= 50 random states and torques."""
    model = FullBodyModel.load(robot)
    data = model.create_data()
    sim = Simulator(SimOptions(robot=robot))
    rng = np.random.default_rng(7)
    errors = []
    while len(errors) < N_STATES:
        state = _random_state(rng, model, sim)
        tau = rng.uniform(-0.1, 0.1, model.effort_limits.shape) * model.effort_limits
        sim.set_full_state(state)
        sim.apply_effort(tau)
        nu_dot_mj = sim.nu_dot()
        if not _only_wheels_touch(sim):  # a link on the floor: not the model's situation
            continue
        terms = model.compute(data, state)
        nu_dot = np.linalg.solve(terms.M, terms.B @ tau - terms.H)
        errors.append(np.abs(nu_dot_mj - nu_dot).max() / (1.0 + np.abs(nu_dot).max()))
    worst = max(errors)
    print(f"{robot}: worst relative acceleration error {worst:.2e} over {N_STATES} states")
    assert worst <= 1e-2


def _model_energy(model: FullBodyModel, data, q, nu) -> tuple[float, np.ndarray]:
    state = FullState(x=0.0, psi=0.0, x0=0.0, y0=0.0, q=q, nu=nu, planar=model.planar)
    terms = model.compute(data, state)
    mass = sum(inertia.mass for inertia in model.pin_model.inertias)
    potential = mass * 9.81 * terms.com_in_frame0[2]
    return 0.5 * nu @ terms.M @ nu + potential, np.linalg.solve(terms.M, -terms.H)


@pytest.mark.parametrize("robot", ROBOTS)
def test_torque_free_rollout_conserves_energy(robot):
    """Zero torque, no joint friction: energy is conserved by the model and by MuJoCo."""
    sim = Simulator(SimOptions(robot=robot))
    model = FullBodyModel.load(robot)
    data = model.create_data()
    start = sim.full_state()
    nu0 = np.random.default_rng(0).uniform(-0.3, 0.3, model.nv)
    state = FullState(x=0.0, psi=0.0, x0=0.0, y0=0.0, q=start.q, nu=nu0, planar=model.planar)
    n_steps, dt = 300, 0.001

    sim.model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY

    def mujoco_rollout(integrator: mujoco.mjtIntegrator) -> tuple[float, float]:
        sim.model.opt.integrator = integrator
        sim.set_full_state(state)
        energy, kinetic = [], []
        for _ in range(n_steps):
            sim.step()
            sim.read_sensors()  # brings data.energy to the current state
            energy.append(sim.data.energy.sum())
            kinetic.append(sim.data.energy[1])
        return max(energy) - min(energy), max(kinetic) - kinetic[0]

    euler_drift, _ = mujoco_rollout(mujoco.mjtIntegrator.mjINT_EULER)
    mj_drift, gained = mujoco_rollout(mujoco.mjtIntegrator.mjINT_RK4)

    n_base = model.layout.n_base
    y = np.concatenate((state.q, state.nu))

    def rate(y: np.ndarray) -> np.ndarray:
        q, nu = y[: model.n], y[model.n :]
        return np.concatenate((nu[n_base:], _model_energy(model, data, q, nu)[1]))

    energies = [_model_energy(model, data, state.q, state.nu)[0]]
    for _ in range(n_steps):
        k1 = rate(y)
        k2 = rate(y + 0.5 * dt * k1)
        k3 = rate(y + 0.5 * dt * k2)
        k4 = rate(y + dt * k3)
        y = y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        energies.append(_model_energy(model, data, y[: model.n], y[model.n :])[0])
    model_drift = max(energies) - min(energies)
    print(
        f"{robot}: model drift {model_drift:.2e} J, MuJoCo RK4 drift {mj_drift:.4f} J "
        f"({mj_drift / gained:.1e} of {gained:.0f} J kinetic energy gained), "
        f"MuJoCo Euler drift {euler_drift:.3f} J ({euler_drift / gained:.1e}); "
        f"pitch after 0.3 s: model {y[0]:.4f}, MuJoCo {sim.base_pitch():.4f} rad"
    )
    assert gained > 10.0  # the robot really falls: the check is not vacuous
    assert model_drift < 1e-6
    assert mj_drift < 2e-3 * gained
    assert abs(y[0] - sim.base_pitch()) < 0.01  # same trajectory
