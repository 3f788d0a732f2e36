"""Robot-side faults in-process, lockstep and deterministic: the command watchdog's states, the
fallback controller keeping a robot up whose whole-body controller went silent, and zero torque
(the policy it replaces) dropping it.

The silence is played as ``sim_node`` plays it in realtime mode: the WBC's last command is held
while younger than command_timeout + command_hold (0.05 + 0.1 s), then the fallback runs at
every physics step (``wip_sim_bridge.sim.faults``), or zero effort is applied.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pytest
from wip_sim_bridge.experiments.closed_loop import ClosedLoop, LqrStationKeeping
from wip_sim_bridge.sim.faults import CommandWatchdog, FallbackController, WatchdogState
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import WbcStatus

PERIOD_S, PERIOD_NS = 0.01, 10_000_000
TIMEOUT_NS, HOLD_NS = 50_000_000, 100_000_000
ROBOTS = ("krang", "krang_planar")


def test_watchdog_holds_then_falls_back_and_only_a_fresh_command_clears():
    wd = CommandWatchdog(TIMEOUT_NS, HOLD_NS)
    ms = 1_000_000
    # (now, newest command stamp) -> state
    steps = [
        ((0, 0), WatchdogState.OK),
        ((50 * ms, 0), WatchdogState.OK),  # exactly command_timeout old: still fresh
        ((60 * ms, 0), WatchdogState.HOLD),
        ((150 * ms, 0), WatchdogState.HOLD),  # timeout + hold
        ((160 * ms, 0), WatchdogState.FALLBACK),
        ((170 * ms, 100 * ms), WatchdogState.FALLBACK),  # 70 ms old: stale, it does not clear
        ((180 * ms, 170 * ms), WatchdogState.OK),  # fresh
        ((240 * ms, 170 * ms), WatchdogState.HOLD),
        ((250 * ms, 240 * ms), WatchdogState.OK),
    ]
    for (now, stamp), expected in steps:
        assert wd.update(now, stamp) == expected, (now, stamp)
    assert (wd.hold_trips, wd.fallback_trips, wd.fallback_steps) == (2, 1, 2)
    with pytest.raises(ValueError):
        CommandWatchdog(0, HOLD_NS)


@dataclass
class Silence:
    """What happened after the WBC went silent."""

    fell_after_s: float | None  # time from the last command to |pitch| or |roll| > 1 rad
    max_pitch_change_rad: float  # largest |base pitch - pitch at engagement| in the fallback
    x_range_m: tuple[float, float]  # x relative to where the fallback engaged
    final_x_dot_m_s: float
    max_body_error_rad: float  # largest |q_j - q_j at engagement| over the body joints
    resumed_statuses: set[WbcStatus]  # of the WBC ticks after it came back
    resumed_fell: bool
    clamps: int


def _silence(robot: str, fallback: str, silent_s: float, resume_s: float = 0.0) -> Silence:
    """1 s of WBC driving towards x = 1 m (about 0.75 m/s when it stops), ``silent_s`` of
    silence with ``fallback`` ("balance" or "zero"), then ``resume_s`` of WBC again."""
    loop = ClosedLoop(robot, config=replace(WbcConfig(), control_period_s=PERIOD_S))
    sim = loop.sim
    loop.balance = LqrStationKeeping(loop.model, sim.full_state(), x_ref=1.0)
    substeps = round(PERIOD_S / sim.options.physics_dt)
    n_wbc = round(1.0 / PERIOD_S)
    for _ in range(n_wbc):
        last = loop.tick().output.tau
    last_stamp_ns = (n_wbc - 1) * PERIOD_NS
    wd = CommandWatchdog(TIMEOUT_NS, HOLD_NS)
    fb = FallbackController(
        sim.actuated_joint_names, sim.n_wheels, sim.effort_limits, sim.options.physics_dt
    )
    fell_after_s = None
    pitch0 = x0 = np.nan
    body0 = np.zeros(0)
    pitch_change, xs, body_error = 0.0, [], 0.0
    for k in range(n_wbc, n_wbc + round(silent_s / PERIOD_S)):
        previous = wd.state
        state = wd.update(k * PERIOD_NS, last_stamp_ns)
        if state != WatchdogState.FALLBACK:
            sim.apply_effort(last)
            sim.step(substeps)
        elif fallback == "zero":
            sim.apply_effort(np.zeros_like(last))
            sim.step(substeps)
        else:
            if previous != state:
                fb.engage(sim.read_sensors(), sim.balance_model())
                s = sim.full_state()
                pitch0, x0, body0 = s.q[0], s.x, s.q[1:].copy()
            for _ in range(substeps):
                sim.apply_effort(fb.effort(sim.read_sensors(), sim.bias_torques()))
                sim.step(1)
            s = sim.full_state()
            pitch_change = max(pitch_change, abs(s.q[0] - pitch0))
            body_error = max(body_error, float(np.max(np.abs(s.q[1:] - body0))))
            xs.append(s.x - x0)
        if sim.fallen(1.0):
            fell_after_s = (k + 1) * PERIOD_S - 1.0
            break
    final_x_dot = float(sim.full_state().nu[0])
    statuses: set[WbcStatus] = set()
    resumed_fell = False
    if fell_after_s is None:
        for _ in range(round(resume_s / PERIOD_S)):
            statuses.add(loop.tick().output.status)
            resumed_fell = resumed_fell or sim.fallen(1.0)
    return Silence(
        fell_after_s,
        pitch_change,
        (min(xs), max(xs)) if xs else (np.nan, np.nan),
        final_x_dot,
        body_error,
        statuses,
        resumed_fell,
        sim.clamp_count,
    )


@pytest.mark.parametrize("robot", ROBOTS)
def test_zero_torque_drops_a_silenced_robot_within_a_second(robot):
    """The policy the fallback replaces: measured 0.38 s (planar) and 0.47 s (Krang) from the
    WBC's last period to the fall (|pitch| or |roll| > 1 rad), the 0.15 s of holding included."""
    r = _silence(robot, "zero", 2.0)
    assert r.fell_after_s is not None and r.fell_after_s < 1.0, r


@pytest.mark.slow
@pytest.mark.parametrize("robot", ROBOTS)
def test_fallback_keeps_a_silenced_robot_up_and_hands_back(robot):
    """Silenced while driving at about 0.75 m/s: the fallback keeps the body where it was,
    brakes, rolls back towards where it engaged and stands for the 10 s of silence; the WBC
    then takes over again (2 s) without a fall or an ERROR tick."""
    r = _silence(robot, "balance", 10.0, resume_s=2.0)
    assert r.fell_after_s is None, r
    assert r.max_pitch_change_rad < 0.3, r
    assert r.x_range_m[0] > -0.2 and r.x_range_m[1] < 1.0, r  # braked within 1 m, no runaway
    assert abs(r.final_x_dot_m_s) < 0.05, r  # standing at the end
    assert r.max_body_error_rad < 0.15, r  # the light wrists deflect most (docs/faults.md)
    assert r.clamps == 0, r  # the fallback saturates its own torques
    assert not r.resumed_fell and WbcStatus.ERROR not in r.resumed_statuses, r
