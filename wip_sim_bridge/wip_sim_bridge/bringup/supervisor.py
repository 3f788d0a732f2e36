"""Start the stack's nodes as child processes and stop every one of them, whatever happens.

ROS-free: used by ``bringup`` and the demo.  Each child gets ``PR_SET_PDEATHSIG = SIGKILL`` so
it dies with the supervisor even if the supervisor itself is killed with SIGKILL; on a normal
exit or SIGINT the supervisor sends SIGINT to every child, waits ``grace_s``, then escalates to
SIGTERM and SIGKILL.  No orphans in any case.

:meth:`Supervisor.cpu_s` reads each running child's CPU time (user + system, all its threads)
from ``/proc/<pid>/stat`` (:func:`process_cpu_s`): ``bringup`` accounts each node's CPU per
control period with it.
"""

from __future__ import annotations

import ctypes
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

_PR_SET_PDEATHSIG = 1
_CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def process_cpu_s(pid: int) -> float:
    """CPU time [s] a process has used so far: user + system of all its threads, from
    ``/proc/<pid>/stat`` (resolution one clock tick, 10 ms); NaN where it cannot be read (the
    process is gone, or no ``/proc``)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except OSError:
        return math.nan
    # after "pid (comm) ": state ppid ... utime (field 14) stime (field 15); comm may hold
    # spaces and parentheses, so count from the last ")"
    fields = text[text.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / _CLOCK_TICKS_PER_S


def native_stacks(pid: int) -> str:
    """Every thread's native backtrace of process ``pid``, by gdb (for a process that hangs in
    C, where Python's faulthandler shows the Python frames only); a line saying so where gdb
    is not installed."""
    if shutil.which("gdb") is None:
        return "(gdb not installed: no native stacks)"
    cmd = ["gdb", "-p", str(pid), "-batch", "-ex", "thread apply all bt 30"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    return out.stdout + out.stderr


def _prepare_child() -> None:
    """Runs in the child between fork and exec: die with the parent, and take SIGINT with its
    default disposition even where the supervisor inherited it ignored (a shell's background
    job, ``nohup ... &``), so that :meth:`Supervisor.stop`'s SIGINT reaches the node."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@dataclass(frozen=True)
class ChildSpec:
    """One node process: a display name and the Python module to run with its arguments."""

    name: str
    module: str
    args: tuple[str, ...] = ()
    env: Mapping[str, str] = field(default_factory=dict)

    def argv(self) -> list[str]:
        """Command line, run with the supervisor's own interpreter."""
        return [sys.executable, "-m", self.module, *self.args]


class ChildFailedError(RuntimeError):
    """A child exited while the stack was supposed to be running."""


class Supervisor:
    """Context manager owning a set of child processes."""

    def __init__(
        self, children: Sequence[ChildSpec], log_dir: Path | None = None, grace_s: float = 5.0
    ) -> None:
        self._specs = list(children)
        self._log_dir = log_dir
        self._grace_s = grace_s
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[IO[bytes]] = []

    def __enter__(self) -> Supervisor:
        try:
            for spec in self._specs:
                self._start(spec)
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def _start(self, spec: ChildSpec) -> None:
        env = {**os.environ, **spec.env}
        out: int | IO[bytes] = subprocess.DEVNULL
        if self._log_dir is not None:
            self._log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self._log_dir / f"{spec.name}.log", "wb")  # noqa: SIM115 (closed in stop)
            self._logs.append(out)
        self.processes[spec.name] = subprocess.Popen(
            spec.argv(),
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            preexec_fn=_prepare_child,
        )

    def check_alive(self) -> None:
        """Raise :class:`ChildFailedError` naming any child that has exited."""
        dead = {n: p.returncode for n, p in self.processes.items() if p.poll() is not None}
        if dead:
            raise ChildFailedError(f"child process(es) exited early: {dead}")

    def cpu_s(self) -> dict[str, float]:
        """CPU time [s] each child has used so far (:func:`process_cpu_s`; NaN once exited)."""
        return {
            n: process_cpu_s(p.pid) if p.poll() is None else math.nan
            for n, p in self.processes.items()
        }

    def stop(self) -> dict[str, int | None]:
        """SIGINT every child, escalate after the grace period; return their exit codes."""
        for proc in self.processes.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for sig in (signal.SIGTERM, signal.SIGKILL):
            deadline = time.monotonic() + self._grace_s
            while time.monotonic() < deadline and any(
                p.poll() is None for p in self.processes.values()
            ):
                time.sleep(0.05)
            for proc in self.processes.values():
                if proc.poll() is None:
                    proc.send_signal(sig)
        for proc in self.processes.values():
            proc.wait()
        for log in self._logs:
            log.close()
        self._logs.clear()
        return {n: p.returncode for n, p in self.processes.items()}
