"""ROS 2 node: TVLQR (section III-C, eqs. 29-36) along ``/wip/plan`` -> ``/wip/balance_command``,
with the live region-of-attraction monitor (section V, eqs. 37-39).

Subscribes latched ``/wip/plan``, ``/wip/plan_pending`` and ``/wip/com_state``.  On a new plan it
linearises along it and integrates the Riccati equation (``tvlqr_along_plan``) at once, and
switches to it at the plan's stamp (its t = 0; ``wip_tvlqr.tvlqr.PlanSchedule``): until then the
previous plan (or station keeping) goes on, so a plan planned ahead for the state the robot will
be in is taken over exactly there; a plan whose stamp has passed is taken over at the next state
(late).  Each switch logs one line with what it changed (command and reference steps, lateness)
and shows them on ``/diagnostics`` (``handover_*``).  ``/wip/plan_pending`` (std_msgs/Header,
from ``planner_node``) announces the stamp of a plan being computed (0: none); with
``plan_wait_s`` > 0 (lockstep) the node holds its answer to the state at or after that stamp until
the plan is there (at most ``plan_wait_s`` wall seconds), so the loop waits for it, as for any
lower-rate input in lockstep.  It answers the first com state of
every control period (``control_period_s``, default 0.1 s; periods counted on the com state's
stamp, so in lockstep the state stamped exactly on each boundary is answered, deterministically)
with a one-point ``/wip/balance_command`` stamped with that state's stamp:
positions [theta(t)], velocities [theta_dot(t)] (the measured state answered: propagate them with
the commanded theta_ddot inside the period), accelerations [theta_ddot = u0 - K (X - X0)] and
effort [tau0] (the psi-row generalised force of eq. 3, > 0 turns left).  Before any plan and
after its final time it keeps station with the fixed-point LQR (``BalanceTracker``).  Bad input is
rejected with one log line per burst of each cause and counted per cause on the input status of
``/diagnostics`` (WARN while inputs are being rejected); nothing non-finite is published.  The
stamps are inputs too (:mod:`wip_msgs_py.stamps`, judged on the node clock): a com state or plan
stamped with the wrong clock or more than ``stamp_future_tolerance_s`` ahead (a plan: more than
``plan_max_lead_s``, its stamp being its start), or a com state
going backwards, is rejected and changes nothing.

Funnel monitor (``monitor.*`` parameters, :mod:`wip_tvlqr.monitor`): every plan's TVLQR closed
loop is certified (goal ROA of the hold LQR, then the funnel of eq. 37 along the plan, cached on
disk) in a background thread, so balance commands keep flowing with the uncertified plan while
the status reads "funnel pending" (``monitor.background: false`` certifies in the plan callback
instead, e.g. for deterministic lockstep replays with a warm cache).  Every answered com state
then gets a ``wip_tvlqr: funnel`` status on ``/diagnostics`` with ``margin = V~(X, t) / rho(t)``
(OK inside, WARN once the state has been at or beyond ``monitor.margin_threshold`` for
``monitor.debounce_samples`` periods; back to OK below ``monitor.clear_threshold``), the funnel is
drawn on ``/wip/markers`` (LINE_STRIP ellipses, frame ``odom``, namespace ``funnel``: projections
of the slices onto ``monitor.marker_states``), and each out-of-funnel event publishes a
``/wip/replan_request`` (std_msgs/Header stamped with the com state that left the funnel;
``wip_planner.planner_node`` answers with a new plan from that state) - at most one per plan.

The node body, :class:`wip_tvlqr.balance_command_node.BalanceCommandNode`, is shared with
``mpc_node`` (the MPC baseline of [8]; no funnel: the certificate is for the TVLQR closed loop).
The model parameters come from ``model_file`` (default ``config/wip_model.yaml``, shared with the
planner and MPC nodes).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray
from wip_msgs_py.diagnostics import (
    DiagLevel,
    make_array,
    make_status,
)
from wip_msgs_py.node_cli import declare_dataclass, user_args
from wip_msgs_py.qos import qos_for
from wip_msgs_py.sync_ros import run_node
from wip_planner.planner import Plan

from wip_msgs_py import conversions as cv
from wip_msgs_py import names
from wip_tvlqr.balance_command_node import BalanceCommandNode, parse_cli
from wip_tvlqr.monitor import (
    CertifiedTracking,
    FunnelMonitor,
    MonitorSettings,
    certify_tracking,
    slice_points,
    slice_states,
)
from wip_tvlqr.tvlqr import (
    Policy,
    TvlqrGains,
    tvlqr_along_plan,
)


class _AbandonedError(Exception):
    """Raised inside a certification whose plan is stale or whose node is closing."""


DIAG_FUNNEL = f"{names.TVLQR_NODE}: funnel"
"""Diagnostic status of the funnel monitor (published with every answered com state)."""


class TvlqrNode(BalanceCommandNode):
    """TVLQR along the plan (eqs. 29-36) with the funnel monitor (eqs. 37-39)."""

    def __init__(self, **node_kwargs: Any) -> None:
        """``node_kwargs`` go to ``rclpy.node.Node`` (e.g. ``context``, ``parameter_overrides``)."""
        super().__init__(names.TVLQR_NODE, default_period_s=0.1, **node_kwargs)
        self._gains_ms = float("nan")
        self._gains: TvlqrGains | None = None
        self._prepared: tuple[Plan, TvlqrGains, float] | None = None  # the latest plan's gains
        pair = MonitorSettings().marker_pair(self.planar)
        self.monitor_settings = MonitorSettings(
            **declare_dataclass(self, "monitor", MonitorSettings(marker_states=pair))
        )
        self._marker_pair = self.monitor_settings.marker_pair(self.planar)
        if not all(n in self.model.state_names for n in self._marker_pair):
            self.get_logger().warn(
                f"monitor.marker_states {list(self._marker_pair)} are not states of the "
                f"{'planar' if self.planar else '3-D'} model; drawing {list(pair)}"
            )
            self._marker_pair = pair
        self._marker_idx = tuple(self.model.index(n) for n in self._marker_pair)
        self._pub_replan = self.create_publisher(
            Header, names.REPLAN_REQUEST, qos_for(names.REPLAN_REQUEST)
        )
        self._pub_markers = self.create_publisher(
            MarkerArray, names.MARKERS, qos_for(names.MARKERS)
        )
        # certification worker: one daemon thread, latest job only
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._job: tuple[int, TvlqrGains] | None = None
        self._done: tuple[int, CertifiedTracking | Exception] | None = None
        self._closing = False
        self._generation = 0
        self._cert_started = 0.0
        self._cert: CertifiedTracking | None = None
        self._cert_error: str | None = None
        self._monitor: FunnelMonitor | None = None
        self._replans_requested = 0
        self._replan_sent = False
        self._markers: MarkerArray | None = None
        self._last_marker_ns: int | None = None
        self._worker: threading.Thread | None = None
        if self.monitor_settings.enabled and self.monitor_settings.background:
            self._worker = threading.Thread(
                target=self._certify_loop, name="funnel-certify", daemon=True
            )
            self._worker.start()

    # ------------------------------------------------------------------ policy
    def make_policy(self, plan: Plan) -> Policy:
        """Gains along the plan (eq. 35); policy eq. 36 (followed from the plan's start on)."""
        t0 = time.perf_counter()
        gains = tvlqr_along_plan(self.model, plan, self.tvlqr_settings)
        self._prepared = (plan, gains, (time.perf_counter() - t0) * 1e3)
        return gains.control

    def extra_diag_values(self) -> dict[str, Any]:
        """Gain computation time of the current plan."""
        return {"gains_ms": self._gains_ms}

    # ------------------------------------------------------------------ certification
    def _certify(self, gains: TvlqrGains, generation: int) -> CertifiedTracking:
        Q, _, R = self.tvlqr_settings.weights_for(self.model)
        s = self.monitor_settings

        def abandon_if_stale(_knot: int, _rho: float) -> None:
            if self._closing or generation != self._generation:
                raise _AbandonedError

        return certify_tracking(
            self.model,
            gains,
            Q,
            R,
            s.knot_stride,
            directory=s.cache_dir or None,
            progress=abandon_if_stale,
        )

    def _certify_loop(self) -> None:
        """Worker thread: certify the latest submitted plan, hand the result back."""
        while True:
            with self._wake:
                while self._job is None and not self._closing:
                    self._wake.wait()
                if self._closing:
                    return
                assert self._job is not None
                generation, gains = self._job
                self._job = None
            try:
                result: CertifiedTracking | Exception = self._certify(gains, generation)
            except _AbandonedError:
                continue  # a newer plan, or shutdown
            except Exception as exc:  # reported on /diagnostics
                result = exc
            with self._lock:
                self._done = (generation, result)

    def plan_installed(self, plan: Plan, stamp_ns: int) -> None:
        """New plan followed: its gains; drop the old certificate, certify this one (background
        or here)."""
        if self._prepared is not None and self._prepared[0] is plan:
            _, self._gains, self._gains_ms = self._prepared
        self._generation += 1
        self._cert, self._cert_error, self._monitor = None, None, None
        self._replan_sent = False
        self._markers = None
        if not self.monitor_settings.enabled or self._gains is None:
            return
        self._cert_started = time.perf_counter()
        if self._worker is not None:
            with self._wake:
                self._job = (self._generation, self._gains)
                self._done = None
                self._wake.notify()
            return
        try:
            self._install(self._generation, self._certify(self._gains, self._generation))
        except Exception as exc:  # reported on /diagnostics
            self._install(self._generation, exc)

    def funnel_ready(self) -> bool:
        """True once the current plan's funnel is certified and monitored (polls the worker)."""
        self._poll()
        return self._monitor is not None

    def _poll(self) -> None:
        with self._lock:
            done, self._done = self._done, None
        if done is not None:
            self._install(*done)

    def _install(self, generation: int, result: CertifiedTracking | Exception) -> None:
        if generation != self._generation:
            return  # a newer plan arrived meanwhile
        if isinstance(result, Exception):
            self._cert_error = f"{type(result).__name__}: {result}"
            self.get_logger().error(f"funnel certification failed: {self._cert_error}")
            return
        self._cert = result
        self._monitor = FunnelMonitor(
            result.funnel,
            result.goal,
            self.monitor_settings,
            nominal=self._gains.nominal if self._gains is not None else None,
        )
        self._markers = self._funnel_markers(result)
        self._last_marker_ns = None
        f = result.funnel
        self.get_logger().info(
            f"funnel certified: {f.t.size} knots, rho in [{f.rho.min():.3g}, {f.rho.max():.3g}], "
            f"goal rho {result.goal.rho:.3g}, {result.solve_time_s:.2f} s"
            f"{' (cache hit)' if result.cache_hit else ''}"
        )

    def destroy_node(self) -> None:
        """Stop the certification worker: a running certification is abandoned at its next knot
        (waits up to 10 s; a goal certificate in progress finishes first)."""
        with self._wake:
            self._closing = True
            self._wake.notify()
        if self._worker is not None:
            self._worker.join(timeout=10.0)
        super().destroy_node()

    # ------------------------------------------------------------------ monitor
    def command_sent(self, stamp_ns: int, t_plan_s: float, X: np.ndarray, mode: str) -> None:
        """Funnel margin of the answered state on /diagnostics; replan request on an event."""
        s = self.monitor_settings
        if not s.enabled:
            return
        self._poll()
        values: dict[str, Any] = {
            "t_plan_s": t_plan_s,
            "replans_requested": self._replans_requested,
        }
        if self._monitor is None or self._cert is None:
            if not self.tracker.has_plan:
                level, text = DiagLevel.OK, "no plan"
            elif self._cert_error is not None:
                level, text = DiagLevel.ERROR, f"funnel certification failed: {self._cert_error}"
            else:
                level, text = DiagLevel.OK, "funnel pending"
                values["pending_s"] = time.perf_counter() - self._cert_started
            self._pub_diag.publish(
                make_array(stamp_ns, [make_status(DIAG_FUNNEL, level, text, values)])
            )
            return
        sample = self._monitor.update(X, t_plan_s)
        if sample.event:
            self.get_logger().warn(
                f"state left the funnel at t_plan {t_plan_s:.2f} s: margin {sample.margin:.3g} "
                f"(threshold {s.margin_threshold})"
            )
            if s.replan and not self._replan_sent:
                self._replan_sent = True
                self._replans_requested += 1
                self._pub_replan.publish(cv.make_header(stamp_ns, names.ODOM_FRAME))
                values["replans_requested"] = self._replans_requested
        cert = self._cert
        values.update(
            {
                "margin": sample.margin,
                "rho": sample.rho,
                "phase": sample.phase,
                "events": sample.events,
                "max_margin": self._monitor.max_margin,
                "knots": int(cert.funnel.t.size),
                "certify_s": cert.solve_time_s,
                "cache_hit": cert.cache_hit,
            }
        )
        level = DiagLevel.WARN if sample.outside else DiagLevel.OK
        text = "outside funnel" if sample.outside else "inside funnel"
        self._pub_diag.publish(
            make_array(stamp_ns, [make_status(DIAG_FUNNEL, level, text, values)])
        )
        due = self._last_marker_ns is None or (
            stamp_ns - self._last_marker_ns >= round(self.diag_period_s * 1e9)
        )
        if due and self._markers is not None:
            self._last_marker_ns = stamp_ns
            self._pub_markers.publish(self._markers)

    def _funnel_markers(self, cert: CertifiedTracking) -> MarkerArray:
        """DELETEALL + one LINE_STRIP per drawn knot (projection onto ``marker_states``)."""
        s = self.monitor_settings
        f = cert.funnel
        out = MarkerArray()
        clear = Marker()
        clear.header = cv.make_header(self.schedule.stamp_ns, names.ODOM_FRAME)
        clear.ns = "funnel"
        clear.action = Marker.DELETEALL
        out.markers.append(clear)
        knots = list(range(0, f.t.size, s.marker_knot_stride))
        if knots[-1] != f.t.size - 1:
            knots.append(f.t.size - 1)
        for k in knots:
            pts = slice_points(
                self.model,
                slice_states(f, k, self._marker_idx, s.marker_points),  # type: ignore[arg-type]
                self._marker_pair,
            )
            if not np.all(np.isfinite(pts)):
                continue
            m = Marker()
            m.header = cv.make_header(self.schedule.stamp_ns, names.ODOM_FRAME)
            m.ns = "funnel"
            m.id = int(k)
            m.type = Marker.LINE_STRIP
            m.action = Marker.ADD
            m.pose.orientation.w = 1.0
            m.scale.x = 0.01
            m.color.r, m.color.g, m.color.b, m.color.a = 0.1, 0.8, 0.3, 0.8
            m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts]
            out.markers.append(m)
        return out


def main(args: list[str] | None = None) -> None:
    """Run the TVLQR node until SIGINT / SIGTERM."""
    parse_cli(
        "tvlqr_node",
        __doc__,
        "tvlqr.yaml",
        user_args(args),
    )
    run_node(TvlqrNode, args)


if __name__ == "__main__":
    main()
