"""sim_node over loopback DDS with a stand-in simulator: lockstep, bad input, latching, faults.

The stand-in (``fake_simulator.FakeSimulator``) implements the ``Simulator`` API with a trivial
double integrator, so these tests pin the node's stepping and fault logic, independent of MuJoCo.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from fake_simulator import JOINTS, PERIOD_NS, SUBSTEPS, FakeSimulator
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import String
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.qos import clock_qos, latched_qos, state_qos
from wip_msgs_py.sync_ros import spin_until
from wip_sim_bridge.sim.sim_node import SimNode

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds


class Harness:
    """A sim node and a test node on one executor, in a private rclpy context."""

    def __init__(self, **params: object) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.fake = FakeSimulator()
        overrides = [Parameter(k, value=v) for k, v in {"republish_period": 0.1, **params}.items()]
        self.sim = SimNode(self.fake, context=self.ctx, parameter_overrides=overrides)
        self.node = rclpy.create_node("sim_test_peer", context=self.ctx)
        self.states: list[JointState] = []
        self.imu: list[Imu] = []
        self.diags: list[DiagnosticArray] = []
        self.answer = False
        self.answer_effort = np.array([1.0, -1.0, 0.5])
        self.node.create_subscription(JointState, names.JOINT_STATES, self._on_state, state_qos())
        self.node.create_subscription(Imu, names.IMU, self.imu.append, state_qos())
        self.node.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self.diags.append, state_qos()
        )
        self.cmd_pub = self.node.create_publisher(JointState, names.EFFORT_COMMAND, state_qos())
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.sim)
        self.ex.add_node(self.node)
        assert self.spin(lambda: self.cmd_pub.get_subscription_count() > 0 and self.states)

    def _on_state(self, msg: JointState) -> None:
        self.states.append(msg)
        if self.answer:
            self.send(cv.time_msg_to_ns(msg.header.stamp), self.answer_effort)

    def send(self, stamp_ns: int, effort, joint_names=JOINTS) -> None:
        msg = JointState()
        msg.header = cv.make_header(stamp_ns)
        msg.name = list(joint_names)
        msg.effort = [float(e) for e in effort]
        self.cmd_pub.publish(msg)

    def spin(self, done, timeout_s: float = 10.0) -> bool:
        return spin_until(self.ex, done, timeout_s, poll_s=0.01)

    def stamps(self) -> list[int]:
        return [cv.time_msg_to_ns(m.header.stamp) for m in self.states]

    def latest_status(self, name: str):
        for arr in reversed(self.diags):
            for st in arr.status:
                if st.name == name:
                    return st
        return None

    def close(self) -> None:
        self.ex.shutdown()
        self.sim.destroy_node()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def harness():
    made: list[Harness] = []

    def make(**params):
        h = Harness(**params)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def test_lockstep_one_control_period_per_command(harness):
    h = harness()
    assert h.stamps()[0] == 0 and h.sim.step_count == 0
    h.answer = True
    h.send(0, h.answer_effort)
    assert h.spin(lambda: h.sim.step_count >= 30)
    h.answer = False
    assert h.spin(lambda: max(h.stamps()) >= h.sim.sim_time_ns, 5.0)
    n = h.sim.step_count
    time.sleep(0.05)
    h.spin(lambda: False, 0.3)  # no command answers the last state: nothing moves
    assert h.sim.step_count == n
    distinct = sorted(set(h.stamps()))
    assert distinct == [k * PERIOD_NS for k in range(n + 1)]
    assert h.fake.step_calls == [SUBSTEPS] * n
    assert len(h.fake.applied) == n
    assert h.fake.time_s == pytest.approx(n * 0.01, abs=1e-12)
    assert h.sim.sim_time_ns == n * PERIOD_NS
    # every output of one step carries the same sim time
    imu_stamps = {cv.time_msg_to_ns(m.header.stamp) for m in h.imu}
    assert imu_stamps == set(distinct)
    assert all(m.header.frame_id == names.BASE_LINK_FRAME for m in h.imu)
    # a second answer to the last state stepped is a duplicate: ignored, counted apart
    h.send((n - 1) * PERIOD_NS, h.answer_effort)
    assert h.spin(lambda: h.sim.duplicate_count == 1, 5.0)
    # a command for an older stamp goes backwards: rejected, counted per cause
    h.send(0, h.answer_effort)
    counts = h.sim.inputs.rejections.counts
    assert h.spin(lambda: counts.get("wbc/effort_command: backwards") == 1, 5.0)
    assert h.sim.step_count == n and h.sim.stale_count == 0


def test_clock_and_odom_throttled_to_their_periods(harness):
    """At a 2 ms control period with clock_period = odom_period = 10 ms, /joint_states and
    /imu/data go out every step, /clock and /odom only with the states at multiples of 10 ms."""
    h = harness(control_period=0.002, clock_period=0.01, odom_period=0.01)
    clocks: list[int] = []
    odoms: list[int] = []
    h.node.create_subscription(
        Clock, names.CLOCK, lambda m: clocks.append(cv.time_msg_to_ns(m.clock)), clock_qos()
    )
    h.node.create_subscription(
        Odometry,
        names.ODOM,
        lambda m: odoms.append(cv.time_msg_to_ns(m.header.stamp)),
        state_qos(),
    )
    time.sleep(0.2)  # let the new subscriptions match
    h.answer = True
    h.send(0, h.answer_effort)
    assert h.spin(lambda: h.sim.step_count >= 25)
    h.answer = False
    n = h.sim.step_count
    assert h.spin(lambda: max(h.stamps()) >= n * 2_000_000, 5.0)
    h.spin(lambda: False, 0.2)
    assert sorted(set(h.stamps())) == [k * 2_000_000 for k in range(n + 1)]
    expected = [t for t in range(2_000_000, n * 2_000_000 + 1, 2_000_000) if t % 10_000_000 == 0]
    assert expected and sorted(set(clocks) - {0}) == expected
    assert sorted(set(odoms) - {0}) == expected


def test_lockstep_republishes_the_initial_state_then_a_state_left_unanswered(harness):
    h = harness()
    assert h.spin(lambda: len(h.states) >= 3, 5.0)
    assert set(h.stamps()) == {0} and h.sim.step_count == 0
    h.send(0, [0.0, 0.0, 0.0])
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)
    n_initial = h.stamps().count(0)
    h.spin(lambda: False, 0.35)  # after the first command: the initial state no more
    assert h.stamps().count(0) == n_initial
    # the next state, unanswered for longer than command_timeout (0.05 s), goes out again
    # every republish_period (0.1 s): a lost state or answer never stalls the loop
    assert 2 <= h.stamps().count(PERIOD_NS) <= 5
    assert h.sim.step_count == 1


@pytest.mark.parametrize(
    "joint_names, effort, error",
    [
        (JOINTS, [1.0, math.nan, 0.0], "non_finite"),
        (JOINTS, [1.0, math.inf, 0.0], "non_finite"),
        ((*JOINTS[:2], "JNoSuch"), [1.0, 1.0, 1.0], "unknown_joint"),
        (JOINTS[:2], [1.0, 1.0], "missing_joint"),
        (JOINTS, [1.0, 1.0], "malformed"),
        ((JOINTS[0], JOINTS[0], JOINTS[1]), [1.0, 1.0, 1.0], "duplicate_joint"),
    ],
)
def test_bad_command_rejected_counted_not_applied(harness, joint_names, effort, error):
    h = harness()
    h.send(0, effort, joint_names)
    h.send(0, effort, joint_names)
    assert h.spin(lambda: h.sim.rejected_count == 2, 5.0)
    assert h.fake.applied == [] and h.sim.step_count == 0

    def reported():
        st = h.latest_status(names.DIAG_SIM_EFFORT_INPUT)
        return st is not None and status_values(st)["rejected_count"] == "2"

    assert h.spin(reported, 5.0)  # the re-publish timer carries the count while waiting
    st = h.latest_status(names.DIAG_SIM_EFFORT_INPUT)
    assert status_values(st)[f"rejected: wbc/effort_command: {error}"] == "2"
    assert status_values(st)["last_rejection"].startswith(f"wbc/effort_command: {error}: ")
    # the node keeps going: a good command for the same stamp steps it
    h.send(0, [0.0, 0.0, 0.0])
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)
    assert len(h.fake.applied) == 1


def test_command_in_another_order_or_with_more_fields_validated_by_name(harness):
    """Commands other than the usual one (actuated names in order, effort only) are read by
    name: reordered ones applied, a non-finite position rejected even though effort is finite,
    and finite efforts whose sum overflows accepted (then clamped)."""
    h = harness()
    h.send(0, [0.5, 2.0, 1.0], joint_names=(JOINTS[2], JOINTS[0], JOINTS[1]))
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)
    np.testing.assert_array_equal(h.fake.applied[0], [2.0, 1.0, 0.5])
    msg = cv.effort_command_msg(PERIOD_NS, JOINTS, [1.0, 1.0, 1.0])
    msg.position = [0.0, math.nan, 0.0]
    h.cmd_pub.publish(msg)
    assert h.spin(lambda: h.sim.rejected_count == 1, 5.0)

    def rejected_position():
        st = h.latest_status(names.DIAG_SIM_EFFORT_INPUT)
        return st is not None and "position: non-finite" in status_values(st)["last_rejection"]

    assert h.spin(rejected_position, 5.0) and h.sim.step_count == 1
    msg.position = [0.0, 0.0, 0.0]
    h.cmd_pub.publish(msg)  # finite position: accepted, effort applied
    assert h.spin(lambda: h.sim.step_count == 2, 5.0)
    h.send(2 * PERIOD_NS, [1e308, 1e308, -1.0])
    assert h.spin(lambda: h.sim.step_count == 3, 5.0)
    assert h.sim.rejected_count == 1
    np.testing.assert_array_equal(h.fake.applied[2], [10.0, 10.0, -1.0])


def test_clamp_and_fall_reported(harness):
    h = harness(diagnostics_period=0.01, fall_pitch_limit=0.5)
    h.send(0, [100.0, 0.0, 0.0])
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)
    np.testing.assert_array_equal(h.fake.applied[0], [10.0, 0.0, 0.0])

    def clamp_warned():
        st = h.latest_status(names.DIAG_SIM_EFFORT_CLAMP)
        return st is not None and status_level(st) == DiagLevel.WARN

    assert h.spin(clamp_warned, 5.0)
    assert status_values(h.latest_status(names.DIAG_SIM_EFFORT_CLAMP))["clamp_count"] == "1"
    fall = h.latest_status(names.DIAG_SIM_FALL)
    assert fall is not None and status_level(fall) == DiagLevel.OK
    h.fake.pitch = 0.7
    h.send(PERIOD_NS, [0.0, 0.0, 0.0])

    def fell():
        st = h.latest_status(names.DIAG_SIM_FALL)
        return st is not None and status_level(st) == DiagLevel.ERROR

    assert h.spin(fell, 5.0)
    assert status_values(h.latest_status(names.DIAG_SIM_FALL))["base_pitch_rad"] == "0.7"
    h.send(2 * PERIOD_NS, [0.0, 0.0, 0.0])  # still running after the fall
    assert h.spin(lambda: h.sim.step_count == 3, 5.0)


def _stepping_error(h) -> bool:
    """The sim's stepping status is ERROR."""
    st = h.latest_status(names.DIAG_SIM_STEPPING)
    return st is not None and status_level(st) == DiagLevel.ERROR


