"""Test-wide settings: DDS stays on loopback and each test process gets its own ROS domain; a
test starts DDS only under ``@pytest.mark.dds`` (what ``make test-fast`` leaves out).

Shared fixtures: what several test modules build the same way is built here, once per session.
Helper modules of ``tests/`` (``golden_ticks``, ``fault_runs``, ``rosbag2_oracle``,
``send_goals``, ``test_stack``'s runs) import by their plain names: ``tests/`` has no
``__init__.py``, so pytest's default ``prepend`` import mode puts it on ``sys.path`` when it
loads this file, before any test module (no ``sys.path`` edits in the modules).
"""

from __future__ import annotations

import os

import numpy as np
import pytest

# Set before anything imports rclpy.  Domain ids 1..100 keep Fast DDS ports valid; the pid
# spreads parallel test processes (and parallel sessions) over different domains.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

NO_DDS_DOMAIN = "none: the test lacks @pytest.mark.dds"
"""``ROS_DOMAIN_ID`` of a test without the ``dds`` marker: not a number, so rcl refuses to
initialise in any process the test starts."""


@pytest.fixture(autouse=True)
def _dds_only_under_the_marker(
    request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Fail a test without ``@pytest.mark.dds`` that initialises rclpy, in this process (its
    ``Context.init`` fails the test) or in a process it starts (no valid ``ROS_DOMAIN_ID``)."""
    if request.node.get_closest_marker("dds") is not None:
        return
    from rclpy.context import Context

    nodeid = request.node.nodeid

    def refuse(*args: object, **kwargs: object) -> None:
        pytest.fail(f"{nodeid} initialises rclpy (DDS) without @pytest.mark.dds", pytrace=False)

    monkeypatch.setattr(Context, "init", refuse)
    monkeypatch.setenv("ROS_DOMAIN_ID", NO_DDS_DOMAIN)


@pytest.fixture(scope="session")
def planar_paper_plan():
    """The paper's planar task, planned once: DDP (eq. 6) with [8]'s settings on the simplified
    planar model with [8]'s parameters, x 0 -> 5 m in t_f = 20 s; returns ``(planner, plan)``.
    The plan's arrays are read-only: a test that changes them would change the others' plan."""
    from wip_planner.params import WipParameters
    from wip_planner.planner import DdpPlanner, PlannerSettings

    planner = DdpPlanner(WipParameters(), PlannerSettings(), planar=True)
    plan = planner.plan(np.zeros(4), planner.goal_state(5.0))
    for array in (plan.times_s, plan.X, plan.U, plan.K_ddp):
        array.flags.writeable = False
    return planner, plan
