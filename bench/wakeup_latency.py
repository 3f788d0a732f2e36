"""Wake-up lateness of a 100 Hz periodic thread beside CPU hogs, at normal priority and on
SCHED_FIFO: the scheduler's share of a realtime node's latency, with no ROS in the way.

A child process sleeps until each 10 ms deadline (``time.sleep`` of what is left), records how
late it woke, and does ~0.5 ms of numpy work per period (a node's tick); ``--hogs`` busy-loop
processes run beside it at normal priority.  The same child runs once as a normal thread and
once on SCHED_FIFO at ``--priority`` (``wip_msgs_py.realtime.set_fifo_priority``, as the nodes
of ``config/realtime.yaml`` do).  One JSON line per policy: lateness percentiles [ms], the
largest, and how many periods woke more than 20 ms late (two control periods).

    .venv/bin/python bench/wakeup_latency.py --hogs 2 --seconds 30

Not a test (it saturates the machine on purpose); figures in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap

from hogs import cpu_hogs

PERIOD_S = 0.01
CHILD = textwrap.dedent(
    """
    import json, sys, time
    import numpy as np
    from wip_msgs_py import realtime

    seconds, priority = float(sys.argv[1]), int(sys.argv[2])
    if priority:
        realtime.set_fifo_priority(priority)
    period = {period}
    work = np.random.default_rng(0).random((60, 60))
    late = []
    deadline = time.monotonic() + period
    end = deadline + seconds
    while deadline < end:
        left = deadline - time.monotonic()
        if left > 0:
            time.sleep(left)
        late.append(time.monotonic() - deadline)
        for _ in range(20):
            work @ work
        deadline += period
    ms = np.array(late) * 1e3
    print(json.dumps({{
        "policy": "SCHED_FIFO %d" % priority if priority else "normal",
        "periods": int(ms.size),
        "p50_ms": round(float(np.percentile(ms, 50)), 3),
        "p99_ms": round(float(np.percentile(ms, 99)), 3),
        "p999_ms": round(float(np.percentile(ms, 99.9)), 3),
        "max_ms": round(float(ms.max()), 2),
        "over_20ms": int((ms > 20.0).sum()),
    }}))
    """
).format(period=PERIOD_S)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hogs", type=int, default=2, help="busy-loop processes beside it")
    parser.add_argument("--seconds", type=float, default=30.0, help="per policy [s]")
    parser.add_argument("--priority", type=int, default=50, help="the SCHED_FIFO priority")
    args = parser.parse_args()
    env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with cpu_hogs(args.hogs):
        for priority in (0, args.priority):
            out = subprocess.run(
                [sys.executable, "-c", CHILD, str(args.seconds), str(priority)],
                capture_output=True,
                text=True,
                env={**os.environ, **env},
                check=False,
            )
            if out.returncode != 0:
                print(out.stderr.strip().splitlines()[-1], file=sys.stderr)
                return 1
            print(json.dumps({"hogs": args.hogs, **json.loads(out.stdout)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