def test_non_finite_sim_state_is_never_published(harness):
    h = harness()
    h.fake.nan_state = True
    n = len(h.states)
    h.send(0, [0.0, 0.0, 0.0])
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)

    assert h.spin(lambda: _stepping_error(h), 5.0)
    assert all(math.isfinite(p) for m in h.states[n:] for p in m.position)
    assert PERIOD_NS not in h.stamps()
    message = h.latest_status(names.DIAG_SIM_STEPPING).message
    assert message == (
        "simulator state invalid at t=0.010 s: position: non-finite value(s) at flat index [0]"
    )
    h.send(PERIOD_NS, [0.0, 0.0, 0.0])  # stepping stopped
    h.spin(lambda: False, 0.2)
    assert h.sim.step_count == 1


def test_non_finite_odometry_stops_stepping_between_odom_periods(harness):
    """The odometry readings are checked in every state, not only in those /odom goes out
    with: a non-finite twist 2 ms after an /odom stamp stops stepping there, nothing published."""
    h = harness(control_period=0.002, odom_period=0.01)
    h.fake.nan_odom = True
    n = len(h.states)
    h.send(0, [0.0, 0.0, 0.0])
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)

    assert h.spin(lambda: _stepping_error(h), 5.0)
    assert h.latest_status(names.DIAG_SIM_STEPPING).message.startswith(
        "simulator state invalid at t=0.002 s: linear_velocity_m_s: non-finite"
    )
    assert 2_000_000 not in h.stamps() and len(h.states) == n


