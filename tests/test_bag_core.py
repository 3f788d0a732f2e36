"""MCAP bag tools without DDS: schemas, writer/reader round trip, crash recovery, metadata,
playback schedule, independent readers, CLI."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from rosbag2_oracle import metadata_differences, oracle_metadata, rosbags_qos
from wip_msgs_py.bag import BagReader, BagWriter, iter_messages, qos_profile, read_info
from wip_msgs_py.bag.cli import main as cli_main
from wip_msgs_py.bag.metadata import load_qos_profiles, playback_qos, read_metadata
from wip_msgs_py.bag.playback import Playback
from wip_msgs_py.bag.reader import rebuild_metadata, repair_file
from wip_msgs_py.bag.schemas import DELIMITER, _load, has_header_first, message_definition

JS = "sensor_msgs/msg/JointState"
STR = "std_msgs/msg/String"
S = 1_000_000_000
LATCHED = qos_profile(durability="transient_local", depth=1)
NO_MESSAGE_START_NS = 2**63 - 1  # rosbag2's starting_time before any message: nanoseconds::max()


def _encoder(type_name: str):
    return serialize_dynamic(type_name, message_definition(type_name))[type_name]


def _joint_state(i: int) -> bytes:
    return _encoder(JS)(
        {
            "header": {"stamp": {"sec": 100 + i, "nanosec": 7}, "frame_id": "base_link"},
            "name": ["wheel_l", "wheel_r"],
            "position": [float(i), -float(i)],
            "velocity": [0.5, 0.25],
            "effort": [],
        }
    )


JS_HASH = "RIHS01_" + "ab" * 32
STR_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def _write_bag(path: Path, n: int = 500, **kwargs) -> list[tuple[str, bytes, int]]:
    """Write n JointStates (1 kHz) and n/10 Strings; return (topic, data, log_time) in order."""
    sent = []
    enc_str = _encoder(STR)
    with BagWriter(path, **kwargs) as w:
        w.add_topic("/joint_states", JS, [qos_profile(depth=10)], JS_HASH)
        w.add_topic("/robot_description", STR, [LATCHED], STR_HASH)
        for i in range(n):
            t = 5 * S + i * 1_000_000
            data = _joint_state(i)
            w.write("/joint_states", data, t, None)
            sent.append(("/joint_states", data, t))
            if i % 10 == 0:
                s = enc_str({"data": f"<robot n='{i}'/>"})
                w.write("/robot_description", s, t + 1)
                sent.append(("/robot_description", s, t + 1))
    return sent


# --- schemas -----------------------------------------------------------------------------------
def test_schema_is_rosbag2_concatenated_definition():
    text = message_definition(JS)
    own, _ = _load(JS)
    header, _ = _load("std_msgs/Header")
    time_, _ = _load("builtin_interfaces/Time")
    expected = (
        own
        + "\n"
        + DELIMITER
        + "MSG: std_msgs/Header\n"
        + header
        + "\n"
        + DELIMITER
        + "MSG: builtin_interfaces/Time\n"
        + time_
    )
    assert text == expected
    assert message_definition(STR) == _load(STR)[0]  # no dependencies, no delimiter
    assert has_header_first(JS) and not has_header_first(STR)


# --- round trip --------------------------------------------------------------------------------
def test_round_trip_info_and_payloads(tmp_path):
    bag = tmp_path / "run1"
    sent = _write_bag(bag)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    info = read_info(bag)
    assert info.counts() == {"/joint_states": 500, "/robot_description": 50}
    assert info.start_ns == 5 * S and info.end_ns == 5 * S + 499 * 1_000_000
    assert info.files[0].has_summary and info.files[0].compression == "zstd"
    got = list(iter_messages(bag))
    assert [(m.topic, m.data, m.log_time_ns) for m in got] == sent
    js = [m for m in got if m.topic == "/joint_states"]
    assert js[3].publish_time_ns == 103 * S + 7  # header stamp
    assert js[3].type == JS and [m.sequence for m in js[:3]] == [1, 2, 3]
    rd = [m for m in got if m.topic == "/robot_description"]
    assert all(m.publish_time_ns == m.log_time_ns for m in rd)  # no header: receive time
    # topic filter
    assert {m.topic for m in iter_messages(bag, ["/robot_description"])} == {"/robot_description"}


def test_metadata_yaml_is_rosbag2_v9(tmp_path):
    """Field by field, structure and value types, what rosbags' rosbag2 v9 writer writes for
    the same topics and messages (``offered_qos_profiles`` a sequence of QoS maps, an empty
    ``custom_data`` null)."""
    bag = tmp_path / "b"
    _write_bag(bag, n=100)
    ours = yaml.safe_load((bag / "metadata.yaml").read_text())
    assert metadata_differences(ours, oracle_metadata(bag, tmp_path / "oracle")) == []
    raw = ours["rosbag2_bagfile_information"]
    assert raw["version"] == 9 and raw["storage_identifier"] == "mcap"
    assert raw["relative_file_paths"] == ["b_0.mcap"] and raw["ros_distro"] == "jazzy"
    assert raw["message_count"] == 110 and raw["duration"]["nanoseconds"] == 99 * 1_000_000
    assert raw["custom_data"] is None  # rosbag2 writes the empty map as ~
    topics = {t["topic_metadata"]["name"]: t for t in raw["topics_with_message_count"]}
    rd = topics["/robot_description"]["topic_metadata"]
    (profile,) = rd["offered_qos_profiles"]  # a YAML sequence of maps, as rosbag2 v9 decodes
    assert profile == {
        "history": "keep_last",
        "depth": 1,
        "reliability": "reliable",
        "durability": "transient_local",
        "deadline": {"sec": 0, "nsec": 0},
        "lifespan": {"sec": 0, "nsec": 0},
        "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0},
        "avoid_ros_namespace_conventions": False,
    }
    assert topics["/joint_states"]["topic_metadata"]["type_description_hash"] == JS_HASH
    md = read_metadata(bag)
    assert {t.name: t.message_count for t in md.topics} == {
        "/joint_states": 100,
        "/robot_description": 10,
    }


def test_playback_qos_follows_recorded_offers():
    assert playback_qos([LATCHED])["durability"] == "transient_local"
    assert playback_qos([LATCHED])["depth"] == 1
    mixed = playback_qos([LATCHED, qos_profile(reliability="best_effort")])
    assert mixed["reliability"] == "reliable" and mixed["durability"] == "volatile"
    assert playback_qos([])["depth"] == 10
    discovered = qos_profile(durability="transient_local", depth=0, history="unknown")
    assert playback_qos([discovered])["depth"] == 1  # latched, depth not discovered
    assert playback_qos([qos_profile(depth=0, history="unknown")])["depth"] == 10
    # integer enums of old rosbag2 versions are understood
    old = load_qos_profiles(
        "- {history: 1, depth: 1, reliability: 1, durability: 1, liveliness: 1}"
    )
    assert old[0]["durability"] == "transient_local" and old[0]["reliability"] == "reliable"


# --- crash recovery ----------------------------------------------------------------------------
def test_truncated_file_yields_prefix_of_complete_chunks(tmp_path):
    bag = tmp_path / "full"
    sent = _write_bag(bag, n=400, chunk_size=4096)
    data = (bag / "full_0.mcap").read_bytes()
    cut_dir = tmp_path / "cut"
    cut_dir.mkdir()
    previous = 0
    seen_counts = set()
    for cut in range(0, len(data), 211):
        (cut_dir / "cut_0.mcap").write_bytes(data[:cut])
        got = [(m.topic, m.data, m.log_time_ns) for m in BagReader(cut_dir).messages()]
        assert got == sent[: len(got)], f"not a prefix at cut {cut}"
        assert len(got) >= previous
        previous = len(got)
        seen_counts.add(len(got))
    assert len(seen_counts) > 10  # many chunks became readable one after the other
    info = read_info(cut_dir)
    assert not info.files[0].has_summary and not info.files[0].complete
    assert info.message_count == previous
    path = rebuild_metadata(cut_dir)
    md = read_metadata(cut_dir)
    assert path.name == "metadata.yaml" and md.message_count == previous
    assert md.files[0].path == "cut_0.mcap"
    assert sum(t.message_count for t in md.topics) == previous


def test_reindex_repairs_truncated_file_and_writes_metadata(tmp_path):
    """``bag reindex`` alone: a complete MCAP file again (original kept) and a metadata.yaml
    that rosbags opens; ``custom_data`` comes back from the record written at open."""
    bag = tmp_path / "r"
    sent = _write_bag(bag, n=300, chunk_size=4096, custom_data={"robot": "krang"})
    mcap = bag / "r_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[:9000])
    (bag / "metadata.yaml").unlink()
    before = [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in iter_messages(bag)]
    assert 0 < len(before) < len(sent)
    assert cli_main(["reindex", str(bag)]) == 0
    assert (bag / "r_0.mcap.truncated").is_file()
    info = read_info(bag)
    assert info.files[0].has_summary and info.files[0].compression == "zstd"
    assert info.message_count == len(before) == read_metadata(bag).message_count
    assert read_metadata(bag).custom_data == {"robot": "krang"}
    assert read_metadata(bag).ros_distro == "jazzy"
    after = [(m.topic, m.data, m.log_time_ns, m.publish_time_ns) for m in iter_messages(bag)]
    assert after == before
    (offer,) = {t.name: t for t in info.topics}["/robot_description"].offered_qos_profiles
    assert offer["durability"] == "transient_local"  # channel metadata survived
    assert not repair_file(mcap)  # complete now: nothing to do
    rosbags = pytest.importorskip("rosbags.rosbag2")
    with rosbags.Reader(bag) as reader:
        assert reader.message_count == len(before)
        assert [(c.topic, bytes(raw), t) for c, t, raw in reader.messages()] == [
            (topic, data, t) for topic, data, t, _ in before
        ]


def test_corrupt_chunk_is_rejected_by_crc(tmp_path):
    bag = tmp_path / "c"
    sent = _write_bag(bag, n=400, chunk_size=4096, compression="none")
    path = bag / "c_0.mcap"
    data = bytearray(path.read_bytes())
    # Flip one payload byte of a message in the middle of the file, in the data section.
    target = _joint_state(200)
    offset = bytes(data).index(target) + len(target) - 3
    data[offset] ^= 0xFF
    truncated = bytes(data[: len(data) * 3 // 4])  # and no summary: forces the scan
    path.write_bytes(truncated)
    got = [m.data for m in BagReader(bag).messages()]
    assert 0 < len(got) < 200 + 20
    assert got == [d for _, d, _ in sent][: len(got)]
    assert target not in got


def test_flushed_chunks_are_readable_before_close(tmp_path):
    w = BagWriter(tmp_path / "open", chunk_size=1 << 30, flush_interval_s=0)
    w.add_topic("/joint_states", JS)
    for i in range(50):
        w.write("/joint_states", _joint_state(i), S + i)
    assert list(iter_messages(tmp_path / "open")) == []  # all still in the open chunk
    w.flush()
    assert [m.data for m in iter_messages(tmp_path / "open")] == [
        _joint_state(i) for i in range(50)
    ]
    w.write("/joint_states", _joint_state(50), S + 50)
    assert len(list(iter_messages(tmp_path / "open"))) == 50
    w.close()
    assert len(list(iter_messages(tmp_path / "open"))) == 51


def test_writer_refuses_non_empty_directory(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("")
    with pytest.raises(FileExistsError):
        BagWriter(tmp_path / "x")


# --- independent readers -----------------------------------------------------------------------
def test_mcap_ros2_support_decodes_the_file(tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    _write_bag(tmp_path / "m", n=50)
    msgs = list(read_ros2_messages(str(tmp_path / "m" / "m_0.mcap")))
    js = [m.ros_msg for m in msgs if m.channel.topic == "/joint_states"]
    assert len(js) == 50 and list(js[7].position) == [7.0, -7.0]
    assert js[7].header.stamp.sec == 107 and js[7].name == ["wheel_l", "wheel_r"]
    assert msgs[0].schema.encoding == "ros2msg" and msgs[0].channel.message_encoding == "cdr"


def test_rosbags_opens_and_decodes_the_bag(tmp_path):
    rosbags = pytest.importorskip("rosbags.rosbag2")
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    _write_bag(tmp_path / "rb", n=50)
    store = get_typestore(Stores.EMPTY)
    with rosbags.Reader(tmp_path / "rb") as reader:
        assert reader.message_count == 55
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {"/joint_states": 50, "/robot_description": 5}
        for c in reader.connections:
            store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        latched = next(c for c in reader.connections if c.topic == "/robot_description")
        assert latched.ext.offered_qos_profiles[0].durability.name.lower() == "transient_local"
        decoded = [
            store.deserialize_cdr(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == "/joint_states"
        ]
    assert [d.position[0] for d in decoded] == [float(i) for i in range(50)]
    assert decoded[3].header.stamp.sec == 103


def test_reader_reads_a_rosbags_written_bag(tmp_path):
    """A bag written by rosbags' rosbag2 v9 MCAP writer: topics, types, counts, type hashes
    (only in its metadata.yaml), offered QoS, payloads, ROS distro."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / "theirs"
    sent = []
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        js = w.add_connection(
            "/joint_states",
            JS,
            msgdef=message_definition(JS),
            rihs01=JS_HASH,
            offered_qos_profiles=[rosbags_qos(qos_profile(depth=10))],
        )
        rd = w.add_connection(
            "/robot_description",
            STR,
            msgdef=message_definition(STR),
            rihs01=STR_HASH,
            offered_qos_profiles=[rosbags_qos(LATCHED)],
        )
        for i in range(30):
            t = 7 * S + i * 1_000_000
            w.write(js, t, _joint_state(i))
            sent.append(("/joint_states", _joint_state(i), t))
        w.write(rd, 8 * S, _encoder(STR)({"data": "<robot/>"}))
        sent.append(("/robot_description", _encoder(STR)({"data": "<robot/>"}), 8 * S))
    info = read_info(bag)
    assert info.counts() == {"/joint_states": 30, "/robot_description": 1}
    topics = {t.name: t for t in info.topics}
    assert topics["/joint_states"].type == JS and topics["/robot_description"].type == STR
    assert topics["/joint_states"].type_description_hash == JS_HASH
    assert topics["/robot_description"].type_description_hash == STR_HASH
    assert topics["/robot_description"].offered_qos_profiles == [LATCHED]
    assert info.start_ns == 7 * S and info.end_ns == 8 * S and info.ros_distro == "rosbags"
    assert [(m.topic, m.data, m.log_time_ns) for m in iter_messages(bag)] == sent
    decoded = [d for m, d in BagReader(bag).decoded(["/joint_states"])]
    assert [d.position[0] for d in decoded] == [float(i) for i in range(30)]


