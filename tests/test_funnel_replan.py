"""Over DDS: planner_node + tvlqr_node (funnel monitor) + a lockstep simplified-model plant.

The plant (planar two-body model, RK4 at 0.01 s) publishes ``/wip/com_state`` at every 0.1 s
period boundary, waits for the ``/wip/balance_command`` stamped with it, holds its theta_ddot for
the period.  At t = 5 s it applies the same COM impulse as ``test_monitor``: the tvlqr node's
funnel status turns WARN, it publishes ``/wip/replan_request`` (std_msgs/Header stamped with the
com state that left the funnel), the planner answers with a plan from the state ``LEAD_S`` later,
and the robot arrives.  With ``monitor.replan: false`` the same push makes the robot fall.  The
nodes run as in lockstep (``LOCKSTEP``): the tvlqr node holds its answer at an announced plan's
start until the plan is there, the planner plans from the com state at that start.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from test_monitor import FALL_RAD, PUSH_NS, PUSH_T_S, _com_impulse
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray
from wip_msgs_py.diagnostics import DiagLevel, status_level, status_values
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import spin_until
from wip_msgs_py.values import ComState
from wip_planner.discrete import Rk4Dynamics
from wip_planner.planner_node import PlannerNode
from wip_tvlqr.tvlqr_node import DIAG_FUNNEL, TvlqrNode

from wip_msgs_py import conversions as cv
from wip_msgs_py import names

pytestmark = pytest.mark.dds

BASE_NS = 1_000_000_000
PERIOD_NS = 100_000_000
T_FINAL_S = 30.0
LEAD_S = 0.2
LOCKSTEP_PLANNER = [Parameter("start_wait_s", value=10.0), Parameter("plan_lead_s", value=LEAD_S)]
LOCKSTEP_TRACKER = [Parameter("plan_wait_s", value=10.0)]
SIM_TIME = ["--ros-args", "-p", "use_sim_time:=true"]
"""The nodes run on sim time, as in the stack: the plant (or the probe) publishes /clock."""
SIM_NOW_NS = 10_000_000_000
"""The probe's /clock in the node tests: after every stamp they send."""


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("funnels"))


def _goal(x: float) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = "odom"
    msg.pose.position.x = x
    msg.pose.orientation.w = 1.0
    return msg


