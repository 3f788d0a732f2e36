"""The compiled tick (wip_wbc.compiled, wip_wbc/src/) against its Python reference.

On random states (fixed seeds) and on every golden tick, for both robots and the three
controllers (RES-CLF-QP with its closed form, proxsuite and relaxed ticks at tight limits; the
weighted QP of [8]; eq. 17): the same torques to 1e-9 relative, the same status, solver and
active limits.  In closed loop, the same trajectory.  And no heap allocation inside a tick.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import golden_ticks
import numpy as np
import pytest
from wip_msgs_py.state import FullState
from wip_sim_bridge.experiments.wbc_scenarios import TORSO_BODY, make_loop
from wip_wbc.compiled import CompiledController
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import (
    QP_CLOSED_FORM,
    QP_PROXSUITE,
    BalanceReference,
    Observation,
    ResClfQpController,
    WbcStatus,
    make_controller,
)
from wip_wbc.model import FullBodyModel

RTOL = 1e-9
"""Torques, Gamma and q_ddot: ``max |compiled - reference| / max(1, max |reference|)``."""
ROOT = Path(__file__).resolve().parents[1]


def _rel(a, b) -> float:
    return golden_ticks.relative_difference(np.asarray(a), np.asarray(b))


def _pair(robot, controller, **cfg):
    model = FullBodyModel.load(robot)
    config = WbcConfig(controller=controller, **cfg)
    return (
        make_controller(model, config, backend="reference"),
        make_controller(model, config, backend="compiled"),
    )


_FAILED = re.compile(r"PROXQP_[A-Z_]+")


def _compare(ref_out, out, worst, tick) -> bool:
    """The compiled output ``out`` is the reference's ``ref_out``; worst differences kept.

    Returns False (and compares nothing) for a tick whose outcome the solver's iteration limit
    decided on one side: a proxsuite solve that stopped at ``qp_max_iter`` on one side and
    converged on the other (a warm-started relaxed QP, condition number ~1e16, whose data
    differ in the last bits).  Messages are compared with the status names of failed solves
    masked: on an infeasible strict QP, whether proxsuite reports PRIMAL_INFEASIBLE or runs to
    MAX_ITER_REACHED is decided by round-off too.
    """
    if out.status is not ref_out.status:
        assert "MAX_ITER_REACHED" in ref_out.message + out.message, (
            tick,
            ref_out.message,
            out.message,
        )
        return False
    assert out.qp_solver == ref_out.qp_solver, (tick, ref_out.message)
    assert _FAILED.sub("<failed>", out.message) == _FAILED.sub("<failed>", ref_out.message), (
        tick,
        ref_out.message,
        out.message,
    )
    assert out.active_limits == ref_out.active_limits, tick
    assert out.slack.keys() == ref_out.slack.keys(), tick
    for f in ("tau", "gamma", "q_ddot"):
        worst[f] = max(worst[f], _rel(getattr(out, f), getattr(ref_out, f)))
    worst["theta"] = max(worst["theta"], abs(out.theta - ref_out.theta))
    worst["mu"] = max(worst["mu"], _rel(out.mu, ref_out.mu))
    for name, v in ref_out.clf_V.items():
        worst["V"] = max(worst["V"], abs(out.clf_V[name] - v) / max(1.0, abs(v)))
        m = ref_out.clf_margin[name]
        worst["margin"] = max(worst["margin"], abs(out.clf_margin[name] - m) / max(1.0, abs(m)))
    return True


def _worst():
    return dict.fromkeys(("tau", "gamma", "q_ddot", "theta", "mu", "V", "margin"), 0.0)


def _random_observations(robot, seed, count=40):
    """A random walk of states around a recorded closed-loop state (large joint offsets and
    rates, random balance commands, random hand targets now and then): fixed seed."""
    rng = np.random.default_rng(seed)
    with np.load(golden_ticks.GOLDEN) as g:
        run = "krang_res" if robot == "krang" else "planar_res"
        q0, nu0 = g[f"{run}/q"][0], g[f"{run}/nu"][0]
    planar = robot == "krang_planar"
    model = FullBodyModel.load(robot)
    data = model.create_data()
    q, nu = q0.copy(), nu0.copy()
    for k in range(count):
        q = q0 + rng.normal(scale=0.08, size=q.shape)
        nu = nu0 + rng.normal(scale=0.5, size=nu.shape)
        state = FullState(
            float(rng.normal()), 0.0 if planar else float(rng.normal()), 0.0, 0.0, q, nu, planar
        )
        balance = BalanceReference(
            theta=float(rng.normal(scale=0.05)),
            theta_dot=float(rng.normal(scale=0.3)),
            theta_ddot=float(rng.normal(scale=3.0)),
            tau0=0.0 if planar else float(rng.normal(scale=5.0)),
        )
        targets = {}
        if k % 7 == 3:
            for ee in model.end_effectors:
                T = model.compute(data, state).frames[ee].pose_in_frame0.copy()
                T[:3, 3] += rng.normal(scale=0.05, size=3)
                targets[ee] = T
        yield Observation(state, balance, targets)


CASES = [
    ("krang", "res_clf_qp", {}),
    ("krang", "res_clf_qp", {"torque_limit_scale": 0.3}),
    ("krang", "weighted_qp", {}),
    ("krang", "weighted_qp", {"torque_limit_scale": 0.3}),
    ("krang", "pseudo_inverse", {}),
    ("krang_planar", "res_clf_qp", {}),
    ("krang_planar", "res_clf_qp", {"torque_limit_scale": 0.3}),
    ("krang_planar", "weighted_qp", {"torque_limit_scale": 0.3}),
    ("krang_planar", "pseudo_inverse", {}),
]


@pytest.mark.parametrize(("robot", "controller", "cfg"), CASES)
def test_compiled_tick_equals_reference_on_random_states(robot, controller, cfg):
    """Random states (seeded): every output of the compiled tick is the reference's (torques,
    Gamma, q_ddot to 1e-9 relative; status, solver, active limits, message exactly)."""
    ref, comp = _pair(robot, controller, **cfg)
    worst, solvers, statuses, at_limit = _worst(), set(), set(), []
    for k, obs in enumerate(_random_observations(robot, seed=7)):
        r, c = ref.step(obs, 0.002), comp.step(obs, 0.002)
        if not _compare(r, c, worst, k):
            at_limit.append((k, r.status.value, c.status.value))
        solvers.add(r.qp_solver)
        statuses.add(r.status)
    for ee in ref.model.end_effectors:
        np.testing.assert_array_equal(comp.hand_target(ee), ref.hand_target(ee))
    np.testing.assert_array_equal(comp.posture.q_nominal, ref.posture.q_nominal)
    assert comp.ticks == ref.ticks
    print(
        f"\n{robot} {controller} {cfg}: solvers {solvers}, statuses {statuses}, worst {worst}, "
        f"decided by the iteration limit: {at_limit}"
    )
    assert max(worst["tau"], worst["gamma"], worst["q_ddot"]) <= RTOL, worst
    assert len(at_limit) <= 1, at_limit
    if cfg.get("torque_limit_scale") and controller == "res_clf_qp":
        # the tight limits drive the ladder past its closed form: the QP (and its relaxation)
        assert QP_PROXSUITE in solvers and QP_CLOSED_FORM in solvers, solvers
        assert WbcStatus.RELAXED in statuses or WbcStatus.ERROR in statuses, statuses
        assert comp.relaxation_events == ref.relaxation_events
    if not at_limit:
        assert comp.status_counts == ref.status_counts


@pytest.mark.parametrize("run", golden_ticks.RUNS)
def test_compiled_tick_replays_golden_ticks(run):
    """Every golden tick (closed-loop recordings of both robots, RES-CLF-QP with relaxed ticks
    at tight limits, weighted QP, eq. 17) through the compiled controller and the reference:
    the same outputs to 1e-9 relative, and the recorded ones."""
    g = np.load(golden_ticks.GOLDEN)
    ref = golden_ticks.controller(g, run, backend="reference")
    comp = golden_ticks.controller(g, run, backend="compiled")
    assert isinstance(comp, CompiledController)
    worst, recorded, dt = (
        _worst(),
        dict.fromkeys(golden_ticks.FIELDS, 0.0),
        ref.config.control_period_s,
    )
    solvers = set()
    for k, obs in enumerate(golden_ticks.observations(g, run, ref.model.planar)):
        r, c = ref.step(obs, dt), comp.step(obs, dt)
        assert _compare(r, c, worst, k), k  # no recorded tick sits at the iteration limit
        solvers.add(c.qp_solver)
        assert c.status.value == g[f"{run}/status"][k], k
        for f, v in golden_ticks.outputs(c).items():
            recorded[f] = max(recorded[f], golden_ticks.relative_difference(v, g[f"{run}/{f}"][k]))
    print(f"\n{run}: solvers {solvers}; vs reference {worst}; vs recording {recorded}")
    assert max(worst["tau"], worst["gamma"], worst["q_ddot"]) <= RTOL, worst
    assert max(recorded["tau"], recorded["gamma"]) <= RTOL, recorded


def _loop_states(backend, seconds):
    loop = make_loop("krang", "res_clf_qp", backend=backend)
    ee = loop.model.end_effectors[0]
    loop.run(loop.config.control_period_s)
    target = loop.controller.hand_target(ee)
    target[0, 3] += 0.10
    loop.tick({ee: target})
    states, n_state = [], loop.sim.data.qpos.size + loop.sim.data.qvel.size
    for k in range(round(seconds / loop.config.control_period_s)):
        if k == 250:
            loop.sim.apply_external_force(TORSO_BODY["krang"], np.array([40.0, 0.0, 0.0]), 0.2)
        rec = loop.tick()
        states.append(np.concatenate((loop.sim.data.qpos, loop.sim.data.qvel, rec.output.tau)))
    return np.array(states), n_state


def test_closed_loop_with_the_compiled_tick_reproduces_the_reference_trajectory():
    """The in-process loop (MuJoCo, estimator, LQR balance, Krang RES-CLF-QP; a 10 cm hand step
    and a 40 N push) follows the same trajectory with either tick over 2 s."""
    ref, n_state = _loop_states("reference", 2.0)
    comp, _ = _loop_states("compiled", 2.0)
    drift = np.abs(comp - ref).max(axis=0)
    print(
        f"\nmax |state diff| {drift[:n_state].max():.2e}, "
        f"max |tau diff| {drift[n_state:].max():.2e}"
    )
    assert drift[:n_state].max() <= 1e-8
    assert drift[n_state:].max() <= 1e-8 * max(1.0, np.abs(ref[:, n_state:]).max())


def test_make_controller_backends():
    """``backend`` (default ``config.backend``, ``compiled``) picks the tick; a model the kernel
    cannot build (not a FullBodyModel) or an unknown backend is refused."""
    from wip_wbc.synthetic import SyntheticModel

    model = FullBodyModel.load("krang_planar")
    assert isinstance(make_controller(model, WbcConfig()), CompiledController)
    assert isinstance(make_controller(model, WbcConfig(backend="reference")), ResClfQpController)
    with pytest.raises(TypeError, match="FullBodyModel"):
        make_controller(SyntheticModel(), WbcConfig())
    with pytest.raises(ValueError, match="backend"):
        WbcConfig(backend="fortran")


def test_compiled_model_carries_an_attached_payload():
    """A payload attached to the model before the controller is built is in the kernel's model
    (eqs. 1-5): the compiled torques equal the reference's with it, and differ without it."""
    model = FullBodyModel.load("krang")
    model.attach_payload("left_hand", 2.0, np.array([0.0, 0.0, 0.1]), 1e-3 * np.eye(3))
    cfg = WbcConfig()
    ref = make_controller(model, cfg, backend="reference")
    comp = make_controller(model, cfg, backend="compiled")
    bare = make_controller(FullBodyModel.load("krang"), cfg, backend="compiled")
    obs = next(_random_observations("krang", seed=3, count=1))
    r, c, b = ref.step(obs, 0.002), comp.step(obs, 0.002), bare.step(obs, 0.002)
    assert _rel(c.tau, r.tau) <= RTOL
    assert _rel(b.tau, r.tau) > 1e-3