def test_mcap_rosbag2_record_is_the_serialized_metadata(tmp_path):
    """As rosbag2's MCAP plugin: a ``rosbag2`` metadata record whose one entry
    ``serialized_metadata`` is the YAML of the bag's metadata, written at open (no message yet)
    and again before the summary (equal to ``metadata.yaml``'s mapping)."""
    bag = tmp_path / "rec"
    _write_bag(bag, n=40, custom_data={"robot": "krang", "run": "7"})
    with (bag / "rec_0.mcap").open("rb") as f:
        records = [r for r in make_reader(f).iter_metadata() if r.name == "rosbag2"]
    assert [sorted(r.metadata) for r in records] == [["serialized_metadata"]] * 2
    first, last = (yaml.safe_load(r.metadata["serialized_metadata"]) for r in records)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert last == info
    assert first == {
        **info,
        "duration": {"nanoseconds": 0},
        "starting_time": {"nanoseconds_since_epoch": NO_MESSAGE_START_NS},
        "message_count": 0,
        "topics_with_message_count": [],
        "files": [
            {
                "path": "rec_0.mcap",
                "starting_time": {"nanoseconds_since_epoch": NO_MESSAGE_START_NS},
                "duration": {"nanoseconds": 0},
                "message_count": 0,
            }
        ],
    }
    assert first["custom_data"] == {"robot": "krang", "run": "7"}
    assert first["ros_distro"] == "jazzy" and first["version"] == 9