def test_robot_description_latched(harness):
    h = harness()
    got: list[String] = []
    late = rclpy.create_node("late_joiner", context=h.ctx)
    late.create_subscription(String, names.ROBOT_DESCRIPTION, got.append, latched_qos())
    h.ex.add_node(late)
    try:
        assert h.spin(lambda: bool(got), 5.0)
        assert got[0].data == FakeSimulator.urdf_text and len(got) == 1
    finally:
        h.ex.remove_node(late)
        late.destroy_node()


@pytest.mark.parametrize("fallback", ["balance", "zero"])
def test_realtime_mode_paced_and_watchdog(harness, fallback):
    """Fresh commands applied, then held (WARN) up to command_timeout + command_hold, then the
    fallback (ERROR): the balance controller at every physics step, or zero effort once per
    control period; a fresh command clears it (OK) and is applied."""
    h = harness(mode="realtime", command_timeout=0.03, command_hold=0.05, command_fallback=fallback)
    assert h.spin(lambda: len(h.states) >= 2, 5.0)
    assert h.sim.step_count == 0  # waits at t = 0 for the first command (re-publishing)
    t0 = time.monotonic()
    h.send(0, [1.0, 2.0, 3.0])
    assert h.spin(lambda: h.sim.step_count >= 5, 5.0)
    assert time.monotonic() - t0 >= 0.035  # paced by the wall clock (10 ms), not free-running
    assert np.all(h.fake.applied[0] == [1.0, 2.0, 3.0])
    # no further commands: held while younger than command_timeout + command_hold, then fallback
    wd = h.sim.watchdog
    assert h.spin(lambda: wd.fallback_trips > 0 and wd.fallback_steps >= 3, 5.0)
    assert wd.hold_trips == 1 and str(wd.state) == "fallback"
    applied = np.array(h.fake.applied)
    held = int(np.sum(np.all(applied == [1.0, 2.0, 3.0], axis=1)))
    assert held == 4 + 5  # ages 0 .. 0.03 s fresh (4 periods), 0.04 .. 0.08 s held (5)
    assert h.fake.step_calls[:held] == [SUBSTEPS] * held
    after = applied[held:]
    if fallback == "zero":
        assert np.all(after == 0.0)
        assert set(h.fake.step_calls[held:]) == {SUBSTEPS}
    else:  # the servo: one effort per physics step, within the limits, not the held command
        assert set(h.fake.step_calls[held:]) == {1} and len(after) >= 3 * SUBSTEPS
        assert np.all(np.isfinite(after)) and np.all(np.abs(after) <= FakeSimulator.effort_limits)
        assert np.all(np.any(after != [1.0, 2.0, 3.0], axis=1))
        assert np.any(after[:, :2] != 0.0)  # the wheels brake the motion the command made
    assert h.spin(
        lambda: status_level(h.latest_status(names.DIAG_SIM_WATCHDOG)) == DiagLevel.ERROR, 5.0
    )
    watchdog = status_values(h.latest_status(names.DIAG_SIM_WATCHDOG))
    assert watchdog["state"] == "fallback" and watchdog["fallback"] == fallback
    # a fresh command clears the watchdog and is applied
    h.send(h.sim.sim_time_ns, [0.5, 0.5, 0.5])
    assert h.spin(lambda: str(wd.state) == "ok", 5.0)
    assert h.spin(lambda: np.all(h.fake.applied[-1] == [0.5, 0.5, 0.5]), 5.0)
    assert wd.fallback_trips == 1
    stamps = h.stamps()  # one state per control period, none skipped or repeated
    assert np.all(np.diff(sorted(set(stamps))) == PERIOD_NS)