def _run(cache_dir: str, replan: bool) -> dict:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=SIM_TIME)
    planar = Parameter("planar", value=True)
    planner = PlannerNode(context=ctx, parameter_overrides=[planar, *LOCKSTEP_PLANNER])
    tvlqr = TvlqrNode(
        context=ctx,
        parameter_overrides=[
            planar,
            *LOCKSTEP_TRACKER,
            Parameter("monitor.enabled", value=True),
            Parameter("monitor.knot_stride", value=10),
            Parameter("monitor.cache_dir", value=cache_dir),
            Parameter("monitor.replan", value=replan),
        ],
    )
    probe = rclpy.create_node("plant", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    for n in (planner, tvlqr, probe):
        ex.add_node(n)
    cmds: dict[int, float] = {}
    plans: list[JointTrajectory] = []
    requests: list[Header] = []
    diags: list[DiagnosticArray] = []
    markers: list[MarkerArray] = []

    def on_cmd(msg: JointTrajectory) -> None:
        c = cv.balance_command_from_msg(msg)
        cmds[c.stamp_ns] = c.theta_ddot_rad_s2

    probe.create_subscription(
        JointTrajectory, names.BALANCE_COMMAND, on_cmd, qos_for(names.BALANCE_COMMAND)
    )
    probe.create_subscription(JointTrajectory, names.PLAN, plans.append, qos_for(names.PLAN))
    probe.create_subscription(
        Header, names.REPLAN_REQUEST, requests.append, qos_for(names.REPLAN_REQUEST)
    )
    probe.create_subscription(
        DiagnosticArray, names.DIAGNOSTICS, diags.append, qos_for(names.DIAGNOSTICS)
    )
    probe.create_subscription(MarkerArray, names.MARKERS, markers.append, qos_for(names.MARKERS))
    pub_com = probe.create_publisher(JointState, names.COM_STATE, qos_for(names.COM_STATE))
    pub_goal = probe.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
    pub_clock = probe.create_publisher(Clock, names.CLOCK, qos_for(names.CLOCK))

    def clock(stamp_ns: int) -> None:
        """The plant's sim time, as the simulator publishes it with its state."""
        pub_clock.publish(Clock(clock=cv.ns_to_time_msg(stamp_ns)))
        assert spin_until(
            ex,
            lambda: all(n.get_clock().now().nanoseconds == stamp_ns for n in (planner, tvlqr)),
            5.0,
        )

    model = tvlqr.model
    plant = Rk4Dynamics(model, 0.01)
    out: dict = {"fell_s": None}
    states: dict[int, np.ndarray] = {}
    try:
        spin_until(ex, lambda: False, 0.3)  # discovery
        X = np.zeros(4)
        clock(BASE_NS)
        pub_com.publish(cv.com_state_to_msg(ComState(stamp_ns=BASE_NS, state=X, planar=True)))
        assert spin_until(ex, lambda: BASE_NS in cmds and planner.scheduler.com is not None, 5.0)
        pub_goal.publish(_goal(5.0))
        assert spin_until(ex, lambda: tvlqr._pending_ns is not None, 10.0)  # announced
        u = cmds[BASE_NS]
        certified = False
        for k in range(1, round(T_FINAL_S / 0.1) + 1):
            for _ in range(10):
                X = np.asarray(plant.step(X.tolist(), [u]))
            t = k * 0.1
            if abs(t - PUSH_T_S) < 1e-9:
                X = _com_impulse(model, X, PUSH_NS)
            if not np.all(np.isfinite(X)) or abs(X[1]) > FALL_RAD:
                out["fell_s"] = t
                break
            stamp = BASE_NS + k * PERIOD_NS
            states[stamp] = X
            clock(stamp)
            pub_com.publish(cv.com_state_to_msg(ComState(stamp_ns=stamp, state=X, planar=True)))
            assert spin_until(ex, lambda s=stamp: s in cmds, 20.0), f"no command at t = {t:.1f}"
            u = cmds[stamp]
            if not certified and tvlqr.tracker.has_plan:
                # lockstep: sim time waits for the (background) certification of the first plan
                assert spin_until(ex, tvlqr.funnel_ready, 60.0), "funnel not certified in 60 s"
                certified = True
        spin_until(ex, lambda: False, 0.2)
    finally:
        ex.shutdown()
        for n in (planner, tvlqr, probe):
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
    funnel = [s for d in diags for s in d.status if s.name == DIAG_FUNNEL]
    out.update(
        X=X,
        states=states,
        plans=plans,
        requests=requests,
        funnel=funnel,
        markers=markers,
        warn=[status_values(s) for s in funnel if status_level(s) == DiagLevel.WARN],
    )
    return out


def test_push_out_of_funnel_replan_request_recovers(cache) -> None:
    r = _run(cache, replan=True)
    X, plans, requests = r["X"], r["plans"], r["requests"]
    warn = r["warn"]
    print(
        f"\nreplan over DDS: {len(requests)} request(s) at "
        f"{[(cv.time_msg_to_ns(h.stamp) - BASE_NS) * 1e-9 for h in requests]} s, "
        f"{len(plans)} plans, first WARN margin {float(warn[0]['margin']) if warn else None}, "
        f"fell {r['fell_s']}, final X {np.round(X, 4)}"
    )
    # certified first, then "inside funnel" until the push
    texts = [s.message for s in r["funnel"]]
    assert "inside funnel" in texts and "outside funnel" in texts
    assert warn and float(warn[0]["margin"]) >= 1.0
    # one replan request, stamped with a com state after the push; the planner answered it
    # with a plan from the state LEAD_S later, taken over exactly there
    assert len(requests) == 1
    req_ns = cv.time_msg_to_ns(requests[0].stamp)
    assert BASE_NS + round(PUSH_T_S * 1e9) <= req_ns <= BASE_NS + round((PUSH_T_S + 0.3) * 1e9)
    assert len(plans) == 2
    replan = cv.plan_from_msg(plans[1])
    assert replan.stamp_ns == req_ns + round(LEAD_S * 1e9)
    np.testing.assert_array_equal(replan.states[0], r["states"][replan.stamp_ns])
    # the robot recovers and arrives
    assert r["fell_s"] is None
    assert abs(X[0] - 5.0) < 0.02 and abs(X[2]) < 0.01 and abs(X[3]) < 0.03, X
    # the funnel was drawn: DELETEALL + LINE_STRIP ellipses in odom
    assert r["markers"]
    m = r["markers"][0].markers
    assert m[0].action == Marker.DELETEALL
    strips = [x for x in m[1:] if x.type == Marker.LINE_STRIP]
    assert len(strips) >= 3 and all(x.header.frame_id == "odom" for x in strips)
    assert all(len(x.points) == 33 for x in strips)


def test_same_push_without_replan_falls(cache) -> None:
    r = _run(cache, replan=False)
    print(f"\nno replan over DDS: fell at {r['fell_s']} s, {len(r['plans'])} plan(s)")
    assert r["warn"] and not r["requests"] and len(r["plans"]) == 1
    assert r["fell_s"] is not None and r["fell_s"] < PUSH_T_S + 2.0
    assert math.isfinite(float(r["warn"][0]["margin"]))


class _Nodes:
    """Nodes + probe on one executor (one context)."""

    def __init__(self, *factories) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, args=SIM_TIME)
        self.nodes = [f(context=self.ctx) for f in factories]
        self.probe = rclpy.create_node("probe", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        for n in (*self.nodes, self.probe):
            self.ex.add_node(n)
        self.plans: list[JointTrajectory] = []
        self.diags: list[DiagnosticArray] = []
        self.cmds: list[JointTrajectory] = []
        p = self.probe
        p.create_subscription(JointTrajectory, names.PLAN, self.plans.append, qos_for(names.PLAN))
        p.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS, self.diags.append, qos_for(names.DIAGNOSTICS)
        )
        p.create_subscription(
            JointTrajectory, names.BALANCE_COMMAND, self.cmds.append, qos_for(names.BALANCE_COMMAND)
        )
        self.pub_com = p.create_publisher(JointState, names.COM_STATE, qos_for(names.COM_STATE))
        self.pub_goal = p.create_publisher(PoseStamped, names.GOAL_POSE, qos_for(names.GOAL_POSE))
        self.pub_req = p.create_publisher(
            Header, names.REPLAN_REQUEST, qos_for(names.REPLAN_REQUEST)
        )
        self.pub_plan = p.create_publisher(JointTrajectory, names.PLAN, qos_for(names.PLAN))
        pub_clock = p.create_publisher(Clock, names.CLOCK, qos_for(names.CLOCK))
        spin_until(self.ex, lambda: False, 0.3)
        pub_clock.publish(Clock(clock=cv.ns_to_time_msg(SIM_NOW_NS)))
        now = [n.get_clock() for n in self.nodes]
        assert self.spin(lambda: all(c.now().nanoseconds == SIM_NOW_NS for c in now), 5.0)

    def spin(self, done, timeout_s: float = 10.0) -> bool:
        return spin_until(self.ex, done, timeout_s)

    def statuses(self, name: str):
        return [s for d in self.diags for s in d.status if s.name == name]

    def close(self) -> None:
        self.ex.shutdown()
        for n in (*self.nodes, self.probe):
            n.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def _com(stamp_ns: int, X) -> JointState:
    return cv.com_state_to_msg(ComState(stamp_ns=stamp_ns, state=np.asarray(X), planar=True))


