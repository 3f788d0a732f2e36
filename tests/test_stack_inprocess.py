"""bringup over DDS (four processes) and the in-process runner give the same reach metrics.

Same scenario file (``config/scenarios/reach.yaml``), same parameter files, same cores; the
differences are the transport and two documented modelling choices: without a goal the
in-process runner tracks a DDP "hold" plan while ``tvlqr_node`` keeps station with the
fixed-point LQR (no plan), and |theta| is the truth's in-process but the wbc's estimate over DDS.
Tolerances (stated here and in the report): final x within 2 mm, max |theta| within 2 mrad,
final end-effector error both below 1e-4 m (the 10 cm reach is done), the same falls (none),
effort clamps and QP failures.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_stack import REACH_S, recorded_reach_run

pytestmark = pytest.mark.dds

TOLERANCES = {"final_x_m": 2e-3, "max_abs_theta_rad": 2e-3}
EE_DONE_M = 1e-4


def inprocess_reach(duration_s: float) -> dict[str, float]:
    from wip_sim_bridge.bringup.scenario import load_scenario
    from wip_sim_bridge.experiments.config import ExperimentSpec, RunSpec
    from wip_sim_bridge.experiments.runner import Runner

    sc = load_scenario("reach").with_overrides(duration_s=duration_s)
    exp = ExperimentSpec("reach", sc, plan_final_time_s=duration_s, duration_s=duration_s)
    # bringup gives the nodes the simplified model lumped from the full one, as here
    log = Runner(RunSpec(exp, "tvlqr", "res_clf_qp", simplified_model="lumped")).run()
    a = log.arrays
    ees = [k.removeprefix("ee_pos_err_") for k in a if k.startswith("ee_pos_err_")]
    return {
        "final_x_m": float(a["x"][-1]),
        "max_abs_theta_rad": float(np.max(np.abs(a["theta"]))),
        "ee_error_m": max(float(a[f"ee_pos_err_{e}"][-1]) for e in ees),
        "falls": int(bool(log.meta.get("fell", False))),
        "qp_failures": int(np.sum(a["status"] == 2)),
    }


def test_reach_over_dds_matches_inprocess():
    duration = REACH_S
    _, dds = recorded_reach_run(0)
    assert dds["sim_time_s"] == pytest.approx(duration), dds["_output"]
    ref = inprocess_reach(duration)
    print(
        "reach, DDS vs in-process: "
        + ", ".join(f"{k} {dds[k]:.6g} / {ref[k]:.6g}" for k in ("final_x_m", "max_abs_theta_rad"))
        + f", ee_error_m {dds['ee_error_m']:.3g} / {ref['ee_error_m']:.3g}"
    )
    for key, tol in TOLERANCES.items():
        assert abs(dds[key] - ref[key]) <= tol, (key, dds[key], ref[key])
    assert dds["ee_error_m"] < EE_DONE_M and ref["ee_error_m"] < EE_DONE_M
    assert dds["falls"] == ref["falls"] == 0
    assert dds["qp_failures"] == ref["qp_failures"] == 0
    assert dds["clamps"] == 0
