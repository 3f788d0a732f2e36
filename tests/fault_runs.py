"""The whole stack over DDS in realtime mode with one node paused (SIGSTOP / SIGCONT) or killed
(SIGKILL): what the robot does, what ``/diagnostics`` says.  The harness of the fault tests in
``tests/test_watchdog.py`` and the measurements of ``docs/faults.md``:

    .venv/bin/python tests/fault_runs.py --fallback balance --pause wbc 1 3 10 --kill wbc 10
    .venv/bin/python tests/fault_runs.py --fallback zero --pause wbc 1 3 10 --kill wbc 10
    .venv/bin/python tests/fault_runs.py --pause tvlqr 1 3

The stack is bringup's for the ``balance`` scenario (sim, planner, tvlqr, wbc with their
config files and bringup's parameters), started as supervised children without bringup's
monitor, so that a killed child does not end the run.  Control at 50 Hz with 0.1 s state
timeouts (``CONTROL``): at 100 Hz the whole stack does not keep real time on a shared
two-core machine, and the sim's watchdog would trip on its own.  The sim's watchdog keeps
its hold of about 0.15 s (0.06 s + 0.1 s).  Nothing here judges: the tests do.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.geometry import quat_wxyz_to_matrix
from wip_msgs_py.qos import qos_for, state_qos
from wip_msgs_py.sync_ros import spin_until
from wip_sim_bridge.bringup import Options, child_specs, resolve
from wip_sim_bridge.bringup.supervisor import Supervisor
from wip_sim_bridge.sim.scene import heading_and_pitch

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

NS = 1_000_000_000
CONTROL = {
    "control_period_s": 0.02,
    "sim": {"command_timeout": 0.06, "command_hold": 0.1, "odom_period": 0.02},
    "wbc": {"stale_timeout_s": 0.1},
}
"""Control period and timeouts of the runs (module docstring)."""


@dataclass
class Status:
    """One DiagnosticStatus as received: sim-time stamp [ns], level, message, values."""

    stamp_ns: int
    level: DiagLevel
    message: str
    values: dict[str, str]


@dataclass
class Episode:
    """What happened from a pause or a kill on: sim times [s], figures, the statuses seen."""

    role: str
    action: str  # "pause" | "kill"
    wall_s: float  # how long the process was paused (or observed after the kill) [wall s]
    start_s: float  # sim time at SIGSTOP / SIGKILL
    end_s: float  # sim time at SIGCONT (pause) or at the end of the observation (kill)
    recovered_s: float | None  # sim time the sim's watchdog was OK again after SIGCONT
    fell_s: float | None  # sim time the fall detection turned ERROR (None: never)
    max_pitch_change_rad: float  # largest |base pitch - pitch at the start| after the start
    position_change_m: float  # |odom position at the end - at the start|
    watchdog: list[tuple[float, str, str]] = field(default_factory=list)  # (t, level, state)
    high_level: list[tuple[float, str, str]] = field(default_factory=list)  # (t, level, message)

    def summary(self) -> str:
        """One line for the measurement tables."""
        fell = "no fall" if self.fell_s is None else f"FELL {self.fell_s - self.start_s:.2f} s in"
        back = ""
        if self.recovered_s is not None:
            back = f", OK again {self.recovered_s - self.end_s:.2f} s after"
        return (
            f"{self.action} {self.role} {self.wall_s:g} s (sim {self.start_s:.2f} to "
            f"{self.end_s:.2f} s): {fell}; max |d pitch| {self.max_pitch_change_rad:.4f} rad, "
            f"moved {self.position_change_m * 1e3:.1f} mm{back}; watchdog "
            f"{_transitions([(lvl, st) for _, lvl, st in self.watchdog])}"
        )


def _transitions(seq: list[tuple[str, str]]) -> str:
    """'OK/ok -> WARN/hold -> ...' without repeats."""
    out: list[tuple[str, str]] = []
    for item in seq:
        if not out or out[-1] != item:
            out.append(item)
    return " -> ".join(f"{lvl}/{st}" for lvl, st in out)


class FaultRun:
    """The stack in realtime mode plus an observer node; ``with FaultRun(...) as run:``.

    Args:
        log_dir: children's logs and parameter files.
        fallback: the sim's ``command_fallback`` ("balance" | "zero").
        sim_params, wbc_params: further parameters (bringup's ``--sim-param``/``--wbc-param``).
        goal_x_m: once the stack runs, a goal this far ahead (``/goal_pose``, odom), and the run
            starts once the robot drives at ``drive_speed_m_s``; None: it balances in place.
        drive_speed_m_s: see ``goal_x_m``.
    """

    def __init__(
        self,
        log_dir: Path,
        fallback: str = "balance",
        sim_params: dict[str, Any] | None = None,
        wbc_params: dict[str, Any] | None = None,
        goal_x_m: float | None = None,
        drive_speed_m_s: float = 0.2,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.goal_x_m, self.drive_speed_m_s = goal_x_m, drive_speed_m_s
        opts = Options(
            scenario="balance",
            mode="realtime",
            duration_s=3600.0,
            control_period_s=CONTROL["control_period_s"],
            log_dir=self.log_dir,
            progress="off",
            sim_params={
                **CONTROL["sim"],
                "command_fallback": fallback,
                "wait_for_nodes": [""],
                **(sim_params or {}),
            },
            wbc_params={**CONTROL["wbc"], **(wbc_params or {})},
        )
        first, sim = child_specs(opts, resolve(opts), self.log_dir)
        self._specs = [*first, sim]
        self.t_ns = -1  # newest /odom stamp: sim time as far as the observer has seen it
        self.odom: list[tuple[int, float, float, float]] = []  # (stamp, x, y, base pitch)
        self.statuses: dict[str, list[Status]] = {}
        self.supervisor: Supervisor | None = None

    # --- observer ---------------------------------------------------------------------------

    def _on_odom(self, msg: Odometry) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        pitch = heading_and_pitch(quat_wxyz_to_matrix([q.w, q.x, q.y, q.z]))[1]
        stamp = cv.time_msg_to_ns(msg.header.stamp)
        self.odom.append((stamp, p.x, p.y, pitch))
        self.t_ns = max(self.t_ns, stamp)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        stamp = cv.time_msg_to_ns(msg.header.stamp)
        for st in msg.status:
            self.statuses.setdefault(st.name, []).append(
                Status(stamp, status_level(st), st.message, status_values(st))
            )

    def spin(self, done: Any, timeout_s: float) -> bool:
        """Spin the observer until ``done()`` or ``timeout_s`` wall seconds."""
        return spin_until(self._ex, done, timeout_s, poll_s=0.01)

    def status(self, name: str) -> list[Status]:
        """Every status named ``name`` received so far."""
        return self.statuses.get(name, [])

    def watchdog_ok_after(self, t_ns: int) -> Status | None:
        """The first OK of the sim's watchdog stamped after ``t_ns``."""
        return next(
            (
                s
                for s in self.status(names.DIAG_SIM_WATCHDOG)
                if s.stamp_ns > t_ns and s.level == DiagLevel.OK
            ),
            None,
        )

    def fell_after(self, t_ns: int) -> Status | None:
        """The first fall-detection ERROR stamped after ``t_ns``."""
        return next(
            (
                s
                for s in self.status(names.DIAG_SIM_FALL)
                if s.stamp_ns > t_ns and s.level == DiagLevel.ERROR
            ),
            None,
        )

    # --- lifecycle --------------------------------------------------------------------------

    def __enter__(self) -> FaultRun:
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx)
        self._node = rclpy.create_node("fault_run_observer", context=self._ctx)
        self._node.create_subscription(Odometry, names.ODOM, self._on_odom, state_qos(1000))
        self._node.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self._on_diag, state_qos(1000)
        )
        self._ex = SingleThreadedExecutor(context=self._ctx)
        self._ex.add_node(self._node)
        self.supervisor = Supervisor(self._specs, log_dir=self.log_dir)
        try:
            self.supervisor.__enter__()
            if not self.spin(lambda: self.t_ns >= 2 * NS, 180.0):
                raise RuntimeError(f"the stack did not run (sim time {self.t_ns * 1e-9:.2f} s)")
            if not self.spin(
                lambda: (
                    bool(wd := self.status(names.DIAG_SIM_WATCHDOG))
                    and wd[-1].level == DiagLevel.OK
                ),
                10.0,
            ):
                raise RuntimeError("the sim's watchdog is not OK: the wbc does not keep up")
            if not self.spin(
                lambda: (
                    bool(hl := self.status(names.DIAG_WBC_HIGH_LEVEL))
                    and hl[-1].level == DiagLevel.OK
                ),
                30.0,
            ):
                raise RuntimeError(
                    "the wbc reports no fresh balance command: the high level is down"
                )
            if self.goal_x_m is not None:
                self._drive()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self.supervisor is not None:
            for proc in self.supervisor.processes.values():
                if proc.poll() is None:
                    os.kill(proc.pid, signal.SIGCONT)  # a paused child must take its SIGINT
            self.exit_codes = self.supervisor.stop()
        self._ex.shutdown()
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._ctx)

    def _drive(self) -> None:
        """Send the goal; wait until the robot drives at ``drive_speed_m_s``."""
        from geometry_msgs.msg import PoseStamped
        from wip_sim_bridge.bringup.monitor_node import goal_msg
        from wip_sim_bridge.bringup.scenario import Goal

        pub = self._node.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
        if not self.spin(lambda: pub.get_subscription_count() > 0, 10.0):
            raise RuntimeError("no planner subscribes /goal_pose")
        pub.publish(goal_msg(Goal(0.0, float(self.goal_x_m), 0.0, 0.0), self.t_ns))

        def driving() -> bool:
            return len(self.odom) > 5 and self.speed_m_s() >= self.drive_speed_m_s

        if not self.spin(driving, 60.0):
            raise RuntimeError(f"the robot does not drive at {self.drive_speed_m_s} m/s")

    def speed_m_s(self) -> float:
        """Odometry speed over the last 0.1 s of sim time."""
        (t0, x0, y0, _), (t1, x1, y1, _) = self.odom[-6], self.odom[-1]
        return math.hypot(x1 - x0, y1 - y0) / max(1e-9, (t1 - t0) / NS)

    def pid(self, role: str) -> int:
        """Process id of child ``role``."""
        assert self.supervisor is not None
        return self.supervisor.processes[role].pid

    # --- faults -----------------------------------------------------------------------------

    def wait_until(self, t_s: float) -> None:
        """Spin until the sim time reaches ``t_s``."""
        if not self.spin(lambda: self.t_ns >= round(t_s * NS), 120.0):
            raise RuntimeError(f"sim time {t_s} s not reached")

    def pause(self, role: str, wall_s: float, recover_timeout_s: float = 20.0) -> Episode:
        """SIGSTOP ``role`` for ``wall_s``, SIGCONT, then wait for the sim's watchdog to be OK
        again (or a fall)."""
        start_ns = self.t_ns
        os.kill(self.pid(role), signal.SIGSTOP)
        try:
            self.spin(lambda: False, wall_s)
        finally:
            os.kill(self.pid(role), signal.SIGCONT)
        end_ns = self.t_ns
        self.spin(
            lambda: (
                self.fell_after(start_ns) is not None
                or (
                    (ok := self.watchdog_ok_after(end_ns)) is not None
                    and self.t_ns >= ok.stamp_ns + NS // 2
                )
            ),
            recover_timeout_s,
        )
        ok = self.watchdog_ok_after(end_ns)
        return self._episode(role, "pause", wall_s, start_ns, end_ns, ok)

    def kill(self, role: str, wall_s: float) -> Episode:
        """SIGKILL ``role``, then observe for ``wall_s``."""
        start_ns = self.t_ns
        os.kill(self.pid(role), signal.SIGKILL)
        self.spin(lambda: False, wall_s)
        return self._episode(role, "kill", wall_s, start_ns, self.t_ns, None)

    def _episode(
        self,
        role: str,
        action: str,
        wall_s: float,
        start_ns: int,
        end_ns: int,
        ok: Status | None,
    ) -> Episode:
        before = [o for o in self.odom if o[0] <= start_ns][-1]
        after = [o for o in self.odom if o[0] > start_ns]
        last = after[-1] if after else before
        fell = self.fell_after(start_ns)
        return Episode(
            role=role,
            action=action,
            wall_s=wall_s,
            start_s=start_ns / NS,
            end_s=end_ns / NS,
            recovered_s=None if ok is None else ok.stamp_ns / NS,
            fell_s=None if fell is None else fell.stamp_ns / NS,
            max_pitch_change_rad=max((abs(o[3] - before[3]) for o in after), default=0.0),
            position_change_m=math.hypot(last[1] - before[1], last[2] - before[2]),
            watchdog=[
                (s.stamp_ns / NS, s.level.name, s.values.get("state", ""))
                for s in self.status(names.DIAG_SIM_WATCHDOG)
                if s.stamp_ns > start_ns
            ],
            high_level=[
                (s.stamp_ns / NS, s.level.name, s.message)
                for s in self.status(names.DIAG_WBC_HIGH_LEVEL)
                if s.stamp_ns > start_ns
            ],
        )


