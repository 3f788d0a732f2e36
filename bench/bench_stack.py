"""The stack over DDS vs in process: real-time factors, the transport floor, CPU per period.

Keys (medians of ``REPEATS`` runs, of 5 for the in-process one):

* ``dds_lockstep_rtf``: ``bringup --scenario reach`` (sim, planner, tvlqr, wbc as four processes,
  lockstep, the scenario's 100 Hz control, 3 s) -- sim seconds per wall second from the first
  step to the last;
* ``dds_lockstep_rtf_1khz``: the same at 1 kHz control (``--control-period 0.001``, 2 s);
* ``dds_sim_responder_periods_per_s``: lockstep control periods per wall second of the sim with
  the PD ``responder_node`` (transport cost alone, no controller), the balance scenario's 100 Hz
  control (10 physics steps per period); ``dds_sim_responder_periods_per_s_1khz``: the same at
  1 kHz control (one physics step per period, 1 s);
* ``dds_pingpong_floor_per_s``: the floor of that exchange, a bare two-process rclpy lockstep
  round trip of the same messages (``bench/dds_pingpong.py``: serialized, as the nodes send
  them), round trips per wall second; ``dds_pingpong_objects_per_s``: the same with rclpy
  message objects; ``dds_sim_responder_over_floor`` = responder periods / floor (100 Hz),
  ``dds_sim_responder_1khz_over_floor`` the same at 1 kHz;
* ``<role>_cpu_us_per_period_100hz`` (role: sim, wbc, tvlqr, planner, monitor = bringup's own
  process): CPU time (user + system) of each process of ``bringup --scenario reach --mode
  realtime`` (100 Hz control, 5 s) per control period, from the first step to the end of the
  run (bringup's account, ``summary.json``); ``realtime_stack_cores_100hz``: the whole stack's CPU
  seconds per wall second; ``realtime_rtf_100hz``: the run's real-time factor;
* the same with ``_1khz`` at 1 kHz control (``--control-period 0.001``, 3 s);
* ``inprocess_rtf``: the reach scenario with the cores composed in one process
  (``wip_sim_bridge.experiments.runner``), 100 Hz control, 3 s; ``inprocess_rtf_1khz``: the
  same at 1 kHz control, 2 s.

``goals``: per goal key ``{value, goal, met, factor_to_goal}`` (the factor by which the value
must improve to meet the goal; <= 1 when met): ``dds_sim_responder_over_floor`` >= 0.5,
``dds_lockstep_rtf_1khz`` >= 1, ``realtime_stack_cores_100hz`` <= 0.25, ``inprocess_rtf_1khz``
>= 10.

``WIP_BENCH_WBC_MODULE`` selects the wbc module the DDS runs use (default ``wip_wbc.wbc_node``).
A run that fails (stalls, a child dies) gives NaN for its key and the reason on stderr.
"""

from __future__ import annotations

import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPEATS = 3
WBC_MODULE = os.environ.get("WIP_BENCH_WBC_MODULE", "wip_wbc.wbc_node")
PINGPONG = Path(__file__).resolve().parent / "dds_pingpong.py"
CPU_ROLES = ("sim", "wbc", "tvlqr", "planner", "monitor")
GOALS = {
    "dds_sim_responder_over_floor": (">=", 0.5),
    "dds_lockstep_rtf_1khz": (">=", 1.0),
    "realtime_stack_cores_100hz": ("<=", 0.25),
    "inprocess_rtf_1khz": (">=", 10.0),
}


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    return env


def _bringup(*args: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "wip_sim_bridge.bringup", "--progress", "off"]
        cmd += ["--log-dir", str(run_dir), "--stall-timeout", "20", *args]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)
        summary_file = run_dir / "summary.json"
        if not summary_file.exists():
            print(f"[bench_stack] bringup failed: {proc.stderr[-2000:]}", file=sys.stderr)
            return {"real_time_factor": math.nan, "failed": ["no summary"]}
        return json.loads(summary_file.read_text())


def _rtf(summary: dict, label: str) -> float:
    bad = [f for f in summary.get("failed", []) if "expect" not in f and "error_m" not in f]
    if any("stalled" in f or "exited" in f or "no summary" in f for f in bad):
        print(f"[bench_stack] {label}: {bad}", file=sys.stderr)
        return math.nan
    return float(summary["real_time_factor"])


