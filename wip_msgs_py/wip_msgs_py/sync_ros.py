"""rclpy glue for :mod:`wip_msgs_py.sync`: fill a StampBuffer from a subscription, spin until.

Message side.  Spinning uses ``executor.spin_once`` in a loop: measured here, a ``spin_once``
loop is as fast as any executor's ``spin`` and, unlike ``EventsExecutor.spin()``, always honours
shutdown.  No background thread (a spin thread plus ``Event.wait`` halved lockstep throughput).

The executor is rclpy's ``EventsExecutor`` (:func:`make_executor`): it dispatches a message in
tens of microseconds where ``SingleThreadedExecutor`` rebuilds its wait set on every
``spin_once`` (about 100 us and more per message, growing with the node's entities); measured on
the 1 kHz lockstep stack it is the larger part of the transport cost.  ``WIP_ROS_EXECUTOR=single``
selects ``SingleThreadedExecutor`` instead (the EventsExecutor is marked experimental in Jazzy),
and so does a process whose ``sys.stderr`` has no file descriptor (a host that captures it in
memory): the EventsExecutor enables ``faulthandler`` on it, which needs one.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy.context import Context
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from wip_msgs_py.conversions import time_msg_to_ns
from wip_msgs_py.sync import StampBuffer
from wip_msgs_py.validation import InvalidInputError

EXECUTOR_ENV = "WIP_ROS_EXECUTOR"
"""Environment variable choosing the executor of every node: ``events`` (default) or ``single``."""
EXECUTORS = ("events", "single")
CONFIGURATION_ERRORS = (ValueError, KeyError, OSError, ParameterException, NameValidationException)
"""What a node's constructor raises for a bad parameter, parameter file or model file:
:func:`run_node` logs it as FATAL and exits with code 1, without a traceback."""


def _stderr_has_fd() -> bool:
    try:
        sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # None, or a stream held in memory
        return False
    return True


def make_executor(context: Context | None = None) -> Executor:
    """The executor every node and tool of the stack spins (see the module docstring)."""
    kind = os.environ.get(EXECUTOR_ENV, "events")
    if kind not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={kind!r}: expected one of {EXECUTORS}")
    if kind == "single" or not _stderr_has_fd():
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


def spin_until(
    executor: Executor,
    done: Callable[[], bool],
    timeout_s: float | None,
    poll_s: float = 0.05,
) -> bool:
    """Spin ``executor`` one callback at a time until ``done()`` or ``timeout_s`` (wall) passes.

    Returns ``done()``.  ``timeout_s=None`` waits until ``done()`` or rclpy shuts down.
    """
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while not done():
        if not rclpy.ok(context=executor.context):
            break
        if deadline is None:
            executor.spin_once(timeout_sec=poll_s)
            continue
        left = deadline - time.monotonic()
        if left <= 0:
            break
        executor.spin_once(timeout_sec=min(poll_s, left))
    return done()


def spin_forever(executor: Executor, poll_s: float = 0.1) -> None:
    """``spin_once`` until the executor's context shuts down (SIGINT / SIGTERM / try_shutdown)."""
    while rclpy.ok(context=executor.context):
        executor.spin_once(timeout_sec=poll_s)


def run_node(
    factory: Callable[[], Node],
    args: list[str] | None = None,
    spin: Callable[[Executor, Node], None] | None = None,
) -> None:
    """The ros2-demos ``main`` body of every node: ``rclpy.init``, spin, clean shutdown.

    ``spin(executor, node)`` defaults to :func:`spin_forever`.  SIGINT shuts the context down;
    a ``take`` racing with it raises ``RuntimeError`` (swallowed only when the context is already
    down), and a ``KeyboardInterrupt`` can land in that handler or in the clean-up: each case
    exits cleanly (code 0) instead of with a traceback.  A configuration error while the node
    is built (:data:`CONFIGURATION_ERRORS`: a wrong parameter type or value, an unknown key, a
    missing file) is logged as FATAL under the program's name and exits with code 1.
    """
    rclpy.init(args=args)
    node = None
    try:
        try:
            try:
                node = factory()
            except CONFIGURATION_ERRORS as exc:
                logger = rclpy.logging.get_logger(os.path.basename(sys.argv[0]) or "node")
                logger.fatal(f"cannot start: {type(exc).__name__}: {exc}")
                raise SystemExit(1) from None
            executor = make_executor()
            executor.add_node(node)
            if spin is None:
                spin_forever(executor)
            else:
                spin(executor, node)
        except RuntimeError:
            if rclpy.ok():
                raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        except KeyboardInterrupt:  # a second Ctrl-C while cleaning up
            pass


