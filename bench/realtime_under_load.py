"""Realtime under load: ``bringup --mode realtime`` runs with CPU hogs beside it, counted.

Each run starts ``--hogs`` busy-loop processes (one Python ``while True`` each), then
``--stacks`` bringups at once (each in its own namespace ``/load<k>``: sim, planner, tvlqr,
wbc, recorder), and reads each run's ``summary.json``: falls, the sim's command-watchdog hold
and fallback trips, the real-time factor.  A run passes when every stack reached its duration
with no fall and no watchdog trip.  One line per run, then a JSON object with the counts.

    .venv/bin/python bench/realtime_under_load.py --runs 10 --hogs 2 --duration 60
    .venv/bin/python bench/realtime_under_load.py --runs 1 --hogs 0 --control-period 0.001
    .venv/bin/python bench/realtime_under_load.py --runs 3 --hogs 0 --stacks 2

Not a test (minutes of wall time with the machine saturated on purpose): the figures go to
``docs/benchmarks.md`` with the command that produced them.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

HOG = "while True:\n    pass\n"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    return env


def _bringup(run_dir: Path, ns: str, ns_args: argparse.Namespace) -> list[str]:
    return [
        *(sys.executable, "-m", "wip_sim_bridge.bringup", "--mode", "realtime"),
        *("--scenario", ns_args.scenario, "--duration", str(ns_args.duration)),
        *("--control-period", str(ns_args.control_period), "--progress", "off"),
        *("--namespace", ns, "--log-dir", str(run_dir)),
    ]


def one_run(k: int, args: argparse.Namespace, tmp: Path) -> list[dict]:
    """Run ``args.stacks`` bringups beside ``args.hogs`` hogs; their summaries."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(args.hogs)]
    dirs = [tmp / f"run{k}_stack{s}" for s in range(args.stacks)]
    try:
        procs = [
            subprocess.Popen(
                _bringup(d, f"/load{s}", args),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=_env(),
            )
            for s, d in enumerate(dirs)
        ]
        for p in procs:
            p.wait(timeout=args.duration * 10 + 300)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    out = []
    for d in dirs:
        f = d / "summary.json"
        out.append(json.loads(f.read_text()) if f.exists() else {"failed": ["no summary"]})
    return out


def passed(s: dict, duration_s: float) -> bool:
    """Reached its duration, no fall, no watchdog trip."""
    return (
        abs(float(s.get("sim_time_s", 0.0)) - duration_s) < 1e-6
        and s.get("falls") == 0
        and s.get("watchdog_hold_trips") == 0
        and s.get("watchdog_fallback_trips") == 0
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--hogs", type=int, default=2, help="busy-loop processes beside the stack")
    parser.add_argument(
        "--stacks", type=int, default=1, help="bringups at once, one namespace each"
    )
    parser.add_argument("--duration", type=float, default=60.0, help="sim seconds per run")
    parser.add_argument("--control-period", type=float, default=0.01, help="[s]: 0.01 = 100 Hz")
    parser.add_argument("--scenario", default="drive")
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.runs):
            for s, summary in enumerate(one_run(k, args, Path(tmp))):
                ok = passed(summary, args.duration)
                results.append(ok)
                print(
                    f"run {k} stack {s}: {'ok' if ok else 'FAILED'}: sim "
                    f"{summary.get('sim_time_s')} s, falls {summary.get('falls')}, watchdog "
                    f"hold/fallback trips {summary.get('watchdog_hold_trips')}/"
                    f"{summary.get('watchdog_fallback_trips')}, rtf "
                    f"{summary.get('real_time_factor')}, failed {summary.get('failed')}",
                    flush=True,
                )
    print(
        json.dumps(
            {
                "runs": args.runs,
                "stacks": args.stacks,
                "hogs": args.hogs,
                "duration_s": args.duration,
                "control_period_s": args.control_period,
                "scenario": args.scenario,
                "passed": sum(results),
                "of": len(results),
                "cpus": os.cpu_count(),
            }
        )
    )
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
