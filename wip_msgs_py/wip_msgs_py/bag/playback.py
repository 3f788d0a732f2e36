"""Playback schedule (ROS-free): when to publish each bag message and each ``/clock`` tick.

A message with log time ``t`` is due at wall time ``w0 + (t - t0) / rate`` where ``t0`` is the
bag's start and ``w0`` the wall time the pass started.  With ``clock_hz > 0`` the bag time
``t0 + (w - w0) * rate`` is published at that frequency (first tick at ``t0``), as
``ros2 bag play --clock`` does.  Time and sleeping are injected, so the schedule is tested with
a fake clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

from .reader import BagMessage

_NS = 1e9
MAX_SLEEP_S = 0.1
"""Longest single sleep, so a stop request is honoured within this time."""


class Playback:
    """Replay messages at their recorded timing.

    :param messages: a callable returning a fresh iterable of messages in log-time order
        (called once per pass, so ``loop`` can restart it).
    :param start_ns: bag time of the start of playback (default: first message's log time).
    :param rate: playback speed factor (2.0 = twice as fast).
    :param loop: restart at the end until ``should_stop`` returns True.
    :param clock_hz: ``/clock`` publishing frequency; 0 disables it.
    :param now: monotonic wall clock [s].
    :param sleep: sleep function [s].
    """

    def __init__(
        self,
        messages: Callable[[], Iterable[BagMessage]],
        *,
        start_ns: int | None = None,
        rate: float = 1.0,
        loop: bool = False,
        clock_hz: float = 0.0,
        now: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not rate > 0:
            raise ValueError("rate must be > 0")
        if clock_hz < 0:
            raise ValueError("clock_hz must be >= 0")
        self._messages = messages
        self._start_ns = start_ns
        self.rate = float(rate)
        self.loop = loop
        self.clock_hz = float(clock_hz)
        self._now = now
        self._sleep = sleep
        self.published = 0
        self.clock_ticks = 0

    def run(
        self,
        publish: Callable[[BagMessage], None],
        publish_clock: Callable[[int], None] | None = None,
        should_stop: Callable[[], bool] = lambda: False,
    ) -> int:
        """Publish every message when due; return how many were published."""
        while True:
            finished = self._pass(publish, publish_clock, should_stop)
            if not (self.loop and finished) or should_stop():
                return self.published

    def _pass(
        self,
        publish: Callable[[BagMessage], None],
        publish_clock: Callable[[int], None] | None,
        should_stop: Callable[[], bool],
    ) -> bool:
        iterator = iter(self._messages())
        first = next(iterator, None)
        if first is None:
            return False
        t0 = self._start_ns if self._start_ns is not None else first.log_time_ns
        w0 = self._now()
        clock = publish_clock if self.clock_hz > 0 else None
        period = 1.0 / self.clock_hz if clock is not None else 0.0
        next_tick = 0

        def bag_time(wall: float) -> int:
            return t0 + round((wall - w0) * self.rate * _NS)

        def wait_until(target: float) -> bool:
            nonlocal next_tick
            while True:
                if should_stop():
                    return False
                now = self._now()
                if clock is not None:
                    tick_wall = w0 + next_tick * period
                    if tick_wall <= now:
                        clock(t0 + round(next_tick * period * self.rate * _NS))
                        self.clock_ticks += 1
                        next_tick += 1
                        continue
                    if tick_wall < target:
                        self._sleep(min(tick_wall - now, MAX_SLEEP_S))
                        continue
                if now >= target:
                    return True
                self._sleep(min(target - now, MAX_SLEEP_S))

        message: BagMessage | None = first
        while message is not None:
            due = w0 + max(0, message.log_time_ns - t0) / (self.rate * _NS)
            if not wait_until(due):
                return False
            publish(message)
            self.published += 1
            message = next(iterator, None)
        if clock is not None and next_tick == 0:
            clock(bag_time(self._now()))
            self.clock_ticks += 1
        return True
