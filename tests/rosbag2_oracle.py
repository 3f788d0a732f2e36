"""rosbag2 Jazzy's ``metadata.yaml`` as an independent writer produces it: the bag tests' oracle.

rosbag2 itself is not on PyPI.  ``rosbags.rosbag2.Writer(version=9)`` (Ternaris' independent
implementation) writes, for the same topics (name, type, definition, type hash, offered QoS) and
the same messages (log times, bytes), the ``metadata.yaml`` that rosbag2 Jazzy writes and reads:
the version-9 layout of ``rosbag2_storage/yaml.hpp`` and ``qos.cpp``.  :func:`metadata_differences`
compares a bag's ``metadata.yaml`` with it field by field, structure and value types everywhere
and values everywhere except the writer's own identity (:data:`WRITER_IDENTITY`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
from wip_msgs_py.bag import BagReader, read_metadata

WRITER_IDENTITY = frozenset({"ros_distro", "relative_file_paths[0]", "files[0].path"})
"""Fields whose values name the writer, not the bag: ``ros_distro`` (rosbags writes
``rosbags``) and the file name (rosbags: ``<bag>.mcap``, rosbag2: ``<bag>_0.mcap``)."""


def _time(d: dict[str, int]) -> QosTime:
    return QosTime(d["sec"], d["nsec"])


def rosbags_qos(profile: dict[str, Any]) -> Qos:
    """A normalized QoS dict (:func:`wip_msgs_py.bag.metadata.normalize_qos`) as a rosbags Qos."""
    return Qos(
        QosHistory[profile["history"].upper()],
        profile["depth"],
        QosReliability[profile["reliability"].upper()],
        QosDurability[profile["durability"].upper()],
        _time(profile["deadline"]),
        _time(profile["lifespan"]),
        QosLiveliness[profile["liveliness"].upper()],
        _time(profile["liveliness_lease_duration"]),
        profile["avoid_ros_namespace_conventions"],
    )


def oracle_metadata(bag: Path, out: Path) -> dict[str, Any]:
    """Write with rosbags, at ``out``, a bag of ``bag``'s topics and messages; return its
    ``metadata.yaml`` mapping."""
    reader = BagReader(bag)
    md = read_metadata(bag)
    assert md is not None, f"{bag} has no metadata.yaml"
    schemas = {s.name: s.data.decode() for s in reader.schemas()}
    w = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    for key, value in md.custom_data.items():
        w.set_custom_data(key, value)
    with w:
        connections = {
            t.name: w.add_connection(
                t.name,
                t.type,
                msgdef=schemas[t.type],
                rihs01=t.type_description_hash,
                serialization_format=t.serialization_format,
                offered_qos_profiles=[rosbags_qos(p) for p in t.offered_qos_profiles],
            )
            for t in md.topics
        }
        for m in reader.messages():
            w.write(connections[m.topic], m.log_time_ns, m.data)
    return yaml.safe_load((out / "metadata.yaml").read_text())


def _by_topic(info: dict[str, Any]) -> dict[str, Any]:
    topics = info.get("topics_with_message_count")
    if isinstance(topics, list):
        info = dict(info)
        info["topics_with_message_count"] = sorted(
            topics, key=lambda t: t["topic_metadata"]["name"]
        )
    return info


def _diff(ours: Any, oracle: Any, path: str, out: list[str]) -> None:
    if isinstance(oracle, dict):
        if not isinstance(ours, dict):
            out.append(f"{path}: {type(ours).__name__} {ours!r}, oracle a map")
            return
        for key in sorted(oracle.keys() | ours.keys()):
            child = f"{path}.{key}" if path else key
            if key not in ours:
                out.append(f"{child}: missing")
            elif key not in oracle:
                out.append(f"{child}: not in the oracle")
            else:
                _diff(ours[key], oracle[key], child, out)
    elif isinstance(oracle, list):
        if not isinstance(ours, list):
            out.append(f"{path}: {type(ours).__name__} {str(ours)[:60]!r}, oracle a sequence")
        elif len(ours) != len(oracle):
            out.append(f"{path}: {len(ours)} items, oracle {len(oracle)}")
        else:
            for i, (a, b) in enumerate(zip(ours, oracle, strict=True)):
                _diff(a, b, f"{path}[{i}]", out)
    elif type(ours) is not type(oracle):
        out.append(f"{path}: {type(ours).__name__} {ours!r}, oracle {type(oracle).__name__}")
    elif ours != oracle and path not in WRITER_IDENTITY:
        out.append(f"{path}: {ours!r}, oracle {oracle!r}")


def metadata_differences(ours: dict[str, Any], oracle: dict[str, Any]) -> list[str]:
    """Every field where the ``metadata.yaml`` mapping ``ours`` differs from ``oracle``: a key
    missing or extra, another YAML type (sequence, map, string, integer, boolean, null), another
    length, or another value outside :data:`WRITER_IDENTITY`.  Topics are matched by name."""
    out: list[str] = []
    key = "rosbag2_bagfile_information"
    if key not in ours:
        return [f"{key}: missing"]
    _diff(_by_topic(ours[key]), _by_topic(oracle[key]), "", out)
    return out
