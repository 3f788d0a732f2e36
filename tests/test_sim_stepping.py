"""The simulator's stepping core (``wip_sim_bridge.sim.stepping``) without DDS: what each command
and timer tick does, on the double-integrator stand-in, with the wall time given by the test."""

from __future__ import annotations

import numpy as np
import pytest
from fake_simulator import JOINTS, PERIOD_NS, SUBSTEPS, FakeSimulator
from wip_sim_bridge.sim.faults import WatchdogState
from wip_sim_bridge.sim.stepping import (
    Log,
    PublishDiagnostics,
    PublishDiagnosticsIfDue,
    PublishState,
    SimStepper,
    SteppingSettings,
    parse_pushes,
)

MS = 1_000_000
EFFORT = np.array([1.0, -1.0, 0.5])
STEPPED = [PublishState(), PublishDiagnosticsIfDue()]
"""What an ordinary control period sends out: the state, the diagnostics when due."""


def _stepper(**settings: object) -> tuple[FakeSimulator, SimStepper]:
    fake = FakeSimulator()
    stepper = SimStepper(fake, SteppingSettings(**settings), wall_ns=0, wall_clock_s=lambda: 0.0)
    return fake, stepper


def _reports(actions: list) -> list:
    return [a.report for a in actions if isinstance(a, PublishDiagnostics)]


def _logs(actions: list, level: str) -> list[str]:
    return [a.text for a in actions if isinstance(a, Log) and a.level == level]


def test_lockstep_waits_for_the_command_of_the_published_state():
    fake, st = _stepper(mode="lockstep", command_timeout_s=0.05)
    assert st.command(0, EFFORT, 0) == [] and st.stale_count == 1  # nothing published yet
    start = st.start(0)
    assert start[0] == PublishState() and not _reports(start)[0].first_command
    # a command for a state that is not the last published one moves nothing
    assert st.command(PERIOD_NS, EFFORT, 1 * MS) == [] and st.stale_count == 2
    assert fake.step_calls == [] and st.sim_time_ns == 0
    for k in range(3):
        assert st.command(k * PERIOD_NS, EFFORT * (k + 1), (k + 2) * MS) == STEPPED
    assert fake.step_calls == [SUBSTEPS] * 3 and st.step_count == 3
    assert st.sim_time_ns == 3 * PERIOD_NS
    np.testing.assert_array_equal(fake.applied[-1], EFFORT * 3)
    # the state stepped last, answered again: counted apart; an older answer is stale
    assert st.command(2 * PERIOD_NS, EFFORT, 6 * MS) == [] and st.duplicate_count == 1
    assert st.command(PERIOD_NS, EFFORT, 6 * MS) == [] and st.stale_count == 3
    report = st.report(7 * MS)
    assert (report.duplicate_commands, report.stale_commands) == (1, 3)
    # the silent low level: physics frozen, and after command_timeout of wall time the wait shows
    # and the state waiting for its answer goes out again (it, or its answer, may be lost)
    assert st.republish(40 * MS) == []
    actions = st.republish(60 * MS)
    (waiting,) = _reports(actions)
    assert "no command for the state of t=0.030 s" in _logs(actions, "info")[0]
    assert actions[1] == PublishState()
    assert st.republish(560 * MS)[0] == PublishState()  # logged once per state
    assert waiting.waiting and waiting.sim_time_ns == 3 * PERIOD_NS and fake.step_calls[3:] == []
    st.command(3 * PERIOD_NS, EFFORT, 61 * MS)
    assert not st.report(62 * MS).waiting and st.step_count == 4


def test_lockstep_republishes_the_initial_state_until_the_first_command():
    _, st = _stepper()
    assert st.republish(0) == []  # not started (wait_for_nodes)
    st.start(0)
    actions = st.republish(500 * MS)
    assert actions[0] == PublishState() and _reports(actions)[0].sim_time_ns == 0
    st.command(0, EFFORT, 501 * MS)
    assert st.republish(502 * MS) == []


