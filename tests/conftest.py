"""Test-wide settings: DDS stays on loopback and each test process gets its own ROS domain; a
test starts DDS only under ``@pytest.mark.dds`` (what ``make test-fast`` leaves out)."""

from __future__ import annotations

import os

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
