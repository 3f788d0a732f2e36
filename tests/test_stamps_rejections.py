"""The stamp rules every node applies (wip_msgs_py.stamps) and the per-cause rejection log."""

from __future__ import annotations

import pytest
from wip_msgs_py.rejections import BurstLimiter, RejectionLog
from wip_msgs_py.stamps import (
    WALL_CLOCK_FLOOR_NS,
    StampError,
    StampFault,
    StampGate,
    StampRules,
    is_wall_clock,
)
from wip_msgs_py.validation import InvalidInputError

S = 1_000_000_000
WALL_NOW = 1_797_530_497 * S  # a wall-clock stamp of late 2026


def _fault(gate: StampGate, stamp_ns: int, now_ns: int) -> StampFault:
    with pytest.raises(StampError) as info:
        gate.admit(stamp_ns, now_ns)
    return info.value.fault


def test_wall_clock_floor_is_2000():
    assert is_wall_clock(WALL_CLOCK_FLOOR_NS)
    assert not is_wall_clock(WALL_CLOCK_FLOOR_NS - 1)
    assert not is_wall_clock(0)
    assert is_wall_clock(WALL_NOW)


def test_a_wall_clock_stamp_on_a_sim_time_node_is_wrong_clock_and_changes_nothing():
    gate = StampGate("joint_states", StampRules(sim_time=True, max_age_ns=S // 20))
    assert gate.admit(4 * S, 4 * S) == 4 * S
    assert _fault(gate, WALL_NOW, 4 * S) is StampFault.WRONG_CLOCK
    assert gate.last_ns == 4 * S  # the rejected stamp did not move anything
    assert gate.admit(4 * S + 1_000_000, 4 * S + 1_000_000) == 4 * S + 1_000_000


def test_a_sim_time_stamp_on_a_wall_clock_node_is_wrong_clock():
    gate = StampGate("goal_pose", StampRules(sim_time=False))
    assert _fault(gate, 4 * S, WALL_NOW) is StampFault.WRONG_CLOCK
    assert gate.admit(WALL_NOW, WALL_NOW) == WALL_NOW


def test_future_beyond_the_tolerance_is_rejected_within_it_admitted():
    rules = StampRules(sim_time=True, future_tolerance_ns=50_000_000)
    gate = StampGate("wbc/effort_command", rules)
    assert _fault(gate, 1004 * S, 4 * S) is StampFault.FUTURE
    assert gate.last_ns is None
    assert gate.admit(4 * S + 50_000_000, 4 * S) == 4 * S + 50_000_000
    assert _fault(gate, 4 * S + 50_000_001 + 10, 4 * S) is StampFault.FUTURE


def test_backwards_is_rejected_an_equal_stamp_admitted():
    gate = StampGate("wip/balance_command", StampRules(sim_time=True))
    gate.admit(2 * S, 2 * S)
    assert gate.admit(2 * S, 2 * S) == 2 * S
    assert _fault(gate, 2 * S - 1, 2 * S) is StampFault.BACKWARDS
    assert gate.last_ns == 2 * S


def test_stale_only_where_the_input_has_a_maximum_age():
    aged = StampGate("joint_states", StampRules(sim_time=True, max_age_ns=S // 20))
    assert _fault(aged, 1 * S, 2 * S) is StampFault.STALE
    assert aged.admit(2 * S - S // 20, 2 * S) == 2 * S - S // 20
    ageless = StampGate("goal_pose", StampRules(sim_time=True))
    assert ageless.admit(1 * S, 100 * S) == 1 * S


def test_zero_means_now_only_where_set():
    goal = StampGate("goal_pose", StampRules(sim_time=False, zero_means_now=True))
    assert goal.admit(0, WALL_NOW) == WALL_NOW
    state = StampGate("joint_states", StampRules(sim_time=False))
    assert _fault(state, 0, WALL_NOW) is StampFault.WRONG_CLOCK


def test_a_stamp_error_is_one_line_naming_input_fault_and_is_an_invalid_input():
    gate = StampGate("joint_states", StampRules(sim_time=True))
    with pytest.raises(InvalidInputError) as info:
        gate.admit(WALL_NOW, 4 * S)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("joint_states stamped 1797530497.000000000 s rejected (wrong_clock)")


def test_negative_tolerances_are_refused():
    with pytest.raises(ValueError):
        StampRules(sim_time=True, future_tolerance_ns=-1)
    with pytest.raises(ValueError):
        StampRules(sim_time=True, max_age_ns=-1)


def test_burst_limiter_logs_a_burst_once_then_reports_what_it_suppressed():
    now = [0.0]
    lim = BurstLimiter(quiet_s=1.0, clock=lambda: now[0])
    assert lim.event() == 0  # first event of a burst: log
    for _ in range(5):
        now[0] += 0.1
        assert lim.event() is None  # same burst: count only
    now[0] += 2.0
    assert lim.event() == 5  # new burst, reports the 5 suppressed
    assert lim.total == 7


def test_a_burst_of_one_cause_does_not_hide_the_first_line_of_another():
    now = [0.0]
    log = RejectionLog(quiet_s=1.0, clock=lambda: now[0])
    assert log.record("joint_states: wrong_clock", "a") is not None
    for _ in range(3):
        now[0] += 0.1
        assert log.record("joint_states: wrong_clock", "a") is None
    line = log.record("left_hand target: out of reach", "5 m away")
    assert line == "rejected left_hand target: out of reach: 5 m away (1 in all)"
    now[0] += 5.0
    assert log.record("joint_states: wrong_clock", "b") == (
        "rejected joint_states: wrong_clock: b (5 in all, 3 more since the last line)"
    )
    assert log.total == 6
    assert log.counts == {"joint_states: wrong_clock": 5, "left_hand target: out of reach": 1}


def test_since_report_counts_reset_when_taken_and_values_name_every_cause():
    log = RejectionLog()
    log.record("wbc/effort_command: future", "1000 s ahead")
    log.record("wbc/effort_command: future", "1000 s ahead")
    taken = log.take_since_report()
    assert taken == {"wbc/effort_command: future": 2}
    assert log.take_since_report() == {}
    values = log.values(taken)
    assert values["rejected_count"] == 2
    assert values["rejected: wbc/effort_command: future"] == 2
    assert values["rejected_since_last_report"] == 2
    assert values["last_rejection"] == "wbc/effort_command: future: 1000 s ahead"


def test_a_sim_time_node_whose_clock_has_not_started_does_not_judge_the_future():
    """Clock 0 on sim time: no /clock received yet (e.g. its publisher not discovered yet)."""
    gate = StampGate("wip/com_state", StampRules(sim_time=True))
    assert gate.admit(60_000_000, 0) == 60_000_000
    assert _fault(gate, WALL_NOW, 0) is StampFault.WRONG_CLOCK
    assert _fault(gate, 1004 * S, 4 * S) is StampFault.FUTURE  # once it runs