@pytest.mark.parametrize("fallback", ["balance", "zero"])
def test_realtime_hold_then_fallback_then_a_fresh_command_recovers(fallback):
    fake, st = _stepper(
        mode="realtime", command_timeout_s=0.05, command_hold_s=0.1, command_fallback=fallback
    )
    st.start(0)
    assert st.pace(1 * MS) == []  # no command yet: wait at t = 0
    assert st.command(0, EFFORT, 2 * MS) == [] and st.step_count == 0  # realtime: only kept
    transitions = {}
    for k in range(21):  # pace k starts at t = k periods: the command stamped 0 is that old
        actions = st.pace((k + 3) * MS)
        if _reports(actions):
            transitions[k] = (_reports(actions)[0].watchdog, _logs(actions, "warn"))
            transitions[k] += (_logs(actions, "error"),)
    # age 0.05 s is still fresh, 0.06 s holds it, 0.16 s (> 0.05 + 0.1) falls back
    assert sorted(transitions) == [6, 16]
    hold, _, _ = transitions[6]
    assert hold == WatchdogState.HOLD and "holding it" in transitions[6][1][0]
    assert transitions[16][0] == WatchdogState.FALLBACK and transitions[16][2]
    assert "command_hold = 0.15 s" in transitions[16][2][0]
    wd = st.watchdog
    assert (wd.hold_trips, wd.fallback_trips, wd.fallback_steps) == (1, 1, 5)
    held = 16  # periods 0..5 fresh, 6..15 held: the command itself
    assert fake.step_calls[:held] == [SUBSTEPS] * held
    for e in fake.applied[:held]:
        np.testing.assert_array_equal(e, EFFORT)
    if fallback == "balance":
        # the fallback servo runs at the physics rate: one step call per physics step
        assert fake.step_calls[held:] == [1] * (5 * SUBSTEPS)
        assert len(fake.applied) == held + 5 * SUBSTEPS and st.fallback.engaged
    else:
        assert fake.step_calls[held:] == [SUBSTEPS] * 5
        for e in fake.applied[held:]:
            np.testing.assert_array_equal(e, np.zeros(len(JOINTS)))
    assert st.step_count == 21
    # a newer but still stale command never clears it; a fresh one (at most
    # command_timeout old) does
    st.command(PERIOD_NS, EFFORT, 30 * MS)
    assert _reports(st.pace(31 * MS)) == [] and st.watchdog.state == WatchdogState.FALLBACK
    st.command(st.sim_time_ns, 2 * EFFORT, 32 * MS)
    actions = st.pace(33 * MS)
    assert "watchdog cleared" in _logs(actions, "info")[0]
    assert _reports(actions)[0].watchdog == WatchdogState.OK
    np.testing.assert_array_equal(fake.applied[-1], 2 * EFFORT)
    assert actions[-2:] == STEPPED
    # an older stamp than the newest command is stale and never replaces it
    st.command(PERIOD_NS, EFFORT, 34 * MS)
    assert st.stale_count == 1
    st.pace(35 * MS)
    np.testing.assert_array_equal(fake.applied[-1], 2 * EFFORT)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_end_time_stops_stepping_and_the_final_state_is_republished(mode):
    fake, st = _stepper(mode=mode, end_time_s=0.03)
    st.start(0)

    def tick(k: int) -> list:
        lockstep = st.command(k * PERIOD_NS, EFFORT, k * MS)
        return st.pace(k * MS) if mode == "realtime" else lockstep

    for k in range(3):
        assert tick(k) == STEPPED
    actions = tick(3)
    assert st.sim_time_ns == 3 * PERIOD_NS and fake.step_calls == [SUBSTEPS] * 3
    assert "end_time 0.03 s reached" in _logs(actions, "info")[0]
    assert PublishState() not in actions and _reports(actions)[0].finished
    # stepping stays stopped, without a second line
    assert tick(3) == [] and st.step_count == 3
    # the final state goes out again every republish period, at end_time
    final = st.republish(500 * MS)
    assert final[0] == PublishState() and _reports(final)[0].sim_time_ns == 3 * PERIOD_NS
    assert not _reports(final)[0].waiting