def test_diverged_physics_stops_stepping_with_error(harness):
    """The simulator raises SimulationDivergedError in the third control period: nothing more
    is published, the stepping status turns ERROR with the cause and the sim time and stays
    so (re-published while nothing moves), later commands change nothing."""
    h = harness(republish_period=0.05)
    h.fake.diverge_at_step = 2 * SUBSTEPS + 5
    h.answer = True
    h.send(0, h.answer_effort)
    assert h.spin(lambda: _stepping_error(h), 5.0)
    h.answer = False
    assert h.sim.step_count == 2 and max(h.stamps()) == 2 * PERIOD_NS
    st = h.latest_status(names.DIAG_SIM_STEPPING)
    assert st.message.startswith("physics diverged at t=0.0250 s: mjWARN_BADQACC on joint")
    values = status_values(st)
    assert values["divergence_warning"] == "mjWARN_BADQACC"
    assert values["divergence_joint"] == JOINTS[2]
    assert float(values["divergence_time_s"]) == pytest.approx(0.025)
    assert h.sim.divergence is not None
    n_states = len(h.states)
    n_errors = sum(
        status_level(st) == DiagLevel.ERROR
        for d in h.diags
        for st in d.status
        if st.name == names.DIAG_SIM_STEPPING
    )
    h.send(2 * PERIOD_NS, h.answer_effort)
    h.spin(lambda: False, 0.4)
    assert h.sim.step_count == 2 and len(h.states) == n_states
    again = sum(
        status_level(st) == DiagLevel.ERROR
        for d in h.diags
        for st in d.status
        if st.name == names.DIAG_SIM_STEPPING
    )
    assert again >= n_errors + 3  # the ERROR is re-published every republish_period


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_after_end_time_the_final_state_is_held_and_republished(harness, mode):
    """After end_time the sim steps no more and re-publishes the final state: a reader that
    subscribes late (``ros2 topic echo --once odom``) gets /odom, /clock and /joint_states
    stamped end_time, and the diagnostics say finished."""
    h = harness(end_time=0.05, mode=mode)
    h.answer = True
    h.send(0, h.answer_effort)

    def finished() -> bool:
        st = h.latest_status(names.DIAG_SIM_STEPPING)
        return st is not None and st.message == "finished (end_time reached)"

    assert h.spin(finished, 5.0)
    h.answer = False
    odoms: list[int] = []
    clocks: list[int] = []
    late = rclpy.create_node("late_reader", context=h.ctx)
    late.create_subscription(
        Odometry, names.ODOM, lambda m: odoms.append(cv.time_msg_to_ns(m.header.stamp)), 10
    )
    late.create_subscription(
        Clock, names.CLOCK, lambda m: clocks.append(cv.time_msg_to_ns(m.clock)), clock_qos()
    )
    h.ex.add_node(late)
    try:
        n_final = h.stamps().count(5 * PERIOD_NS)
        assert h.spin(
            lambda: len(odoms) >= 2 and clocks and h.stamps().count(5 * PERIOD_NS) >= n_final + 2,
            5.0,
        ), (odoms, clocks)
        assert set(odoms) == set(clocks) == {5 * PERIOD_NS}
        assert h.sim.step_count == 5 and max(h.stamps()) == 5 * PERIOD_NS
        assert finished() and status_level(h.latest_status(names.DIAG_SIM_STEPPING)) == DiagLevel.OK
    finally:
        h.ex.remove_node(late)
        late.destroy_node()


