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

Stopping (:func:`run_node`): SIGINT and SIGTERM only *request* a stop (:func:`stop_requested`);
the spin loops return between callbacks and the node is destroyed and the context shut down
after that, in the main thread.  rclpy's own handlers are not installed: they shut the context
down from a signal-handling thread at once, so a callback running at that moment publishes on
an invalid context ("Failed to publish: publisher's context is invalid"), which the executor
logs as a FATAL exception with a traceback.

Teardown (:func:`tear_down`) is bounded in time: Fast DDS 2.14 (the Jazzy wheels) deletes a
node's participant by waiting, in a loop that spins on the lock a discovery callback needs, for
that callback to end (eProsima/Fast-DDS#6513).  When peers leave at the same moment (every node
stopped at once) a callback can be in flight and the loop can spin for good (figures in
``docs/faults.md``, from ``bench/teardown_race.py``).  The spin holds the GIL, so no Python
thread can act on it: ``faulthandler``'s watchdog (a C thread) ends the process after
:data:`TEARDOWN_TIMEOUT_S` with exit code 1 and every thread's Python stack on stderr.
"""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rclpy.timer import Timer

from wip_msgs_py.conversions import time_msg_to_ns
from wip_msgs_py.node_cli import exit_fatal
from wip_msgs_py.realtime import (
    DEFAULT_REALTIME_PRIORITY,
    REALTIME_PRIORITY_DESCRIPTION,
    REALTIME_PRIORITY_PARAMETER,
    check_priority,
    set_fifo_priority,
)
from wip_msgs_py.stamps import (
    DEFAULT_FUTURE_TOLERANCE_NS,
    TOLERANCE_DESCRIPTION,
    TOLERANCE_PARAMETER,
    StampRules,
)
from wip_msgs_py.sync import StampBuffer
from wip_msgs_py.validation import InvalidInputError

EXECUTOR_ENV = "WIP_ROS_EXECUTOR"
"""Environment variable choosing the executor of every node: ``events`` (default) or ``single``."""
EXECUTORS = ("events", "single")
TEARDOWN_TIMEOUT_S = 8.0
"""Longest :func:`tear_down` may take [s, wall] before the process exits with code 1 (see the
module docstring): a node's teardown takes well under 1 s here, and ``ros2 launch`` sends
SIGKILL 10 s after its SIGINT."""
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


_stop_signal = 0
"""The signal (SIGINT / SIGTERM) that requested a stop of this process's node; 0 while none."""


def stop_requested() -> bool:
    """Whether SIGINT or SIGTERM asked :func:`run_node`'s node to stop."""
    return _stop_signal != 0


def _request_stop(signum: int, frame: FrameType | None) -> None:
    """Signal handler of :func:`run_node`: the first signal requests the stop, a second one
    (the node did not return from a callback) interrupts it."""
    global _stop_signal
    if _stop_signal:
        raise KeyboardInterrupt
    _stop_signal = signum


def _running(executor: Executor) -> bool:
    return rclpy.ok(context=executor.context) and not stop_requested()


def spin_until(
    executor: Executor,
    done: Callable[[], bool],
    timeout_s: float | None,
    poll_s: float = 0.05,
) -> bool:
    """Spin ``executor`` one callback at a time until ``done()`` or ``timeout_s`` (wall) passes.

    Returns ``done()``.  ``timeout_s=None`` waits until ``done()``, rclpy shuts down or a stop
    is requested (:func:`stop_requested`).
    """
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while not done():
        if not _running(executor):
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
    """``spin_once`` until a stop is requested (SIGINT / SIGTERM) or the context shuts down."""
    while _running(executor):
        executor.spin_once(timeout_sec=poll_s)