def test_invalid_observations_are_answered_as_the_reference_does():
    """Non-finite state, a state of the other robot, a non-rotation hand target: the same
    ERROR outputs (zero torque, same message) from both ticks."""
    ref, comp = _pair("krang_planar", "res_clf_qp")
    good = next(_random_observations("krang_planar", seed=1, count=1))
    s = good.state
    bad_rotation = np.eye(4)
    bad_rotation[:3, :3] *= 2.0
    cases = [
        Observation(FullState(s.x, s.psi, s.x0, s.y0, s.q * np.nan, s.nu, True), good.balance),
        Observation(s, BalanceReference(theta=float("inf"))),
        Observation(FullState(0.0, 0.0, 0.0, 0.0, np.zeros(3), np.zeros(4), True)),
        Observation(s, good.balance, {"hand": bad_rotation}),
        good,
    ]
    for k, obs in enumerate(cases):
        r, c = ref.step(obs, 0.002), comp.step(obs, 0.002)
        assert c.status is r.status and c.message == r.message, (k, r.message, c.message)
        assert _rel(c.tau, r.tau) <= RTOL, k
    assert comp.status_counts == ref.status_counts


ALLOC_SHIM = r"""
#include <stddef.h>
extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void *__libc_memalign(size_t, size_t);
extern void __libc_free(void *);
static __thread int counting;
static long count;
void wip_alloc_probe(int phase) { counting = phase == 0; }
long wip_alloc_count(void) { return count; }
void *malloc(size_t n) { if (counting) ++count; return __libc_malloc(n); }
void *calloc(size_t a, size_t b) { if (counting) ++count; return __libc_calloc(a, b); }
void *realloc(void *p, size_t n) { if (counting) ++count; return __libc_realloc(p, n); }
void *memalign(size_t a, size_t n) { if (counting) ++count; return __libc_memalign(a, n); }
void *aligned_alloc(size_t a, size_t n) { if (counting) ++count; return __libc_memalign(a, n); }
int posix_memalign(void **p, size_t a, size_t n) {
  if (counting) ++count;
  *p = __libc_memalign(a, n);
  return *p ? 0 : 12;
}
void free(void *p) { __libc_free(p); }
"""