# --- playback schedule -------------------------------------------------------------------------
class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt > 0
        self.t += dt


def test_playback_timing_rate_loop_and_clock(tmp_path):
    bag = tmp_path / "p"
    _write_bag(bag, n=101)  # /joint_states every 1 ms over 100 ms
    reader = BagReader(bag)
    fake = FakeClock()
    out: list[tuple[float, str, int]] = []
    clocks: list[tuple[float, int]] = []
    pb = Playback(
        lambda: reader.messages(["/joint_states"]),
        start_ns=reader.info().start_ns,
        rate=2.0,
        clock_hz=100.0,
        now=fake.now,
        sleep=fake.sleep,
    )
    n = pb.run(
        lambda m: out.append((fake.t, m.topic, m.log_time_ns)), lambda t: clocks.append((fake.t, t))
    )
    assert n == 101 and {topic for _, topic, _ in out} == {"/joint_states"}
    for wall, _, log in out:  # due at w0 + (t - t0) / rate, never early
        assert wall == pytest.approx(100.0 + (log - 5 * S) / 2e9, abs=1e-9)
    # /clock: 100 Hz of wall time, bag time advancing at twice the wall time
    assert [t for _, t in clocks[:3]] == [5 * S, 5 * S + 20_000_000, 5 * S + 40_000_000]
    assert all(b[0] - a[0] == pytest.approx(0.01) for a, b in itertools.pairwise(clocks))
    assert len(clocks) == 6  # ticks at 0, 10, ..., 50 ms of the 50 ms replay
    # loop: play twice then stop
    fake2 = FakeClock()
    seen: list[int] = []
    pb2 = Playback(
        lambda: reader.messages(["/robot_description"]),
        rate=1.0,
        loop=True,
        now=fake2.now,
        sleep=fake2.sleep,
    )
    pb2.run(lambda m: seen.append(m.log_time_ns), should_stop=lambda: len(seen) >= 22)
    assert len(seen) in (22, 23) and seen[11] == seen[0]
    assert fake2.t - 100.0 == pytest.approx(0.2, abs=1e-6)  # two passes of 100 ms each
    with pytest.raises(ValueError):
        Playback(lambda: [], rate=0)


