"""The floor of the stack's DDS lockstep: a bare two-process rclpy round trip.

``dds_pingpong.py pong`` answers every ``joint_states`` message (sensor_msgs/JointState with the
Krang sim's actuated joints: names, positions, velocities, efforts) with one
``wbc/effort_command`` (sensor_msgs/JointState: names and efforts) carrying the same stamp.
``dds_pingpong.py ping --rounds N`` sends a state, waits for the answer to it, then sends the
next one: the lockstep exchange of ``sim_node`` and its low level, with nothing else in it.  It
prints one JSON line, ``{"round_trips_per_s": ...}``: N rounds (after ``--warmup`` rounds) per
wall second.

Both sides use the stack's topics and QoS (:mod:`wip_msgs_py.qos`), its executor
(:func:`wip_msgs_py.sync_ros.make_executor`, rclpy's EventsExecutor) and ``spin_once`` loops, as
the nodes do (``EventsExecutor.spin()`` can hang).  Per round they do no validation, no
conversion and no arithmetic: with ``--transport raw`` (default, what ``sim_node`` and
``wbc_node`` do for these topics) each side publishes a message serialized once at start-up
with the new stamp spliced in, and takes the other's serialized; with ``--transport objects``
they publish and take rclpy message objects (one of each, reused).
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
import time

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import run_node

from wip_msgs_py import names

STAMP_AT = 4
"""Byte offset of ``header.stamp`` (int32 sec, uint32 nanosec) after the CDR encapsulation."""
_STAMP = struct.Struct("<iI")
ROUND_NS = 1_000_000
"""Stamp step between rounds (a 1 kHz sim clock)."""
MATCH_RETRY_S = 0.2
"""Wall seconds the first state waits for its answer before it is sent again (late match)."""


def _joint_state(joints: tuple[str, ...], fields: tuple[str, ...]) -> JointState:
    msg = JointState()
    msg.name = list(joints)
    for f in fields:
        setattr(msg, f, [0.1 * i for i in range(len(joints))])
    return msg


def _splice(template: bytes, stamp_ns: int) -> bytes:
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return template[:STAMP_AT] + _STAMP.pack(sec, nsec) + template[STAMP_AT + _STAMP.size :]


def _stamp_ns(data: bytes) -> int:
    sec, nsec = _STAMP.unpack_from(data, STAMP_AT)
    return sec * 1_000_000_000 + nsec


class Pong(Node):
    """Answers each state with an effort message of the same stamp."""

    def __init__(self, joints: tuple[str, ...], raw: bool) -> None:
        super().__init__("pingpong_pong")
        self._reply = _joint_state(joints, ("effort",))
        self._template = bytes(serialize_message(self._reply))
        self._pub = self.create_publisher(
            JointState, names.EFFORT_COMMAND, qos_for(names.EFFORT_COMMAND)
        )
        callback = self._on_raw if raw else self._on_msg
        self.create_subscription(
            JointState, names.JOINT_STATES, callback, qos_for(names.JOINT_STATES), raw=raw
        )

    def _on_raw(self, data: bytes) -> None:
        self._pub.publish(
            self._template[:STAMP_AT]
            + data[STAMP_AT : STAMP_AT + _STAMP.size]
            + self._template[STAMP_AT + _STAMP.size :]
        )

    def _on_msg(self, msg: JointState) -> None:
        self._reply.header.stamp = msg.header.stamp
        self._pub.publish(self._reply)


class Ping(Node):
    """Sends a state, waits for its answer, repeats."""

    def __init__(self, joints: tuple[str, ...], raw: bool) -> None:
        super().__init__("pingpong_ping")
        self._raw = raw
        self._msg = _joint_state(joints, ("position", "velocity", "effort"))
        self._template = bytes(serialize_message(self._msg))
        self.answered_ns = -1
        self._pub = self.create_publisher(
            JointState, names.JOINT_STATES, qos_for(names.JOINT_STATES)
        )
        callback = self._on_raw if raw else self._on_msg
        self.create_subscription(
            JointState, names.EFFORT_COMMAND, callback, qos_for(names.EFFORT_COMMAND), raw=raw
        )

    def _on_raw(self, data: bytes) -> None:
        self.answered_ns = _stamp_ns(data)

    def _on_msg(self, msg: JointState) -> None:
        self.answered_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def send(self, stamp_ns: int) -> None:
        """Publish the state stamped ``stamp_ns``."""
        if self._raw:
            self._pub.publish(_splice(self._template, stamp_ns))
            return
        self._msg.header.stamp.sec, self._msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self._pub.publish(self._msg)

    def round_trips(self, executor: Executor, first: int, count: int) -> int:
        """``count`` lockstep rounds from round ``first``; the next round's number."""
        for k in range(first, first + count):
            stamp = k * ROUND_NS
            self.send(stamp)
            while self.answered_ns != stamp:
                executor.spin_once(timeout_sec=0.1)
        return first + count

    def first_answer(self, executor: Executor, timeout_s: float) -> int:
        """Send states until one is answered (the endpoints matched); the next round's number."""
        deadline = time.monotonic() + timeout_s
        k = 1
        while time.monotonic() < deadline:
            self.send(k * ROUND_NS)
            retry = time.monotonic() + MATCH_RETRY_S
            while time.monotonic() < retry:
                executor.spin_once(timeout_sec=0.02)
                if self.answered_ns == k * ROUND_NS:
                    return k + 1
            k += 1
        raise TimeoutError(f"no answer from the pong process within {timeout_s} s")


def main(argv: list[str] | None = None) -> None:
    """``dds_pingpong.py {ping,pong} [--rounds N] [--warmup N] [--transport raw|objects]``."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("role", choices=("ping", "pong"))
    parser.add_argument("--rounds", type=int, default=3000, help="measured round trips")
    parser.add_argument("--warmup", type=int, default=300, help="round trips before measuring")
    parser.add_argument("--transport", choices=("raw", "objects"), default="raw")
    parser.add_argument("--robot", default="krang", help="whose actuated joints the state has")
    parser.add_argument("--match-timeout", type=float, default=60.0, help="wall seconds")
    ns = parser.parse_args(sys.argv[1:] if argv is None else argv)
    from wip_sim_bridge.scene import actuated_joint_names

    joints = actuated_joint_names(ns.robot)
    raw = ns.transport == "raw"
    if ns.role == "pong":
        run_node(lambda: Pong(joints, raw), [])
        return

    def measure(executor: Executor, node: Node) -> None:
        assert isinstance(node, Ping)
        k = node.first_answer(executor, ns.match_timeout)
        k = node.round_trips(executor, k, ns.warmup)
        t0 = time.perf_counter()
        node.round_trips(executor, k, ns.rounds)
        wall_s = time.perf_counter() - t0
        print(json.dumps({"round_trips_per_s": ns.rounds / wall_s, "joints": len(joints)}))

    run_node(lambda: Ping(joints, raw), [], spin=measure)


if __name__ == "__main__":
    main()