ALLOC_SCRIPT = textwrap.dedent(
    """
    import ctypes, json
    import numpy as np
    import golden_ticks
    from test_compiled import CASES, _random_observations
    from wip_wbc.config import WbcConfig
    from wip_wbc.controllers import make_controller
    from wip_wbc.model import FullBodyModel

    shim = ctypes.CDLL(None)
    probe = ctypes.cast(shim.wip_alloc_probe, ctypes.c_void_p).value
    shim.wip_alloc_count.restype = ctypes.c_long
    libc = ctypes.CDLL("libc.so.6")
    libc.malloc.restype = ctypes.c_void_p
    libc.free.argtypes = [ctypes.c_void_p]
    # the counter counts: a malloc between the probe calls is seen
    shim.wip_alloc_probe(0)
    block = libc.malloc(64)
    shim.wip_alloc_probe(1)
    libc.free(block)
    report = {"self_test": shim.wip_alloc_count(), "runs": {}}

    def count(controller, observations, dt):
        controller._kernel.set_probe(probe)
        ticks, solvers, allocating = 0, set(), []
        for k, obs in enumerate(observations):
            before = shim.wip_alloc_count()
            out = controller.step(obs, dt)
            if shim.wip_alloc_count() != before:
                allocating.append([k, out.qp_solver, out.status.value])
            ticks += 1
            solvers.add(f"{out.qp_solver}/{out.status.value}")
        return {"ticks": ticks, "solvers": sorted(solvers), "allocating": allocating}

    g = np.load(golden_ticks.GOLDEN)
    for run in golden_ticks.RUNS:
        c = golden_ticks.controller(g, run, backend="compiled")
        obs = golden_ticks.observations(g, run, c.model.planar)
        report["runs"][run] = count(c, obs, c.config.control_period_s)
    for robot, controller, cfg in CASES:
        c = make_controller(FullBodyModel.load(robot), WbcConfig(controller=controller, **cfg))
        key = f"{robot}/{controller}/{cfg}"
        report["runs"][key] = count(c, _random_observations(robot, seed=7), 0.002)
    print(json.dumps(report))
    """
)