def _pingpong(transport: str) -> float:
    """Round trips per wall second of ``dds_pingpong.py`` (NaN when it fails)."""
    env = _env()
    pong = subprocess.Popen(
        [sys.executable, str(PINGPONG), "pong", "--transport", transport],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        proc = subprocess.run(
            [sys.executable, str(PINGPONG), "ping", "--transport", transport],
            capture_output=True,
            text=True,
            env=env,
            timeout=120,
        )
        return float(json.loads(proc.stdout.strip().splitlines()[-1])["round_trips_per_s"])
    except (subprocess.TimeoutExpired, json.JSONDecodeError, IndexError, KeyError) as exc:
        print(f"[bench_stack] ping-pong ({transport}) failed: {exc!r}", file=sys.stderr)
        return math.nan
    finally:
        pong.send_signal(signal.SIGINT)
        try:
            pong.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pong.kill()
            pong.wait()


def _realtime_cpu(tag: str, *args: str) -> dict[str, float]:
    """Medians over ``REPEATS`` realtime runs of bringup's CPU account (module docstring)."""
    runs: list[dict[str, float]] = []
    for _ in range(REPEATS):
        summary = _bringup(*args, "--mode", "realtime")
        if math.isnan(_rtf(summary, f"realtime {tag}")):
            continue
        per_period = summary.get("cpu_us_per_period", {})
        row = {f"{r}_cpu_us_per_period_{tag}": per_period.get(r, math.nan) for r in CPU_ROLES}
        row[f"realtime_stack_cores_{tag}"] = summary.get("stack_cores", math.nan)
        row[f"realtime_rtf_{tag}"] = summary["real_time_factor"]
        runs.append(row)
    keys = [f"{r}_cpu_us_per_period_{tag}" for r in CPU_ROLES]
    keys += [f"realtime_stack_cores_{tag}", f"realtime_rtf_{tag}"]
    return {k: statistics.median(r[k] for r in runs) if runs else math.nan for k in keys}


def goals(values: dict[str, float]) -> dict[str, dict[str, Any]]:
    """Each :data:`GOALS` key's value, goal, whether it is met and the factor to the goal."""
    out: dict[str, dict[str, Any]] = {}
    for key, (op, bound) in GOALS.items():
        v = values.get(key, math.nan)
        factor = bound / v if op == ">=" else v / bound
        out[key] = {
            "value": v,
            "goal": f"{op} {bound:g}",
            "met": bool(v >= bound if op == ">=" else v <= bound),
            "factor_to_goal": factor,
        }
    return out


def _inprocess_rtf(duration_s: float, control_period_s: float | None = None) -> float:
    from wip_sim_bridge.bringup.scenario import load_scenario
    from wip_sim_bridge.experiments.config import ExperimentSpec, RunSpec
    from wip_sim_bridge.experiments.runner import Runner

    sc = load_scenario("reach").with_overrides(duration_s=duration_s)
    exp = ExperimentSpec("reach", sc, plan_final_time_s=duration_s, duration_s=duration_s)
    spec = RunSpec(
        exp, "tvlqr", "res_clf_qp", simplified_model="file", control_period_s=control_period_s
    )
    runner = Runner(spec)
    t0 = time.perf_counter()
    runner.run()
    return duration_s / (time.perf_counter() - t0)


def run() -> dict[str, Any]:
    """Measure the keys of the module docstring on this machine."""
    full = ["--scenario", "reach", "--node-module", f"wbc={WBC_MODULE}"]
    out: dict[str, float] = {}
    # first, while no stack's processes are still winding down
    try:
        out["inprocess_rtf"] = statistics.median(_inprocess_rtf(3.0) for _ in range(5))
        out["inprocess_rtf_1khz"] = statistics.median(_inprocess_rtf(2.0, 0.001) for _ in range(3))
    except Exception as exc:  # the in-process runner is another package's; report, go on
        print(f"[bench_stack] in-process run failed: {exc!r}", file=sys.stderr)
        out.setdefault("inprocess_rtf", math.nan)
        out["inprocess_rtf_1khz"] = math.nan
    out["dds_lockstep_rtf"] = statistics.median(
        _rtf(_bringup(*full, "--duration", "3.0"), "100 Hz") for _ in range(REPEATS)
    )
    out["dds_lockstep_rtf_1khz"] = statistics.median(
        _rtf(_bringup(*full, "--duration", "2.0", "--control-period", "0.001"), "1 kHz")
        for _ in range(REPEATS)
    )
    responder = ["--scenario", "balance", "--high-level", "none", "--low-level", "responder"]
    rates = [
        100.0 * _rtf(_bringup(*responder, "--duration", "5.0"), "responder") for _ in range(REPEATS)
    ]
    out["dds_sim_responder_periods_per_s"] = statistics.median(rates)
    at_1khz = [*responder, "--duration", "1.0", "--control-period", "0.001"]
    rates = [1000.0 * _rtf(_bringup(*at_1khz), "responder 1 kHz") for _ in range(REPEATS)]
    out["dds_sim_responder_periods_per_s_1khz"] = statistics.median(rates)
    for transport, key in (
        ("raw", "dds_pingpong_floor_per_s"),
        ("objects", "dds_pingpong_objects_per_s"),
    ):
        out[key] = statistics.median(_pingpong(transport) for _ in range(REPEATS))
    floor = out["dds_pingpong_floor_per_s"]
    out["dds_sim_responder_over_floor"] = out["dds_sim_responder_periods_per_s"] / floor
    out["dds_sim_responder_1khz_over_floor"] = out["dds_sim_responder_periods_per_s_1khz"] / floor
    out.update(_realtime_cpu("100hz", *full, "--duration", "5.0"))
    out.update(_realtime_cpu("1khz", *full, "--duration", "3.0", "--control-period", "0.001"))
    return {**out, "goals": goals(out)}


if __name__ == "__main__":
    print(json.dumps(run()))
