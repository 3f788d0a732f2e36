"""The whole stack over DDS, as users run it (``bringup``: sim, planner, tvlqr and wbc as
processes in lockstep), with a second publisher in the test process (issue 14, items 2 and 3).

Each test runs bringup's ``reach`` scenario while a :class:`Peer` node, spun in a thread of
this process, watches the simulator's state and publishes what a hostile or careless node would:
a wall-clock stamp, effort commands from the future, joint states with other names or a little
ahead of the real ones, messages bringup's monitor must survive, a hand target 5 m away.  Every
run must end (no stall), with ``summary.json``, the robot upright; the rejections are counted
per cause on ``/diagnostics`` (printed: the figures of the report).
"""

from __future__ import annotations

import copy
import json
import math
import os
import subprocess
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Imu, JointState
from wip_msgs_py.diagnostics import status_level, status_values
from wip_msgs_py.paths import config_path
from wip_msgs_py.qos import qos_for, state_qos

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = [pytest.mark.dds, pytest.mark.slow]

BRINGUP = [sys.executable, "-m", "wip_sim_bridge.bringup", "--progress", "lines"]
DURATION_S = 2.0
PERIOD_NS = 10_000_000  # the scenario's control period
FROM_NS = 500_000_000  # the peer acts from this sim time on
WALL_NS = 1_797_530_497_000_000_000
"""A wall-clock stamp (late 2026): what a node without use_sim_time stamps with."""


PEER_NODE = "hostile_peer"

HOSTILE_TOPICS = {
    names.JOINT_STATES: (JointState, None),
    names.IMU: (Imu, None),
    names.EFFORT_COMMAND: (JointState, None),
    names.ODOM: (Odometry, None),
    names.COM_STATE: (JointState, None),
    names.DIAGNOSTICS: (DiagnosticArray, qos_for(names.DIAGNOSTICS)),
    names.GOAL_POSE: (PoseStamped, qos_for(names.GOAL_POSE)),
}
"""What the peer may publish on (its publishers exist before bringup starts: matched before
the simulator's first state)."""


class Peer:
    """A node of this process, spun in a thread while bringup runs: on every state the
    simulator publishes it calls ``act(peer, joint_state)`` once (its own messages, stamped off
    the control grid or with other names, are not states; a state the sim sends again is
    skipped), and it keeps every /diagnostics status it sees."""

    def __init__(self, act: Callable[[Peer, JointState], None]) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(PEER_NODE, context=self.ctx)
        self.act = act
        self.statuses: list[DiagnosticStatus] = []
        self.sent = 0
        self._seen: set[int] = set()
        self._done = threading.Event()
        self.node.create_subscription(
            JointState, names.JOINT_STATES, self._on_state, state_qos(2000)
        )
        # the simulator waits for the peer on its state topics (wait_for_nodes): matched
        # before its first state, whenever discovery takes its time
        for topic, msg_type in ((names.IMU, Imu), (names.ODOM, Odometry)):
            self.node.create_subscription(msg_type, topic, lambda _msg: None, state_qos())
        self.node.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self._on_diag, state_qos(2000)
        )
        self.pubs = {
            topic: self.node.create_publisher(msg_type, topic, qos or state_qos())
            for topic, (msg_type, qos) in HOSTILE_TOPICS.items()
        }
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)

    def publish(self, topic: str, msg: object) -> None:
        self.pubs[topic].publish(msg)
        self.sent += 1

    def _on_state(self, msg: JointState) -> None:
        if _stamp(msg) % PERIOD_NS or (msg.name and msg.name[0].endswith("_other")):
            return  # our own
        if _stamp(msg) in self._seen:
            return  # the sim re-sends a state whose answer is late: act once per state
        self._seen.add(_stamp(msg))
        self.act(self, msg)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.statuses.extend(msg.status)

    def _spin(self) -> None:
        while not self._done.is_set():
            self.ex.spin_once(timeout_sec=0.05)

    def __enter__(self) -> Peer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join(timeout=5.0)
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)

    def last(self, name: str) -> DiagnosticStatus:
        """The last status named ``name`` (AssertionError if none came)."""
        found = [s for s in self.statuses if s.name == name]
        assert found, f"no {name!r} status on /diagnostics"
        return found[-1]

    def rejected(self, name: str) -> dict[str, int]:
        """Per-cause rejection counts in the last status ``name``."""
        values = status_values(self.last(name))
        prefix = "rejected: "
        return {k[len(prefix) :]: int(v) for k, v in values.items() if k.startswith(prefix)}

    def warned(self, name: str, text: str) -> bool:
        """Some status ``name`` was WARN with ``text`` in its message."""
        return any(
            s.name == name and status_level(s) == 1 and text in s.message for s in self.statuses
        )