def test_scheduled_push_applied_at_its_control_step(harness):
    h = harness(
        push_start_times=[0.025, 0.0],
        push_forces=[10.0, 0.0, 0.0, 0.0, -5.0, 0.0],
        push_durations=[0.1, 0.02],
    )
    h.answer = True
    h.send(0, h.answer_effort)
    assert h.spin(lambda: h.sim.step_count >= 5)
    h.answer = False
    # physics step index when applied: 0 (t = 0) and 30 (first control step at or after 25 ms)
    assert h.fake.pushes == [
        (0, "base_link", [0.0, -5.0, 0.0], 0.02),
        (30, "base_link", [10.0, 0.0, 0.0], 0.1),
    ]


def test_bad_parameters_rejected():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        for params in (
            {"mode": "fast"},
            {"control_period": 0.0125},
            {"push_start_times": [1.0], "push_forces": [1.0, 2.0], "push_durations": [0.1]},
            {"clock_period": -0.01},
            {"odom_period": -1.0},
        ):
            with pytest.raises(ValueError):
                SimNode(
                    FakeSimulator(),
                    context=ctx,
                    parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
                )
    finally:
        rclpy.try_shutdown(context=ctx)


def test_realtime_command_from_the_future_is_rejected_and_never_applied(harness):
    """One command stamped 1000 s ahead: rejected (future), never applied, the watchdog keeps
    judging the real commands (it never reads a negative command age) and every real command
    is applied (none dropped as stale)."""
    h = harness(mode="realtime", command_timeout=0.05, command_hold=0.05)
    assert h.spin(lambda: len(h.states) >= 2, 5.0)
    h.answer = True  # answer every state with (1, -1, 0.5)
    h.send(0, h.answer_effort)
    assert h.spin(lambda: h.sim.step_count >= 5, 5.0)
    hostile = np.array([-7.0, 7.0, -3.0])
    h.send(h.sim.sim_time_ns + 1000 * 1_000_000_000, hostile)
    assert h.spin(lambda: h.sim.step_count >= 40, 10.0)
    h.answer = False
    assert not any(np.array_equal(a, hostile) for a in h.fake.applied)
    assert h.sim.watchdog.hold_trips == 0 and h.sim.stale_count == 0
    st = h.latest_status(names.DIAG_SIM_WATCHDOG)
    assert st is not None and float(status_values(st)["command_age_s"]) >= 0.0
    counts = h.sim.inputs.rejections.counts
    print(f"\nrejected: {dict(counts)}, stale {h.sim.stale_count}")
    assert counts == {"wbc/effort_command: future": 1}


