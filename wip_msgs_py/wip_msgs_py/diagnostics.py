"""``/diagnostics`` builders (message side).

:class:`DiagLevel` is plain Python; :func:`make_status` and :func:`make_array` build
diagnostic_msgs messages.  Counting and log-limiting rejected inputs is
:mod:`wip_msgs_py.rejections` (ROS-free); :func:`input_status` and :class:`InputStatusReporter`
report it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from enum import IntEnum

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from wip_msgs_py.conversions import make_header
from wip_msgs_py.rejections import InputGuard, InputReport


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


def input_status(name: str, report: InputReport, hardware_id: str = "") -> DiagnosticStatus:
    """A node's input status from :meth:`wip_msgs_py.rejections.InputGuard.report`: WARN while
    inputs were rejected since the previous report, every cause's count."""
    level = DiagLevel.WARN if report.warn else DiagLevel.OK
    return make_status(name, level, report.message, report.values, hardware_id)


INPUT_REPORT_PERIOD_S = 0.5
"""Wall period of the input status reports that nothing else carries: while rejections go on,
and once OK after them (:class:`InputStatusReporter`, ``wbc_node``'s timer)."""


class InputStatusReporter:
    """The input status of a node that has no periodic diagnostics of its inputs: reported at
    once for the first rejection of a burst, from a timer (:meth:`on_timer`) while rejections
    go on (every :data:`INPUT_REPORT_PERIOD_S`), and once OK after them."""

    def __init__(
        self, guard: InputGuard, name: str, publish: Callable[[DiagnosticStatus], None]
    ) -> None:
        """``publish`` sends one status (in a DiagnosticArray stamped with the node's now)."""
        self._guard = guard
        self._name = name
        self._publish = publish

    def publish(self) -> None:
        """Report now (this starts a new report period)."""
        self._publish(input_status(self._name, self._guard.report()))

    def rejected(self) -> None:
        """Call after a rejection: the first of a burst is reported at once."""
        if self._guard.last_logged:
            self.publish()

    def on_timer(self) -> None:
        """Report rejections not reported yet, and once OK after a WARN report."""
        if self._guard.pending or self._guard.last_warned:
            self.publish()
