"""``bag play``: publish a bag's serialized messages at their recorded timing.

Each topic is published with the QoS its publishers offered while recording (the
``offered_qos_profiles`` of the bag, adapted like rosbag2: all offers equal -> that profile, so
latched topics are replayed transient_local with depth 1).  Options: ``--rate``, ``--loop``,
``--topics``, ``--clock [HZ]`` (publish bag time on ``/clock``), ``--delay`` and
``--wait-for-subscribers`` (start only once every publisher is matched, or after a timeout).
"""

from __future__ import annotations

import argparse
import signal
import time
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from wip_msgs_py.sync_ros import tear_down

from .metadata import playback_qos
from .playback import Playback
from .reader import BagMessage, BagReader
from .rosglue import dict_to_qos, message_class


class Player(Node):
    """Node owning one publisher per played topic (and ``/clock`` when asked).

    :param reader: the bag.
    :param topics: topics to play (all when None).
    :param clock: create a ``/clock`` publisher.
    :param node_kwargs: passed to ``rclpy.node.Node`` (e.g. ``context``).
    """

    def __init__(
        self,
        reader: BagReader,
        topics: list[str] | None = None,
        clock: bool = False,
        node_name: str = "wip_bag_player",
        **node_kwargs: Any,
    ) -> None:
        super().__init__(node_name, start_parameter_services=False, **node_kwargs)
        self.reader = reader
        self.info = reader.info()
        wanted = None if topics is None else set(topics)
        self.topics = [t for t in self.info.topics if wanted is None or t.name in wanted]
        self._pubs = {}
        for t in self.topics:
            qos = dict_to_qos(playback_qos(t.offered_qos_profiles))
            self._pubs[t.name] = self.create_publisher(message_class(t.type), t.name, qos)
        self._clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock

            from wip_msgs_py.qos import clock_qos

            self._clock_pub = self.create_publisher(Clock, "/clock", clock_qos())
            self._clock_msg = Clock()

    def publish(self, message: BagMessage) -> None:
        """Publish one recorded message (raw CDR bytes)."""
        self._pubs[message.topic].publish(message.data)

    def publish_clock(self, t_ns: int) -> None:
        """Publish ``t_ns`` on ``/clock``."""
        if self._clock_pub is not None:
            sec, nanosec = divmod(int(t_ns), 1_000_000_000)
            self._clock_msg.clock.sec = sec
            self._clock_msg.clock.nanosec = nanosec
            self._clock_pub.publish(self._clock_msg)

    def wait_for_subscribers(
        self, timeout_s: float, should_stop: Callable[[], bool] = lambda: False
    ) -> bool:
        """Wait until every topic publisher has a matched subscription; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not should_stop():
            if all(p.get_subscription_count() > 0 for p in self._pubs.values()):
                return True
            time.sleep(0.01)
        return False

    def play(
        self,
        rate: float = 1.0,
        loop: bool = False,
        clock_hz: float = 0.0,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> int:
        """Play the bag (until done or ``should_stop()``); return the messages published."""
        names = [t.name for t in self.topics]
        playback = Playback(
            lambda: self.reader.messages(names),
            start_ns=self.info.start_ns,
            rate=rate,
            loop=loop,
            clock_hz=clock_hz if self._clock_pub is not None else 0.0,
        )
        n = playback.run(
            self.publish, self.publish_clock, lambda: should_stop() or not self.context.ok()
        )
        return n

    def wait_for_all_acked(self, timeout_s: float = 2.0) -> bool:
        """Wait until reliable subscribers acknowledged everything published (before exit)."""
        from rclpy.duration import Duration

        return all(
            p.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9)))
            for p in self._pubs.values()
        )


def run(ns: argparse.Namespace) -> int:
    """Play a bag with parsed ``bag play`` arguments."""
    reader = BagReader(ns.bag)
    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    rclpy.init(args=ns.ros_args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        node = Player(reader, topics=ns.topics or None, clock=ns.clock is not None)
        stopped = lambda: stop["flag"]  # noqa: E731
        if ns.wait_for_subscribers and not node.wait_for_subscribers(
            ns.wait_for_subscribers, stopped
        ):
            node.get_logger().warning("not every topic has a subscriber; playing anyway")
        end = time.monotonic() + ns.delay
        while time.monotonic() < end and not stopped():
            time.sleep(min(0.05, max(0.0, end - time.monotonic())))
        n = node.play(rate=ns.rate, loop=ns.loop, clock_hz=ns.clock or 0.0, should_stop=stopped)
        if not stop["flag"]:  # let reliable subscribers get the tail before exiting
            node.wait_for_all_acked()
        print(f"published {n} messages", flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        tear_down(None, node)
    return 0


def main(args: list[str] | None = None) -> int:
    """Entry point: ``bag play`` with ``args`` (defaults to ``sys.argv[1:]``)."""
    import sys

    from .cli import main as cli_main

    return cli_main(["play", *(sys.argv[1:] if args is None else args)])