def _stamp(msg: JointState) -> int:
    return cv.time_msg_to_ns(msg.header.stamp)


def run_stack(run_dir: Path, act: Callable[[Peer, JointState], None], *args: str) -> tuple:
    """bringup on the reach scenario (lockstep) with a :class:`Peer` acting; return
    ``(summary, peer, wbc log)``.  The summary must exist and the run must not stall."""
    with Peer(act) as peer:
        proc = subprocess.run(
            [
                *BRINGUP,
                "--log-dir",
                str(run_dir),
                "--duration",
                str(DURATION_S),
                "--stall-timeout",
                "15",
                "--sim-param",
                f"wait_for_nodes:=[{names.MONITOR_STATE_NODE}, {PEER_NODE}]",
                *(args or ("--scenario", "reach")),
            ],
            capture_output=True,
            text=True,
            timeout=300,
            env=dict(os.environ),
        )
    output = proc.stdout + proc.stderr
    summary_file = run_dir / "summary.json"
    assert summary_file.exists(), output
    summary = json.loads(summary_file.read_text())
    assert not any("stalled" in f or "exited" in f for f in summary["failed"]), output
    assert summary["sim_time_s"] == pytest.approx(DURATION_S), output
    assert summary["falls"] == 0, output
    wbc_log = (run_dir / "wbc.log").read_text()
    return summary, peer, wbc_log


def _report(what: str, summary: dict, peer: Peer) -> None:
    def rejected(name: str) -> dict[str, int] | None:
        return peer.rejected(name) if any(s.name == name for s in peer.statuses) else None

    print(
        f"\n{what}: peer sent {peer.sent}; wbc rejected {rejected(names.DIAG_WBC_INPUT)}; "
        f"sim rejected {rejected(names.DIAG_SIM_EFFORT_INPUT)}; tvlqr rejected "
        f"{rejected(names.DIAG_TVLQR_INPUT)}; planner rejected "
        f"{rejected(names.DIAG_PLANNER_INPUT)}; monitor rejected "
        f"{summary.get('rejected_inputs')}; falls {summary['falls']}, clamps {summary['clamps']}, "
        f"max |pitch| {summary['max_abs_pitch_rad']:.4f} rad, max |theta| "
        f"{summary['max_abs_theta_rad']:.4f} rad, EE error {summary['ee_error_m']:.4g} m"
    )


def _lines(log: str, text: str) -> list[str]:
    return [line for line in log.splitlines() if text in line]


def test_one_wall_clock_joint_state(tmp_path):
    """One /joint_states stamped with the wall clock: the wbc rejects it (one line), its now
    does not move, every later state is answered; without the rule it would judge every later
    real state '1797530497 s old': no more commands, the lockstep run stalls (realtime: a
    fall)."""
    sent: list[int] = []

    def act(peer: Peer, msg: JointState) -> None:
        if not sent and _stamp(msg) >= FROM_NS:
            wall = copy.deepcopy(msg)
            wall.header.stamp = cv.ns_to_time_msg(WALL_NS)
            peer.publish(names.JOINT_STATES, wall)
            sent.append(_stamp(msg))

    summary, peer, wbc_log = run_stack(tmp_path, act)
    _report("wall-clock joint state", summary, peer)
    assert sent and peer.rejected(names.DIAG_WBC_INPUT) == {"joint_states: wrong_clock": 1}
    assert len(_lines(wbc_log, "rejected joint_states: wrong_clock")) == 1
    assert summary["rejected_inputs"] == {"joint_states: wrong_clock": 1}


def test_effort_commands_from_the_future(tmp_path):
    """An effort command 1000 s ahead and one 50 ms ahead (past the sim's newest state), with
    efforts far beyond the limits: both rejected by the sim (future), none applied (0 clamps),
    no real command dropped as stale.  Admitted, the 50 ms one would wait in the sim and be applied
    in place of the wbc's answer; the 1000 s one would be the realtime 'newest command' for ever."""
    sent: list[int] = []

    def act(peer: Peer, msg: JointState) -> None:
        if sent or _stamp(msg) < FROM_NS:
            return
        for ahead in (1000 * 10**9, 5 * PERIOD_NS):
            cmd = cv.effort_command_msg(_stamp(msg) + ahead, msg.name, [5000.0] * len(msg.name))
            peer.publish(names.EFFORT_COMMAND, cmd)
        sent.append(_stamp(msg))

    summary, peer, _ = run_stack(tmp_path, act)
    _report("effort commands from the future", summary, peer)
    stepping = status_values(peer.last(names.DIAG_SIM_STEPPING))
    assert summary["clamps"] == 0 and stepping["stale_commands"] == "0"
    assert peer.rejected(names.DIAG_SIM_EFFORT_INPUT) == {"wbc/effort_command: future": 2}
    assert peer.warned(names.DIAG_SIM_EFFORT_INPUT, "rejected wbc/effort_command: future")


