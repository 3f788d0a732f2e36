"""rclpy glue shared by the recorder, the player and the replay helper (imports rclpy).

QoS profiles cross the ROS boundary here: rclpy ``QoSProfile`` <-> rosbag2's serialized dicts
(:mod:`.metadata`).  Message classes are looked up by type name without rosidl_runtime_py.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Iterator
from typing import Any, NamedTuple

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from .metadata import normalize_qos
from .schemas import split_type_name

_NS = 1_000_000_000
_INFINITE_NS = 9223372036 * _NS + 854775807


def message_class(type_name: str) -> type:
    """The generated Python class of ``pkg/msg/Type`` (e.g. ``sensor_msgs.msg.JointState``)."""
    pkg, ns, name = split_type_name(type_name)
    return getattr(importlib.import_module(f"{pkg}.{ns}"), name)


def _duration_dict(d: Duration) -> dict[str, int]:
    ns = min(int(d.nanoseconds), _INFINITE_NS)
    return {"sec": ns // _NS, "nsec": ns % _NS}


def _duration(d: dict[str, int]) -> Duration:
    ns = int(d.get("sec", 0)) * _NS + int(d.get("nsec", 0))
    return Duration(nanoseconds=min(ns, _INFINITE_NS))


# One table per policy: the rclpy enums are IntEnums whose values overlap across policies.
_HISTORY_NAMES = {
    HistoryPolicy.SYSTEM_DEFAULT: "system_default",
    HistoryPolicy.KEEP_LAST: "keep_last",
    HistoryPolicy.KEEP_ALL: "keep_all",
}
_RELIABILITY_NAMES = {
    ReliabilityPolicy.SYSTEM_DEFAULT: "system_default",
    ReliabilityPolicy.RELIABLE: "reliable",
    ReliabilityPolicy.BEST_EFFORT: "best_effort",
}
_DURABILITY_NAMES = {
    DurabilityPolicy.SYSTEM_DEFAULT: "system_default",
    DurabilityPolicy.TRANSIENT_LOCAL: "transient_local",
    DurabilityPolicy.VOLATILE: "volatile",
}
_LIVELINESS_NAMES = {
    LivelinessPolicy.SYSTEM_DEFAULT: "system_default",
    LivelinessPolicy.AUTOMATIC: "automatic",
    LivelinessPolicy.MANUAL_BY_TOPIC: "manual_by_topic",
}


def qos_to_dict(qos: QoSProfile) -> dict[str, Any]:
    """rclpy profile -> rosbag2 serialized dict."""
    return {
        "history": _HISTORY_NAMES.get(qos.history, "unknown"),
        "depth": int(qos.depth),
        "reliability": _RELIABILITY_NAMES.get(qos.reliability, "unknown"),
        "durability": _DURABILITY_NAMES.get(qos.durability, "unknown"),
        "deadline": _duration_dict(qos.deadline),
        "lifespan": _duration_dict(qos.lifespan),
        "liveliness": _LIVELINESS_NAMES.get(qos.liveliness, "unknown"),
        "liveliness_lease_duration": _duration_dict(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def _policy(names: dict[Any, str], value: str, default: Any) -> Any:
    for policy, name in names.items():
        if name == value:
            return policy
    return default


def dict_to_qos(profile: dict[str, Any]) -> QoSProfile:
    """rosbag2 serialized dict -> rclpy profile (unknown policies become system defaults)."""
    p = normalize_qos(profile)
    return QoSProfile(
        history=_policy(_HISTORY_NAMES, p["history"], HistoryPolicy.KEEP_LAST),
        depth=max(1, p["depth"]),
        reliability=_policy(_RELIABILITY_NAMES, p["reliability"], ReliabilityPolicy.SYSTEM_DEFAULT),
        durability=_policy(_DURABILITY_NAMES, p["durability"], DurabilityPolicy.SYSTEM_DEFAULT),
        deadline=_duration(p["deadline"]),
        lifespan=_duration(p["lifespan"]),
        liveliness=_policy(_LIVELINESS_NAMES, p["liveliness"], LivelinessPolicy.SYSTEM_DEFAULT),
        liveliness_lease_duration=_duration(p["liveliness_lease_duration"]),
        avoid_ros_namespace_conventions=p["avoid_ros_namespace_conventions"],
    )


def type_hash_string(type_hash: Any) -> str:
    """``RIHS01_<hex>`` from an rclpy ``TypeHash`` ("" when unset)."""
    version = getattr(type_hash, "version", -1)
    if version is None or version < 0:
        return ""
    return f"RIHS{version:02d}_{bytes(type_hash.value).hex()}"


class ReplayMessage(NamedTuple):
    """A deserialized bag message for feeding a node under test."""

    topic: str
    stamp_ns: int
    msg: Any


def iter_deserialized(
    bag: Any, topics: Iterable[str] | None = None, stamp: str = "log"
) -> Iterator[ReplayMessage]:
    """Yield ``(topic, stamp_ns, message)`` from a bag, messages as generated rclpy classes.

    Messages come in recording order (log time); feed them to a fresh node's callbacks to
    replay a run as a regression test.

    :param bag: a bag path or a :class:`.reader.BagReader`.
    :param topics: only these topics (all when None).
    :param stamp: ``"log"`` (receive time) or ``"publish"`` (header stamp when present).
    """
    from rclpy.serialization import deserialize_message

    from .reader import BagReader

    if stamp not in ("log", "publish"):
        raise ValueError("stamp must be 'log' or 'publish'")
    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    classes: dict[str, type] = {}
    for m in reader.messages(topics):
        cls = classes.get(m.type)
        if cls is None:
            cls = classes[m.type] = message_class(m.type)
        t = m.log_time_ns if stamp == "log" else m.publish_time_ns
        yield ReplayMessage(m.topic, t, deserialize_message(m.data, cls))
