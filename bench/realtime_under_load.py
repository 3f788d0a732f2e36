"""Realtime under load: ``bringup --mode realtime`` runs with CPU hogs beside it, counted.

Each run starts ``--hogs`` busy-loop processes (one Python ``while True`` each), then
``--stacks`` bringups at once (each in its own namespace ``/load<k>``: sim, planner, tvlqr,
wbc, recorder), and reads each run's ``summary.json``: falls, the sim's command-watchdog hold
and fallback trips, the real-time factor.  A run passes when every stack reached its duration
with no fall and no watchdog trip.  One line per run, then a JSON object with the counts.

    .venv/bin/python bench/realtime_under_load.py --runs 10 --hogs 2 --duration 60
    .venv/bin/python bench/realtime_under_load.py --runs 1 --hogs 0 --control-period 0.001
    .venv/bin/python bench/realtime_under_load.py --runs 3 --hogs 0 --stacks 2
    .venv/bin/python bench/realtime_under_load.py --runs 10 --hogs 2 --by-hand
    .venv/bin/python bench/realtime_under_load.py --runs 10 --hogs 2 --realtime-priority 0

``--by-hand`` starts the README's by-hand realtime stack instead of bringup: the four nodes one
by one with the README's arguments (each node's file, then ``config/realtime.yaml``:
best-effort stream subscriptions, SCHED_FIFO for sim, wbc and tvlqr), the sim with
``end_time`` set, and the README's ``goal_publisher_node`` goal; each run is judged from the
sim's log (end_time reached, no "robot fell" or divergence, no watchdog hold or fallback line).

Not a test (minutes of wall time with the machine saturated on purpose): the figures go to
``docs/benchmarks.md`` with the command that produced them.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hogs import cpu_hogs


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
        *(
            ("--realtime-priority", str(ns_args.realtime_priority))
            if ns_args.realtime_priority is not None
            else ()
        ),
    ]


def one_run(k: int, args: argparse.Namespace, tmp: Path) -> list[dict]:
    """Run ``args.stacks`` bringups beside ``args.hogs`` hogs; their summaries."""
    dirs = [tmp / f"run{k}_stack{s}" for s in range(args.stacks)]
    with cpu_hogs(args.hogs):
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
    out = []
    for d in dirs:
        f = d / "summary.json"
        out.append(json.loads(f.read_text()) if f.exists() else {"failed": ["no summary"]})
    return out


BY_HAND = {  # the README's "Running nodes by hand" (realtime), as python -m (what ros2 run runs)
    "sim": ["wip_sim_bridge.sim.sim_node", "sim.yaml"],
    "wbc": ["wip_wbc.wbc_node", "wbc.yaml", "-p", "use_sim_time:=true"],
    "tvlqr": ["wip_tvlqr.tvlqr_node", "tvlqr.yaml", "-p", "use_sim_time:=true"],
    "planner": ["wip_planner.planner_node", "planner.yaml", "-p", "use_sim_time:=true"],
}

GOAL = [
    *("wip_sim_bridge.bringup.goal_publisher_node", "--x", "1.0", "--y", "0.5", "--yaw", "0.5"),
    *("--ros-args", "-p", "use_sim_time:=true"),
]


def by_hand_run(k: int, args: argparse.Namespace, tmp: Path) -> dict:
    """The README's by-hand stack beside ``args.hogs`` hogs, judged from the sim's log."""
    from wip_msgs_py.paths import config_path
    from wip_sim_bridge.bringup.children import realtime_parameters

    run_dir = tmp / f"run{k}_by_hand"
    run_dir.mkdir(parents=True)
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    t0 = time.monotonic()
    with cpu_hogs(args.hogs):
        try:
            for role, (module, params, *extra) in BY_HAND.items():
                cmd = [sys.executable, "-m", module, "--ros-args"]
                cmd += ["--params-file", str(config_path(params))]
                cmd += ["--params-file", str(config_path("realtime.yaml")), *extra]
                on_fifo = "realtime_priority" in realtime_parameters(role, "")
                if args.realtime_priority is not None and on_fifo:
                    cmd += ["-p", f"realtime_priority:={args.realtime_priority}"]
                if role == "sim":
                    cmd += ["-p", f"end_time:={args.duration}"]
                for param in args.wbc_param if role == "wbc" else []:
                    cmd += ["-p", param]
                logs[role] = (run_dir / f"{role}.log").open("w")
                procs[role] = subprocess.Popen(
                    cmd, stdout=logs[role], stderr=subprocess.STDOUT, env=_env()
                )
            logs["goal"] = (run_dir / "goal.log").open("w")
            procs["goal"] = subprocess.Popen(
                [sys.executable, "-m", *GOAL],
                stdout=logs["goal"],
                stderr=subprocess.STDOUT,
                env=_env(),
            )
            deadline = t0 + args.duration * 10 + 300
            sim_log = run_dir / "sim.log"
            # "stepping stopped": end_time reached, or the physics diverged
            while "stepping stopped" not in sim_log.read_text() and time.monotonic() < deadline:
                if any(p.poll() is not None for r, p in procs.items() if r != "goal"):
                    break
                time.sleep(1.0)
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in procs.values():
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for f in logs.values():
                f.close()
    text = (run_dir / "sim.log").read_text()
    return {
        "sim_time_s": args.duration if "s reached: stepping stopped" in text else float("nan"),
        "falls": text.count("robot fell") + text.count("physics diverged"),
        "watchdog_hold_trips": text.count("holding it for at most"),
        "watchdog_fallback_trips": text.count("> command_timeout + command_hold"),
        "real_time_factor": None,
        "wall_time_s": time.monotonic() - t0,
        "failed": [
            line.split("]: ", 1)[-1]
            for line in text.splitlines()
            if "robot fell" in line or "command_timeout" in line or "diverged" in line
        ],
    }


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
    parser.add_argument(
        "--by-hand", action="store_true", help="the README's by-hand stack instead of bringup"
    )
    parser.add_argument(
        "--wbc-param",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="with --by-hand: one more parameter for the wbc (repeatable)",
    )
    parser.add_argument(
        "--realtime-priority",
        type=int,
        metavar="N",
        help="SCHED_FIFO priority of sim, wbc and tvlqr (default: config/realtime.yaml's 50; "
        "0 = normal scheduling)",
    )
    args = parser.parse_args()
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.runs):
            summaries = (
                [by_hand_run(k, args, Path(tmp))] if args.by_hand else one_run(k, args, Path(tmp))
            )
            for s, summary in enumerate(summaries):
                ok = passed(summary, args.duration)
                results.append(ok)
                print(
                    f"run {k} stack {s}: {'ok' if ok else 'FAILED'}: sim "
                    f"{summary.get('sim_time_s')} s, falls {summary.get('falls')}, watchdog "
                    f"hold/fallback trips {summary.get('watchdog_hold_trips')}/"
                    f"{summary.get('watchdog_fallback_trips')}, rtf "
                    f"{summary.get('real_time_factor')}, wall {summary.get('wall_time_s')} s, "
                    f"failed {summary.get('failed')}",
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
                "scenario": "README by hand" if args.by_hand else args.scenario,
                "wbc_params": args.wbc_param,
                "realtime_priority": args.realtime_priority,
                "passed": sum(results),
                "of": len(results),
                "cpus": os.cpu_count(),
            }
        )
    )
    return 0 if all(results) else 1


if __name__ == "__main__":
    sys.exit(main())
