"""``bag record``: subscribe to topics with raw (CDR) callbacks and write a rosbag2 MCAP bag.

* Topics: the given names, or every topic with ``--all`` (minus ``--exclude``).  A topic is
  subscribed as soon as a publisher appears (graph polled every ``discovery_period_s``).  Given
  names are resolved like the recorder node's own topics (a relative ``joint_states`` under
  namespace ``/robot1`` is ``/robot1/joint_states``; remapping applies); the bag holds fully
  qualified names, as rosbag2's.
* QoS: adapted to the publishers' offers like rosbag2 (reliable if every publisher is reliable,
  transient_local if every publisher is transient_local, so latched topics such as
  ``/robot_description`` and ``/wip/plan`` are received), keep-last with a deep queue
  (``--depth``, default 1000 = 1 s at 1 kHz) so a burst does not overwrite unread samples.  The
  publishers' offered profiles are stored per topic (``offered_qos_profiles``) for playback.
* Times: log time = receive time: the middleware's reception stamp of the sample (system
  clock), or the node's ``/clock`` time with ``--use-sim-time``; publish time = the
  ``std_msgs/Header`` stamp when the type starts with one and it is non-zero, else the receive
  time.
* Throughput: each executor wake-up drains every sample already queued on that subscription
  (one wait-set per burst instead of one per message).
* Stop: SIGINT/SIGTERM set a flag; the recorder then drains what is still queued, finishes the
  MCAP file and writes ``metadata.yaml``.  SIGKILL leaves the completed chunks (see
  :mod:`.writer`); ``bag reindex <bag>`` makes that bag readable by every reader again.
"""

from __future__ import annotations

import argparse
import re
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_topic_name import validate_topic_name

from wip_msgs_py import names
from wip_msgs_py.sync_ros import tear_down, wall_timer

from .rosglue import message_class, qos_to_dict, type_hash_string
from .writer import BagWriter, default_bag_name


class Recorder(Node):
    """Node that records topics into a :class:`.writer.BagWriter`.

    :param writer: an open bag writer.
    :param topics: topic names to record (relative ones resolved with the node's namespace);
        None records every topic.
    :param exclude: regular expression of topic names not to record.
    :param depth: keep-last depth of each subscription.
    :param use_sim_time: stamp log times with ``/clock``.
    :param discovery_period_s: graph polling period [s].
    """

    def __init__(
        self,
        writer: BagWriter,
        topics: list[str] | None = None,
        exclude: str | None = None,
        depth: int = 1000,
        use_sim_time: bool = False,
        discovery_period_s: float = 0.1,
        node_name: str = names.RECORDER_NODE,
    ) -> None:
        super().__init__(
            node_name,
            parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)],
            start_parameter_services=False,
        )
        self.writer = writer
        self._wanted = None if topics is None else {self.resolve_topic_name(t) for t in topics}
        self._exclude = re.compile(exclude) if exclude else None
        self._depth = int(depth)
        self._sim = use_sim_time
        self._subs: dict[str, Any] = {}
        self._offers: dict[str, list[dict[str, Any]]] = {}
        self._warned: set[str] = set()
        self.received = 0
        self._clock = self.get_clock()
        # Graph discovery runs on the steady clock: on sim time it would wait for a /clock
        # that it can only subscribe to once discovery has run.
        wall_timer(self, discovery_period_s, self._tick)
        self._discover()

    # --- discovery --------------------------------------------------------------------------
    def _wants(self, name: str) -> bool:
        if self._wanted is not None:
            return name in self._wanted
        return not (self._exclude is not None and self._exclude.search(name))

    def _tick(self) -> None:
        self._discover()
        self.writer.flush_if_due()

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if not self._wants(name):
                continue
            infos = self.get_publishers_info_by_topic(name)
            if name in self._subs:
                self._update_offers(name, infos)
                continue
            if not infos:
                continue
            if len(types) != 1:
                if name not in self._warned:
                    self._warned.add(name)
                    self.get_logger().warning(f"{name}: several types {types}, not recorded")
                continue
            self._subscribe(name, types[0], infos)

    def _update_offers(self, name: str, infos: list[Any]) -> None:
        offers = [qos_to_dict(i.qos_profile) for i in infos]
        known = self._offers[name]
        new = [o for o in offers if o not in known]
        if new:
            known.extend(new)
            self.writer.update_offered_qos(name, known)
            sub_qos = self._subs[name].qos_profile
            for o in new:
                if sub_qos.reliability == ReliabilityPolicy.RELIABLE and o["reliability"] != (
                    "reliable"
                ):
                    self.get_logger().warning(
                        f"{name}: a best-effort publisher appeared; the reliable recorder "
                        "subscription does not match it"
                    )

    def _subscribe(self, name: str, type_name: str, infos: list[Any]) -> None:
        offers = [qos_to_dict(i.qos_profile) for i in infos]
        reliable = all(o["reliability"] == "reliable" for o in offers)
        latched = all(o["durability"] == "transient_local" for o in offers)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self._depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        type_hash = next((type_hash_string(i.topic_type_hash) for i in infos), "")
        try:
            msg_type = message_class(type_name)
            self.writer.add_topic(name, type_name, offers, type_hash)
        except (LookupError, ImportError, AttributeError, ValueError) as exc:
            if name not in self._warned:
                self._warned.add(name)
                self.get_logger().error(f"{name}: cannot record {type_name}: {exc}")
            return
        self._offers[name] = offers
        holder: list[Any] = []
        callback = self._make_callback(name, holder)
        sub = self.create_subscription(msg_type, name, callback, qos, raw=True)
        holder.append(sub)
        self._subs[name] = sub
        self.get_logger().info(
            f"recording {name} [{type_name}] "
            f"({'reliable' if reliable else 'best_effort'}, "
            f"{'transient_local' if latched else 'volatile'}, depth {self._depth})"
        )

    # --- messages ---------------------------------------------------------------------------
    def _make_callback(
        self, name: str, holder: list[Any]
    ) -> Callable[[bytes, dict[str, Any]], None]:
        write = self.writer.write
        sim_now = self._clock.now
        sim = self._sim

        def store(data: bytes, info: dict[str, Any]) -> None:
            # Log time: the middleware's reception stamp (system clock), or /clock in sim time.
            t = sim_now().nanoseconds if sim else (info.get("received_timestamp") or time.time_ns())
            write(name, data, t)  # publish time: header stamp (see BagWriter.write)
            self.received += 1

        def callback(data: bytes, info: dict[str, Any]) -> None:
            store(data, info)
            # Drain the samples already queued on this subscription without another wait-set.
            sub = holder[0]
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, True)
                    if taken is None:
                        break
                    store(taken[0], taken[1])

        return callback

    def subscribed_topics(self) -> list[str]:
        """Topics currently being recorded."""
        return sorted(self._subs)


