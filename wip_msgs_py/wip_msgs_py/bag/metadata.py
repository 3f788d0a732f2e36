"""rosbag2 ``metadata.yaml`` (format version 9, as Jazzy writes it) and QoS profiles (ROS-free).

QoS profiles are plain dicts in rosbag2's serialized form (``rosbag2_storage/qos.cpp``, version
>= 9: policies as the strings of ``rmw_qos_*_policy_to_str``, durations as ``{sec, nsec}``)::

    {"history": "keep_last", "depth": 10, "reliability": "reliable", "durability": "volatile",
     "deadline": {"sec": ..., "nsec": ...}, "lifespan": {...}, "liveliness": "automatic",
     "liveliness_lease_duration": {...}, "avoid_ros_namespace_conventions": False}

A topic's ``offered_qos_profiles`` (one profile per publisher seen while recording) is, as in
rosbag2 Jazzy (``rosbag2_storage/yaml.hpp``), a YAML *sequence* of these maps in
``metadata.yaml`` (rosbag2 rejects anything else for version >= 9 with "bad conversion") and a
YAML *string* holding that sequence in the MCAP channel metadata (``serialize_rclcpp_qos_vector``).

The same ``rosbag2_bagfile_information`` mapping, without that key, is what rosbag2's MCAP
plugin stores in the file itself: a ``rosbag2`` metadata record whose one entry
``serialized_metadata`` is its YAML (:func:`serialize_metadata`), written when the file is
opened and again before it is closed; a reader takes the last one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

METADATA_FILENAME = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
"""``RMW_DURATION_INFINITE`` as rosbag2 serializes it."""
UNSPECIFIED_DURATION = {"sec": 0, "nsec": 0}
NO_MESSAGE_START_NS = 2**63 - 1
"""``starting_time`` of a bag (or file) without messages: rosbag2 starts from
``nanoseconds::max()`` and takes the minimum over the messages."""

# Integer enums of rmw (metadata versions <= 8 wrote these).
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {
    0: "system_default",
    1: "reliable",
    2: "best_effort",
    3: "unknown",
    4: "best_available",
}
_DURABILITY = {
    0: "system_default",
    1: "transient_local",
    2: "volatile",
    3: "unknown",
    4: "best_available",
}
_LIVELINESS = {
    0: "system_default",
    1: "automatic",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}


def qos_profile(
    reliability: str = "reliable",
    durability: str = "volatile",
    depth: int = 10,
    history: str = "keep_last",
) -> dict[str, Any]:
    """A QoS profile dict with unspecified deadline/lifespan and automatic liveliness."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(UNSPECIFIED_DURATION),
        "lifespan": dict(UNSPECIFIED_DURATION),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(UNSPECIFIED_DURATION),
        "avoid_ros_namespace_conventions": False,
    }


def _enum(value: Any, table: dict[int, str]) -> str:
    if isinstance(value, int):
        return table.get(value, "unknown")
    return str(value)


def _duration(value: dict[str, Any]) -> dict[str, int]:
    return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}


def normalize_qos(profile: dict[str, Any]) -> dict[str, Any]:
    """Accept integer (rosbag2 <= 8) or string (>= 9) policy values; return the version-9 form:
    the nine keys in rosbag2's order, policies as strings, depth and durations as integers."""
    out = qos_profile()
    out.update({k: v for k, v in profile.items() if k in out})
    out["history"] = _enum(out["history"], _HISTORY)
    out["reliability"] = _enum(out["reliability"], _RELIABILITY)
    out["durability"] = _enum(out["durability"], _DURABILITY)
    out["liveliness"] = _enum(out["liveliness"], _LIVELINESS)
    out["depth"] = int(out["depth"])
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        out[key] = _duration(out[key])
    out["avoid_ros_namespace_conventions"] = bool(out["avoid_ros_namespace_conventions"])
    return out