def header_stamp_ns(msg: object) -> int:
    """Integer-ns ``header.stamp`` of a stamped message."""
    return time_msg_to_ns(msg.header.stamp)  # type: ignore[attr-defined]


class StampedInput[T]:
    """A subscription whose converted messages land in a :class:`StampBuffer` keyed by stamp.

    ``convert`` turns a message into the typed value (raising ``InvalidInputError`` on bad input);
    rejected messages go to ``on_invalid`` (default: counted only) and are never buffered.
    """

    def __init__(
        self,
        node: Node,
        msg_type: type,
        topic: str,
        qos: QoSProfile,
        convert: Callable[[object], T],
        stamp_of: Callable[[object], int] = header_stamp_ns,
        capacity: int = 64,
        on_invalid: Callable[[object, InvalidInputError], None] | None = None,
    ) -> None:
        """Subscribe ``node`` to ``topic``; see the class docstring for the arguments."""
        self.buffer: StampBuffer[T] = StampBuffer(capacity)
        self.rejected_count = 0
        self._convert = convert
        self._stamp_of = stamp_of
        self._on_invalid = on_invalid
        self.subscription = node.create_subscription(msg_type, topic, self._callback, qos)

    def _callback(self, msg: object) -> None:
        try:
            value = self._convert(msg)
        except InvalidInputError as exc:
            self.rejected_count += 1
            if self._on_invalid is not None:
                self._on_invalid(msg, exc)
            return
        self.buffer.push(self._stamp_of(msg), value)

    def wait_for(self, executor: Executor, stamp_ns: int, timeout_s: float | None) -> T | None:
        """Spin until the input stamped exactly ``stamp_ns`` is buffered; return it or None."""
        spin_until(executor, lambda: stamp_ns in self.buffer, timeout_s)
        return self.buffer.get(stamp_ns)

    def wait_at_or_before(
        self, executor: Executor, stamp_ns: int, timeout_s: float | None
    ) -> tuple[int, T] | None:
        """Spin until some input stamped <= ``stamp_ns`` is buffered; return the newest such."""
        spin_until(
            executor, lambda: self.buffer.latest_at_or_before(stamp_ns) is not None, timeout_s
        )
        return self.buffer.latest_at_or_before(stamp_ns)


class FreshClock:
    """A node's "now" for judging stamps, fresh even when its executor is behind.

    rclpy's clock moves when the executor dispatches a ``/clock`` message; a node whose
    callback ran long (a plan, TVLQR gains) or whose process was descheduled then handles the
    inputs queued meanwhile against the clock of before, and would judge them "from the
    future".  This object has its own ``/clock`` subscription and, when asked, takes the newest
    message already received (the middleware receives while the executor is busy): now is that
    stamp or the node clock, whichever is later.  On the wall clock (no ``use_sim_time``) it is
    the node clock.
    """

    def __init__(self, node: Node) -> None:
        """Subscribe ``node`` to ``/clock`` when it runs on sim time."""
        from rosgraph_msgs.msg import Clock

        from wip_msgs_py import names
        from wip_msgs_py.cdr import header_stamp_ns
        from wip_msgs_py.qos import clock_qos

        self._node = node
        self._stamp_of = header_stamp_ns  # /clock's Time sits where a header's stamp does
        self._newest_ns = 0
        self._sub = None
        if node.get_parameter("use_sim_time").value:
            self._sub = node.create_subscription(
                Clock, names.CLOCK, self._on_clock, clock_qos(), raw=True
            )

    def _on_clock(self, data: bytes) -> None:
        stamp = self._stamp_of(data)
        if stamp is not None and stamp > self._newest_ns:
            self._newest_ns = stamp

    def now_ns(self) -> int:
        """Now [ns]: the newest ``/clock`` received (sim time) or the node clock if later."""
        sub = self._sub
        if sub is not None:
            with sub.handle:
                while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                    self._on_clock(taken[0])
        return max(self._node.get_clock().now().nanoseconds, self._newest_ns)