def test_planner_replans_from_the_requested_com_state() -> None:
    """A replan request names the com state it refers to: the plan starts LEAD_S after it, from
    the com state there (lockstep); an unknown stamp refers to the newest com state."""
    h = _Nodes(
        lambda **kw: PlannerNode(
            parameter_overrides=[Parameter("planar", value=True), *LOCKSTEP_PLANNER], **kw
        )
    )
    lead_ns = round(LEAD_S * 1e9)
    try:
        planner = h.nodes[0]
        h.pub_com.publish(_com(BASE_NS, np.zeros(4)))
        assert h.spin(lambda: planner.scheduler.com is not None, 5.0)
        h.pub_req.publish(cv.make_header(BASE_NS, "odom"))  # no goal yet: rejected
        assert h.spin(lambda: len(h.statuses(names.DIAG_PLANNER_INPUT)) == 1, 5.0)
        assert status_level(h.statuses(names.DIAG_PLANNER_INPUT)[0]) == DiagLevel.WARN
        assert "no_goal" in h.statuses(names.DIAG_PLANNER_INPUT)[0].message
        h.pub_goal.publish(_goal(2.0))
        h.spin(lambda: False, 0.2)
        h.pub_com.publish(_com(BASE_NS + lead_ns, np.zeros(4)))  # the start of the goal's plan
        assert h.spin(lambda: len(h.plans) == 1, 20.0)
        X1, X2, X3 = (
            np.array(v) for v in ([0.3, 0.05, 0.4, 0.1], [0.5, 0, 0.2, 0], [0.6, 0, 0, 0])
        )
        h.pub_com.publish(_com(BASE_NS + 3 * PERIOD_NS, X1))
        h.pub_com.publish(_com(BASE_NS + 4 * PERIOD_NS, X2))
        assert h.spin(lambda: planner.scheduler.com.stamp_ns == BASE_NS + 4 * PERIOD_NS, 5.0)
        h.pub_req.publish(cv.make_header(BASE_NS + 3 * PERIOD_NS, "odom"))  # an older state
        h.spin(lambda: False, 0.2)
        h.pub_com.publish(_com(BASE_NS + 3 * PERIOD_NS + lead_ns, X3))
        assert h.spin(lambda: len(h.plans) == 2, 20.0)
        plan = cv.plan_from_msg(h.plans[1])
        assert plan.stamp_ns == BASE_NS + 3 * PERIOD_NS + lead_ns
        np.testing.assert_allclose(plan.states[0], X3, atol=1e-12)
        assert abs(plan.states[-1, 0] - 2.0) < 0.05  # to the last goal
        assert h.spin(lambda: len(h.statuses(names.DIAG_PLANNER)) == 2, 5.0)
        ok = h.statuses(names.DIAG_PLANNER)[-1]
        assert ok.message == "replan published" and status_values(ok)["reason"] == "replan"
        assert status_values(ok)["start_state"] == "measured"
        # unknown (future) stamp: the newest com state
        newest = BASE_NS + 3 * PERIOD_NS + lead_ns
        h.pub_req.publish(cv.make_header(BASE_NS + 70 * PERIOD_NS, "odom"))
        h.spin(lambda: False, 0.2)
        h.pub_com.publish(_com(newest + lead_ns, X3))
        assert h.spin(lambda: len(h.plans) == 3, 20.0)
        assert cv.plan_from_msg(h.plans[2]).stamp_ns == newest + lead_ns
    finally:
        h.close()


