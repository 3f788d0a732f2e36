"""The wbc's choice of balance reference per state (wip_wbc.balance_input, ROS-free)."""

from __future__ import annotations

import pytest
from wip_wbc.balance_input import BalanceInput
from wip_wbc.controllers import BalanceReference

MS = 1_000_000
CMD = BalanceReference(0.1, 0.2, 0.5, 3.0)


def test_the_exact_command_is_used_as_is():
    b = BalanceInput(period_s=0.1, wait_s=0.0, timeout_s=0.3)
    b.push(100 * MS, CMD)
    choice = b.reference_at(100 * MS, wall_s=0.0)
    assert choice.reference == CMD and choice.ready and choice.transition == ""
    assert b.age_ns == 0


def test_between_commands_the_newest_is_propagated_with_theta_ddot_held():
    b = BalanceInput(period_s=0.1, wait_s=0.0, timeout_s=0.3)
    b.push(100 * MS, CMD)
    choice = b.reference_at(150 * MS, wall_s=0.0)
    assert choice.ready and b.age_ns == 50 * MS
    assert choice.reference == CMD.propagate(0.05)
    assert choice.reference.theta == pytest.approx(0.1 + 0.2 * 0.05 + 0.5 * 0.05**2 / 2)


def test_before_any_command_the_controller_runs_without_one():
    b = BalanceInput(period_s=0.1, wait_s=0.0, timeout_s=0.3)
    choice = b.reference_at(30 * MS, 0.0)
    assert choice.reference is None and choice.ready and b.age_ns is None


def test_at_a_boundary_it_waits_up_to_balance_wait_s_then_goes_on():
    b = BalanceInput(period_s=0.1, wait_s=2.0, timeout_s=0.3)
    b.push(100 * MS, CMD)
    assert not b.reference_at(200 * MS, wall_s=10.0).ready  # the boundary's command not yet
    assert b.waited_s(11.5) == pytest.approx(1.5)
    assert not b.reference_at(200 * MS, wall_s=11.9).ready
    late = b.reference_at(200 * MS, wall_s=12.0)  # waited 2 s: the newest, propagated
    assert late.ready and late.reference == CMD.propagate(0.1)
    b.answered()
    assert b.waited_s(12.5) is None
    # not a boundary: no wait at all
    assert b.reference_at(210 * MS, wall_s=13.0).ready


def test_the_boundary_command_arriving_ends_the_wait():
    b = BalanceInput(period_s=0.1, wait_s=30.0, timeout_s=0.3)
    assert not b.reference_at(100 * MS, wall_s=0.0).ready
    b.push(100 * MS, CMD)
    assert b.reference_at(100 * MS, wall_s=0.1).reference == CMD


def test_a_command_older_than_the_timeout_engages_the_stale_hold_once_and_a_fresh_one_ends_it():
    b = BalanceInput(period_s=0.0, wait_s=0.0, timeout_s=0.3)
    b.push(0, CMD)
    assert b.reference_at(300 * MS, 0.0).transition == ""  # exactly the timeout: still fresh
    stale = b.reference_at(310 * MS, 0.0)
    assert stale.transition == "stale" and stale.reference == BalanceReference()
    assert b.stale and b.stale_events == 1 and b.age_ns == 310 * MS
    again = b.reference_at(320 * MS, 0.0)
    assert again.transition == "" and again.reference == BalanceReference()
    assert b.stale_events == 1
    b.push(330 * MS, CMD)
    back = b.reference_at(340 * MS, 0.0)
    assert back.transition == "fresh" and back.reference == CMD.propagate(0.01)
    assert not b.stale and b.stale_events == 1


@pytest.mark.parametrize(
    "period_s, wait_s, timeout_s", [(0.1, 0.0, 0.0), (0.1, 0.0, float("nan")), (-0.1, 0.0, 0.3)]
)
def test_bad_settings_are_rejected(period_s, wait_s, timeout_s):
    with pytest.raises(ValueError):
        BalanceInput(period_s, wait_s, timeout_s)
