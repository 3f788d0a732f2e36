"""The stack over DDS vs in process: real-time factors of the reach scenario (Krang 3-D).

Keys (sim seconds per wall second; medians of ``REPEATS`` runs, of 5 for the in-process one):

* ``dds_lockstep_rtf``: ``bringup --scenario reach`` (sim, planner, tvlqr, wbc as four processes,
  lockstep, the scenario's 100 Hz control, 3 s) -- wall time from the first step to the last;
* ``dds_lockstep_rtf_1khz``: the same at 1 kHz control (``--control-period 0.001``, 2 s);
* ``dds_sim_responder_periods_per_s``: lockstep control periods per wall second of the sim with
  the PD ``responder_node`` (transport cost alone, no controller);
* ``inprocess_rtf``: the same reach scenario with the cores composed in one process
  (``wip_sim_bridge.experiments.runner``).

``WIP_BENCH_WBC_MODULE`` selects the wbc module the DDS runs use (default ``wip_wbc.wbc_node``).
A run that fails (stalls, a child dies) gives NaN for its key and the reason on stderr.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPEATS = 3
WBC_MODULE = os.environ.get("WIP_BENCH_WBC_MODULE", "wip_wbc.wbc_node")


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


def _inprocess_rtf(duration_s: float) -> float:
    from wip_sim_bridge.bringup.scenario import load_scenario
    from wip_sim_bridge.experiments.config import ExperimentSpec, RunSpec
    from wip_sim_bridge.experiments.runner import Runner

    sc = load_scenario("reach").with_overrides(duration_s=duration_s)
    exp = ExperimentSpec("reach", sc, plan_final_time_s=duration_s, duration_s=duration_s)
    runner = Runner(RunSpec(exp, "tvlqr", "res_clf_qp", simplified_model="file"))
    t0 = time.perf_counter()
    runner.run()
    return duration_s / (time.perf_counter() - t0)


def run() -> dict[str, float]:
    """Measure the keys of the module docstring on this machine."""
    full = ["--scenario", "reach", "--node-module", f"wbc={WBC_MODULE}"]
    out: dict[str, float] = {}
    # first, while no stack's processes are still winding down
    try:
        out["inprocess_rtf"] = statistics.median(_inprocess_rtf(3.0) for _ in range(5))
    except Exception as exc:  # the in-process runner is another package's; report, go on
        print(f"[bench_stack] in-process run failed: {exc!r}", file=sys.stderr)
        out["inprocess_rtf"] = math.nan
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
    return out


if __name__ == "__main__":
    print(json.dumps(run()))
