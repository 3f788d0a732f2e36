"""Whole-body controller benchmark (section III-B, eqs. 17-28) in the in-process closed loop.

``run()`` returns (wall-clock, this machine, one process):

* ``wbc_tick_us_median`` / ``wbc_tick_us_p99``: one whole-body tick, ``controller.step`` of the
  compiled RES-CLF-QP (:mod:`wip_wbc.compiled`) on Krang 3-D, replayed on the observations of
  2 s of closed loop in which the left hand steps 10 cm and the torso is pushed with 40 N;
* ``wbc_tick_floor_us``: on the same model and states, timed interleaved with those ticks, the
  raw Pinocchio calls the tick needs, called from Python: crba, non-linear effects, kinematics
  with velocity (and zero acceleration), joint Jacobians, frame placements, COM at the
  acceleration level with its Jacobian, both hands' frame Jacobians and classical
  accelerations; ``wbc_tick_over_floor`` = median tick / median floor (goals <= 2, moonshot 1;
  p99 <= 3x the median, ``wbc_tick_p99_over_median``); ``wbc_tick_floor_us_p99`` shows how much
  of a p99 is the machine (the floor's calls change nothing between ticks);
* ``wbc_tick_us_median_fifo`` / ``..._p99_fifo``, ``wbc_tick_floor_us_p99_fifo`` and
  ``wbc_tick_p99_over_median_fifo``: the same interleaved timing with the timing thread on
  SCHED_FIFO at ``config/realtime.yaml``'s priority (50), as the realtime ``wbc_node`` runs
  (:mod:`wip_msgs_py.realtime`): no other process's thread preempts it, so what remains of the
  tail is the tick's own and the interrupts'; absent where the system refuses SCHED_FIFO
  (``python bench/bench_wbc.py --no-push --hogs 2``: both beside two CPU hogs);
* ``wbc_tick_us_median_reference``: the Python reference tick, interleaved the same way;
* ``wbc_tick_us_median_weighted_qp`` (``..._reference``): the weighted QP of [8], likewise;
* ``wbc_loop_tick_us_median``: the closed loop's own tick time, estimator (Python) included;
* ``wbc_qp_us_median``: the tick's solve ladder (``WbcOutput.qp_time_s``: the closed-form optimum,
  and where a torque limit binds the QP build, proxsuite and its verification);
* ``wbc_closed_form_fraction``: the share of those ticks whose QP optimum was the closed form;
* ``<robot>_<controller>_step_rate_per_s`` (measured mean decay rate of V of the stepped hand's
  position CLF, promised 7.32 1/s) and ``..._standing_drift_mm``;
* ``<robot>_<controller>_max_push_n``: largest 0.2 s forward torso push recovered (no fall, hands
  back within 1 cm after 3 s), by bisection (``max_push=False`` skips it).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
from wip_sim_bridge.experiments.wbc_scenarios import (
    TORSO_BODY,
    make_loop,
    max_survivable_push,
    scenario_standing,
    scenario_step,
)
from wip_wbc.controllers import QP_CLOSED_FORM, make_controller
from wip_wbc.model import FullBodyModel

ROBOTS = ("krang", "krang_planar")
CONTROLLERS = ("res_clf_qp", "weighted_qp")


class _Recorder:
    """A controller that records the observations it answers (everything else forwarded)."""

    def __init__(self, controller) -> None:
        self.controller = controller
        self.observations: list = []

    def step(self, observation, dt):
        self.observations.append(observation)
        return self.controller.step(observation, dt)

    def __getattr__(self, name):
        return getattr(self.controller, name)


def scenario(robot: str = "krang", controller: str = "res_clf_qp", seconds: float = 2.0):
    """The closed-loop scenario (hand step, 40 N push): its observations, per-tick loop times
    [us], solve-ladder times [us] and closed-form fraction."""
    loop = make_loop(robot, controller)
    recorder = _Recorder(loop.controller)
    loop.controller = recorder
    ee = loop.model.end_effectors[0]
    loop.run(loop.config.control_period_s)
    target = loop.controller.hand_target(ee)
    target[0, 3] += 0.10
    loop.tick({ee: target})
    qp, closed = [], 0
    for k in range(round(seconds / loop.config.control_period_s)):
        if k == round(0.5 / loop.config.control_period_s):
            loop.sim.apply_external_force(TORSO_BODY[robot], np.array([40.0, 0.0, 0.0]), 0.2)
        out = loop.tick().output
        qp.append(out.qp_time_s * 1e6)
        closed += out.qp_solver == QP_CLOSED_FORM
    ticks = np.array(loop.tick_times_s[2:]) * 1e6
    return recorder.observations, loop.config, ticks, np.array(qp), closed / len(qp)


def floor_call(model: FullBodyModel, data):
    """The raw Pinocchio calls of one tick, from Python (after ``model._fill``)."""
    pm, pd = model.pin_model, data.pin_data
    frames = [pm.getFrameId(ee) for ee in model.end_effectors]
    lwa = pin.LOCAL_WORLD_ALIGNED
    level = pin.KinematicLevel.ACCELERATION

    def call() -> None:
        q = data.q_full
        pin.crba(pm, pd, q)
        pin.nonLinearEffects(pm, pd, q, data.v_full)
        pin.forwardKinematics(pm, pd, q, data.v_rel, data.a_zero)
        pin.computeJointJacobians(pm, pd)
        pin.updateFramePlacements(pm, pd)
        pin.centerOfMass(pm, pd, level, True)
        for fid in frames:
            pin.getFrameJacobian(pm, pd, fid, lwa)
            pin.getFrameClassicalAcceleration(pm, pd, fid, lwa)
        pin.jacobianCenterOfMass(pm, pd, False)

    return call


def interleaved_us(observations, config, robot: str = "krang", passes: int = 3):
    """Per tick [us] of the compiled tick, the floor and the reference tick, timed one after
    the other on each recorded observation (fresh controllers each pass)."""
    model = FullBodyModel.load(robot)
    data = model.create_data()
    floor = floor_call(model, data)
    dt = config.control_period_s
    clock = time.perf_counter
    times: dict[str, list[float]] = {"compiled": [], "floor": [], "reference": []}
    for _ in range(passes):
        compiled = make_controller(model, config, backend="compiled")
        reference = make_controller(model, config, backend="reference")
        for obs in observations:
            t0 = clock()
            compiled.step(obs, dt)
            t1 = clock()
            model._fill(data, obs.state)
            t2 = clock()
            floor()
            t3 = clock()
            reference.step(obs, dt)
            t4 = clock()
            times["compiled"].append(t1 - t0)
            times["floor"].append(t3 - t2)
            times["reference"].append(t4 - t3)
    return {k: np.array(v[2:]) * 1e6 for k, v in times.items()}


FIFO_PRIORITY = 50
"""config/realtime.yaml's ``realtime_priority`` of the wbc."""