# --- CLI ---------------------------------------------------------------------------------------
def test_cli_help_needs_no_dds():
    code = (
        "import sys\nfrom wip_msgs_py.bag.cli import main\n"
        "for cmd in ([], ['record'], ['play'], ['info'], ['reindex']):\n"
        "    try:\n        main([*cmd, '--help'])\n"
        "    except SystemExit as e:\n        assert e.code == 0, e.code\n"
        "assert 'rclpy' not in sys.modules\nprint('ok')\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok") and "usage: bag" in out.stdout


def test_cli_info_and_reindex(tmp_path, capsys):
    bag = tmp_path / "cli"
    _write_bag(bag, n=20)
    (bag / "metadata.yaml").unlink()
    assert cli_main(["reindex", str(bag)]) == 0
    assert read_metadata(bag).message_count == 22
    assert cli_main(["info", str(bag)]) == 0
    text = capsys.readouterr().out
    assert "cli_0.mcap" in text and "Messages:          22" in text
    assert "/joint_states" in text and "Count: 20" in text and JS in text
    assert "Duration:          0.019000000s" in text and "ROS Distro:        jazzy" in text
    assert "Start:             Jan 01 1970 00:00:05.000000000 UTC (5.000000000)" in text


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_info_prints_compression_as_the_metadata_says(tmp_path, capsys, compression):
    """rosbag2's metadata counts MCAP chunk compression as none (``compression_format: ''``):
    ``bag info`` says so, and names the chunks' compression on its own line."""
    bag = tmp_path / compression
    _write_bag(bag, n=20, compression=compression)
    md = read_metadata(bag)
    assert (md.compression_format, md.compression_mode) == ("", "")
    assert cli_main(["info", str(bag)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "Compression:       none" in lines and f"Chunk compression: {compression}" in lines
    assert cli_main(["info", str(bag), "--metadata-yaml"]) == 0
    assert "Compression:       none" in capsys.readouterr().out.splitlines()
    with pytest.raises(SystemExit):
        cli_main(["bogus"])


def test_cli_errors_are_one_line_and_exit_code_1(tmp_path, capsys):
    """A missing bag, or an output directory that already holds files: one line on stderr naming
    the problem, exit code 1, no traceback."""
    missing = tmp_path / "missing"
    for command in ("info", "reindex"):
        assert cli_main([command, str(missing)]) == 1
        assert capsys.readouterr().err == f"bag {command}: no bag at {missing}\n"
    taken = tmp_path / "taken"
    _write_bag(taken, n=2)
    assert cli_main(["record", "-a", "-o", str(taken)]) == 1
    assert f"bag record: bag directory {taken} exists and is not empty" in capsys.readouterr().err
    new = tmp_path / "new"
    assert cli_main(["record", "bad name", "-o", str(new), "--max-duration", "0.1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("bag record: Invalid topic name: ") and "'bad name'" in err, err
    assert len(err.splitlines()) == 1 and not new.exists()


def test_every_contract_type_has_a_parseable_definition():
    from wip_msgs_py.names import TOPIC_TYPE_NAMES

    for type_name in sorted(set(TOPIC_TYPE_NAMES.values())):
        text = message_definition(type_name)
        assert type_name in serialize_dynamic(type_name, text), type_name
