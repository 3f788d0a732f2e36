"""The process supervisor leaves no orphans: normal exit, SIGINT and SIGKILL of the parent."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from wip_sim_bridge.bringup.supervisor import (
    ChildFailedError,
    ChildSpec,
    Supervisor,
    native_stacks,
    process_cpu_s,
)

# Sleepers here sleep in slices, as the stack's own loops do: a SIGINT that lands after the
# interpreter's last check for signals but before a sleep's system call starts is taken by the C
# handler only, and the sleep it then enters is not cut short. One 30 s sleep held the
# KeyboardInterrupt back for its full length (CI, once: the supervisor process still asleep 15 s
# after SIGINT, no signal pending, its children untouched).
SLEEPER = ChildSpec(
    "sleeper",
    "timeit",
    ("-n", "1", "-r", "1", "-s", "import time", "for _ in range(600): time.sleep(0.05)"),
)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); look at its state.
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] != "Z"


def _wait_dead(pids: list[int], timeout_s: float = 5.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = [p for p in pids if _alive(p)]
        if not alive:
            return []
        time.sleep(0.05)
    return alive


def test_children_stopped_on_normal_exit():
    with Supervisor([SLEEPER, ChildSpec("sleeper2", "timeit", SLEEPER.args)]) as sup:
        pids = [p.pid for p in sup.processes.values()]
        assert all(_alive(p) for p in pids)
        sup.check_alive()
    assert _wait_dead(pids) == []


def test_children_take_sigint_even_when_it_is_ignored_here():
    """A supervisor that inherited SIGINT ignored still stops its children with SIGINT (exit
    code 1 from timeit's KeyboardInterrupt, or -2 before Python's handler is in), not only by
    the SIGTERM after the grace period."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sup = Supervisor([SLEEPER], grace_s=20.0)
        with sup:
            pid = sup.processes["sleeper"].pid
            deadline = time.monotonic() + 10.0  # past exec: SIGINT before it may be lost
            while "\0-m\0timeit\0" not in Path(f"/proc/{pid}/cmdline").read_text():
                assert time.monotonic() < deadline
                time.sleep(0.01)
            with open(f"/proc/{pid}/status") as f:
                ignored = int(next(ln for ln in f if ln.startswith("SigIgn")).split()[1], 16)
            assert not ignored & (1 << (signal.SIGINT - 1))
            t0 = time.monotonic()
        assert sup.processes["sleeper"].returncode in (1, -signal.SIGINT)
        assert time.monotonic() - t0 < 10.0
    finally:
        signal.signal(signal.SIGINT, previous)


def test_early_exit_is_reported():
    with Supervisor([ChildSpec("quick", "timeit", ("-n", "1", "-r", "1", "pass"))]) as sup:
        sup.processes["quick"].wait(timeout=10)
        try:
            sup.check_alive()
        except ChildFailedError as err:
            assert "quick" in str(err)
        else:
            raise AssertionError("an exited child was not reported")


def test_process_cpu_s_is_the_cpu_time_this_process_used():
    """/proc's user + system time agrees with the process's own CPU clock (to two ticks: each
    of the two is counted in whole ticks)."""
    t0 = time.process_time()
    while time.process_time() - t0 < 0.3:
        pass
    own, proc = time.process_time(), process_cpu_s(os.getpid())
    assert own - 0.025 <= proc <= own + 0.005
    assert math.isnan(process_cpu_s(2**22 + 1))  # above the kernel's largest pid: no process