def test_second_joint_state_publisher_with_wrong_names(tmp_path):
    """A second /joint_states publisher with other joint names, stamped like the real state
    and there before it (the next state's stamp) for 1 s: every one rejected before the stamp
    join, no state lost, the input status WARN (rejections, 2 publishers); bringup's monitor
    leaves them out of its metrics and writes its summary."""

    def act(peer: Peer, msg: JointState) -> None:
        t = _stamp(msg)
        if FROM_NS <= t < FROM_NS + 1_000_000_000:
            other = copy.deepcopy(msg)
            other.name = [f"{n}_other" for n in msg.name]
            other.header.stamp = cv.ns_to_time_msg(t + PERIOD_NS)
            peer.publish(names.JOINT_STATES, other)

    summary, peer, wbc_log = run_stack(tmp_path, act)
    _report("second publisher, wrong names", summary, peer)
    assert peer.sent == 100  # 0.5 .. 1.49 s
    assert peer.rejected(names.DIAG_WBC_INPUT) == {"joint_states: unknown_joint": 100}
    assert peer.warned(names.DIAG_WBC_INPUT, "2 publishers on joint_states")
    assert summary["rejected_inputs"] == {"joint_states: unknown_joint": 10}  # 0.1 s samples
    assert 1 <= len(_lines(wbc_log, "rejected joint_states: unknown_joint")) <= 3  # per burst
    assert summary["ee_error_m"] < 0.02


def test_second_publisher_a_little_ahead_locks_nothing_out(tmp_path):
    """Right names and the real values, stamped 35 ms ahead (within the 50 ms tolerance,
    between two states): never joined, and the real states after it are not 'backwards'
    (that would stall the lockstep sim, which waits for the answer to each state); the
    second publisher is reported (WARN)."""

    def act(peer: Peer, msg: JointState) -> None:
        t = _stamp(msg)
        if FROM_NS <= t < FROM_NS + 1_000_000_000:
            ahead = copy.deepcopy(msg)
            ahead.header.stamp = cv.ns_to_time_msg(t + 35_000_000)
            peer.publish(names.JOINT_STATES, ahead)

    summary, peer, _ = run_stack(tmp_path, act)
    _report("second publisher 35 ms ahead", summary, peer)
    inputs = [s.message for s in peer.statuses if s.name == names.DIAG_WBC_INPUT]
    assert peer.sent == 100
    # every real state answered (run_stack: the lockstep run did not stall and reached its
    # end); the only rejections are the peer's own messages that came after a newer real
    # state (how many depends on how far this process lags, i.e. on the machine's load)
    rejected = peer.rejected(names.DIAG_WBC_INPUT)
    assert set(rejected) <= {"joint_states: backwards"}, inputs
    assert sum(rejected.values()) <= peer.sent, inputs
    assert peer.warned(names.DIAG_WBC_INPUT, "2 publishers on joint_states"), inputs
    assert summary["ee_error_m"] < 0.02


def test_a_burst_from_a_second_publisher_never_stalls_the_lockstep_loop(tmp_path):
    """A second /joint_states publisher sends 300 messages (other joint names) at once: the
    wbc's reader keeps the last 10 (keep-last depth), so a real state queued under the burst
    can be pushed out before the wbc takes it.  The lockstep sim re-sends a state that waits
    for its answer (every ``republish_period``, once the wait exceeds ``command_timeout``), so
    the loop goes on to its end instead of waiting for good."""
    bursts: list[int] = []

    def act(peer: Peer, msg: JointState) -> None:
        t = _stamp(msg)
        if t >= FROM_NS and len(bursts) < 3 and t % 100_000_000 == 0:
            bursts.append(t)
            other = copy.deepcopy(msg)
            other.name = [f"{n}_other" for n in msg.name]
            other.header.stamp = cv.ns_to_time_msg(t + PERIOD_NS)
            for _ in range(300):
                peer.publish(names.JOINT_STATES, other)

    summary, peer, _ = run_stack(tmp_path, act)
    _report("burst of a second publisher", summary, peer)
    assert peer.sent == 900
    assert set(peer.rejected(names.DIAG_WBC_INPUT)) <= {"joint_states: unknown_joint"}
    assert summary["ee_error_m"] < 0.02