def test_divergence_stops_stepping_at_the_last_good_state():
    fake, st = _stepper()
    fake.diverge_at_step = 25
    st.start(0)
    st.command(0, EFFORT, 0)
    st.command(PERIOD_NS, EFFORT, 0)
    actions = st.command(2 * PERIOD_NS, EFFORT, 0)
    (line,) = _logs(actions, "error")
    assert "physics diverged" in line and "stepping stopped" in line
    (report,) = _reports(actions)
    assert report.failure.startswith("physics diverged") and report.divergence is not None
    assert report.divergence.joint == JOINTS[2] and PublishState() not in actions
    assert st.sim_time_ns == 2 * PERIOD_NS and st.step_count == 2
    # nothing steps or goes out any more but the ERROR, kept visible
    assert st.command(2 * PERIOD_NS, EFFORT, 0) == []
    (kept,) = _reports(st.republish(500 * MS))
    assert st.republish(500 * MS)[0] != PublishState() and kept.failure == report.failure


def test_fall_clamps_and_scheduled_pushes():
    # given out of order: the one at 0.03 s lies on a step boundary
    pushes = parse_pushes([0.03, 0.015], [0.0, 10.0, 0.0, 40.0, 0.0, 0.0], [0.1, 0.2])
    fake, st = _stepper(pushes=pushes, push_body="torso", fall_pitch_limit_rad=1.0)
    st.start(0)
    assert st.command(0, [20.0, 0.0, 0.0], 0) == [
        Log("warn", "effort clamped on 1 joint(s) at t=0.000 s (1 clamps in all)"),
        *STEPPED,
    ]
    st.command(PERIOD_NS, [20.0, 0.0, 0.0], 0)  # the same burst: counted, not logged again
    assert (st.clamped_commands, st.clamped_now, fake.clamp_count) == (2, 1, 2)
    assert fake.pushes == []  # due at 0.015 s: the step that starts at 0.02 s applies it
    fake.pitch = 1.5
    actions = st.command(2 * PERIOD_NS, EFFORT, 0)
    assert fake.pushes == [(20, "torso", [40.0, 0.0, 0.0], 0.2)]
    assert "push on torso" in _logs(actions, "info")[0]
    assert "robot fell" in _logs(actions, "error")[0]
    assert actions[-2] == PublishState() and _reports(actions)[0].fallen
    # still stepping after the fall, reported fallen; a push due on a boundary starts there
    assert st.command(3 * PERIOD_NS, EFFORT, 0) == [
        Log("info", "push on torso: [0.0, 10.0, 0.0] N for 0.1 s at t=0.030 s"),
        *STEPPED,
    ]
    assert fake.pushes[1] == (30, "torso", [0.0, 10.0, 0.0], 0.1) and st.report(0).fallen


def test_real_time_factor_over_the_window_and_since_the_first_command():
    _, st = _stepper(rtf_window_s=1.0)
    st.start(0)
    assert np.isnan(st.real_time_factor()).all()
    st.command(0, EFFORT, 0)
    # 0.01 s of sim per 10 ms of wall (rtf 1) for 2 s, then per 5 ms (rtf 2) for 1.5 s
    for k in range(1, 501):
        wall = k * 10 * MS if k <= 200 else 2000 * MS + (k - 200) * 5 * MS
        st.command(k * PERIOD_NS, EFFORT, wall)
    window, total = st.real_time_factor()
    assert window == pytest.approx(2.0, rel=0.01)  # the last wall second: rtf 2 only
    assert total == pytest.approx(5.01 / 3.5, rel=1e-9)  # 501 periods in 3.5 s of wall


def test_bad_settings_rejected():
    for bad in (
        {"mode": "fast"},
        {"control_period_s": 0.0125},
        {"command_timeout_s": 0.0},
        {"command_hold_s": -0.1},
        {"command_fallback": "freeze"},
    ):
        with pytest.raises(ValueError):
            SteppingSettings(**bad)
    with pytest.raises(ValueError):
        parse_pushes([1.0], [1.0, 2.0], [0.1])