def test_children_cpu_time_counts_their_work_only():
    """A child that burns CPU until its CPU clock reads 0.6 s, then sleeps: its CPU time reaches
    0.6 s (less the ticks /proc truncates) and stays there; NaN once it has exited."""
    burner = ChildSpec(
        "burner",
        "timeit",
        (
            *("-n", "1", "-r", "1", "-s", "import time"),
            *("while time.process_time() < 0.6: pass", "time.sleep(30)"),
        ),
    )
    with Supervisor([burner, SLEEPER]) as sup:
        deadline = time.monotonic() + 30.0
        while (cpu := sup.cpu_s())["burner"] < 0.55:
            assert time.monotonic() < deadline, cpu
            time.sleep(0.05)
        time.sleep(0.5)
        asleep = sup.cpu_s()
        time.sleep(0.3)
        later = sup.cpu_s()
        assert 0.57 <= asleep["burner"] <= 0.63, asleep
        assert later["burner"] == asleep["burner"]  # asleep: no more CPU
        assert 0.0 <= later["sleeper"] < 0.5  # start-up and imports only
        sup.processes["burner"].kill()
        sup.processes["burner"].wait()
        assert math.isnan(sup.cpu_s()["burner"])


# The supervisor as launched from a terminal: SIGINT raises KeyboardInterrupt even where the
# test runs with SIGINT ignored (a shell's background job), which the parent would inherit.
PARENT = textwrap.dedent(
    """
    import signal, sys, time
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from wip_sim_bridge.bringup.supervisor import ChildSpec, Supervisor
    spec = ChildSpec("s", "timeit", ARGS)
    with Supervisor([spec, ChildSpec("t", spec.module, spec.args)]) as sup:
        print(" ".join(str(p.pid) for p in sup.processes.values()), flush=True)
        for _ in range(600):
            time.sleep(0.05)
    """
).replace("ARGS", repr(SLEEPER.args))


def _proc_report(pids: list[int]) -> str:
    """State, signal masks and wait channel of each process (for a failure message)."""
    keys = ("State", "SigPnd", "ShdPnd", "SigBlk", "SigIgn", "SigCgt", "Threads")
    out = []
    for pid in pids:
        try:
            status = Path(f"/proc/{pid}/status").read_text().splitlines()
            cmd = Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")[:80]
            wchan = Path(f"/proc/{pid}/wchan").read_text()
        except OSError:
            out.append(f"{pid}: gone")
            continue
        fields = " ".join(ln.replace("\t", "") for ln in status if ln.startswith(keys))
        out.append(f"{pid} ({cmd}): {fields} wchan {wchan}")
    return "; ".join(out)


def _start_parent() -> tuple[subprocess.Popen[str], list[int]]:
    """The supervisor process and its two children's pids, once both children run Python's
    timeit (past fork and exec)."""
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    pids = [int(p) for p in parent.stdout.readline().split()]
    assert len(pids) == 2 and all(_alive(p) for p in pids)
    deadline = time.monotonic() + 10.0  # before exec a child's command line is the parent's
    while time.monotonic() < deadline and not all(
        "\0-m\0timeit\0" in Path(f"/proc/{p}/cmdline").read_text() for p in pids
    ):
        time.sleep(0.01)
    return parent, pids


def test_sigint_to_parent_stops_children():
    """(Failed in suites run as a shell's background job, where SIGINT is ignored and the
    parent inherited that: the report on timeout showed it; PARENT now installs the handler.)"""
    parent, pids = _start_parent()
    parent.send_signal(signal.SIGINT)
    try:
        parent.wait(timeout=15)
    except subprocess.TimeoutExpired:
        report = _proc_report([parent.pid, *pids])
        parent.kill()
        raise AssertionError(f"supervisor still running 15 s after SIGINT: {report}") from None
    assert _wait_dead(pids) == []


def test_sigkill_of_parent_kills_children():
    parent, pids = _start_parent()
    parent.kill()
    parent.wait(timeout=5)
    assert _wait_dead(pids) == []


def test_native_stacks_show_where_a_child_sleeps():
    """gdb's backtrace of a sleeping child names its thread and the sleep (or says gdb is
    missing)."""
    with Supervisor([SLEEPER]) as sup:
        text = native_stacks(sup.processes["sleeper"].pid)
    if shutil.which("gdb") is None:
        assert "gdb not installed" in text
    else:
        assert "Thread 1" in text and "sleep" in text, text