def test_bringup_monitor_survives_every_hostile_message(tmp_path):
    """Diagnostics with levels and counters the monitor cannot read, wall-clock odometry and
    com states, a non-finite IMU, joint states with other names, a NaN goal: the run ends with
    its summary; the monitor
    leaves them out of its metrics, counted per cause; the stack is unharmed."""
    sent: list[int] = []

    def act(peer: Peer, msg: JointState) -> None:
        t = _stamp(msg)
        if sent or t < FROM_NS or t % 100_000_000 != 0:
            return
        sent.append(t)
        next_meter = t + 100_000_000  # bringup samples its hand errors every 0.1 s
        bad = DiagnosticArray(header=cv.make_header(t))
        for level, name in ((7, "wip_sim: stepping"), (1, "wip_sim: effort clamp")):
            values = [
                KeyValue(key=k, value=v)
                for k, v in (
                    ("clamp_count", "nan"),
                    ("zero_trips", "inf"),
                    ("plans", "-1e400"),
                    ("real_time_factor_total", "x"),
                )
            ]
            bad.status.append(DiagnosticStatus(level=bytes([level]), name=name, values=values))
        bad.status.append(
            DiagnosticStatus(
                level=b"\x00",
                name="wip_wbc: controller",
                values=[KeyValue(key="qp_error_ticks", value="nan")],
            )
        )
        odom = Odometry(header=cv.make_header(WALL_NS, names.ODOM_FRAME))
        odom.pose.pose.orientation.w = 1.0
        com = JointState(header=cv.make_header(WALL_NS), name=list(names.COM_STATE_JOINTS))
        com.position = [0.0] * 5
        com.velocity = [0.0] * 5
        imu = Imu(header=cv.make_header(next_meter, names.BASE_LINK_FRAME))
        imu.orientation.w = math.nan
        other = copy.deepcopy(msg)
        other.name = [f"{n}_other" for n in msg.name]
        other.header.stamp = cv.ns_to_time_msg(next_meter)
        goal = PoseStamped(header=cv.make_header(0, names.ODOM_FRAME))
        goal.pose.position.x = math.nan
        for topic, message in (
            (names.DIAGNOSTICS, bad),
            (names.ODOM, odom),
            (names.COM_STATE, com),
            (names.IMU, imu),
            (names.JOINT_STATES, other),
            (names.GOAL_POSE, goal),
        ):
            peer.publish(topic, message)

    summary, peer, _ = run_stack(tmp_path, act)
    _report("hostile messages for the monitor", summary, peer)
    assert sent and peer.sent == 6
    assert summary["rejected_inputs"] == {
        "odom: wrong_clock": 1,
        "wip/com_state: wrong_clock": 1,
        "imu/data: non_finite": 1,
        "joint_states: unknown_joint": 1,
    }
    assert peer.rejected(names.DIAG_WBC_INPUT) == {
        "imu/data: non_finite": 1,
        "joint_states: unknown_joint": 1,
    }
    assert peer.rejected(names.DIAG_TVLQR_INPUT) == {"wip/com_state: wrong_clock": 1}
    assert summary["plans"] == 0 and summary["ee_error_m"] < 0.02


def test_a_hand_target_5_m_away(tmp_path):
    """The reach scenario with its left-hand target 5 m ahead: limited (0.12 m from the
    nominal position, approached at 0.25 m/s), one WARN line, ``wip_wbc: hand targets`` WARN;
    the robot balances with its torques within their limits (simulator clamp count 0, no QP
    failure, no torque limit active)."""
    scenario = yaml.safe_load(config_path("scenarios", "reach.yaml").read_text())
    scenario.update(
        name="reach_far",
        hand_targets=[{"hand": "left", "time_s": 0.5, "offset_m": [5.0, 0.0, 0.0]}],
        expect={"falls": 0},
    )
    path = tmp_path / "reach_far.yaml"
    path.write_text(yaml.safe_dump(scenario))
    summary, peer, wbc_log = run_stack(
        tmp_path / "run", lambda peer, msg: None, "--scenario", str(path)
    )
    _report("hand target 5 m away", summary, peer)
    lines = _lines(wbc_log, "target limited")
    print("\n".join(lines))
    assert (
        len(lines) == 1 and "[WARN]" in lines[0] and "left_hand target limited: 5.000 m" in lines[0]
    )
    assert summary["clamps"] == 0 and summary["qp_failures"] == 0
    assert summary["max_abs_theta_rad"] < 0.02
    targets = peer.last(names.DIAG_WBC_TARGETS)
    values = status_values(targets)
    assert status_level(targets) == 1 and values["left_hand_limited"] == "true"
    assert float(values["left_hand_requested_offset_m"]) == pytest.approx(5.0, abs=1e-6)
    assert float(values["left_hand_admitted_offset_m"]) == pytest.approx(0.12)
    controller = [s for s in peer.statuses if s.name == "wbc: controller"]
    assert controller and all(not status_values(s)["active_torque_limits"] for s in controller)
    # the hand is where the limited target is: 5 m - 0.12 m from the requested one
    assert summary["ee_error_m"] == pytest.approx(5.0 - 0.12, abs=2e-3)