def dump_qos_profiles(profiles: list[dict[str, Any]]) -> str:
    """Offered QoS profiles as the YAML string of an MCAP channel's metadata ("" for none)."""
    if not profiles:
        return ""
    return yaml.safe_dump([normalize_qos(p) for p in profiles], sort_keys=False)


def load_qos_profiles(text: str | list | None) -> list[dict[str, Any]]:
    """Parse an ``offered_qos_profiles`` value (YAML string or an already-parsed list)."""
    if not text:
        return []
    data = yaml.safe_load(text) if isinstance(text, str) else text
    if not isinstance(data, list):
        return []
    return [normalize_qos(p) for p in data if isinstance(p, dict)]


def playback_qos(profiles: list[dict[str, Any]], default_depth: int = 10) -> dict[str, Any]:
    """The profile a player offers for a topic (rosbag2's ``adapt_offer_to_recorded_offers``).

    All recorded offers effectively equal (reliability, durability, deadline, liveliness) -> that
    profile; otherwise, or with no offers, reliable/volatile.  The depth is the largest recorded
    keep-last depth; DDS discovery does not carry history, so offers seen by the recorder have
    depth 0, and then the depth is 1 for a transient_local (latched) topic, as in the contract,
    else ``default_depth``.
    """
    normalized = [normalize_qos(p) for p in profiles]
    keys = ("reliability", "durability", "deadline", "liveliness", "liveliness_lease_duration")
    depths = [p["depth"] for p in normalized if p["history"] == "keep_last" and p["depth"] > 0]
    depth = max(depths) if depths else default_depth
    if normalized and all(all(p[k] == normalized[0][k] for k in keys) for p in normalized):
        if not depths and normalized[0]["durability"] == "transient_local":
            depth = 1
        out = dict(normalized[0])
        out["history"] = "keep_last"
        out["depth"] = depth
        return out
    return qos_profile(depth=depth)


@dataclass
class TopicMetadata:
    """One topic of a bag: name, type, serialization, offered QoS, type hash, message count."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The ``topics_with_message_count`` entry, in rosbag2's key order."""
        return {
            "topic_metadata": {
                "name": self.name,
                "type": self.type,
                "serialization_format": self.serialization_format,
                "offered_qos_profiles": [normalize_qos(p) for p in self.offered_qos_profiles],
                "type_description_hash": self.type_description_hash,
            },
            "message_count": int(self.message_count),
        }


@dataclass
class FileMetadata:
    """One storage file of a bag (path relative to the bag directory)."""

    path: str
    starting_time_ns: int = NO_MESSAGE_START_NS
    duration_ns: int = 0
    message_count: int = 0

    @classmethod
    def spanning(cls, path: str, start_ns: int, end_ns: int, message_count: int) -> FileMetadata:
        """A file whose ``message_count`` messages span ``[start_ns, end_ns]`` [ns]."""
        if not message_count:
            return cls(path)
        return cls(path, int(start_ns), int(end_ns - start_ns), int(message_count))


