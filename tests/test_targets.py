"""Hand targets the robot cannot reach (issue 14, item 3): the target limits of
wip_wbc.targets, and a 5 m target in closed loop with the simulator (in-process, lockstep)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from wip_sim_bridge.experiments.wbc_scenarios import make_loop
from wip_wbc.config import WbcConfig
from wip_wbc.targets import HandTargetFilter, TargetLimits

LIMITS = TargetLimits(max_offset_m=0.12, max_step_m=0.11, max_speed_m_s=0.25)


def _pose(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = x, y, z
    return T


def _filter() -> HandTargetFilter:
    f = HandTargetFilter(LIMITS)
    f.latch({"left_hand": _pose(0.5, 0.2, 1.0), "right_hand": _pose(0.5, -0.2, 1.0)})
    return f


def test_a_reachable_target_is_handed_over_unchanged_in_the_same_tick():
    f = _filter()
    target = _pose(0.6, 0.2, 1.0)  # 0.10 m: within both limits
    assert f.request("left_hand", target, 1.0) is None
    refs = f.references(1.0)
    assert refs.keys() == {"left_hand"} and refs["left_hand"] is target
    assert f.references(1.01) == {}  # nothing moves afterwards
    assert f.current == {"left_hand": None, "right_hand": None} and f.limited_count == 0


def test_a_far_target_is_moved_onto_the_ball_and_approached_at_the_speed_limit():
    f = _filter()
    target = _pose(5.5, 0.2, 1.0)  # 5 m ahead of the nominal position
    target[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    limitation = f.request("left_hand", target, 2.0)
    assert limitation is not None and limitation.moved and limitation.ramped
    assert limitation.requested_offset_m == pytest.approx(5.0)
    assert limitation.admitted_offset_m == pytest.approx(0.12)
    assert limitation.message == (
        "left_hand target limited: 5.000 m from the hand's nominal position, beyond "
        "target_max_offset_m 0.12 m: moved to 0.120 m from it; 0.120 m from the current "
        "reference, beyond target_max_step_m 0.11 m: approached at target_max_speed_m_s "
        "0.25 m/s"
    )
    # the reference moves at 0.25 m/s along the line, with the target's orientation
    for t, x in ((2.0, 0.5), (2.2, 0.55), (2.4, 0.6)):
        ref = f.references(t)["left_hand"]
        np.testing.assert_allclose(ref[:3, 3], [x, 0.2, 1.0], atol=1e-15)
        np.testing.assert_array_equal(ref[:3, :3], target[:3, :3])
    final = f.references(2.48)["left_hand"]  # 0.12 m after 0.48 s: arrived, and stays
    np.testing.assert_allclose(final[:3, 3], [0.62, 0.2, 1.0], atol=1e-15)
    assert f.references(3.0) == {}
    np.testing.assert_array_equal(target[:3, 3], [5.5, 0.2, 1.0])  # the request is not changed
    assert f.current["left_hand"] is limitation and f.limited_count == 1


def test_a_new_target_during_the_approach_starts_from_where_the_reference_is():
    f = _filter()
    f.request("left_hand", _pose(0.5, 0.2, 6.0), 0.0)  # far up: ramps to z = 1.12
    f.references(0.0)
    f.references(0.2)  # z = 1.05
    near = _pose(0.5, 0.2, 1.1)  # 0.05 m from the moving reference: handed over at once
    assert f.request("left_hand", near, 0.2) is None
    assert f.references(0.2)["left_hand"] is near
    back = _pose(0.5, 0.2, 0.9)  # 0.2 m away: approached from z = 1.1
    limitation = f.request("left_hand", back, 0.3)
    assert limitation is not None and limitation.ramped and not limitation.moved
    np.testing.assert_allclose(f.references(0.3)["left_hand"][:3, 3], [0.5, 0.2, 1.1])
    np.testing.assert_allclose(f.references(0.5)["left_hand"][:3, 3], [0.5, 0.2, 1.05])


def test_limits_are_checked_and_come_from_the_configuration():
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="target_max_step_m"):
            TargetLimits(0.12, bad, 0.25)
    assert TargetLimits.from_config(WbcConfig()) == LIMITS
    with pytest.raises(ValueError, match="finite 4x4"):
        _filter().request("left_hand", np.full((4, 4), np.nan), 0.0)


def _far_target_run(robot: str, hand: int, offset_m: np.ndarray, seconds: float) -> dict:
    """Closed loop (MuJoCo, estimator, RES-CLF-QP, station keeping) at the paper's 0.01 s:
    0.2 s standing, then one hand target ``offset_m`` from the hand's pose, ``seconds`` more."""
    loop = make_loop(robot, "res_clf_qp", control_period_s=0.01)
    ee = loop.model.end_effectors[hand]
    pitch0 = loop.sim.base_pitch()  # balanced: the whole-body COM above the axle
    pitch = [pitch0]
    for _ in range(20):
        loop.tick()
        pitch.append(loop.sim.base_pitch())
    target = loop.controller.hand_target(ee).copy()  # the pose latched on the first tick
    nominal = target[:3, 3].copy()
    target[:3, 3] += offset_m
    records = [loop.tick({ee: target})]
    for _ in range(round(seconds / 0.01) - 1):
        records.append(loop.tick())
        pitch.append(loop.sim.base_pitch())
        if loop.sim.fallen(1.0):
            break
    direction = offset_m / np.linalg.norm(offset_m)
    admitted = nominal + LIMITS.max_offset_m * direction
    hand = loop.model.compute(loop.model.create_data(), loop.sim.full_state()).frames[ee]
    hand = hand.pose_in_frame0
    return {
        "fell": loop.sim.fallen(1.0),
        "clamps": loop.sim.clamp_count,
        "pitch0": pitch0,
        "max_pitch": max(abs(p) for p in pitch),
        "max_theta": max(abs(r.theta) for r in records),
        "statuses": {s: sum(r.output.status.value == s for r in records) for s in ("ok",)},
        "limit_ticks": sum(bool(r.output.active_limits) for r in records),
        "hand_error_m": float(np.linalg.norm(hand[:3, 3] - admitted)),
        "loop": loop,
        "ticks": len(records),
    }