def tear_down(executor: Executor | None, node: Node | None, context: Context | None = None) -> None:
    """Stop ``executor``, destroy ``node``, shut ``context`` (default: rclpy's) down, in that
    order: the executor lets go of the node's entities first, so the node and its DDS
    participant are destroyed here and not later by the garbage collector.

    Bounded by :data:`TEARDOWN_TIMEOUT_S` (module docstring).  A further signal during it (the
    user's second Ctrl-C, raising KeyboardInterrupt) skips what is left of it.
    """
    stderr = sys.stderr if _stderr_has_fd() else None
    if stderr is not None:
        faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT_S, exit=True, file=stderr)
    try:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    except KeyboardInterrupt:
        pass
    finally:
        if stderr is not None:
            faulthandler.cancel_dump_traceback_later()


def run_node(
    factory: Callable[[], Node],
    args: list[str] | None = None,
    spin: Callable[[Executor, Node], None] | None = None,
) -> None:
    """The ros2-demos ``main`` body of every node: ``rclpy.init``, spin, clean shutdown.

    ``spin(executor, node)`` defaults to :func:`spin_forever`.  SIGINT or SIGTERM requests a
    stop (see the module docstring): the spin returns after the callback in progress, the node
    is destroyed, the context shut down, and the process exits with code 0; a second signal
    interrupts a callback that does not return.  A configuration error while the node is built
    (:data:`CONFIGURATION_ERRORS`: a wrong parameter type or value, an unknown key, a missing
    file) and invalid ROS arguments are logged as one FATAL line and exit with code 1.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _request_stop)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError is a RuntimeError
        exit_fatal(exc)
    node = None
    executor = None
    try:
        try:
            node = factory()
        except CONFIGURATION_ERRORS as exc:
            exit_fatal(exc)
        executor = make_executor()
        executor.add_node(node)
        if spin is None:
            spin_forever(executor)
        else:
            spin(executor, node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        tear_down(executor, node)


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


def declare_stamp_rules(node: Node) -> StampRules:
    """The stamp rules of ``node``'s inputs (:mod:`wip_msgs_py.stamps`): it declares the
    ``stamp_future_tolerance_s`` parameter every node has, and judges on its ``use_sim_time``."""
    tolerance_s = node.declare_parameter(
        TOLERANCE_PARAMETER,
        DEFAULT_FUTURE_TOLERANCE_NS * 1e-9,
        ParameterDescriptor(description=TOLERANCE_DESCRIPTION),
    ).value
    use_sim_time = bool(node.get_parameter("use_sim_time").value)
    return StampRules.for_node(use_sim_time, float(tolerance_s))


def declare_realtime_priority(node: Node) -> int:
    """Declare ``realtime_priority`` on ``node`` (:mod:`wip_msgs_py.realtime`) and apply it:
    see :func:`apply_realtime_priority`."""
    priority = node.declare_parameter(
        REALTIME_PRIORITY_PARAMETER,
        DEFAULT_REALTIME_PRIORITY,
        ParameterDescriptor(description=REALTIME_PRIORITY_DESCRIPTION),
    ).value
    return apply_realtime_priority(node, priority)


def apply_realtime_priority(node: Node, priority: object) -> int:
    """Put ``node``'s process on ``SCHED_FIFO`` at ``priority`` (0: leave it as it is).

    Returns the priority in force: ``priority``, or 0 when the system refuses it (no
    ``CAP_SYS_NICE``, no rtprio limit), which is logged as one WARN and the node runs on at
    normal priority.  A priority out of range raises ``ValueError`` (a configuration error:
    :func:`run_node` logs it as FATAL).
    """
    value = check_priority(priority)
    if value == 0:
        return 0
    try:
        threads = set_fifo_priority(value)
    except OSError as exc:
        node.get_logger().warning(
            f"{REALTIME_PRIORITY_PARAMETER} {value}: SCHED_FIFO refused ({exc}); running at "
            "normal priority (grant CAP_SYS_NICE or an rtprio limit: docs/running.md)"
        )
        return 0
    node.get_logger().info(f"SCHED_FIFO priority {value} on this process's {threads} threads")
    return value


def wall_timer(node: Node, period_s: float, callback: Callable[[], None]) -> Timer:
    """A timer of ``node`` on the steady clock: it fires every ``period_s`` wall seconds
    whatever ``use_sim_time`` says (a node on sim time waits for inputs of a given stamp, and
    reports that it waits, while sim time stands still)."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