def run(ns: argparse.Namespace) -> int:
    """Run the recorder with parsed ``bag record`` arguments until SIGINT/SIGTERM."""
    if not ns.all and not ns.topics:
        raise SystemExit("bag record: give topic names or --all")
    for name in ns.topics:  # before the bag exists: a typo is one error line, not an empty bag
        try:
            validate_topic_name(name)
        except InvalidTopicNameException as exc:
            raise ValueError(f"{str(exc).splitlines()[0].rstrip(':')}: {name!r}") from None
    output = Path(ns.output) if ns.output else Path(default_bag_name())
    writer = BagWriter(
        output,
        chunk_size=ns.chunk_size,
        compression=ns.compression,
        flush_interval_s=ns.flush_interval,
    )
    stop = {"flag": False}

    def on_signal(signum: int, frame: object) -> None:
        stop["flag"] = True

    rclpy.init(args=ns.ros_args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    executor = None
    try:
        node = Recorder(
            writer,
            topics=None if ns.all else list(ns.topics),
            exclude=ns.exclude,
            depth=ns.depth,
            use_sim_time=ns.use_sim_time,
        )
        # not make_executor(): rclpy Jazzy's EventsExecutor fails ("null argument to internal
        # routine") on callbacks taking the message info, which give the log time here; the
        # callback drains its queue itself, so the wait set is rebuilt once per burst only.
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        print(f"recording to {output} (Ctrl-C to stop)", flush=True)
        deadline = None if ns.max_duration is None else time.monotonic() + ns.max_duration
        while not stop["flag"] and (deadline is None or time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.1)
        # Drain what is still queued in the subscriptions.
        quiet = 0
        while quiet < 2:
            before = node.received
            executor.spin_once(timeout_sec=0.05)
            quiet = quiet + 1 if node.received == before else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        writer.close()
        if node is not None:
            counts = {t: m.message_count for t, m in writer.topics.items()}
            print(f"wrote {writer.message_count} messages to {output}: {counts}", flush=True)
        tear_down(executor, node)
    return 0


def main(args: list[str] | None = None) -> int:
    """Entry point: ``bag record`` with ``args`` (defaults to ``sys.argv[1:]``)."""
    import sys

    from .cli import main as cli_main

    return cli_main(["record", *(sys.argv[1:] if args is None else args)])