@dataclass
class BagMetadata:
    """Contents of a rosbag2 ``metadata.yaml``."""

    topics: list[TopicMetadata]
    files: list[FileMetadata]
    starting_time_ns: int = NO_MESSAGE_START_NS
    duration_ns: int = 0
    message_count: int = 0
    storage_identifier: str = "mcap"
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO
    version: int = METADATA_VERSION

    @classmethod
    def of_files(
        cls,
        topics: list[TopicMetadata],
        files: list[FileMetadata],
        custom_data: dict[str, str] | None = None,
        ros_distro: str = ROS_DISTRO,
    ) -> BagMetadata:
        """The metadata of a bag made of ``files``: its time span and count are theirs."""
        counted = [f for f in files if f.message_count]
        start = min((f.starting_time_ns for f in counted), default=NO_MESSAGE_START_NS)
        end = max((f.starting_time_ns + f.duration_ns for f in counted), default=start)
        return cls(
            topics=topics,
            files=files,
            starting_time_ns=start,
            duration_ns=end - start,
            message_count=sum(f.message_count for f in files),
            custom_data=dict(custom_data or {}),
            ros_distro=ros_distro,
        )

    def to_info(self) -> dict[str, Any]:
        """The ``rosbag2_bagfile_information`` mapping, in rosbag2's key order.

        As rosbag2 encodes it: ``offered_qos_profiles`` a sequence of QoS maps, an empty
        ``custom_data`` null (yaml-cpp writes ``~`` for the empty map).
        """
        return {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": int(self.duration_ns)},
            "starting_time": {"nanoseconds_since_epoch": int(self.starting_time_ns)},
            "message_count": int(self.message_count),
            "topics_with_message_count": [t.to_dict() for t in self.topics],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": [f.path for f in self.files],
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": int(f.starting_time_ns)},
                    "duration": {"nanoseconds": int(f.duration_ns)},
                    "message_count": int(f.message_count),
                }
                for f in self.files
            ],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }

    def to_dict(self) -> dict[str, Any]:
        """The contents of ``metadata.yaml``: ``{"rosbag2_bagfile_information": ...}``."""
        return {"rosbag2_bagfile_information": self.to_info()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> BagMetadata:
        """Parse a loaded ``metadata.yaml`` (versions 4..9), or the bare mapping of an MCAP
        ``serialized_metadata``."""
        info = data.get("rosbag2_bagfile_information", data)
        topics = [
            TopicMetadata(
                name=t["topic_metadata"]["name"],
                type=t["topic_metadata"]["type"],
                serialization_format=t["topic_metadata"].get("serialization_format", "cdr"),
                offered_qos_profiles=load_qos_profiles(
                    t["topic_metadata"].get("offered_qos_profiles")
                ),
                type_description_hash=t["topic_metadata"].get("type_description_hash") or "",
                message_count=int(t.get("message_count", 0)),
            )
            for t in info.get("topics_with_message_count") or []
        ]
        files = [
            FileMetadata(
                path=f["path"],
                starting_time_ns=int(f["starting_time"]["nanoseconds_since_epoch"]),
                duration_ns=int(f["duration"]["nanoseconds"]),
                message_count=int(f["message_count"]),
            )
            for f in info.get("files") or []
        ] or [FileMetadata(path=p) for p in info.get("relative_file_paths") or []]
        return cls(
            topics=topics,
            files=files,
            starting_time_ns=int(info["starting_time"]["nanoseconds_since_epoch"]),
            duration_ns=int(info["duration"]["nanoseconds"]),
            message_count=int(info["message_count"]),
            storage_identifier=info.get("storage_identifier", "mcap"),
            compression_format=info.get("compression_format") or "",
            compression_mode=info.get("compression_mode") or "",
            custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()},
            ros_distro=info.get("ros_distro") or "",
            version=int(info.get("version", METADATA_VERSION)),
        )


def serialize_metadata(metadata: BagMetadata) -> str:
    """The ``serialized_metadata`` of the MCAP ``rosbag2`` record: the YAML of
    :meth:`BagMetadata.to_info` (rosbag2's ``MetadataIo::serialize_metadata``)."""
    return yaml.safe_dump(metadata.to_info(), sort_keys=False)


def write_metadata(bag_dir: str | os.PathLike[str], metadata: BagMetadata) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, then rename); return its path."""
    path = Path(bag_dir) / METADATA_FILENAME
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(yaml.safe_dump(metadata.to_dict(), sort_keys=False))
    os.replace(tmp, path)
    return path


def read_metadata(bag_dir: str | os.PathLike[str]) -> BagMetadata | None:
    """Read ``bag_dir/metadata.yaml``; None when it does not exist."""
    path = Path(bag_dir) / METADATA_FILENAME
    if not path.is_file():
        return None
    return BagMetadata.from_dict(yaml.safe_load(path.read_text()))