def on_fifo(timed: Callable[[], Any], priority: int = FIFO_PRIORITY) -> Any:
    """``timed()`` with this thread on SCHED_FIFO at ``priority``, then back on its policy;
    None where the system refuses SCHED_FIFO."""
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        return None
    try:
        return timed()
    finally:
        os.sched_setscheduler(0, policy, param)


def run(max_push: bool = True) -> dict[str, float]:
    """Run the benchmark; see the module docstring for the keys."""
    out: dict[str, float] = {}
    observations, config, loop_ticks, qp, closed = scenario("krang", "res_clf_qp")
    t = interleaved_us(observations, config)
    out["wbc_tick_us_median"] = float(np.median(t["compiled"]))
    out["wbc_tick_us_p99"] = float(np.percentile(t["compiled"], 99))
    out["wbc_tick_floor_us"] = float(np.median(t["floor"]))
    out["wbc_tick_floor_us_p99"] = float(np.percentile(t["floor"], 99))
    out["wbc_tick_over_floor"] = out["wbc_tick_us_median"] / out["wbc_tick_floor_us"]
    out["wbc_tick_p99_over_median"] = out["wbc_tick_us_p99"] / out["wbc_tick_us_median"]
    t_fifo = on_fifo(lambda: interleaved_us(observations, config))
    if t_fifo is not None:
        out["wbc_tick_us_median_fifo"] = float(np.median(t_fifo["compiled"]))
        out["wbc_tick_us_p99_fifo"] = float(np.percentile(t_fifo["compiled"], 99))
        out["wbc_tick_floor_us_p99_fifo"] = float(np.percentile(t_fifo["floor"], 99))
        out["wbc_tick_p99_over_median_fifo"] = (
            out["wbc_tick_us_p99_fifo"] / out["wbc_tick_us_median_fifo"]
        )
    out["wbc_tick_us_median_reference"] = float(np.median(t["reference"]))
    out["wbc_loop_tick_us_median"] = float(np.median(loop_ticks))
    out["wbc_qp_us_median"] = float(np.median(qp))
    out["wbc_closed_form_fraction"] = closed
    observations_w, config_w, _, _, _ = scenario("krang", "weighted_qp")
    t_w = interleaved_us(observations_w, config_w, passes=1)
    out["wbc_tick_us_median_weighted_qp"] = float(np.median(t_w["compiled"]))
    out["wbc_tick_us_median_weighted_qp_reference"] = float(np.median(t_w["reference"]))
    for robot in ROBOTS:
        for controller in CONTROLLERS:
            key = f"{robot}_{controller}"
            step = scenario_step(robot, controller)
            out[f"{key}_step_rate_per_s"] = step.measured_rate
            out[f"{key}_step_final_error_mm"] = step.final_error_m * 1e3
            out[f"{key}_standing_drift_mm"] = (
                scenario_standing(robot, controller).max_hand_error_m * 1e3
            )
            if max_push:
                out[f"{key}_max_push_n"] = max_survivable_push(robot, controller, iterations=7)
    return out


if __name__ == "__main__":
    import argparse

    from hogs import cpu_hogs

    parser = argparse.ArgumentParser(description="the whole-body benchmark, one run (see above)")
    parser.add_argument("--no-push", action="store_true", help="skip the push bisections")
    parser.add_argument("--hogs", type=int, default=0, help="busy-loop processes beside it")
    cli = parser.parse_args()
    with cpu_hogs(cli.hogs):
        for k, v in run(max_push=not cli.no_push).items():
            print(f"{k}: {v:.4g}")
