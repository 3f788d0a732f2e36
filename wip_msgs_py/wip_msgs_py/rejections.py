"""Counting and logging rejected inputs: one log line per burst of each cause (ROS-free).

Every node rejects bad input with one clear log line per cause, counts it, shows the counts on
``/diagnostics`` and turns its input status WARN while inputs are being rejected
(``ARCHITECTURE.md``, "Faults and bad input").  :class:`RejectionLog` does the bookkeeping; the
node logs the lines it returns and publishes :meth:`RejectionLog.values`.  :class:`InputGuard`
puts it together with the stamp rules of :mod:`wip_msgs_py.stamps`: one per node.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

from wip_msgs_py.stamps import StampError, StampGate, StampRules
from wip_msgs_py.validation import InvalidInputError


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


class RejectionLog:
    """Per-cause counts of rejected inputs, with one log line per burst of each cause.

    A cause is a short stable string naming the input and the reason, e.g.
    ``"joint_states: wrong_clock"`` or ``"left_hand target: out of reach"``: each cause has its
    own :class:`BurstLimiter`, so a burst of one cause never hides the first line of another.
    """

    def __init__(self, quiet_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        """Bursts of a cause end after ``quiet_s`` seconds (of ``clock``) without one."""
        self._quiet_s = quiet_s
        self._clock = clock
        self._limiters: dict[str, BurstLimiter] = {}
        self.counts: dict[str, int] = {}
        """Rejections per cause since the start."""
        self.since_report: dict[str, int] = {}
        """Rejections per cause since the last :meth:`take_since_report`."""
        self.last_error = ""
        """The detail of the newest rejection."""

    @property
    def total(self) -> int:
        """Rejections of every cause since the start."""
        return sum(self.counts.values())

    def record(self, cause: str, detail: str) -> str | None:
        """Count one rejection of ``cause``; return the line to log now, or None to stay quiet.

        The line is ``"rejected <cause>: <detail>"`` plus, for the first rejection of a new burst,
        how many of that cause were suppressed since its last line and the cause's total.
        """
        self.counts[cause] = self.counts.get(cause, 0) + 1
        self.since_report[cause] = self.since_report.get(cause, 0) + 1
        self.last_error = f"{cause}: {detail}"
        limiter = self._limiters.get(cause)
        if limiter is None:
            limiter = self._limiters[cause] = BurstLimiter(self._quiet_s, self._clock)
        suppressed = limiter.event()
        if suppressed is None:
            return None
        more = f", {suppressed} more since the last line" if suppressed else ""
        return f"rejected {cause}: {detail} ({self.counts[cause]} in all{more})"

    def take_since_report(self) -> dict[str, int]:
        """The per-cause counts since the previous call (empty: nothing rejected), reset."""
        taken, self.since_report = self.since_report, {}
        return taken

    def values(self, since_report: dict[str, int] | None = None) -> dict[str, object]:
        """``/diagnostics`` key-values: the total, the count of every cause (``rejected: <cause>``),
        what was rejected since the last report (when given) and the last error."""
        out: dict[str, object] = {"rejected_count": self.total}
        out.update({f"rejected: {cause}": n for cause, n in sorted(self.counts.items())})
        if since_report is not None:
            out["rejected_since_last_report"] = sum(since_report.values())
        out["last_rejection"] = self.last_error
        return out


class InputReport(NamedTuple):
    """A node's input status for ``/diagnostics`` (:meth:`InputGuard.report`).

    Attributes:
        warn: inputs were rejected since the previous report (or ``warnings`` were given).
        message: ``"ok"``, or the causes rejected since the previous report with their counts.
        values: :meth:`RejectionLog.values` with the since-report count.
    """

    warn: bool
    message: str
    values: dict[str, object]


class InputGuard:
    """The inputs of one node: its stamp rules, a :class:`StampGate` per input, the per-cause
    :class:`RejectionLog` and the input status it reports (ROS-free).

    ``log`` receives the lines to log (the node's WARN logger); a cause is ``"<input>:
    <reason>"``, for stamps ``"<input>: <fault>"`` (e.g. ``"joint_states: wrong_clock"``).
    """

    def __init__(
        self,
        rules: StampRules,
        log: Callable[[str], None],
        quiet_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """``rules``: the node's stamp rules (each gate may change some fields); ``quiet_s``
        and ``clock``: as :class:`RejectionLog`."""
        self.rules = rules
        self.rejections = RejectionLog(quiet_s, clock)
        self._log = log
        self.last_warned = False
        """The last report was WARN (a node reporting on events sends one OK report after)."""
        self.last_logged = False
        """The last rejection started a burst of its cause: its line was logged."""

    def gate(self, what: str, **changes: object) -> StampGate:
        """A gate for input ``what`` under the node's rules with ``changes`` (fields of
        :class:`StampRules`, e.g. ``zero_means_now=True``)."""
        return StampGate(what, self.rules.but(**changes) if changes else self.rules)

    def admit(self, gate: StampGate, stamp_ns: int, now_ns: int) -> int | None:
        """The stamp to use (:meth:`StampGate.admit`), or None after counting and logging its
        rejection under the cause ``"<input>: <fault>"``."""
        try:
            return gate.admit(stamp_ns, now_ns)
        except StampError as exc:
            self.reject_error(gate.what, exc)
            return None

    def reject_error(self, what: str, exc: InvalidInputError) -> bool:
        """:meth:`reject` an input ``what`` for ``exc``, under the cause ``"<what>: <fault>"``."""
        return self.reject(f"{what}: {exc.fault}", exc.detail)

    def reject(self, cause: str, detail: str) -> bool:
        """Count one rejection of ``cause`` and log its line if it starts a burst (returned
        True then)."""
        line = self.rejections.record(cause, detail)
        if line is not None:
            self._log(line)
        self.last_logged = line is not None
        return self.last_logged

    @property
    def pending(self) -> bool:
        """Rejections happened since the last report."""
        return bool(self.rejections.since_report)

    def report(self, warnings: Sequence[str] = ()) -> InputReport:
        """The input status since the previous report: WARN while inputs were rejected (or for
        ``warnings``, e.g. a second publisher on a topic), with every cause's count."""
        since = self.rejections.take_since_report()
        parts = [f"rejected {cause} ({n})" for cause, n in sorted(since.items())]
        parts += list(warnings)
        self.last_warned = bool(parts)
        return InputReport(bool(parts), "; ".join(parts) or "ok", self.rejections.values(since))