@pytest.mark.slow
@pytest.mark.parametrize(
    ("robot", "hand", "offset"),
    [
        ("krang", 0, (5.0, 0.0, 0.0)),
        ("krang", 1, (0.0, -5.0, 0.0)),
        ("krang", 0, (0.0, 0.0, 5.0)),
        ("krang_planar", 0, (5.0, 0.0, 0.0)),
    ],
)
def test_a_target_5_m_away_keeps_the_robot_upright_within_its_torque_limits(robot, hand, offset):
    """A hand target 5 m away (ahead, sideways, up): every tick OK (no torque limit active,
    simulator clamp count 0), the robot balanced (COM angle theta within 0.02 rad; the base
    pitches back as the arm reaches forward, the simulator's fall limit is 1 rad), the hand
    at the limited target, one limitation.  Without the limits the controller asks for
    500 m/s^2 of hand acceleration: joints clamp at the simulator and the robot falls."""
    r = _far_target_run(robot, hand, np.array(offset), seconds=3.0)
    print(
        f"\n{robot} hand {hand} target {offset} m: fell {r['fell']}, clamps {r['clamps']}, "
        f"base pitch {r['pitch0']:.3f} rad at the start, max |pitch| {r['max_pitch']:.3f} rad "
        f"(fall: 1 rad), max |theta| {r['max_theta']:.4f} rad, "
        f"active-limit ticks {r['limit_ticks']}, hand "
        f"{r['hand_error_m'] * 1e3:.3f} mm from the limited target"
    )
    assert not r["fell"] and r["ticks"] == 300
    assert r["clamps"] == 0 and r["limit_ticks"] == 0
    assert r["statuses"]["ok"] == 300
    assert r["max_pitch"] < 0.9 and r["max_theta"] < 0.02
    assert r["hand_error_m"] < 1e-3
    limitations = r["loop"].limitations
    print(limitations[0].message)
    assert len(limitations) == 1 and limitations[0].moved
