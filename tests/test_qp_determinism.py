"""QP solutions are the same bits whatever the heap layout and in every process
(``wip_wbc.qp_backend``: proxsuite's portable build)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import numpy as np
import wip_wbc.qp as qp
from wip_sim_bridge.experiments.wbc_scenarios import make_loop
from wip_wbc.controllers import Observation

from wip_wbc import qp_backend


def test_the_portable_build_is_the_one_loaded():
    assert qp_backend.PORTABLE_BUILD
    assert qp.proxsuite is qp_backend.proxsuite
    assert qp.proxsuite._submodule.__name__ == qp_backend.PORTABLE_MODULE


def test_a_dense_qp_gives_one_solution_whatever_the_heap_layout():
    """The weighted QP of [8] (dense H) on Krang right after a 10 cm hand step, solved cold 200
    times by fresh workspaces with the heap shifted between solves: with proxsuite's AVX-512
    build (on this machine) two distinct solutions came out, 1e-13 apart.  The QP is the
    reference tick's (the compiled tick's proxsuite is compiled without AVX)."""
    loop = make_loop("krang", "weighted_qp", backend="reference")
    ctrl = loop.controller
    ee = loop.model.end_effectors[0]
    loop.tick()
    target = ctrl.hand_target(ee)
    target[0, 3] += 0.10
    tick = ctrl.prepare(Observation(loop.sim.full_state(), hand_targets={ee: target}))
    problem = ctrl.build_problem(tick, loop.config.control_period_s)
    solutions = set()
    for j in range(200):
        junk = [np.empty(s) for s in range(1, 300, 7)][: j % 40]  # noqa: F841 - heap layout
        ws = qp.QpWorkspace(problem.n_var, problem.n_in, qp.QpSettings(eps_abs=1e-9))
        solutions.add(ws.solve(problem).x.tobytes())
    assert len(solutions) == 1


RUN = """
import hashlib, numpy as np
from wip_sim_bridge.experiments.wbc_scenarios import make_loop
loop = make_loop("krang", "weighted_qp")
ee = loop.model.end_effectors[0]
loop.tick()
target = loop.controller.hand_target(ee)
target[0, 3] += 0.10
h = hashlib.sha256()
for k in range(20):
    h.update(np.ascontiguousarray(loop.tick({ee: target} if k == 0 else None).output.tau).tobytes())
print(h.hexdigest())
"""


def test_weighted_qp_closed_loop_identical_across_processes():
    """Three processes (different hash seeds) run the same 20 ticks: the same torques, bit for
    bit (before the portable build, about half of such pairs differed from tick 0)."""
    digests = set()
    for seed in ("1", "2", "3"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        out = subprocess.run(
            [sys.executable, "-c", RUN], capture_output=True, text=True, env=env, timeout=120
        )
        assert out.returncode == 0, out.stderr
        digests.add(out.stdout.strip())
    assert len(digests) == 1, digests
    assert len(next(iter(digests))) == len(hashlib.sha256().hexdigest())
