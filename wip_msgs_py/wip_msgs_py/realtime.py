"""Realtime scheduling of a node's process: Linux ``SCHED_FIFO`` on every one of its threads.

On a loaded machine the kernel's fair scheduler shares a core between a control node and
whatever else is runnable, and a node that has just woken up can wait tens of milliseconds for
its turn (``docs/benchmarks.md``: beside two CPU hogs on two cores the realtime stack's effort
command went 60-160 ms stale).  A ``SCHED_FIFO`` thread runs as soon as it is runnable and ahead
of every normal thread, which is how robot stacks keep their period (ros2_control's controller
manager sets ``SCHED_FIFO`` on its update thread, priority 50 by default).

:func:`set_fifo_priority` moves *every* thread of the process, not only the caller: a node's
input reaches its callback through the middleware's receive threads, which starve like the
main thread does.  Threads created afterwards inherit the policy of the thread that creates
them.

Before it does, it limits BLAS and OpenMP to one thread (:func:`single_thread_blas`).
OpenBLAS's caller spins until its worker threads finish their share; on SCHED_FIFO a spinning
thread is never preempted by a thread of the same priority, so two nodes that each spin for a
worker on a 2-core machine wait for good.  Measured with the README's by-hand stack (no
``OPENBLAS_NUM_THREADS`` set) beside two CPU hogs: in one run of 20 the wbc and the tvlqr each
took 94 % of a core, both main threads in OpenBLAS's ``exec_blas``, and the sim stopped.

It needs ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO`` of at least the priority (``ulimit -r``;
``/etc/security/limits.conf``: ``@realtime - rtprio 98``); without either it raises
``PermissionError`` and changes nothing.  The kernel's realtime throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 0.95 s of every 1 s by default) keeps a runaway
``SCHED_FIFO`` thread from freezing the machine.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""The environment variables a BLAS or OpenMP library reads for its thread count when it loads."""
REALTIME_PRIORITY_PARAMETER = "realtime_priority"
REALTIME_PRIORITY_DESCRIPTION = (
    "SCHED_FIFO priority of every thread of this node's process (1-99, Linux; needs "
    "CAP_SYS_NICE or an rtprio limit, else a WARN and normal scheduling); 0 = normal scheduling"
)
DEFAULT_REALTIME_PRIORITY = 0
"""The nodes' default: normal scheduling (``config/realtime.yaml`` sets 50)."""


def check_priority(priority: object) -> int:
    """``priority`` if it is an int, 0 (normal scheduling) or a ``SCHED_FIFO`` priority; else
    ``ValueError`` (a parameter's value may be of any type)."""
    top = os.sched_get_priority_max(os.SCHED_FIFO) if hasattr(os, "SCHED_FIFO") else 99
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= top:
        raise ValueError(
            f"{REALTIME_PRIORITY_PARAMETER} must be an integer in [0, {top}], got {priority!r}"
        )
    return priority


def thread_ids() -> list[int]:
    """The kernel ids of this process's threads (``/proc/self/task``)."""
    return sorted(int(tid) for tid in os.listdir("/proc/self/task"))


def single_thread_blas() -> None:
    """One thread for every BLAS and OpenMP library of this process: those loaded already
    (threadpoolctl), and those loaded later (the environment variables they read at load)."""
    for name in BLAS_THREAD_VARIABLES:
        os.environ[name] = "1"
    threadpool_limits(limits=1)


def set_fifo_priority(priority: int) -> int:
    """Put every thread of this process on ``SCHED_FIFO`` at ``priority`` (1-99), BLAS
    limited to one thread first (module docstring).

    Returns the number of threads moved.  ``PermissionError`` without the privilege (module
    docstring; nothing is changed then: the first thread is refused); ``ValueError`` for a
    priority out of range; ``OSError`` on a system without ``SCHED_FIFO``.
    """
    if check_priority(priority) == 0:
        raise ValueError(f"{REALTIME_PRIORITY_PARAMETER} 0 is normal scheduling, not SCHED_FIFO")
    if not hasattr(os, "sched_setscheduler"):
        raise OSError("SCHED_FIFO needs Linux (os.sched_setscheduler)")
    param = os.sched_param(priority)
    os.sched_setscheduler(0, os.SCHED_FIFO, param)  # the caller first: refused, nothing changes
    single_thread_blas()
    moved = 0
    for tid in thread_ids():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
        except ProcessLookupError:  # the thread ended since the listing
            continue
        moved += 1
    return moved
