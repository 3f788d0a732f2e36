"""Complete ``ros2msg`` message definitions, as rosbag2 writes them into MCAP schemas (ROS-free).

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) stores, for a topic type, the type's own
``.msg`` text followed by every dependency, each preceded by a line of 80 ``=`` and a line
``MSG: <pkg>/<Type>``; dependencies are visited depth-first in sorted order, each once.  This
module reproduces that from the ``share/<pkg>/msg/<Type>.msg`` files of the ament prefixes, so
bags written here carry the same schema text as bags written by ``ros2 bag record``.
"""

from __future__ import annotations

import functools
import os
import re
import struct
import sys
from pathlib import Path

DELIMITER = "=" * 80 + "\n"
"""Line that separates definitions in a ``ros2msg`` schema."""

_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    (
        "bool", "byte", "char", "float32", "float64", "string",
        "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
    )
)  # fmt: skip
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_RE = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


class DefinitionNotFoundError(LookupError):
    """No ``.msg`` file for a type in any ament prefix."""


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into ``(pkg, namespace, Type)``.

    :param type_name: ROS 2 type name, with or without the ``msg`` namespace.
    :raises ValueError: if the name is not of that form.
    """
    match = _TYPE_RE.match(type_name)
    if match is None:
        raise ValueError(f"not a ROS 2 type name: {type_name!r}")
    return match.group(1), match.group(2) or "msg", match.group(3)


def normalize_type_name(type_name: str) -> str:
    """Return the ``pkg/msg/Type`` spelling of a type name."""
    pkg, ns, name = split_type_name(type_name)
    return f"{pkg}/{ns}/{name}"


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if share not in seen:
            seen.append(share)
    return seen


@functools.cache
def _load(type_name: str) -> tuple[str, str]:
    """Return ``(text, package)`` of a type's ``.msg`` file."""
    pkg, ns, name = split_type_name(type_name)
    for share in _share_dirs():
        path = share / pkg / ns / f"{name}.msg"
        if path.is_file():
            return path.read_text(), pkg
    raise DefinitionNotFoundError(
        f"no {pkg}/{ns}/{name}.msg under {', '.join(str(s) for s in _share_dirs())}"
    )


def _dependencies(text: str, package: str) -> list[str]:
    deps: set[str] = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


@functools.cache
def message_definition(type_name: str) -> str:
    """Complete ``ros2msg`` definition of a type, byte-for-byte as rosbag2 builds it.

    :param type_name: e.g. ``sensor_msgs/msg/JointState``.
    :raises DefinitionNotFoundError: if a ``.msg`` file is missing.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {type_name} nests too deep")
        text, package = _load(name)
        out = text
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(type_name, 50)


@functools.cache
def has_header_first(type_name: str) -> bool:
    """True when the type's first field is ``std_msgs/Header`` (its CDR then starts with the stamp).

    :param type_name: e.g. ``sensor_msgs/msg/JointState``.
    """
    try:
        text, _ = _load(type_name)
    except (DefinitionNotFoundError, ValueError):
        return False
    for raw_line in text.splitlines():
        line = raw_line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in line:  # constants do not occupy the payload
            continue
        return parts[0] in ("std_msgs/Header", "std_msgs/msg/Header")
    return False


_STAMP = struct.Struct("<iI")
_STAMP_BE = struct.Struct(">iI")


def header_stamp_ns(cdr: bytes) -> int | None:
    """Header stamp [ns] of a CDR message whose first field is ``std_msgs/Header``.

    Returns None for a zero or negative stamp (treated as "not set") or a too-short payload.

    :param cdr: serialized message including the 4-byte encapsulation header.
    """
    if len(cdr) < 12:
        return None
    sec, nanosec = (_STAMP if cdr[1] & 1 else _STAMP_BE).unpack_from(cdr, 4)
    if sec < 0 or (sec == 0 and nanosec == 0):
        return None
    return sec * 1_000_000_000 + nanosec
