"""Stamp-synchronised input buffer for lockstep (ROS-free core).

A node that answers the state stamped ``t`` needs the input stamped ``t`` (the effort command
answering a state, the balance command at a TVLQR boundary) or the newest input at or before
``t`` (a lower-rate input between boundaries).  :class:`StampBuffer` keeps inputs keyed by integer
nanosecond stamps, bounded in size, oldest dropped first.  The rclpy glue that fills one from a
subscription and spins until a stamp arrives is in :mod:`wip_msgs_py.sync_ros`;
:class:`StampJoiner` joins several streams (joint states + IMU) by exact stamp.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator


class StampBuffer[T]:
    """Bounded buffer of values keyed by integer-ns stamps, kept sorted by stamp.

    Pushing a stamp already present replaces its value (the newest message for a stamp wins).
    When full, the oldest stamp is dropped; a value older than everything kept in a full buffer is
    dropped on arrival.  Every drop is counted in :attr:`dropped_count`.
    """

    def __init__(self, capacity: int = 64) -> None:
        """Create an empty buffer holding at most ``capacity`` (>= 1) stamps."""
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self._capacity = int(capacity)
        self._stamps: list[int] = []
        self._values: dict[int, T] = {}
        self.dropped_count = 0
        self.replaced_count = 0

    @property
    def capacity(self) -> int:
        """Maximum number of stamps kept."""
        return self._capacity

    def __len__(self) -> int:
        return len(self._stamps)

    def __iter__(self) -> Iterator[tuple[int, T]]:
        """Iterate ``(stamp_ns, value)`` from oldest to newest."""
        return ((s, self._values[s]) for s in list(self._stamps))

    def stamps(self) -> tuple[int, ...]:
        """Stamps held, oldest first."""
        return tuple(self._stamps)

    def push(self, stamp_ns: int, value: T) -> bool:
        """Insert ``value`` at ``stamp_ns``; return False if it was dropped at once (too old)."""
        stamp_ns = int(stamp_ns)
        if stamp_ns in self._values:
            self._values[stamp_ns] = value
            self.replaced_count += 1
            return True
        if len(self._stamps) >= self._capacity and stamp_ns < self._stamps[0]:
            self.dropped_count += 1
            return False
        bisect.insort(self._stamps, stamp_ns)
        self._values[stamp_ns] = value
        while len(self._stamps) > self._capacity:
            del self._values[self._stamps.pop(0)]
            self.dropped_count += 1
        return True

    def get(self, stamp_ns: int) -> T | None:
        """The value stamped exactly ``stamp_ns``, or None."""
        return self._values.get(int(stamp_ns))

    def __contains__(self, stamp_ns: object) -> bool:
        return stamp_ns in self._values

    def latest_at_or_before(self, stamp_ns: int) -> tuple[int, T] | None:
        """``(stamp, value)`` with the largest stamp <= ``stamp_ns``, or None."""
        i = bisect.bisect_right(self._stamps, int(stamp_ns))
        if i == 0:
            return None
        s = self._stamps[i - 1]
        return s, self._values[s]

    def latest(self) -> tuple[int, T] | None:
        """``(stamp, value)`` with the largest stamp, or None if empty."""
        if not self._stamps:
            return None
        s = self._stamps[-1]
        return s, self._values[s]

    def pop(self, stamp_ns: int) -> T | None:
        """Remove and return the value stamped exactly ``stamp_ns`` (None if absent)."""
        stamp_ns = int(stamp_ns)
        if stamp_ns not in self._values:
            return None
        self._stamps.remove(stamp_ns)
        return self._values.pop(stamp_ns)

    def drop_older_than(self, stamp_ns: int) -> int:
        """Remove every stamp < ``stamp_ns``; return how many (not counted as drops)."""
        i = bisect.bisect_left(self._stamps, int(stamp_ns))
        for s in self._stamps[:i]:
            del self._values[s]
        del self._stamps[:i]
        return i

    def clear(self) -> None:
        """Remove everything (counters kept)."""
        self._stamps.clear()
        self._values.clear()


class StampJoiner:
    """Join several input streams by exact stamp (e.g. ``/joint_states`` + ``/imu/data``).

    One bounded :class:`StampBuffer` per key.  :meth:`push` returns the joined set
    ``{key: value}`` the moment the last missing key for that stamp arrives, and removes it (and
    every older, now unjoinable, entry) from the buffers, so each stamp is delivered once.
    """

    def __init__(self, keys: tuple[str, ...] | list[str], capacity: int = 64) -> None:
        """Create a joiner over ``keys`` (unique), each buffering at most ``capacity`` stamps."""
        if not keys or len(set(keys)) != len(keys):
            raise ValueError(f"keys must be non-empty and unique, got {keys!r}")
        self.keys: tuple[str, ...] = tuple(keys)
        self._buffers: dict[str, StampBuffer[object]] = {k: StampBuffer(capacity) for k in keys}
        self.last_joined_ns: int | None = None
        self.discarded_count = 0

    def buffer(self, key: str) -> StampBuffer[object]:
        """The buffer of one stream (KeyError for an unknown key)."""
        return self._buffers[key]

    def push(self, key: str, stamp_ns: int, value: object) -> dict[str, object] | None:
        """Add ``value`` for ``key`` at ``stamp_ns``; return the joined set if now complete.

        A stamp at or before the last joined one is discarded (counted): it can never complete.
        """
        stamp_ns = int(stamp_ns)
        if self.last_joined_ns is not None and stamp_ns <= self.last_joined_ns:
            self.discarded_count += 1
            return None
        self._buffers[key].push(stamp_ns, value)
        if not all(stamp_ns in b for b in self._buffers.values()):
            return None
        joined = {k: b.get(stamp_ns) for k, b in self._buffers.items()}
        for b in self._buffers.values():
            self.discarded_count += b.drop_older_than(stamp_ns)
            b.pop(stamp_ns)
        self.last_joined_ns = stamp_ns
        return joined

    def pending_stamps(self) -> tuple[int, ...]:
        """Stamps that some, but not all, streams have delivered, oldest first."""
        stamps: set[int] = set()
        for b in self._buffers.values():
            stamps.update(b.stamps())
        return tuple(sorted(stamps))


class PeriodGate:
    """Throttle of a stamped stream to one sample per period of stamps (ROS-free).

    :meth:`due` is True for the first stamp at or after each multiple of ``period_ns`` (so a
    period that is not a multiple of the stream's own period still gives one sample per period)
    and for a stamp equal to the last one let through (a re-published sample goes out in full);
    ``period_ns <= 1`` lets every stamp through.  Decisions depend on stamps only, so a lockstep
    run throttles identically every time.
    """

    def __init__(self, period_ns: int) -> None:
        """Gate with ``period_ns`` (>= 0) [ns]."""
        if period_ns < 0:
            raise ValueError(f"period must be >= 0 ns, got {period_ns}")
        self.period_ns = max(1, int(period_ns))
        self._next_ns: int | None = None
        self._last_ns: int | None = None

    def due(self, stamp_ns: int) -> bool:
        """Whether the sample stamped ``stamp_ns`` goes out (and, if so, record it)."""
        if stamp_ns == self._last_ns:
            return True
        if self._next_ns is not None and stamp_ns < self._next_ns:
            return False
        self._last_ns = stamp_ns
        self._next_ns = (stamp_ns // self.period_ns + 1) * self.period_ns
        return True
