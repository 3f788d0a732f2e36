"""The rules every node applies to the stamps of the messages it receives (ROS-free).

A stamp is an input like any other (``ARCHITECTURE.md``, "Time and stepping").  Each input of a
node has a :class:`StampGate`; the node passes it every received stamp with the node's own
"now" (its clock: sim time with ``use_sim_time``, else wall time), and the gate either admits the
stamp or raises :class:`StampError` naming one :class:`StampFault`:

1. **wrong clock** - stamps at or after :data:`WALL_CLOCK_FLOOR_NS` (2000-01-01T00:00:00Z) are
   wall-clock time, stamps before it sim time (a simulation starts at 0 and never runs 30
   years).  A node on sim time rejects a wall-clock stamp, a node on wall time a sim-time stamp;
2. **future** - a stamp more than ``future_tolerance_ns`` after now.  A node on sim time whose
   clock still reads 0 has not received ``/clock`` yet (the simulator's clock publisher is
   discovered after the data of nodes that ran before it): it cannot tell the future, and
   does not judge it until its clock starts;
3. **backwards** - for a stream (``monotonic``), a stamp before the last stamp this gate admitted
   (an equal stamp is admitted: duplicates are the consumer's business, e.g. lockstep
   re-publication of the initial state).  A stamp admitted from the future (within the
   tolerance) is remembered as the now it was judged at: a second publisher a little ahead of
   the real one cannot make the real stream look backwards and lock it out;
4. **stale** - a stamp more than ``max_age_ns`` before now, for inputs that have a maximum age.

Where ``zero_means_now`` is set (goal poses and hand targets, which ``ros2 topic pub`` sends with
a zero stamp), a zero stamp is taken as now.  Requests (goals, hand targets, replan requests,
plans) are not streams: they come from several senders whose clocks follow ``/clock`` at
different phases, so they are judged for the clock and the future only (``monotonic=False``).

Checks run in the order above; a rejected stamp changes nothing: neither the gate's last
admitted stamp nor, since a node advances its "now" only from admitted stamps, the node's notion
of now.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

from wip_msgs_py.simtime import NS_PER_S, ns_to_seconds, seconds_to_ns
from wip_msgs_py.validation import InvalidInputError

WALL_CLOCK_FLOOR_NS = 946_684_800 * NS_PER_S
"""2000-01-01T00:00:00Z [ns since the epoch]: stamps at or after it are wall-clock time."""

DEFAULT_FUTURE_TOLERANCE_NS = 50_000_000
"""Default of :attr:`StampRules.future_tolerance_ns`: 0.05 s, five 100 Hz periods (a node's sim
clock follows ``/clock``, published at 100 Hz, and may trail the states it answers)."""

TOLERANCE_PARAMETER = "stamp_future_tolerance_s"
"""The ROS parameter every node declares for :attr:`StampRules.future_tolerance_ns` [s]."""
TOLERANCE_DESCRIPTION = "how far ahead of this node's clock an input's stamp may be [s]"
"""Its description."""


class StampFault(enum.StrEnum):
    """Why a stamp was rejected (also the cause's name in logs and ``/diagnostics``)."""

    WRONG_CLOCK = "wrong_clock"
    FUTURE = "future"
    BACKWARDS = "backwards"
    STALE = "stale"


def is_wall_clock(stamp_ns: int) -> bool:
    """True for a wall-clock stamp (at or after :data:`WALL_CLOCK_FLOOR_NS`), False for sim time."""
    return stamp_ns >= WALL_CLOCK_FLOOR_NS


class StampError(InvalidInputError):
    """A rejected stamp: :attr:`fault` says which rule, the message says it in one line."""

    def __init__(self, fault: StampFault, what: str, stamp_ns: int, now_ns: int, detail: str):
        """``what`` names the input (e.g. ``"joint_states"``), ``detail`` the rule broken."""
        super().__init__(
            f"{what} stamped {ns_to_seconds(stamp_ns):.9f} s rejected ({fault}): {detail}"
        )
        self.fault: StampFault = fault
        self._detail = f"stamped {ns_to_seconds(stamp_ns):.9f} s: {detail}"
        self.what = what
        self.stamp_ns = stamp_ns
        self.now_ns = now_ns

    @property
    def detail(self) -> str:
        """The stamp and the rule it broke, without the input's name (for per-cause logs)."""
        return self._detail


@dataclass(frozen=True)
class StampRules:
    """The stamp rules of one input (module docstring).

    Attributes:
        sim_time: the receiving node runs on sim time (stamps must be sim time).
        future_tolerance_ns: how far after now a stamp may be [ns].
        max_age_ns: how far before now a stamp may be [ns]; None: any age.
        zero_means_now: a zero stamp means "now" (unstamped goals and targets).
        monotonic: the input is a stream whose stamps must not go backwards.
        judge_future: the future rule applies; False for a stream the node's now is made of
            (``wbc_node``'s states: its clock may trail them by any time, a paused process, a
            ``/clock`` publisher discovered late), which cannot be ahead of itself.
    """

    sim_time: bool
    future_tolerance_ns: int = DEFAULT_FUTURE_TOLERANCE_NS
    max_age_ns: int | None = None
    zero_means_now: bool = False
    monotonic: bool = True
    judge_future: bool = True

    @classmethod
    def for_node(cls, sim_time: bool, future_tolerance_s: float, **kwargs: object) -> StampRules:
        """The rules of a node on sim time (or not) with the tolerance given in seconds, as the
        ``stamp_future_tolerance_s`` parameter every node declares; ``kwargs``: other fields."""
        if not future_tolerance_s >= 0.0:
            raise ValueError(f"stamp_future_tolerance_s must be >= 0, got {future_tolerance_s}")
        return cls(sim_time, seconds_to_ns(future_tolerance_s), **kwargs)  # type: ignore[arg-type]

    def but(self, **changes: object) -> StampRules:
        """These rules with some fields changed (one input's variant of the node's rules)."""
        return dataclasses.replace(self, **changes)  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        """Reject negative tolerances."""
        if self.future_tolerance_ns < 0 or (self.max_age_ns is not None and self.max_age_ns < 0):
            raise ValueError(
                f"stamp tolerances must be >= 0, got future {self.future_tolerance_ns} ns, "
                f"max age {self.max_age_ns} ns"
            )

    def judge(
        self, stamp_ns: int, now_ns: int, last_ns: int | None
    ) -> tuple[StampFault, str] | None:
        """The first rule ``stamp_ns`` breaks, with its one-line detail, or None if admitted.

        Args:
            stamp_ns: the received stamp (already mapped from zero to now where that applies).
            now_ns: the receiving node's now [ns].
            last_ns: the last stamp admitted on this input (capped at the now it was judged at),
                None before the first.
        """
        wall = is_wall_clock(stamp_ns)
        if wall and self.sim_time:
            return (
                StampFault.WRONG_CLOCK,
                "a wall-clock stamp while this node runs on sim time (use_sim_time): the "
                "publisher runs on the wall clock",
            )
        if not wall and not self.sim_time:
            return (
                StampFault.WRONG_CLOCK,
                "a sim-time stamp while this node runs on the wall clock: start it with "
                "use_sim_time:=true",
            )
        ahead_ns = stamp_ns - now_ns
        clock_started = now_ns != 0 or not self.sim_time
        if self.judge_future and clock_started and ahead_ns > self.future_tolerance_ns:
            return (
                StampFault.FUTURE,
                f"{ns_to_seconds(ahead_ns):.6f} s ahead of this node's clock "
                f"(tolerance {ns_to_seconds(self.future_tolerance_ns)} s)",
            )
        if self.monotonic and last_ns is not None and stamp_ns < last_ns:
            return (
                StampFault.BACKWARDS,
                f"{ns_to_seconds(last_ns - stamp_ns):.6f} s before the last stamp accepted",
            )
        if self.max_age_ns is not None and -ahead_ns > self.max_age_ns:
            return (
                StampFault.STALE,
                f"{ns_to_seconds(-ahead_ns):.6f} s old (limit {ns_to_seconds(self.max_age_ns)} s)",
            )
        return None


class StampGate:
    """Admits or rejects the stamps of one input under its :class:`StampRules`."""

    def __init__(self, what: str, rules: StampRules) -> None:
        """``what`` names the input in rejection messages (e.g. ``"wbc/effort_command"``)."""
        self.what = what
        self.rules = rules
        self.last_ns: int | None = None

    def admit(self, stamp_ns: int, now_ns: int) -> int:
        """Check ``stamp_ns`` against ``now_ns``; return the stamp to use (now for an admitted
        zero stamp where zero means now) and remember it (at most ``now_ns``: module
        docstring), or raise :class:`StampError`."""
        if stamp_ns == 0 and self.rules.zero_means_now:
            stamp_ns = now_ns
        verdict = self.rules.judge(stamp_ns, now_ns, self.last_ns)
        if verdict is not None:
            raise StampError(verdict[0], self.what, stamp_ns, now_ns, verdict[1])
        self.last_ns = min(stamp_ns, now_ns)
        return stamp_ns
