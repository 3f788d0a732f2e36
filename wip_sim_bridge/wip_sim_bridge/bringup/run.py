"""One bringup run (ROS): start the children in stages, show progress, stop them all, write and
print the summary; the ``bringup`` entry point (:func:`main`)."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import traceback
from pathlib import Path

from wip_sim_bridge.bringup.children import child_specs, namespace_ros_args
from wip_sim_bridge.bringup.hand_targets import HandErrorMeter, hand_target_message_factory
from wip_sim_bridge.bringup.options import Options, parse_options, resolve
from wip_sim_bridge.bringup.scenario import ScenarioError
from wip_sim_bridge.bringup.summary import (
    Metrics,
    MetricsCollector,
    check_expectations,
    format_summary,
)
from wip_sim_bridge.bringup.supervisor import ChildFailedError, Supervisor


class _Progress:
    """tqdm bar on a terminal, plain lines otherwise, or nothing."""

    def __init__(self, kind: str, total_s: float, label: str) -> None:
        if kind == "auto":
            kind = "bar" if sys.stderr.isatty() else "lines"
        self.kind, self.total, self.label = kind, total_s, label
        self._bar = None
        self._shown = 0.0
        self._next_line = 0.0
        if kind == "bar":
            from tqdm import tqdm

            self._bar = tqdm(
                total=round(total_s, 3),
                unit="sim s",
                desc=label,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.2f}/{total:.2f} sim s "
                "[{elapsed}<{remaining}{postfix}]",
                mininterval=0.25,
            )

    def update(self, t_s: float, postfix: str) -> None:
        t_s = min(t_s, self.total)
        if self._bar is not None:
            if t_s > self._shown:
                self._bar.update(t_s - self._shown)
                self._shown = t_s
                self._bar.set_postfix_str(postfix, refresh=False)
        elif self.kind == "lines" and t_s >= self._next_line:
            print(f"[bringup] {self.label}: t = {t_s:.2f} / {self.total:.2f} s {postfix}")
            self._next_line = t_s + max(self.total / 10.0, 1e-9)
            sys.stdout.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def run(opts: Options) -> tuple[int, Metrics]:
    """Run the stack once; return (exit code, metrics).  Exit codes: 0 ok, 1 an expectation or
    the run failed, 130 interrupted."""
    sc = resolve(opts)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_dir = opts.log_dir or Path("runs") / "bringup" / f"{sc.name}-{stamp}-{os.getpid()}"
    run_dir.mkdir(parents=True, exist_ok=True)
    first, sim_spec = child_specs(opts, sc, run_dir)
    stop = {"signal": 0}

    def on_signal(signum: int, frame: object) -> None:
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # the rclpy side, imported here: ``bringup --help`` starts no ROS
    from wip_sim_bridge.bringup.monitor_node import close_monitor, open_monitor

    monitor = open_monitor(sc, MetricsCollector(sc.duration_s), namespace_ros_args(opts.namespace))
    label = f"{sc.name} [{opts.mode}, {opts.high_level}, {opts.low_level}]"
    if opts.namespace:
        label += f" in {opts.namespace}"
    print(f"[bringup] {label}: {sc.robot}, {sc.duration_s} s, logs in {run_dir}", flush=True)
    code = 0
    error = ""
    progress = None
    exit_codes: dict[str, int | None] = {}
    try:
        with Supervisor(first, log_dir=run_dir) as controllers:
            _print_pids(controllers, run_dir)
            if opts.low_level != "responder":  # (model + initial state: while children start)
                meter = HandErrorMeter(sc)
                target_msg = hand_target_message_factory(sc, meter.initial_poses)
                monitor.set_hand_tools(target_msg if sc.hand_targets else None, meter)
            roles = [s.name for s in first]
            if not monitor.wait_ready(roles, opts, lambda: bool(stop["signal"]), controllers):
                raise ChildFailedError("controllers not ready: " + monitor.last_wait_text)
            hl_log = run_dir / f"{opts.high_level}.log" if opts.high_level != "none" else None
            monitor.deliver_initial_events(lambda: bool(stop["signal"]), controllers, hl_log)
            with Supervisor([sim_spec], log_dir=run_dir) as sim:
                _print_pids(sim, run_dir, {**controllers.processes, **sim.processes})
                progress = _Progress(opts.progress, sc.duration_s, label)
                code, error = monitor.run_until_done(
                    opts, progress, lambda: stop["signal"], (controllers, sim)
                )
                progress.close()
                exit_codes.update(sim.stop())  # the sim first: nothing steps any more
            exit_codes.update(controllers.stop())
    except ChildFailedError as exc:
        code, error = 1, str(exc)
    except Exception as exc:  # a failure of bringup itself: the children stop, the summary says
        traceback.print_exc()
        code, error = 1, f"bringup failed: {type(exc).__name__}: {exc}"
    finally:
        if progress is not None:
            progress.close()
        for s, h in old.items():
            signal.signal(s, h)
        metrics = monitor.collector.m
        close_monitor(monitor)
    if stop["signal"]:
        code, error = 130, f"interrupted by signal {stop['signal']}"
    failed = check_expectations(metrics, sc.expect)
    if error:
        failed = [error, *failed]
    if failed and code == 0:
        code = 1
    if exit_codes:
        print(f"[bringup] children stopped, exit codes {exit_codes}", flush=True)
    print(format_summary(metrics, f"[bringup] summary of {label}:", failed), flush=True)
    summary = {
        "scenario": sc.name,
        "robot": sc.robot,
        "mode": opts.mode,
        "high_level": opts.high_level,
        "low_level": opts.low_level,
        "namespace": opts.namespace,
        "exit_code": code,
        "failed": failed,
        "children_exit_codes": exit_codes,
        **metrics.as_dict(),
    }
    out = opts.summary_json or run_dir / "summary.json"
    out.write_text(json.dumps(summary, indent=2, allow_nan=True))
    return code, metrics


def _print_pids(sup: Supervisor, run_dir: Path, all_procs: dict | None = None) -> None:
    for name, proc in sup.processes.items():
        print(f"[bringup] started {name} (pid {proc.pid})", flush=True)
    procs = all_procs if all_procs is not None else sup.processes
    (run_dir / "children.json").write_text(json.dumps({n: p.pid for n, p in procs.items()}))


def main(args: list[str] | None = None) -> None:
    """``bringup`` entry point; exits with :func:`run`'s code."""
    argv = sys.argv[1:] if args is None else list(args)
    if "--ros-args" in argv:
        argv = argv[: argv.index("--ros-args")]
    opts = parse_options(argv)
    try:
        code, _ = run(opts)
    except ScenarioError as exc:
        print(f"bringup: {exc}", file=sys.stderr)
        code = 2
    sys.exit(code)
