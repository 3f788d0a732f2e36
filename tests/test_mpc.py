"""MPC baseline of [8]: receding-horizon DDP on the simplified model (shares wip_planner's DDP)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from wip_planner.ddp import BoxDdp
from wip_planner.model import WipModel
from wip_planner.params import WipParameters, load_yaml_section
from wip_planner.planner import DdpPlanner, PlannerSettings
from wip_planner.simulate import simulate_simplified
from wip_tvlqr.mpc import MpcController, MpcSettings
from wip_tvlqr.tvlqr import TvlqrSettings, tvlqr_along_plan

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.fixture(scope="module")
def planar_plan(planar_paper_plan):
    planner, plan = planar_paper_plan
    return planner.model, plan


def test_on_plan_mpc_follows_the_nominal(planar_plan) -> None:
    model, plan = planar_plan
    mpc = MpcController(model, plan, MpcSettings())
    for t in (0.0, 1.0, 2.5, 4.0):
        mpc.reset()
        X0, u0 = plan.sample(t)
        mpc.control(t, X0)
        res = mpc.last_solution
        assert res is not None and mpc.info.converged
        # the horizon ends on the plan (terminal weight 1e5) with the plan's mean control; how
        # the control is spread inside the 0.1 s is left to the small running penalties
        X_end, _ = plan.sample(t + 0.1)
        np.testing.assert_allclose(res.Z[-1, :4], X_end, atol=2e-4)
        assert abs(res.U[:, 0].mean() - u0[0]) < 0.03 * abs(u0[0]) + 0.02, (t, res.U[:, 0], u0)


def test_warm_start_and_reference_beyond_plan(planar_plan) -> None:
    model, plan = planar_plan
    mpc = MpcController(model, plan, MpcSettings())
    X = np.array([0.02, 0.03, 0.0, 0.0])
    mpc.control(0.0, X)
    first = mpc.info.iterations
    mpc.control(0.01, X)
    assert mpc.info.iterations <= first
    X_ref, u_ref = mpc.reference(19.95)
    np.testing.assert_allclose(X_ref[-1], plan.X[-1])
    assert X_ref.shape == (11, 4) and u_ref.shape == (10, 1)


def test_mpc_uses_the_planner_solver(planar_plan, monkeypatch) -> None:
    """No twin solver: the MPC step goes through wip_planner.ddp.BoxDdp.solve."""
    model, plan = planar_plan
    calls = []
    original = BoxDdp.solve

    def spy(self, *args, **kwargs):
        calls.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(BoxDdp, "solve", spy)
    MpcController(model, plan, MpcSettings()).control(0.0, np.zeros(4))
    assert len(calls) == 1


def test_mpc_3d_tracks_a_turning_plan() -> None:
    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=8.0), planar=False)
    plan = planner.plan(np.zeros(8), planner.goal_state(1.0, 0.5, 0.5))
    mpc = MpcController(planner.model, plan, MpcSettings())
    log = simulate_simplified(planner.model, mpc.control, np.zeros(8), 10.0, 0.01, 0.01)
    final = log.X[-1]
    assert np.hypot(final[6] - 1.0, final[7] - 0.5) < 0.02, final
    assert abs(final[1] - 0.5) < 0.02 and mpc.done(10.0, final), final


def test_mpc_and_tvlqr_yaml_equal_the_code_defaults_unknown_keys_raise() -> None:
    mpc = load_yaml_section(CONFIG / "mpc.yaml", "wip_mpc")
    assert MpcSettings.from_dict(mpc["mpc"]) == MpcSettings()
    tv = load_yaml_section(CONFIG / "tvlqr.yaml", "wip_tvlqr")
    assert TvlqrSettings.from_dict(tv["tvlqr"]) == TvlqrSettings()
    with pytest.raises(KeyError, match="horizon"):
        MpcSettings.from_dict({"horizon": 3})


class _StrongerXCoupling(WipModel):
    """The simplified model with its x_ddot scaled by ``gain``: a plant whose x responds to
    theta_ddot more strongly than the controllers' model says, as the full robot's does
    (``x_ddot_model_gain`` of the experiments: 1.05-1.10 on the planar robot)."""

    def __init__(self, model: WipModel, gain: float) -> None:
        super().__init__(model.params, planar=model.planar)
        self.gain = gain

    def f_components(self, X, u, ns=math):
        out = super().f_components(X, u, ns)
        out[2] = out[2] * self.gain  # planar x_ddot
        return out


def test_a_5_percent_x_dynamics_mismatch_makes_the_mpc_chatter_but_not_the_tvlqr(planar_plan):
    """Why [8]'s MPC falls on the full planar robot (docs/results.md): its 0.1 s horizon with
    terminal weights of 1e5 turns a 5 % model mismatch in x_ddot into a theta_ddot command that
    swings by about +-13 rad/s^2 every few ticks; TVLQR along the same plan stays smooth.
    Measured: std of theta_ddot over 1-3 s 0.09 (MPC) / 0.007 (TVLQR) on the model itself,
    13.1 / 0.024 with the mismatch."""
    model, plan = planar_plan
    gains = tvlqr_along_plan(model, plan, TvlqrSettings())

    def command_std(gain: float, high: str) -> float:
        plant = _StrongerXCoupling(model, gain)
        if high == "mpc":
            policy, period = MpcController(model, plan, MpcSettings()).control, 0.01
        else:
            policy, period = gains.control, 0.1
        log = simulate_simplified(plant, policy, np.zeros(4), 3.0, period, 0.01)
        return float(log.U[100:, 0].std())

    assert command_std(1.0, "mpc") < 0.5
    assert command_std(1.05, "mpc") > 5.0
    assert command_std(1.05, "tvlqr") < 0.5