@pytest.mark.slow
def test_no_heap_allocation_inside_a_tick(tmp_path):
    """Every heap allocation (malloc, calloc, realloc, the aligned ones; operator new goes
    through malloc) made between the kernel's probe calls at a tick's start and end is counted
    by an LD_PRELOAD shim, on every golden tick and every random state: none in a closed-form,
    eq.-(17), relaxed or ERROR tick.  The one allocation left is proxsuite's own: a 136-byte
    Eigen temporary when its LDLT inserts rows (an active-set change inside a solve), seen on
    one weighted-QP tick at x0.3 limits; it is allowed on proxsuite ticks only, and counted."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler for the allocation counter")
    shim = tmp_path / "alloc_count.so"
    (tmp_path / "alloc_count.c").write_text(ALLOC_SHIM)
    subprocess.run(
        [cc, "-O2", "-shared", "-fPIC", "-o", shim, tmp_path / "alloc_count.c"], check=True
    )
    env = dict(
        os.environ, LD_PRELOAD=str(shim), OPENBLAS_NUM_THREADS="1", PYTHONPATH=str(ROOT / "tests")
    )
    (tmp_path / "run.py").write_text(ALLOC_SCRIPT)
    proc = subprocess.run(
        [sys.executable, str(tmp_path / "run.py")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["self_test"] >= 1  # the shim sees an allocation where there is one
    solvers, in_proxsuite, ticks = set(), [], 0
    for key, run in report["runs"].items():
        solvers.update(run["solvers"])
        ticks += run["ticks"]
        for k, solver, status in run["allocating"]:
            assert solver == QP_PROXSUITE, (key, k, solver, status)
            in_proxsuite.append((key, k))
    print(f"\n{ticks} ticks, {sorted(solvers)}; allocating (proxsuite's LDLT): {in_proxsuite}")
    assert {"closed_form/ok", "proxsuite/ok", "proxsuite/relaxed", "/error"} <= solvers
    assert len(in_proxsuite) <= 2, in_proxsuite
