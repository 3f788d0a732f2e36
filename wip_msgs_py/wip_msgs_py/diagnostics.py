"""``/diagnostics`` builders (message side).

:class:`DiagLevel` is plain Python; :func:`make_status` and :func:`make_array` build
diagnostic_msgs messages.  Counting and log-limiting rejected inputs is
:mod:`wip_msgs_py.rejections` (ROS-free).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from enum import IntEnum

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from wip_msgs_py.conversions import make_header


class DiagLevel(IntEnum):
    """DiagnosticStatus levels (the message uses single bytes)."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def make_status(
    name: str,
    level: DiagLevel | int,
    message: str,
    values: Mapping[str, object] | None = None,
    hardware_id: str = "",
) -> DiagnosticStatus:
    """A DiagnosticStatus; ``values`` become key-value pairs (numbers via ``repr``)."""
    return DiagnosticStatus(
        level=bytes([int(level)]),
        name=name,
        message=message,
        hardware_id=hardware_id,
        values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()],
    )


def make_array(stamp_ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """A DiagnosticArray stamped with sim time ``stamp_ns``."""
    return DiagnosticArray(header=make_header(stamp_ns), status=list(statuses))


def status_level(status: DiagnosticStatus) -> DiagLevel:
    """The :class:`DiagLevel` of a received DiagnosticStatus."""
    lvl = status.level
    return DiagLevel(lvl[0] if isinstance(lvl, bytes | bytearray) else int(lvl))


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """``{key: value}`` of a DiagnosticStatus."""
    return {kv.key: kv.value for kv in status.values}
