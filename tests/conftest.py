"""Test-wide settings: DDS stays on loopback and each test process gets its own ROS domain."""

from __future__ import annotations

import os

# Set before anything imports rclpy.  Domain ids 1..100 keep Fast DDS ports valid; the pid
# spreads parallel test processes (and parallel sessions) over different domains.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