def test_lockstep_command_for_a_state_not_yet_published_is_rejected(harness):
    """A command stamped one period after the newest state (a second publisher ahead of the
    wbc) is rejected as future: the real command for that state is applied when it comes."""
    h = harness()
    h.send(0, [1.0, 1.0, 1.0])
    assert h.spin(lambda: h.sim.step_count == 1, 5.0)
    h.send(2 * PERIOD_NS, [-9.0, -9.0, -9.0])  # the state stamped 20 ms is not published yet

    def warned():
        st = h.latest_status(names.DIAG_SIM_EFFORT_INPUT)
        return st is not None and status_level(st) == DiagLevel.WARN

    assert h.spin(warned, 5.0)
    assert (
        "rejected wbc/effort_command: future (1)"
        in h.latest_status(names.DIAG_SIM_EFFORT_INPUT).message
    )
    h.send(PERIOD_NS, [2.0, 2.0, 2.0])
    assert h.spin(lambda: h.sim.step_count == 2, 5.0)
    h.send(2 * PERIOD_NS, [3.0, 3.0, 3.0])
    assert h.spin(lambda: h.sim.step_count == 3, 5.0)
    np.testing.assert_array_equal(h.fake.applied, [[1.0] * 3, [2.0] * 3, [3.0] * 3])
    counts = h.sim.inputs.rejections.counts
    assert h.sim.stale_count == 0 and counts == {"wbc/effort_command: future": 1}
