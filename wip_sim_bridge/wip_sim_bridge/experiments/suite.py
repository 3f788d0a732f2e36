"""The paper's experiments (section IV) with the baselines: ``python -m wip_sim_bridge.experiments``
(``make experiments``).

For every experiment of ``config/experiments.yaml`` and every combination of its high levels
{TVLQR, MPC} and low levels {RES-CLF-QP, weighted QP}, one in-process lockstep run
(:mod:`wip_sim_bridge.experiments.runner`) writes
``<output>/<experiment>/<high>-<low>/metrics.json`` (plus the tick log), then
:mod:`wip_sim_bridge.experiments.report` writes ``<output>/report.md`` and the figures.  The runs
are independent and deterministic; ``--workers`` runs them in parallel processes.  Every run is
made at each control period of ``control_periods_s`` (the paper's 100 Hz and 1 kHz), and the
low levels' largest recovered push is found by bisection at each (``push_recovery``).

Exit status: 0 when every run and bisection produced its figures (whatever they say), 1
otherwise.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import time
import traceback
from dataclasses import replace
from pathlib import Path
from typing import Any

from wip_sim_bridge.experiments.config import ExperimentsConfig, RunSpec, load_experiments_config
from wip_sim_bridge.experiments.runner import execute


def run_specs(
    cfg: ExperimentsConfig,
    only: list[str] | None = None,
    wbc_weights: dict[str, float] | None = None,
) -> list[RunSpec]:
    """The runs of ``cfg`` (optionally only the experiments in ``only``), most ticks first: every
    experiment x high level x low level x control period (``control_periods_s``; the
    scenario's own period gives the plain label); ``wbc_weights``: weighted-QP weight overrides
    for every run (one set for all)."""

    def own_or(period: float | None, exp: Any) -> float | None:
        own = exp.scenario.control_period_s
        return None if period is None or abs(period - own) < 1e-12 else period

    specs = [
        RunSpec(
            experiment=exp,
            high=high,
            low=low,
            physics_dt_s=cfg.physics_dt_s,
            state_source=cfg.state_source,
            fall_pitch_rad=cfg.fall_pitch_rad,
            simplified_model=cfg.simplified_model,
            parameter_files=cfg.parameter_files,
            wbc_weights=dict(wbc_weights or {}),
            control_period_s=own_or(period, exp),
        )
        for name, exp in cfg.experiments.items()
        if not only or name in only
        for high in cfg.high_levels
        for low in cfg.low_levels
        for period in (cfg.control_periods_s or (None,))
    ]
    return sorted(specs, key=lambda s: -_ticks(s))


def _ticks(spec: RunSpec) -> float:
    """Control periods of a run (its cost, roughly)."""
    period = spec.control_period_s or spec.experiment.scenario.control_period_s
    return spec.experiment.duration_s / period


def source_fingerprint() -> dict[str, str]:
    """SHA-1 over the packages' Python sources and the config files (what produced the numbers),
    plus the newest modification time among them."""
    import hashlib

    from wip_msgs_py.paths import config_dirs

    root = Path(__file__).resolve().parents[3]
    files = [(f, f.relative_to(root)) for f in sorted(root.glob("wip_*/wip_*/**/*.py"))]
    for directory in config_dirs():
        found = sorted(directory.rglob("*.yaml")) + sorted(directory.glob("robots/*.urdf"))
        files += [(f, f.relative_to(directory)) for f in found]
    h = hashlib.sha1()
    newest = 0.0
    for f, name in files:
        h.update(str(name).encode())
        h.update(f.read_bytes())
        newest = max(newest, f.stat().st_mtime)
    stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(newest))
    return {"sources_sha1": h.hexdigest(), "files": str(len(files)), "newest_file": stamp}


def kind_weights(base: dict[str, float], by_kind: dict[str, float]) -> dict[str, float]:
    """Weighted-QP weight overrides setting every task of a kind (``balance``, ``position``,
    ``orientation``, ``posture``, ``speed``, ``regularization``): the kind's own key and every
    task-name key of that kind in ``base`` (``left_hand_position``, ...)."""
    out = {}
    for kind, w in by_kind.items():
        out[kind] = float(w)
        for key in base:
            if key.endswith(f"_{kind}"):
                out[key] = float(w)
    return out


def tune_weighted_qp(cfg: ExperimentsConfig, output: Path, workers: int) -> dict[str, Any]:
    """The weighted QP's weights chosen on one experiment (``weighted_qp_tuning`` of the config:
    a grid over weights per task kind, scored by the largest fraction of a success tolerance used
    (reach error, held-hand deviation, orientation deviation) among runs that pass); every
    weighted-QP run then uses the winner unchanged.  Writes
    ``<output>/weighted_qp_tuning.json``."""
    import itertools

    from wip_sim_bridge.experiments.config import ControllerParameters

    tcfg = cfg.weighted_qp_tuning
    if not tcfg:
        return {}
    base = dict(ControllerParameters.load(cfg.parameter_files).wbc.weights)
    grid = {k: list(v) for k, v in tcfg["grid"].items()}
    exp = cfg.experiments[tcfg["experiment"]]
    combos = [dict(zip(grid, vals, strict=True)) for vals in itertools.product(*grid.values())]
    specs = [
        RunSpec(
            experiment=exp,
            high=tcfg.get("high", "tvlqr"),
            low="weighted_qp",
            physics_dt_s=cfg.physics_dt_s,
            state_source=cfg.state_source,
            fall_pitch_rad=cfg.fall_pitch_rad,
            simplified_model=cfg.simplified_model,
            parameter_files=cfg.parameter_files,
            wbc_weights=kind_weights(base, c),
        )
        for c in combos
    ]
    t0 = time.perf_counter()
    jobs = [(sp, "") for sp in specs]
    if workers > 1:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            results = pool.map(_run_one, jobs)
    else:
        results = [_run_one(j) for j in jobs]
    rows: list[dict[str, Any]] = []
    for c, (_e, _l, m, err) in zip(combos, results, strict=True):
        if m is None:
            rows.append({"weights": c, "success": False, "score": None, "error": err[-300:]})
            continue
        thr = exp.success
        score = max(
            m.get("reach_final_error_m", 0.0) / thr.get("reach_tolerance_m", 0.02),
            m["ee_pos_max_dev_m"] / thr.get("ee_pos_max_dev_m", 0.02),
            m["ee_rot_max_dev_rad"] / thr.get("ee_rot_max_dev_rad", 0.05),
        )
        rows.append(
            {
                "weights": c,
                "success": m["success"],
                "score": score,
                "reach_final_error_m": m.get("reach_final_error_m"),
                "ee_pos_max_dev_m": m["ee_pos_max_dev_m"],
                "ee_rot_max_dev_rad": m["ee_rot_max_dev_rad"],
            }
        )
    ok = [r for r in rows if r["success"] and r["score"] is not None]
    best = min(ok, key=lambda r: r["score"]) if ok else None
    out = {
        "experiment": exp.name,
        "high": tcfg.get("high", "tvlqr"),
        "base_weights": base,
        "rows": rows,
        "chosen": best["weights"] if best else None,
        "chosen_overrides": kind_weights(base, best["weights"]) if best else {},
        "wall_s": time.perf_counter() - t0,
    }
    output.mkdir(parents=True, exist_ok=True)
    (output / "weighted_qp_tuning.json").write_text(json.dumps(out, indent=2) + "\n")
    print(
        f"weighted-QP weights tuned on {exp.name}: {out['chosen']} "
        f"({len(rows)} candidates, {out['wall_s']:.1f} s)",
        flush=True,
    )
    return out


def push_recovery(cfg: ExperimentsConfig, output: Path, workers: int) -> dict[str, Any]:
    """The largest 0.2 s forward torso push the low level alone recovers, standing with its
    hands held (:func:`~wip_sim_bridge.experiments.wbc_scenarios.max_survivable_push`, by
    bisection), for every robot of ``push_recovery.robots`` x low level x control period.
    Writes ``<output>/push_recovery.json``."""
    pcfg = cfg.push_recovery
    if not pcfg:
        return {}
    jobs = [
        (robot, low, period, int(pcfg.get("iterations", 7)), float(pcfg.get("seconds", 3.0)))
        for robot in pcfg.get("robots", ())
        for low in cfg.low_levels
        for period in (cfg.control_periods_s or (0.01,))
    ]
    t0 = time.perf_counter()
    if workers > 1 and len(jobs) > 1:
        with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
            rows = pool.map(_push_one, jobs)
    else:
        rows = [_push_one(j) for j in jobs]
    out = {
        "force_duration_s": 0.2,
        "iterations": int(pcfg.get("iterations", 7)),
        "seconds": float(pcfg.get("seconds", 3.0)),
        "rows": rows,
        "wall_s": time.perf_counter() - t0,
    }
    output.mkdir(parents=True, exist_ok=True)
    (output / "push_recovery.json").write_text(json.dumps(out, indent=2) + "\n")
    for r in rows:
        print(
            f"push recovery {r['robot']} {r['low']} at {r['rate_hz']} Hz: "
            + (f"{r['max_push_n']:.0f} N" if not r["error"] else "CRASHED"),
            flush=True,
        )
    return out


def _push_one(job: tuple[str, str, float, int, float]) -> dict[str, Any]:
    from wip_sim_bridge.experiments.config import rate_hz
    from wip_sim_bridge.experiments.wbc_scenarios import max_survivable_push

    robot, low, period, iterations, seconds = job
    row: dict[str, Any] = {
        "robot": robot,
        "low": low,
        "control_period_s": period,
        "rate_hz": rate_hz(period),
        "error": "",
    }
    t0 = time.perf_counter()
    try:
        row["max_push_n"] = max_survivable_push(
            robot, low, iterations=iterations, seconds=seconds, control_period_s=period
        )
    except Exception:  # a crashed bisection is reported, never hidden
        row["max_push_n"] = None
        row["error"] = traceback.format_exc()[-2000:]
    row["wall_s"] = time.perf_counter() - t0
    return row


def _run_one(args: tuple[RunSpec, str]) -> tuple[str, str, dict[str, Any] | None, str]:
    spec, output = args
    try:
        return spec.experiment.name, spec.label, execute(spec, output or None), ""
    except Exception:  # a crashed run is reported, never hidden
        err = traceback.format_exc()
        if output:
            d = Path(output) / spec.experiment.name / spec.label
            d.mkdir(parents=True, exist_ok=True)
            (d / "error.txt").write_text(err)
        return spec.experiment.name, spec.label, None, err


def run_all(
    cfg: ExperimentsConfig,
    output: Path,
    workers: int,
    only: list[str] | None = None,
    render: bool = True,
    tune: bool = True,
    push: bool = True,
) -> dict[str, Any]:
    """Run every spec (``workers`` processes) and (``push``) the push-recovery bisections,
    write the report; returns the summary."""
    output.mkdir(parents=True, exist_ok=True)
    before = source_fingerprint()
    t0 = time.perf_counter()
    tuning = tune_weighted_qp(cfg, output, workers) if tune else {}
    specs = run_specs(cfg, only, tuning.get("chosen_overrides"))
    jobs = [(s, str(output)) for s in specs]
    results = []
    if workers > 1 and len(jobs) > 1:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(workers, len(jobs))) as pool:
            for r in pool.imap_unordered(_run_one, jobs):
                results.append(r)
                _print_result(r)
    else:
        for job in jobs:
            r = _run_one(job)
            results.append(r)
            _print_result(r)
    runs_wall = time.perf_counter() - t0
    pushes = push_recovery(cfg, output, workers) if push else {}
    from wip_sim_bridge.experiments.report import write_report

    after = source_fingerprint()
    provenance = {
        **after,
        "sources_changed_during_runs": before["sources_sha1"] != after["sources_sha1"],
        "runs_finished": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
    }
    (output / "provenance.json").write_text(json.dumps(provenance, indent=2) + "\n")
    t1 = time.perf_counter()
    write_report(output, cfg, render=render)
    summary = {
        "runs": len(results),
        "failed_to_run": [f"{e}/{label}" for e, label, m, _ in results if m is None],
        "succeeded": sorted(f"{e}/{label}" for e, label, m, _ in results if m and m["success"]),
        "runs_wall_s": runs_wall,
        "push_bisections": len(pushes.get("rows", [])),
        "push_failed_to_run": [
            f"{r['robot']}/{r['low']}@{r['rate_hz']}hz"
            for r in pushes.get("rows", [])
            if r["error"]
        ],
        "report_wall_s": time.perf_counter() - t1,
        "workers": workers,
    }
    (output / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _print_result(r: tuple[str, str, dict[str, Any] | None, str]) -> None:
    exp, label, m, err = r
    if m is None:
        print(f"{exp}/{label}: CRASHED\n{err}", flush=True)
        return
    verdict = "PASS" if m["success"] else "FAIL"
    failed = [k for k, v in m["checks"].items() if not v]
    print(
        f"{exp}/{label}: {verdict} (arrival {m['arrival_time_s']:.2f} s, "
        f"EE {m['ee_pos_max_dev_m'] * 100:.2f} cm, wall {m['wall_time_s']:.1f} s)"
        + (f" failed: {', '.join(failed)}" if failed else ""),
        flush=True,
    )


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(
        prog="python -m wip_sim_bridge.experiments", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--config", help="experiments YAML (default config/experiments.yaml)")
    parser.add_argument("--output", help="output directory (default: the config's output_dir)")
    parser.add_argument("--workers", type=int, help="worker processes (default: the config's)")
    parser.add_argument("--only", nargs="*", help="run only these experiments")
    parser.add_argument(
        "--short", action="store_true", help="the short versions (config 'short' section)"
    )
    parser.add_argument(
        "--no-render", action="store_true", help="no MuJoCo offscreen snapshots (kinematic only)"
    )
    parser.add_argument(
        "--no-tune", action="store_true", help="skip the weighted-QP tuning (wbc.yaml's weights)"
    )
    parser.add_argument("--no-push", action="store_true", help="skip the push-recovery bisections")
    parser.add_argument(
        "--control-periods",
        nargs="+",
        type=float,
        help="control periods of every run [s] (default: the config's control_periods_s)",
    )
    args = parser.parse_args(argv)
    cfg = load_experiments_config(args.config)
    if args.short:
        cfg = cfg.shortened()
    if args.control_periods:
        cfg = replace(cfg, control_periods_s=tuple(args.control_periods))
    output = Path(args.output or cfg.output_dir)
    t0 = time.perf_counter()
    summary = run_all(
        cfg,
        output,
        args.workers or cfg.workers,
        args.only,
        render=not args.no_render,
        tune=not args.no_tune,
        push=not args.no_push,
    )
    total = time.perf_counter() - t0
    summary["total_wall_s"] = total
    (output / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(
        f"{summary['runs']} runs, {len(summary['succeeded'])} passed, "
        f"{len(summary['failed_to_run'])} crashed; {total:.1f} s wall; report: "
        f"{output / 'report.md'}",
        flush=True,
    )
    return 1 if summary["failed_to_run"] or summary["push_failed_to_run"] else 0
