"""CPU hogs for the load benchmarks: busy-loop processes at normal priority beside what is
measured (``realtime_under_load.py``, ``wakeup_latency.py``, ``bench_wbc.py --hogs``)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager

HOG = "while True:\n    pass\n"
"""One hog: a Python busy loop, one core's worth of runnable work."""


@contextmanager
def cpu_hogs(n: int) -> Iterator[None]:
    """``n`` hog processes for the duration of the ``with`` block, killed at its end."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(n)]
    try:
        yield
    finally:
        for h in hogs:
            h.kill()
            h.wait()
