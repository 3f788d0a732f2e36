"""Whole-body controller benchmark (section III-B, eqs. 17-28) in the in-process closed loop.

``run()`` returns (wall-clock, this machine, one process):

* ``wbc_tick_us_median`` / ``wbc_tick_us_p99``: one WBC tick on Krang 3-D with the RES-CLF-QP
  (estimator + model + tasks + QP + output, from the sensor readings: the simulator's own sensor
  pass, ~30-40 us of ``mj_forward``, is not counted), over 2 s of closed loop in which the left hand
  steps 10 cm and the torso is pushed with 40 N (goals <= 250 / <= 1000);
* ``wbc_qp_us_median``: the tick's solve ladder (``WbcOutput.qp_time_s``: the closed-form optimum,
  and where a torque limit binds the QP build, proxsuite and its verification);
* ``wbc_closed_form_fraction``: the share of those ticks whose QP optimum was the closed form;
* ``wbc_tick_us_median_weighted_qp``: the same tick with the weighted QP of [8];
* ``<robot>_<controller>_step_rate_per_s`` (measured mean decay rate of V of the stepped hand's
  position CLF, promised 7.32 1/s) and ``..._standing_drift_mm``;
* ``<robot>_<controller>_max_push_n``: largest 0.2 s forward torso push recovered (no fall, hands
  back within 1 cm after 3 s), by bisection (``max_push=False`` skips it).
"""

from __future__ import annotations

import numpy as np
from wip_wbc.closed_loop import (
    TORSO_BODY,
    make_loop,
    max_survivable_push,
    scenario_standing,
    scenario_step,
)
from wip_wbc.controllers import QP_CLOSED_FORM

ROBOTS = ("krang", "krang_planar")
CONTROLLERS = ("res_clf_qp", "weighted_qp")


def tick_times_us(robot: str = "krang", controller: str = "res_clf_qp", seconds: float = 2.0):
    """Per-tick WBC wall times [us], solve-ladder times [us] and the closed-form fraction over
    the benchmark scenario."""
    loop = make_loop(robot, controller)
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
    return ticks, np.array(qp), closed / len(qp)


def run(max_push: bool = True) -> dict[str, float]:
    """Run the benchmark; see the module docstring for the keys."""
    out: dict[str, float] = {}
    ticks, qp, closed = tick_times_us("krang", "res_clf_qp")
    out["wbc_tick_us_median"] = float(np.median(ticks))
    out["wbc_tick_us_p99"] = float(np.percentile(ticks, 99))
    out["wbc_qp_us_median"] = float(np.median(qp))
    out["wbc_closed_form_fraction"] = closed
    ticks_w, _, _ = tick_times_us("krang", "weighted_qp")
    out["wbc_tick_us_median_weighted_qp"] = float(np.median(ticks_w))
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
    import sys

    for k, v in run(max_push="--no-push" not in sys.argv).items():
        print(f"{k}: {v:.4g}")