def test_nodes_load_the_one_model_file(tmp_path) -> None:
    from wip_planner.params import load_wip_parameters, resolve_model_file
    from wip_tvlqr.mpc_node import MpcNode

    default = load_wip_parameters(resolve_model_file("wip_model.yaml"))
    model = tmp_path / "model.yaml"
    model.write_text("/**:\n  ros__parameters:\n    wip:\n      wheel_radius_m: 0.3\n")
    over = [
        Parameter("planar", value=True),
        Parameter("monitor.marker_states", value=["x0", "y0"]),  # not planar states: fallback
        Parameter("model_file", value=str(model)),
        Parameter("wip.body_mass_kg", value=100.0),  # a node's own wip.* wins over the file
        Parameter("monitor.enabled", value=False),
    ]
    h = _Nodes(
        PlannerNode,
        lambda **kw: TvlqrNode(
            parameter_overrides=[Parameter("monitor.enabled", value=False)], **kw
        ),
        MpcNode,
    )
    try:
        for node in h.nodes:
            params = node.planner.model.params if hasattr(node, "planner") else node.model.params
            assert params == default, type(node).__name__
    finally:
        h.close()
    h = _Nodes(lambda **kw: TvlqrNode(parameter_overrides=over, **kw))
    try:
        p = h.nodes[0].model.params
        assert h.nodes[0]._marker_pair == ("x", "theta")
        assert p.wheel_radius_m == 0.3 and p.body_mass_kg == 100.0
        assert p.com_distance_m == default.com_distance_m  # the rest: built-in defaults
    finally:
        h.close()


def test_tvlqr_keeps_commanding_while_the_funnel_is_pending(tmp_path) -> None:
    """The certification worker is held on an event: commands flow, status "funnel pending";
    released, the funnel is installed and the status reads "inside funnel"."""
    import threading

    from wip_planner.params import WipParameters
    from wip_planner.plan_values import plan_to_wip_plan
    from wip_planner.planner import DdpPlanner, PlannerSettings

    planner = DdpPlanner(WipParameters(), PlannerSettings(final_time_s=2.0), planar=True)
    plan = planner.plan(np.zeros(4), planner.goal_state(0.5))
    over = [
        Parameter("planar", value=True),
        Parameter("monitor.enabled", value=True),
        Parameter("monitor.cache_dir", value=str(tmp_path)),
        Parameter("monitor.knot_stride", value=5),
    ]
    h = _Nodes(lambda **kw: TvlqrNode(parameter_overrides=over, **kw))
    node = h.nodes[0]
    gate = threading.Event()
    certify = node._certify

    def held(gains, generation):
        gate.wait(30.0)
        return certify(gains, generation)

    node._certify = held
    try:
        h.pub_plan.publish(cv.plan_to_msg(plan_to_wip_plan(plan, BASE_NS, "odom")))
        assert h.spin(lambda: node.has_plan, 5.0)
        for k in range(3):
            h.pub_com.publish(_com(BASE_NS + k * PERIOD_NS, plan.X[k]))
            assert h.spin(lambda k=k: len(h.cmds) == k + 1, 5.0)
        assert h.spin(lambda: len(h.statuses(DIAG_FUNNEL)) == 3, 5.0)
        pending = h.statuses(DIAG_FUNNEL)
        assert all(s.message == "funnel pending" for s in pending)
        assert all(status_level(s) == DiagLevel.OK for s in pending)
        assert not node.funnel_ready()
        gate.set()
        assert h.spin(node.funnel_ready, 60.0)
        h.pub_com.publish(_com(BASE_NS + 3 * PERIOD_NS, plan.X[3]))
        assert h.spin(lambda: len(h.statuses(DIAG_FUNNEL)) == 4, 5.0)
        last = h.statuses(DIAG_FUNNEL)[-1]
        assert last.message == "inside funnel" and float(status_values(last)["margin"]) < 1e-3
        assert int(status_values(last)["knots"]) == 5  # 21 plan knots, every 5th
    finally:
        gate.set()
        h.close()
