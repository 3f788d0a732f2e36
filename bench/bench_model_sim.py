"""Benchmarks of the simulator core and the full-body model (medians over repeats).

* ``sim_rtf_krang_inprocess``: simulated seconds per wall second for Krang at 1 ms physics with
  an effort vector applied from Python before every step (goal >= 50).  Runs in segments of
  0.25 s from the balanced default pose (reset between segments, not timed), so that the robot
  is upright with only the wheels touching, as under a balancing controller.
* ``model_eval_us_median``: one full ``FullBodyModel.compute`` for Krang (M, H, B, Mq,
  kappa_h, both hands' Jacobians and J_dot q_dot, theta and its derivatives) [us] (goal <= 60).
"""

from __future__ import annotations

import time

import numpy as np
from wip_msgs_py.state import FullState
from wip_sim_bridge.sim.simulator import SimOptions, Simulator
from wip_wbc.model import FullBodyModel


def _sim_rtf(repeats: int = 7, steps: int = 250) -> float:
    sim = Simulator(SimOptions(robot="krang"))
    rng = np.random.default_rng(0)
    efforts = rng.uniform(-0.02, 0.02, (steps, sim.effort_limits.shape[0])) * sim.effort_limits
    rates = []
    for _ in range(repeats):
        sim.reset()
        start = time.perf_counter()
        for effort in efforts:
            sim.apply_effort(effort)
            sim.step()
        rates.append(steps * sim.options.physics_dt / (time.perf_counter() - start))
    return float(np.median(rates))


def _model_eval_us(repeats: int = 15, calls: int = 200) -> float:
    model = FullBodyModel.load("krang")
    data = model.create_data()
    rng = np.random.default_rng(1)
    state = FullState(
        x=0.0,
        psi=0.3,
        x0=0.0,
        y0=0.0,
        q=rng.uniform(-0.3, 0.3, model.n),
        nu=rng.uniform(-0.5, 0.5, model.nv),
    )
    for _ in range(calls):  # warm-up
        model.compute(data, state, 1.0)
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            model.compute(data, state, 1.0)
        samples.append((time.perf_counter() - start) / calls * 1e6)
    return float(np.median(samples))


def run() -> dict[str, float]:
    """Run both benchmarks; returns their medians."""
    return {
        "sim_rtf_krang_inprocess": _sim_rtf(),
        "model_eval_us_median": _model_eval_us(),
    }


if __name__ == "__main__":
    for name, value in run().items():
        print(f"{name}: {value:.1f}")
