"""``/diagnostics`` builders and the one-log-line-per-burst limiter (message side).

:class:`DiagLevel` and :class:`BurstLimiter` are plain Python; :func:`make_status` and
:func:`make_array` build diagnostic_msgs messages.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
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


class BurstLimiter:
    """Allow one log line per burst of events.

    An event that comes more than ``quiet_s`` after the previous event starts a new burst and may
    be logged; events inside a burst are only counted.  :meth:`event` returns the number of events
    suppressed since the last logged one (>= 0) when this one should be logged, else None.
    The clock is injectable (wall monotonic by default: logging does not touch lockstep results).
    """

    def __init__(self, quiet_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        """Create a limiter whose bursts end after ``quiet_s`` seconds without events."""
        if quiet_s < 0:
            raise ValueError(f"quiet_s must be >= 0, got {quiet_s}")
        self._quiet_s = float(quiet_s)
        self._clock = clock
        self._last_event_s: float | None = None
        self._suppressed = 0
        self.total = 0

    def event(self) -> int | None:
        """Record one event; return the suppressed count to log now, or None to stay quiet."""
        now = self._clock()
        self.total += 1
        new_burst = self._last_event_s is None or now - self._last_event_s > self._quiet_s
        self._last_event_s = now
        if new_burst:
            suppressed, self._suppressed = self._suppressed, 0
            return suppressed
        self._suppressed += 1
        return None
