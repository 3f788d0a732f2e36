"""Watchdogs across processes, tripped by pausing a process with SIGSTOP (resumed with SIGCONT).

sim side (realtime mode): the effort commands stop (the low level is paused) -> the sim holds the
last command (WARN) for ``command_hold`` sim seconds once it is older than ``command_timeout``,
then its fallback balances the robot (ERROR); when commands come back the watchdog clears.
The whole stack with wbc_node or tvlqr_node paused or killed (``tests/fault_runs.py``): the
fallback keeps the robot up where zero torque drops it; the wbc reports a stale high level.
"""

from __future__ import annotations

import itertools
import os
import signal
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from fault_runs import FaultRun
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import ReliabilityPolicy
from sensor_msgs.msg import JointState
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.paths import config_path
from wip_msgs_py.qos import qos_for, state_qos
from wip_msgs_py.sync_ros import spin_until
from wip_sim_bridge.bringup.supervisor import ChildSpec, Supervisor

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds

TIMEOUT_S, HOLD_S = 0.05, 0.1
ENV = {"OMP_NUM_THREADS": "1"}


def _sim_spec(*params: str) -> ChildSpec:
    args = ["--ros-args", "--params-file", str(config_path("sim.yaml"))]
    for p in params:
        args += ["-p", p]
    return ChildSpec("sim", "wip_sim_bridge.sim.sim_node", tuple(args), ENV)


class Peer:
    """Test node collecting /diagnostics (watchdog statuses) and /joint_states."""

    def __init__(self) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("watchdog_peer", context=self.ctx)
        self.watchdog: list[tuple[int, DiagLevel, dict]] = []
        self.states: list[JointState] = []
        self.rtf: list[float] = []
        self.node.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self._diag, state_qos(1000)
        )
        self.node.create_subscription(
            JointState, names.JOINT_STATES, self.states.append, state_qos(1000)
        )
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _diag(self, msg: DiagnosticArray) -> None:
        t = cv.time_msg_to_ns(msg.header.stamp)
        for st in msg.status:
            if st.name == names.DIAG_SIM_WATCHDOG:
                self.watchdog.append((t, status_level(st), status_values(st)))
            elif st.name == names.DIAG_SIM_STEPPING:
                self.rtf.append(float(status_values(st)["real_time_factor"]))

    def levels(self) -> list[DiagLevel]:
        return [lvl for _, lvl, _ in self.watchdog]

    def spin(self, done, timeout_s: float) -> bool:
        return spin_until(self.ex, done, timeout_s, poll_s=0.01)

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def test_sim_holds_then_falls_back_on_a_stale_command_and_recovers(tmp_path):
    peer = Peer()
    sim = _sim_spec(
        "mode:=realtime",
        f"command_timeout:={TIMEOUT_S}",
        f"command_hold:={HOLD_S}",
        "robot:=krang",
    )
    responder = ChildSpec(
        "responder", "wip_sim_bridge.sim.responder_node", ("--ros-args", "-p", "kp:=50.0"), ENV
    )
    try:
        with Supervisor([responder, sim], log_dir=tmp_path) as sup:
            # stepping with fresh commands
            assert peer.spin(lambda: len(peer.states) > 50, 60.0), "no realtime stepping"
            assert peer.spin(lambda: DiagLevel.OK in peer.levels(), 10.0)
            assert DiagLevel.ERROR not in peer.levels()
            # realtime: paced by the wall clock, the achieved real-time factor is reported
            assert peer.spin(lambda: len([r for r in peer.rtf if r == r]) >= 3, 10.0)
            rtf = [r for r in peer.rtf if r == r][-1]
            assert 0.5 < rtf < 1.05, rtf
            n_ok = len(peer.watchdog)
            os.kill(sup.processes["responder"].pid, signal.SIGSTOP)
            paused_wall = time.monotonic()
            try:
                assert peer.spin(lambda: DiagLevel.ERROR in peer.levels()[n_ok:], 10.0)
                tripped_wall = time.monotonic() - paused_wall
            finally:
                os.kill(sup.processes["responder"].pid, signal.SIGCONT)
            after = peer.watchdog[n_ok:]
            # first WARN (holding), then ERROR (fallback); the ages say why
            levels = [lvl for _, lvl, _ in after]
            i_warn, i_err = levels.index(DiagLevel.WARN), levels.index(DiagLevel.ERROR)
            assert i_warn < i_err, levels
            t_warn, _, v_warn = after[i_warn]
            t_err, _, v_err = after[i_err]
            assert v_warn["state"] == "hold" and v_err["state"] == "fallback"
            assert v_err["fallback"] == "balance"
            assert TIMEOUT_S < float(v_warn["command_age_s"]) <= TIMEOUT_S + 0.0100001
            assert (
                TIMEOUT_S + HOLD_S < float(v_err["command_age_s"]) <= TIMEOUT_S + HOLD_S + 0.0100001
            )
            assert (t_err - t_warn) == pytest.approx(HOLD_S * 1e9, abs=0.0100001e9)
            assert tripped_wall < 5.0
            # the applied efforts (JointState.effort): held constant, then the fallback's.  The
            # executor may take /diagnostics ahead of queued /joint_states: first receive a
            # state past t_err (in-order on its topic, so every earlier state is in too).
            assert peer.spin(
                lambda: any(cv.time_msg_to_ns(m.header.stamp) > t_err for m in peer.states), 5.0
            )
            by_stamp = {cv.time_msg_to_ns(m.header.stamp): np.array(m.effort) for m in peer.states}
            held = [e for t, e in sorted(by_stamp.items()) if t_warn < t <= t_err - 1]
            assert held and all(np.array_equal(e, held[0]) for e in held)
            assert np.any(held[0] != 0.0)
            fallback = [
                np.array(m.effort) for m in peer.states if cv.time_msg_to_ns(m.header.stamp) > t_err
            ][:5]
            assert fallback and all(np.any(e != held[0]) for e in fallback)
            assert all(np.any(e[:2] != 0.0) for e in fallback)  # balancing on the wheels
            # resumed: fresh commands clear the watchdog
            n_err = len(peer.watchdog)
            assert peer.spin(lambda: DiagLevel.OK in peer.levels()[n_err:], 10.0)
            # the backlog the responder answers first is stale: fallback until a fresh one
            recovery = peer.levels()[n_err:]
            assert DiagLevel.WARN not in recovery[: recovery.index(DiagLevel.OK)], recovery
            codes = sup.stop()
    finally:
        peer.close()
    assert codes == {"responder": 0, "sim": 0}
    log = (tmp_path / "sim.log").read_text()
    assert "holding it for at most" in log and "balancing on the wheels" in log
    assert "watchdog cleared" in log


