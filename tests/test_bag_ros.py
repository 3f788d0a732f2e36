"""``bag record`` / ``bag play`` over DDS (loopback): counts at >= 1 kHz, SIGKILL, QoS, timing,
and a recorded stack run checked against rosbag2 Jazzy's format (:mod:`rosbag2_oracle`)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosbag2_oracle import metadata_differences, oracle_metadata, rosbags_qos  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_stack import RESPONDER, run_bringup  # noqa: E402
from wip_msgs_py.bag import BagReader, BagWriter, qos_profile, read_info, read_metadata  # noqa: E402
from wip_msgs_py.bag.rosglue import iter_deserialized  # noqa: E402
from wip_msgs_py.qos import clock_qos, default_qos, latched_qos, state_qos  # noqa: E402

from wip_msgs_py import names  # noqa: E402

pytestmark = pytest.mark.dds
S = 1_000_000_000
BAG_CLI = [sys.executable, "-m", "wip_msgs_py.bag.cli"]
# Topics under a per-process namespace: other processes may share this ROS domain.
NS = f"/bagtest_{os.getpid()}"
JOINT_STATES = names.resolve_topic(names.JOINT_STATES, NS)
EFFORT = names.resolve_topic(names.EFFORT_COMMAND, NS)
ROBOT_DESCRIPTION = names.resolve_topic(names.ROBOT_DESCRIPTION, NS)
TEXT = NS + "/wip/test_text"
CLOCK = NS + names.CLOCK
TOPIC_A, TOPIC_B = NS + "/a", NS + "/b"
REMAP_CLOCK = ["--ros-args", "-r", f"{names.CLOCK}:={CLOCK}"]


@pytest.fixture
def ros():
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bag_test", context=ctx, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _joint_state(k: int, n_joints: int = 19) -> bytes:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(10 * S + k * 1_000_000, S)
    msg.header.frame_id = "base_link"
    msg.name = [f"joint_{j}" for j in range(n_joints)]
    msg.position = [float(k)] + [0.1 * j for j in range(1, n_joints)]
    msg.velocity = [0.0] * n_joints
    msg.effort = [float(-k)] * n_joints
    return serialize_message(msg)


def _string(text: str) -> bytes:
    return serialize_message(String(data=text))


class Recorder:
    """``bag record`` in a subprocess (always killed at the end)."""

    def __init__(self, out: Path, *args: str) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            [*BAG_CLI, "record", "-o", str(out), *args],
            env=dict(os.environ),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def stop(self, sig: int = signal.SIGINT) -> str:
        self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=30)
        return out

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=30)


def _wait_matched(publishers, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not all(p.get_subscription_count() > 0 for p in publishers):
        assert time.monotonic() < deadline, "recorder never subscribed"
        time.sleep(0.01)
    time.sleep(0.2)  # let the reverse match (reader -> writer) settle too


def _publish_paced(schedule, rate_hz: float, on_step=None) -> float:
    """Publish ``schedule[k]`` (a list of (publisher, bytes)) at ``rate_hz``; return achieved Hz."""
    start = time.monotonic()
    for k, batch in enumerate(schedule):
        delay = start + k / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for pub, data in batch:
            pub.publish(data)
        if on_step is not None:
            on_step(k)
    return len(schedule) / (time.monotonic() - start)


def test_record_counts_equal_publisher_counters_at_1khz(ros, tmp_path):
    node, _ = ros
    latched = node.create_publisher(String, ROBOT_DESCRIPTION, latched_qos())
    urdf = _string("<robot name='krang'/>")
    latched.publish(urdf)  # before the recorder exists: only transient_local gets it
    js = node.create_publisher(JointState, JOINT_STATES, state_qos())
    eff = node.create_publisher(JointState, EFFORT, state_qos())
    diag = node.create_publisher(String, TEXT, default_qos())
    n = 2000  # 2 s at 1 kHz on both high-rate topics
    payloads = [_joint_state(k) for k in range(n)]
    texts = [_string(f"status {k}") for k in range(0, n, 50)]
    schedule = [
        [(js, p), (eff, p)] + ([(diag, texts[k // 50])] if k % 50 == 0 else [])
        for k, p in enumerate(payloads)
    ]
    bag = tmp_path / "rate"
    topics = [JOINT_STATES, EFFORT, ROBOT_DESCRIPTION, TEXT]
    with Recorder(bag, *topics) as rec:
        _wait_matched([js, eff, diag, latched])
        achieved = _publish_paced(schedule, 1000.0)
        for p in (js, eff, diag):
            assert p.wait_for_all_acked(Duration(seconds=10))
        log = rec.stop()
    assert rec.proc.returncode == 0, log
    print(f"publisher rate {achieved:.0f} Hz per topic; recorder: {log.strip().splitlines()[-1]}")
    assert achieved >= 900  # paced at 1 kHz; bursts catch up when the CPU is shared
    info = read_info(bag)
    assert info.counts() == {
        JOINT_STATES: n,
        EFFORT: n,
        ROBOT_DESCRIPTION: 1,
        TEXT: len(texts),
    }
    reader = BagReader(bag)
    by_topic: dict[str, list[bytes]] = {}
    for m in reader.messages():
        by_topic.setdefault(m.topic, []).append(m.data)
    assert by_topic[JOINT_STATES] == payloads  # identical bytes, in order
    assert by_topic[EFFORT] == payloads
    # DDS pads a serialized payload to a multiple of 4 bytes; the bag keeps it as received.
    (got_urdf,) = by_topic[ROBOT_DESCRIPTION]
    assert got_urdf == urdf + bytes(-len(urdf) % 4)
    md = {t.name: t for t in read_metadata(bag).topics}
    (offer,) = md[ROBOT_DESCRIPTION].offered_qos_profiles
    assert offer["durability"] == "transient_local"  # (discovery does not carry the depth)
    (offer,) = md[JOINT_STATES].offered_qos_profiles
    assert offer["reliability"] == "reliable" and offer["durability"] == "volatile"
    assert md[JOINT_STATES].type_description_hash.startswith("RIHS01_")
    # publish time = header stamp, log time = receive time (wall clock here)
    first = next(reader.messages([JOINT_STATES]))
    assert first.publish_time_ns == 10 * S and abs(first.log_time_ns - time.time_ns()) < 600 * S
    # replay helper: deserialized messages for feeding a node
    replay = list(iter_deserialized(bag, [JOINT_STATES], stamp="publish"))
    assert len(replay) == n and isinstance(replay[5].msg, JointState)
    assert replay[5].msg.position[0] == 5.0 and replay[5].stamp_ns == 10 * S + 5_000_000


def test_sigkill_leaves_a_bag_that_bag_reindex_alone_makes_readable(ros, tmp_path):
    """A recorder killed with SIGKILL: the complete chunks are a prefix of what was sent, and
    the one command ``bag reindex <bag>`` gives a bag that rosbags opens (complete MCAP file and
    a metadata.yaml equal, field by field, to rosbags' own for the same topics and messages)."""
    node, _ = ros
    js = node.create_publisher(JointState, JOINT_STATES, state_qos())
    payloads = [_joint_state(k, n_joints=4) for k in range(1500)]
    bag = tmp_path / "killed"
    with Recorder(bag, JOINT_STATES, "--chunk-size", "8192", "--flush-interval", "0.1") as rec:
        _wait_matched([js])

        def kill_at(k: int) -> None:
            if k == 1000:
                rec.proc.send_signal(signal.SIGKILL)

        _publish_paced([[(js, p)] for p in payloads], 1000.0, on_step=kill_at)
        rec.proc.communicate(timeout=30)
    assert rec.proc.returncode == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    got = [m.data for m in BagReader(bag).messages()]
    assert len(got) >= 300, len(got)  # chunks written every 0.1 s (or 8 KiB) until the kill
    assert got == payloads[: len(got)]  # a prefix of what was sent
    info = read_info(bag)
    assert not info.files[0].has_summary and info.message_count == len(got)
    out = subprocess.run(
        [*BAG_CLI, "info", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert out.returncode == 0 and "no summary" in out.stdout and str(len(got)) in out.stdout
    out = subprocess.run(
        [*BAG_CLI, "reindex", str(bag)],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert out.returncode == 0, out.stderr
    md = read_metadata(bag)
    assert md.message_count == len(got) and md.topics[0].name == JOINT_STATES
    assert md.topics[0].offered_qos_profiles[0]["reliability"] == "reliable"
    assert md.topics[0].type_description_hash.startswith("RIHS01_")
    assert read_info(bag).files[0].has_summary  # a complete MCAP file again
    assert [m.data for m in BagReader(bag).messages()] == got
    ours = yaml.safe_load((bag / "metadata.yaml").read_text())
    assert metadata_differences(ours, oracle_metadata(bag, tmp_path / "oracle")) == []
    rosbags = pytest.importorskip("rosbags.rosbag2")
    with rosbags.Reader(bag) as reader:
        assert reader.message_count == len(got)
        assert [bytes(raw) for _, _, raw in reader.messages()] == got


def test_record_resolves_relative_topic_names_in_its_namespace(ros, tmp_path):
    """``bag record joint_states`` in namespace NS records ``NS/joint_states``, under that fully
    qualified name (rosbag2's)."""
    node, _ = ros
    js = node.create_publisher(JointState, f"{NS}/joint_states", state_qos())
    payloads = [_joint_state(k, n_joints=2) for k in range(20)]
    bag = tmp_path / "ns"
    with Recorder(bag, "joint_states", "--ros-args", "-r", f"__ns:={NS}") as rec:
        _wait_matched([js])
        _publish_paced([[(js, p)] for p in payloads], 200.0)
        assert js.wait_for_all_acked(Duration(seconds=10))
        log = rec.stop()
    assert rec.proc.returncode == 0, log
    assert read_info(bag).counts() == {f"{NS}/joint_states": 20}
    assert [m.data for m in BagReader(bag).messages()] == payloads


def _absolute(name: str) -> str:
    return "/" + name.lstrip("/")


def test_recorded_stack_run_is_a_rosbag2_jazzy_bag(tmp_path):
    """A lockstep sim + responder run recorded by bringup's recorder (``bag record --all``):
    every topic of its metadata.yaml equals, field by field (structure, value types, values),
    what rosbags' rosbag2 v9 writer writes for the same topics, types, type hashes, offered
    QoS and messages; rosbags opens the bag and reads the same topics, QoS and payloads."""
    d = tmp_path / "run"
    args = ("--scenario", "push", "--duration", "0.3", "--record", str(d / "bag"))
    s = run_bringup(d, *RESPONDER, *args)
    assert s["children_exit_codes"] == {"responder": 0, "sim": 0, "recorder": 0}, s["_output"]
    bag = d / "bag"
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap", "metadata.yaml"]
    ours = yaml.safe_load((bag / "metadata.yaml").read_text())
    assert metadata_differences(ours, oracle_metadata(bag, tmp_path / "oracle")) == []
    md = read_metadata(bag)
    topics = {t.name: t for t in md.topics}
    stack = {names.JOINT_STATES, names.IMU, names.ODOM, names.CLOCK, names.EFFORT_COMMAND}
    stack |= {names.ROBOT_DESCRIPTION, names.DIAGNOSTICS}
    assert {_absolute(n) for n in stack} <= set(topics), sorted(topics)  # fully qualified
    assert all(t.message_count for n, t in topics.items() if n in {_absolute(x) for x in stack})
    assert all(t.offered_qos_profiles and t.type_description_hash for t in md.topics)
    rosbags = pytest.importorskip("rosbags.rosbag2")
    with rosbags.Reader(bag) as reader:
        assert reader.message_count == md.message_count
        for c in reader.connections:
            t = topics[c.topic]
            assert (c.msgtype, c.digest, c.msgcount) == (
                t.type,
                t.type_description_hash,
                t.message_count,
            )
            assert c.ext.offered_qos_profiles == [rosbags_qos(p) for p in t.offered_qos_profiles]
        theirs = sorted((t, c.topic, bytes(raw)) for c, t, raw in reader.messages())
    assert theirs == sorted((m.log_time_ns, m.topic, m.data) for m in BagReader(bag).messages())


def test_record_with_sim_time_stamps_with_clock(ros, tmp_path):
    node, _ = ros
    clock_pub = node.create_publisher(Clock, CLOCK, clock_qos())
    js = node.create_publisher(JointState, JOINT_STATES, state_qos())
    clock = Clock()
    sim_ns = 1000 * S

    def tick() -> None:
        nonlocal sim_ns
        sim_ns += 10_000_000
        clock.clock.sec, clock.clock.nanosec = divmod(sim_ns, S)
        clock_pub.publish(clock)

    bag = tmp_path / "sim"
    with Recorder(bag, JOINT_STATES, "--use-sim-time", *REMAP_CLOCK) as rec:
        deadline = time.monotonic() + 20
        while js.get_subscription_count() == 0 or clock_pub.get_subscription_count() == 0:
            assert time.monotonic() < deadline
            tick()
            time.sleep(0.01)
        for _ in range(30):  # the recorder's time source now has /clock
            tick()
            time.sleep(0.01)
        first_sim = sim_ns
        for k in range(50):
            tick()
            js.publish(_joint_state(k, n_joints=2))
            time.sleep(0.005)
        last_sim = sim_ns
        assert js.wait_for_all_acked(Duration(seconds=10))
        log = rec.stop()
    assert rec.proc.returncode == 0, log
    times = [m.log_time_ns for m in BagReader(bag).messages()]
    assert len(times) == 50
    assert all(1000 * S < t <= last_sim for t in times), times[:3]  # sim time, not wall time
    assert times == sorted(times) and times[-1] >= first_sim


def _play_bag(path: Path) -> list[bytes]:
    """/a and /b: 40 Strings each, 25 ms apart (975 ms); a latched /robot_description."""
    a = [_string(f"a{k}") for k in range(40)]
    with BagWriter(path) as w:
        w.add_topic(TOPIC_A, "std_msgs/msg/String", [qos_profile(depth=10)])
        w.add_topic(TOPIC_B, "std_msgs/msg/String", [qos_profile(depth=10)])
        w.add_topic(
            ROBOT_DESCRIPTION,
            "std_msgs/msg/String",
            [qos_profile(durability="transient_local", depth=1)],
        )
        w.write(ROBOT_DESCRIPTION, _string("<robot/>"), 50 * S)
        for k in range(40):
            w.write(TOPIC_A, a[k], 50 * S + k * 25_000_000)
            w.write(TOPIC_B, _string(f"b{k}"), 50 * S + k * 25_000_000 + 1)
    return a


def test_play_rate_topic_filter_clock_and_latched_qos(ros, tmp_path):
    node, executor = ros
    bag = tmp_path / "play"
    sent_a = _play_bag(bag)
    got: dict[str, list] = {TOPIC_A: [], TOPIC_B: [], CLOCK: [], "rd": []}
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(  # with its publication time (the player's pace)
        String,
        TOPIC_A,
        lambda m, info: got[TOPIC_A].append((info["source_timestamp"] * 1e-9, m.data)),
        reliable,
    )
    node.create_subscription(String, TOPIC_B, lambda m: got[TOPIC_B].append(m.data), reliable)
    node.create_subscription(
        Clock,
        CLOCK,
        lambda m: got[CLOCK].append(m.clock.sec * S + m.clock.nanosec),
        clock_qos(),
    )
    latched = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    node.create_subscription(String, ROBOT_DESCRIPTION, lambda m: got["rd"].append(m.data), latched)
    proc = subprocess.Popen(
        [
            *BAG_CLI,
            "play",
            str(bag),
            "--rate",
            "2",
            "--topics",
            TOPIC_A,
            ROBOT_DESCRIPTION,
            "--clock",
            "50",
            "--wait-for-subscribers",
            "20",
            *REMAP_CLOCK,
        ],
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    assert [d for _, d in got[TOPIC_A]] == [f"a{k}" for k in range(40)] and len(sent_a) == 40
    assert got[TOPIC_B] == []  # filtered out
    # rate 2: half the recorded 975 ms, between the first and the last publication.  The
    # publication stamps measure the player itself: arrival times also carry this process's
    # scheduling (a freshly matched reader got the first samples in one burst; a busy CI run
    # delivered most of them in bursts)
    published = [t for t, _ in got[TOPIC_A]]
    span = published[-1] - published[0]
    assert published == sorted(published)
    assert 0.975 / 2 * 0.9 <= span <= 0.975 / 2 * 1.8, span
    ticks = got[CLOCK]
    assert len(ticks) >= 5 and ticks == sorted(ticks)
    assert ticks[0] >= 50 * S and ticks[-1] <= 50 * S + 1_100_000_000
    # player ran ~0.49 s of wall time at rate 2 -> bag time advanced ~2x the wall time
    assert ticks[-1] - ticks[0] >= 0.6 * S
    assert got["rd"] == ["<robot/>"]


def test_player_offers_recorded_qos(ros, tmp_path):
    from wip_msgs_py.bag.play import Player

    node, _ = ros
    _play_bag(tmp_path / "q")
    player = Player(BagReader(tmp_path / "q"), context=node.context)
    try:
        pubs = {
            p.topic_name: p.qos_profile
            for p in player.publishers
            if p.topic_name in (TOPIC_A, ROBOT_DESCRIPTION)
        }
        assert pubs[ROBOT_DESCRIPTION].durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert pubs[ROBOT_DESCRIPTION].depth == 1
        assert pubs[TOPIC_A].reliability == ReliabilityPolicy.RELIABLE
        assert pubs[TOPIC_A].durability == DurabilityPolicy.VOLATILE and pubs[TOPIC_A].depth == 10
    finally:
        player.destroy_node()


def test_qos_dicts_round_trip_through_rclpy_profiles():
    from wip_msgs_py.bag.rosglue import dict_to_qos, qos_to_dict

    for profile in (latched_qos(), state_qos(), clock_qos()):
        as_dict = qos_to_dict(profile)
        back = dict_to_qos(as_dict)
        assert (back.reliability, back.durability, back.history, back.depth) == (
            profile.reliability,
            profile.durability,
            profile.history,
            profile.depth,
        )
        assert qos_to_dict(back) == as_dict
    assert qos_to_dict(latched_qos())["durability"] == "transient_local"
    assert qos_to_dict(clock_qos())["reliability"] == "best_effort"
    assert qos_to_dict(state_qos())["history"] == "keep_last"


def test_record_all_discovers_topics_and_honours_exclude(ros, tmp_path):
    node, _ = ros
    keep = node.create_publisher(String, TOPIC_A, state_qos())
    drop = node.create_publisher(String, TOPIC_B, state_qos())
    bag = tmp_path / "all"
    with Recorder(bag, "--all", "--exclude", f"^{TOPIC_B}$") as rec:
        _wait_matched([keep])
        data = [_string(f"m{k}") for k in range(100)]
        _publish_paced([[(keep, d), (drop, d)] for d in data], 500.0)
        assert keep.wait_for_all_acked(Duration(seconds=10))
        log = rec.stop()
    assert rec.proc.returncode == 0, log
    assert drop.get_subscription_count() == 0  # excluded: never subscribed
    counts = read_info(bag).counts()
    assert counts[TOPIC_A] == 100 and TOPIC_B not in counts
    assert [m.data for m in BagReader(bag).messages([TOPIC_A])] == [
        d + bytes(-len(d) % 4) for d in data
    ]