def _high_level_summary(ep: Episode) -> str:
    """'OK -> WARN stale (up to 1.100 s old) -> OK' from an episode's ``wip_wbc: high level``."""
    seq: list[list[str]] = []
    for _, level, message in ep.high_level:
        kind = "stale" if "s old" in message else message.split(" ")[0]
        if not seq or seq[-1][:2] != [level, kind]:
            seq.append([level, kind, message])
        else:
            seq[-1][2] = message
    parts = []
    for level, kind, message in seq:
        if kind == "stale":
            age = message.split("balance command ")[1].split(" s old")[0]
            parts.append(f"{level} stale (up to {age} s old)")
        else:
            parts.append(f"{level} {message}")
    return " -> ".join(parts)


def _push_parameters(at_s: float, force_n: float, duration_s: float) -> dict[str, Any]:
    """The sim's parameters of one forward push on ``base_link``."""
    return {
        "push_start_times": [at_s],
        "push_forces": [force_n, 0.0, 0.0],
        "push_durations": [duration_s],
    }


def main(argv: list[str] | None = None) -> int:
    """Measure: one stack, the pauses in order, then the kill; one line per episode."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fallback", default="balance", choices=("balance", "zero"))
    parser.add_argument("--pause", nargs="+", default=[], metavar=("ROLE", "WALL_S"))
    parser.add_argument("--kill", nargs=2, default=None, metavar=("ROLE", "WALL_S"))
    parser.add_argument("--goal", type=float, default=None, help="drive to x = GOAL m first")
    parser.add_argument(
        "--push",
        nargs=3,
        type=float,
        default=None,
        metavar=("AT_S", "FORCE_N", "DURATION_S"),
        help="push the base forward at sim time AT_S; the first pause starts 0.5 s before it",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the episodes here")
    parser.add_argument("--log-dir", type=Path, default=None, help="keep the children's logs")
    args = parser.parse_args(argv)
    pauses = [(args.pause[0], float(s)) for s in args.pause[1:]] if args.pause else []
    episodes: list[Episode] = []
    with (
        tempfile.TemporaryDirectory() as tmp,
        FaultRun(
            args.log_dir or Path(tmp),
            args.fallback,
            goal_x_m=args.goal,
            sim_params=_push_parameters(*args.push) if args.push else None,
        ) as run,
    ):
        print(f"stack up at sim t = {run.t_ns / NS:.2f} s, fallback {args.fallback}", flush=True)
        if args.push:
            run.wait_until(args.push[0] - 0.5)
        for role, wall_s in pauses:
            speed = run.speed_m_s()
            ep = run.pause(role, wall_s)
            print(f"(speed when paused: {speed:.3f} m/s)")
            episodes.append(ep)
            print(ep.summary(), flush=True)
            if ep.fell_s is not None:
                break
            run.spin(lambda: False, 2.0)
        if args.kill and not any(e.fell_s is not None for e in episodes):
            ep = run.kill(args.kill[0], float(args.kill[1]))
            episodes.append(ep)
            print(ep.summary(), flush=True)
        for ep in episodes:
            if ep.high_level:
                print(f"{ep.action} {ep.role}: wbc high level {_high_level_summary(ep)}")
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(e) for e in episodes], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