WBC_MODULE = os.environ.get("WIP_TEST_WBC_MODULE", "wip_wbc.wbc_node")


@pytest.mark.slow
def test_paused_wbc_trips_the_sim_watchdog_and_answers_no_stale_state(tmp_path):
    """Full stack in realtime mode; the wbc process is paused (SIGSTOP/SIGCONT) until the sim
    has fallen back, and 0.15 s of sim time more.

    The wbc takes every queued state before it judges staleness, against the newest one
    received as well as its clock: after SIGCONT its executor dispatches the queued states one
    by one, before the /clock that followed them.

    sim: the commands go stale -> hold (WARN) -> fallback (ERROR) -> OK again.
    wbc: its state subscriptions are best-effort in realtime (a paused reliable reader could
    stall the sim's publish); of the states stamped during the pause, those the transport
    still delivers after SIGCONT are older than ``stale_timeout_s``: it reports them stale
    (ERROR) and answers none of them, then answers the fresh ones again.  50 Hz control and
    0.1 s timeouts, so that a loaded 2-core machine keeps up in realtime.
    """
    import json
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [
            *(sys.executable, "-m", "wip_sim_bridge.bringup", "--progress", "off"),
            *("--scenario", "balance", "--mode", "realtime", "--duration", "6.0"),
            *("--log-dir", str(run_dir), "--node-module", f"wbc={WBC_MODULE}"),
            # 50 Hz and 0.1 s timeouts: a shared 2-core machine keeps up in realtime
            *("--control-period", "0.02", "--wbc-param", "stale_timeout_s:=0.1"),
            *("--sim-param", "command_timeout:=0.1", "--sim-param", "command_hold:=0.1"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=dict(os.environ),
    )
    peer = Peer()
    wbc_status: list[tuple[int, DiagLevel, str]] = []
    efforts: list[tuple[int, float]] = []  # (stamp, wall time received)
    clock = {"t": -1}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.startswith("wbc"):
                wbc_status.append(
                    (cv.time_msg_to_ns(msg.header.stamp), status_level(st), st.message)
                )

    from rosgraph_msgs.msg import Clock as ClockMsg

    peer.node.create_subscription(DiagnosticArray, names.DIAGNOSTICS, on_diag, state_qos(1000))
    peer.node.create_subscription(
        JointState,
        names.EFFORT_COMMAND,
        lambda m: efforts.append((cv.time_msg_to_ns(m.header.stamp), clock["t"])),
        state_qos(1000),
    )
    peer.node.create_subscription(
        ClockMsg,
        names.CLOCK,
        lambda m: clock.update(t=cv.time_msg_to_ns(m.clock)),
        qos_for(names.CLOCK),
    )
    try:
        assert peer.spin(lambda: clock["t"] >= 1_000_000_000, 90.0), "stack not running"
        # keeping up: the sim's watchdog reports OK (last status), the wbc has been answering
        assert peer.spin(lambda: peer.levels()[-1:] == [DiagLevel.OK], 10.0), peer.levels()
        n_sim, n_wbc, n_eff = len(peer.watchdog), len(wbc_status), len(efforts)
        # realtime: bringup made the wbc's state subscriptions best-effort (a paused reliable
        # reader would stall the sim's publish: wip_msgs_py.qos.stream_overriding_options)
        for topic in (names.JOINT_STATES, names.IMU):
            (wbc_sub,) = [
                i
                for i in peer.node.get_subscriptions_info_by_topic("/" + topic)
                if i.node_name == names.WBC_NODE
            ]
            assert wbc_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, topic
        wbc_pid = json.loads((run_dir / "children.json").read_text())["wbc"]
        os.kill(wbc_pid, signal.SIGSTOP)
        paused_at = clock["t"]
        try:
            # paused until the sim has fallen back (ERROR, command_timeout + command_hold after
            # the last answer it got) and 0.15 s of sim time after the fallback's own stamp:
            # this peer's clock only trails the sim's (by up to 0.2 s in CI), so the pause then
            # spans at least 0.35 s after the wbc's last answer, whatever that lag
            assert peer.spin(lambda: DiagLevel.ERROR in peer.levels()[n_sim:], 5.0), "no fallback"
            fallback_ns = next(t for t, lvl, _ in peer.watchdog[n_sim:] if lvl == DiagLevel.ERROR)
            assert peer.spin(lambda: clock["t"] >= fallback_ns + 150_000_000, 5.0)
        finally:
            os.kill(wbc_pid, signal.SIGCONT)
        resumed_at = clock["t"]
        assert resumed_at - paused_at >= 300_000_000, "sim did not keep stepping"
        assert peer.spin(lambda: DiagLevel.OK in peer.levels()[n_sim + 2 :], 10.0)
        sim_levels = peer.levels()[n_sim:]
        assert DiagLevel.WARN in sim_levels and DiagLevel.ERROR in sim_levels, sim_levels
        assert sim_levels.index(DiagLevel.WARN) < sim_levels.index(DiagLevel.ERROR)
        # wbc: none of the states stamped during the pause answered.  Its subscriptions are
        # best-effort here, so the transport may drop them while it is stopped; those that do
        # reach it are older than stale_timeout_s, and it reports them stale (ERROR) instead
        # of answering them (tests/test_wbc_node.py judges that part with reliable delivery)
        stale_texts = [t for _, lvl, t in wbc_status[n_wbc:] if lvl == DiagLevel.ERROR]
        assert all("stale" in t for t in stale_texts), stale_texts
        assert peer.spin(lambda: any(s > resumed_at for s, _ in efforts[n_eff:]), 5.0)
        # The states stamped while it was paused reached it only after SIGCONT; those older
        # than stale_timeout_s (0.1 s) may not be answered.  Where the wbc stopped is judged
        # from the answers themselves, not from this peer's clock at SIGSTOP (which lagged the
        # sim by up to 0.16 s in a CI run): the answered stamps must show one gap of at least
        # 0.35 - 0.1 s - one period.  Answering every state leaves gaps of one period (0.02 s).
        answered = sorted({s for s, _ in efforts})
        gaps = [(b - a, a, b) for a, b in itertools.pairwise(answered)]
        gap, last_before, first_after = max(gaps)
        print(
            f"paused {paused_at * 1e-9:.2f} .. {resumed_at * 1e-9:.2f} s (peer's clock); "
            f"answers stop at {last_before * 1e-9:.2f}, resume at {first_after * 1e-9:.2f} s; "
            f"wbc stale reports: {len(stale_texts)}"
        )
        assert gap >= 230_000_000, f"largest gap in answered states {gap * 1e-9:.3f} s"
        assert paused_at - 500_000_000 < last_before and first_after <= resumed_at + 200_000_000
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        peer.close()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert all(c == 0 for c in summary["children_exit_codes"].values()), summary


def _sequence(episode_statuses: list[tuple[float, str, str]]) -> list[tuple[str, str]]:
    """(level, state) of an episode's watchdog statuses, repeats dropped."""
    out: list[tuple[str, str]] = []
    for _, level, state in episode_statuses:
        if not out or out[-1] != (level, state):
            out.append((level, state))
    return out


PUSH_AT_S = 4.0
"""A 100 N, 0.2 s forward push on the base at this sim time lands in the first pause."""


@pytest.mark.slow
def test_paused_and_killed_wbc_the_fallback_keeps_the_robot_up(tmp_path):
    """Realtime stack (tests/fault_runs.py: bringup's balance scenario at 50 Hz): wbc_node
    paused 3 s (a 100 N push lands meanwhile), paused 1 s, then killed.  Each time the sim's
    watchdog goes OK -> WARN (hold) -> ERROR (fallback) and, after SIGCONT, OK again; the robot
    never falls and stands 10 s (wall) after the kill.  With zero torque it falls within a
    second (next test)."""
    push = {"push_start_times": [PUSH_AT_S], "push_forces": [100.0, 0.0, 0.0]}
    with FaultRun(tmp_path, "balance", sim_params={**push, "push_durations": [0.2]}) as run:
        run.wait_until(PUSH_AT_S - 0.5)
        for wall_s in (3.0, 1.0):
            ep = run.pause("wbc", wall_s)
            print(ep.summary())
            assert ep.fell_s is None, ep.summary()
            assert ep.end_s - ep.start_s >= 0.5 * wall_s, "the sim did not keep stepping"
            assert ep.recovered_s is not None, ep.summary()
            seq = _sequence(ep.watchdog)
            i_hold = seq.index(("WARN", "hold"))
            i_fallback = seq.index(("ERROR", "fallback"), i_hold)
            assert ("OK", "ok") in seq[i_fallback:], seq
            assert ep.max_pitch_change_rad < 0.2, ep.summary()
            run.spin(lambda: False, 2.0)
        ep = run.kill("wbc", 10.0)
        print(ep.summary())
        assert ep.fell_s is None, ep.summary()
        assert ep.end_s - ep.start_s >= 5.0, "the sim did not keep stepping"
        assert _sequence(ep.watchdog)[-1] == ("ERROR", "fallback")
        assert ep.max_pitch_change_rad < 0.2 and ep.position_change_m < 0.1, ep.summary()
        assert run.status(names.DIAG_SIM_FALL)[-1].level == DiagLevel.OK


@pytest.mark.slow
def test_paused_wbc_with_zero_torque_falls_within_a_second(tmp_path):
    """``command_fallback: zero`` (the policy the fallback replaces): the same 1 s pause of
    wbc_node topples the standing robot."""
    with FaultRun(tmp_path, "zero") as run:
        ep = run.pause("wbc", 1.0)
    print(ep.summary())
    assert ep.fell_s is not None and ep.fell_s - ep.start_s < 1.0, ep.summary()


@pytest.mark.slow
def test_paused_tvlqr_is_reported_stale_by_the_wbc_and_recovers(tmp_path):
    """tvlqr_node paused 1 s: the wbc notices the balance commands age past balance_timeout_s
    (0.3 s), reports WARN (wip_wbc: high level) with the age, holds theta = 0 meanwhile; after
    SIGCONT the high level answers again and the status is OK; the robot stays up."""
    with FaultRun(tmp_path) as run:
        ep = run.pause("tvlqr", 1.0)
        assert run.spin(
            lambda: (
                (s := run.status(names.DIAG_WBC_HIGH_LEVEL))
                and s[-1].level == DiagLevel.OK
                and s[-1].stamp_ns > ep.end_s * 1e9
            ),
            10.0,
        )
    print(ep.summary())
    assert ep.fell_s is None, ep.summary()
    stale = [(t, msg) for t, level, msg in ep.high_level if level == "WARN"]
    assert stale, ep.high_level
    age = float(stale[-1][1].split("balance command ")[1].split(" s old")[0])
    assert 0.3 < age <= ep.end_s - ep.start_s + 0.3, stale
    assert "holding theta = 0" in stale[0][1]
