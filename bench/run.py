"""Run every benchmark module and print one JSON object as the last line (also runs/bench.json).

Each ``bench/bench_*.py`` exposes ``run() -> dict[str, float]`` returning medians measured on
this machine, and optionally under ``"goals"`` the goals its keys have: ``{key: {"value", "goal",
"met", "factor_to_goal"}}``, gathered into one ``"goals"`` object of the output (and a line per
goal on stderr).  A module that fails is reported under ``"errors"`` instead of aborting the rest.
``WIP_BENCH_ONLY=name1,name2`` restricts the run to some modules (``model_sim``, ``high_level``,
``wbc``, ``roa``, ...).

Single-threaded BLAS (``OPENBLAS_NUM_THREADS=1`` unless set): the benchmarked calls are small
matrices, and on this 2-core machine BLAS threads only compete with each other (the batched
Riccati step measured 3.5 ms single-threaded vs 12-35 ms threaded under load).

``_meta.calibration`` holds a machine-speed reading taken before and after the modules: the
median of 5 timings of a pure-Python loop of 10^6 additions [ms] and of one numpy addition of two
13-vectors [ns].  The machine's speed changes from day to day (the same WBC tick measured
350-400 us on one day and 1000-1800 us on another), so figures from different runs compare only
together with it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import time
import traceback
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before any bench module imports numpy

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _commit() -> str:
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
    except OSError:
        return "unknown"


def calibration() -> dict[str, float]:
    """Machine-speed reading (module docstring): medians of 5 timings."""
    import numpy as np

    def loop_ms() -> float:
        t0 = time.perf_counter()
        total = 0
        for i in range(1_000_000):
            total += i
        return (time.perf_counter() - t0) * 1e3

    a = np.ones(13)

    def numpy_add_ns() -> float:
        t0 = time.perf_counter()
        for _ in range(10_000):
            a + a
        return (time.perf_counter() - t0) / 10_000 * 1e9

    return {
        "python_loop_1e6_ms": round(statistics.median(loop_ms() for _ in range(5)), 1),
        "numpy_add_13_ns": round(statistics.median(numpy_add_ns() for _ in range(5)), 1),
    }


def main() -> int:
    only = {s for s in os.environ.get("WIP_BENCH_ONLY", "").split(",") if s}
    results: dict[str, object] = {}
    goals: dict[str, dict[str, object]] = {}
    errors: dict[str, str] = {}
    timings: dict[str, float] = {}
    calibration_before = calibration()
    for path in sorted(HERE.glob("bench_*.py")):
        name = path.stem.removeprefix("bench_")
        if only and name not in only:
            continue
        start = time.perf_counter()
        try:
            values = _load(path).run()
            goals.update(values.pop("goals", {}))
            results.update(values)
            print(f"[bench] {name}: {json.dumps(values)}", file=sys.stderr, flush=True)
        except Exception:  # one failing module must not hide the others' figures
            errors[name] = traceback.format_exc(limit=3)
            print(f"[bench] {name} FAILED:\n{errors[name]}", file=sys.stderr, flush=True)
        timings[name] = round(time.perf_counter() - start, 2)
    for key, g in goals.items():
        state = "met" if g["met"] else f"NOT met (factor {g['factor_to_goal']:.3g} to go)"
        print(f"[bench] goal {key} {g['goal']}: {g['value']:.4g}, {state}", file=sys.stderr)
    if goals:
        results["goals"] = goals
    results["_meta"] = {
        "commit": _commit(),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "module_wall_s": timings,
        "calibration": {"before": calibration_before, "after": calibration()},
        "errors": errors,
    }
    out = ROOT / "runs" / "bench.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(results, sort_keys=True)
    out.write_text(text + "\n")
    print(text)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
