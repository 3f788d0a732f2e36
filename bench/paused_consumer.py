"""Does a paused subscriber stall its publisher?  Fast DDS, measured (``docs/faults.md``).

A publisher process sends a JointState of the 18 joints on two reliable topics (keep-last 10,
the contract's state QoS) at up to 1 kHz to a subscriber process, which is paused (SIGSTOP)
for 0.2 s, resumed for 50 to 150 ms, ``--cycles`` times.  It counts the pauses during which one
``publish()`` call took more than 100 ms, and the longest call, once with the subscriber's
subscriptions reliable and once best-effort (the writers stay reliable in both).

    .venv/bin/python bench/paused_consumer.py --cycles 150

Not a test: the stall is a race (a few percent of the pauses), so a short run may see none.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

TOPICS = ("paused_consumer_a", "paused_consumer_b")
STALL_S = 0.1


def _qos(reliability: ReliabilityPolicy) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=reliability)


def subscriber(reliability: str) -> None:
    """The consumer: takes both topics, with a little work per message."""
    rclpy.init()
    node = rclpy.create_node("paused_consumer_sub")
    qos = _qos(ReliabilityPolicy[reliability])
    for topic in TOPICS:
        node.create_subscription(JointState, topic, lambda _m: sum(range(2000)), qos)
    with contextlib.suppress(KeyboardInterrupt, ExternalShutdownException):
        rclpy.spin(node)


def publisher(reliability: str, cycles: int) -> dict[str, float | int | str]:
    """Publish through ``cycles`` pauses of a subscriber with ``reliability``; the counts."""
    node = rclpy.create_node("paused_consumer_pub")
    pubs = [node.create_publisher(JointState, t, _qos(ReliabilityPolicy.RELIABLE)) for t in TOPICS]
    sub = subprocess.Popen([sys.executable, __file__, "--subscriber", reliability])
    try:
        while any(p.get_subscription_count() < 1 for p in pubs):
            time.sleep(0.05)
        time.sleep(1.0)
        msg = JointState()
        msg.name = [f"joint_{i}" for i in range(18)]
        msg.position, msg.velocity, msg.effort = [0.1] * 18, [0.2] * 18, [0.3] * 18
        stalled, worst = 0, 0.0
        for c in range(cycles):
            os.kill(sub.pid, signal.SIGSTOP)
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                t0 = time.monotonic()
                for p in pubs:
                    p.publish(msg)
                took = time.monotonic() - t0
                worst = max(worst, took)
                if took > STALL_S:
                    stalled += 1
                    break
                time.sleep(0.001)
            os.kill(sub.pid, signal.SIGCONT)
            end = time.monotonic() + 0.05 + 0.05 * (c % 3)
            while time.monotonic() < end:
                for p in pubs:
                    p.publish(msg)
                time.sleep(0.001)
    finally:
        os.kill(sub.pid, signal.SIGCONT)
        sub.terminate()
        sub.wait()
        node.destroy_node()
    return {
        "subscriber": reliability.lower(),
        "pauses": cycles,
        "pauses_with_a_stalled_publish": stalled,
        "longest_publish_ms": round(worst * 1e3, 1),
    }


def main() -> None:
    """Both reliabilities, one line each, then a JSON list."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=150, help="pauses per reliability")
    parser.add_argument("--subscriber", choices=("RELIABLE", "BEST_EFFORT"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.subscriber:
        subscriber(args.subscriber)
        return
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    try:
        results = [publisher(r, args.cycles) for r in ("RELIABLE", "BEST_EFFORT")]
    finally:
        rclpy.try_shutdown()
    for r in results:
        print(
            f"{r['subscriber']:>12} subscriber: {r['pauses_with_a_stalled_publish']} of "
            f"{r['pauses']} pauses stalled a publish (> {STALL_S * 1e3:.0f} ms); longest "
            f"{r['longest_publish_ms']} ms"
        )
    print(json.dumps(results))


if __name__ == "__main__":
    main()
