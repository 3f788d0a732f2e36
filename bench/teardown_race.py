"""Do nodes stopped all at once tear down cleanly?  Fast DDS, measured (``docs/faults.md``).

Each round starts ``--peers`` node processes, each with ``--endpoints`` publishers and as many
subscriptions on shared topics (so every peer matches every other), publishing every 2 ms and
run by :func:`wip_msgs_py.sync_ros.run_node` as the stack's nodes are; after 0.5 s every peer
gets SIGINT at once, so each deletes its participant while the others' endpoints leave.  Each
stop is counted as clean (exit 0), bounded (exit 1 after ``TEARDOWN_TIMEOUT_S``: faulthandler's
"Timeout" dump, the teardown's watchdog), or hung (still running 20 s after SIGINT; its
threads' native stacks, where gdb is installed, go to ``--stacks DIR``).

    ROS_DOMAIN_ID=71 .venv/bin/python bench/teardown_race.py --rounds 300

Not a test: the spin in Fast DDS's participant deletion is a race (a few stops in a thousand).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rclpy.node import Node
from std_msgs.msg import Float64MultiArray
from wip_msgs_py.sync_ros import run_node
from wip_sim_bridge.bringup.supervisor import native_stacks

HUNG_AFTER_S = 20.0


class Peer(Node):
    """``endpoints`` publishers and subscriptions on topics ``t0``.. shared by every peer."""

    def __init__(self, index: int, endpoints: int) -> None:
        super().__init__(f"teardown_peer_{index}")
        pubs = [self.create_publisher(Float64MultiArray, f"t{i}", 10) for i in range(endpoints)]
        for i in range(endpoints):
            self.create_subscription(Float64MultiArray, f"t{i}", lambda _m: None, 10)
        msg = Float64MultiArray(data=[0.0] * 20)
        self.create_timer(0.002, lambda: [p.publish(msg) for p in pubs])
        print("up", flush=True)


def _round(args: argparse.Namespace, k: int, counts: dict[str, int]) -> None:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [sys.executable, __file__, "--peer", "--endpoints", str(args.endpoints)]
    peers = [
        subprocess.Popen(
            [*cmd, "--index", str(i)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            text=True,
        )
        for i in range(args.peers)
    ]
    for p in peers:
        assert p.stdout is not None
        p.stdout.readline()
    time.sleep(0.5)
    for p in peers:
        p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + HUNG_AFTER_S
    for p in peers:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            counts["hung"] += 1
            if args.stacks is not None:
                args.stacks.mkdir(parents=True, exist_ok=True)
                (args.stacks / f"round{k}_pid{p.pid}.txt").write_text(native_stacks(p.pid))
            p.kill()
            p.wait()
            continue
        assert p.stdout is not None
        out = p.stdout.read()
        if p.returncode == 0:
            counts["clean"] += 1
        elif p.returncode == 1 and "Timeout (" in out:
            counts["bounded"] += 1
        else:
            counts["other"] += 1
            print(f"round {k}: exit {p.returncode}:\n{out[-2000:]}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=100)
    parser.add_argument("--peers", type=int, default=3)
    parser.add_argument("--endpoints", type=int, default=20)
    parser.add_argument("--stacks", type=Path, help="folder for the native stacks of hung peers")
    parser.add_argument("--peer", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.peer:
        run_node(lambda: Peer(args.index, args.endpoints), [])
        return
    counts = {"clean": 0, "bounded": 0, "hung": 0, "other": 0}
    t0 = time.monotonic()
    for k in range(args.rounds):
        _round(args, k, counts)
    print(
        json.dumps(
            {
                "rounds": args.rounds,
                "stops": args.rounds * args.peers,
                **counts,
                "wall_s": round(time.monotonic() - t0),
            }
        )
    )


if __name__ == "__main__":
    main()
