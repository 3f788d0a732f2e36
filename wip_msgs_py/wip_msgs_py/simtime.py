"""Simulation time in integer nanoseconds (ROS-free).

Stamps are compared as integers: two stamps are equal iff their ``int`` nanoseconds are equal, so
lockstep matching is exact.  Floating seconds are converted once, by rounding to the nearest ns.
"""

from __future__ import annotations

import math

NS_PER_S = 1_000_000_000


def seconds_to_ns(t_s: float) -> int:
    """Round a time in seconds to integer nanoseconds; raise ValueError if not finite."""
    if not math.isfinite(t_s):
        raise ValueError(f"time must be finite, got {t_s!r}")
    return round(t_s * NS_PER_S)


def ns_to_seconds(t_ns: int) -> float:
    """Integer nanoseconds to float seconds."""
    return t_ns / NS_PER_S


def split_ns(t_ns: int) -> tuple[int, int]:
    """Split integer nanoseconds into ``(sec, nanosec)`` with ``0 <= nanosec < 1e9``."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def join_ns(sec: int, nanosec: int) -> int:
    """Join ``(sec, nanosec)`` into integer nanoseconds."""
    return int(sec) * NS_PER_S + int(nanosec)
