"""In-process scenario runner: a scenario's scene + whole-body controller + high level (TVLQR or
MPC along a DDP plan) on the in-process closed loop
(:class:`wip_sim_bridge.experiments.closed_loop.ClosedLoop`), in lockstep, deterministic, no ROS.

It composes the same cores the nodes wrap, with the nodes' conventions:

* planner (``wip_planner_node``): a DDP plan of the simplified model from the start state to the
  scenario's goal (no goal: a plan that holds the start position), with ``planner.yaml``'s
  settings and the plan's final time of the experiment;
* high level (``tvlqr_node`` / ``mpc_node``): ``BalanceTracker`` with the TVLQR policy of
  eq. (36) or [8]'s MPC, answering the simplified state at the first tick of each of its periods
  (TVLQR 0.1 s, MPC 0.01 s) with (theta, theta_dot) of that state and theta_ddot = u; within the
  period the runner propagates the reference with the held theta_ddot (the wbc node's
  zero-order hold), so theta_ddot_ref is the second derivative of theta_ref;
* low level (``wbc_node``): ``make_controller`` (RES-CLF-QP or weighted QP), fed the estimator's
  state (or the ground truth), hand targets = initial hand pose + the scenario's offsets
  (frame 0), through the target limits (``wip_wbc.targets.HandTargetFilter``);
* simulator (``sim_node``): ``Simulator`` with the scenario's robot, tray, cup and initial pose;
  the efforts answer the state of the same tick, then the physics advances one control period.

Each tick logs the ground truth (simplified state, end-effector errors, COM, cup pose, torques,
statuses, timings) in a :class:`RunLog`; ``metrics.compute_metrics`` turns it into numbers.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wip_sim_bridge.bringup.scenario import (
    attach_payload,
    end_effector_of,
    hand_target_pose,
    payload_frame,
    scenario_simulator,
    scene_payload_bodies,
)
from wip_sim_bridge.experiments.config import (
    ControllerParameters,
    RunSpec,
    wbc_parameter_hash,
    wbc_parameter_set,
)
from wip_sim_bridge.sim.simulator import Simulator

FloatArray = NDArray[np.float64]

STATUS_CODES = {"ok": 0, "relaxed": 1, "error": 2}
_TICK_KEYS = (
    *("x", "psi", "theta", "x_dot", "psi_dot", "theta_dot", "x0", "y0"),
    *("ref_x", "ref_theta", "ref_x_dot", "ref_theta_dot", "ref_theta_ddot"),
    *("ref_psi", "ref_x0", "ref_y0"),
    *("cmd_theta", "cmd_theta_dot", "cmd_theta_ddot", "cmd_tau0"),
    *("t", "tau", "status", "clf_ok", "wbc_tick_s", "high_tick_s"),
)
"""The first :class:`RunLog` keys of a tick, in the runner's row order (per end effector and
scene keys follow)."""


# --------------------------------------------------------------------------- the log
@dataclass
class RunLog:
    """Per-tick record of a run (ground truth unless noted), plus run facts.

    Arrays have one row per control tick (the state the tick answered).  ``arrays`` keys:
    ``t``; simplified state of the truth ``x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0``;
    plan reference at t ``ref_x, ref_theta, ref_x_dot, ref_theta_dot, ref_theta_ddot, ref_x0,
    ref_y0, ref_psi``; high-level command ``cmd_theta, cmd_theta_dot, cmd_theta_ddot, cmd_tau0``;
    ``tau`` (T, n_act) commanded; ``status`` (codes of ``STATUS_CODES``); ``clf_ok`` (1 when
    every predicted CLF margin <= 0); ``wbc_tick_s``, ``high_tick_s`` (0 when not run);
    ``ee_pos_err_<ee>``, ``ee_rot_err_<ee>`` (frame 0); ``com`` (T, 3) frame 0; ``q`` (T, n);
    ``cup_rel`` (T, 3) cup centre in the tray-top frame minus its initial value (tray runs).
    """

    meta: dict[str, Any]
    arrays: dict[str, FloatArray]

    def save(self, directory: Path) -> None:
        """Write ``log.npz`` and ``log_meta.json`` into ``directory``."""
        directory.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(directory / "log.npz", allow_pickle=False, **self.arrays)
        (directory / "log_meta.json").write_text(json.dumps(self.meta, indent=2, default=float))

    @classmethod
    def load(cls, directory: Path) -> RunLog:
        """Read a log written by :meth:`save`."""
        with np.load(directory / "log.npz") as z:
            arrays = {k: z[k] for k in z.files}
        return cls(json.loads((directory / "log_meta.json").read_text()), arrays)


def rotation_angle(R: FloatArray) -> float:
    """Angle [rad] of a rotation matrix."""
    c = 0.5 * (float(np.trace(R)) - 1.0)
    return float(math.acos(min(1.0, max(-1.0, c))))


class PlanTracking:
    """The high level as the loop's balance policy (``tvlqr_node`` / ``mpc_node`` with the wbc
    node's zero-order hold): at the first tick of each of its periods (every ``every`` ticks)
    ``policy`` answers the simplified state with u = (theta_ddot, tau0) and the command is
    (theta, theta_dot) of that state with theta_ddot = u; within the period the reference is
    propagated with theta_ddot held (``BalanceReference.propagate``'s rule), so theta_ddot_ref
    is the second derivative of theta_ref.

    Args:
        tracker: ``wip_tvlqr.tvlqr.BalanceTracker`` with its policy (TVLQR of eq. 36 or [8]'s
            MPC) set along the plan.
        every: ticks per high-level period (>= 1).
        planar: the planar robot's simplified state (x, theta, x_dot, theta_dot) and no tau0.
    """

    def __init__(self, tracker: Any, every: int, planar: bool) -> None:
        self.tracker, self.every, self.planar = tracker, every, planar
        self.solve_s = 0.0
        """Wall time of the last call's high-level answer [s] (0 when it only propagated)."""
        self._calls = 0
        self._t = 0.0
        self._theta = self._theta_dot = 0.0
        self._u = np.zeros(1 if planar else 2)

    def __call__(self, X: Any, t: float) -> Any:
        """The balance reference at time ``t`` for the measured simplified state ``X``."""
        from wip_wbc.controllers import BalanceReference

        self.solve_s = 0.0
        if self._calls % self.every == 0:
            if self.planar:
                x = np.array([X.x, X.theta, X.x_dot, X.theta_dot])
            else:
                x = np.array([X.x, X.psi, X.theta, X.x_dot, X.psi_dot, X.theta_dot, X.x0, X.y0])
            h0 = time.perf_counter()
            self._u, _mode = self.tracker.control(t, x)
            self.solve_s = time.perf_counter() - h0
            self._t, self._theta, self._theta_dot = t, X.theta, X.theta_dot
        self._calls += 1
        h, u0 = t - self._t, float(self._u[0])
        return BalanceReference(
            theta=self._theta + self._theta_dot * h + 0.5 * u0 * h * h,
            theta_dot=self._theta_dot + u0 * h,
            theta_ddot=u0,
            tau0=0.0 if self.planar else float(self._u[1]),
        )


# --------------------------------------------------------------------------- the run
class Runner:
    """One lockstep run of a :class:`RunSpec` on the in-process closed loop
    (:class:`~wip_sim_bridge.experiments.closed_loop.ClosedLoop`, build with the spec, call
    :meth:`run`): the scenario's scene, the controllers' model carrying the payload, the DDP plan
    to the goal and its TVLQR or MPC as the balance policy (:class:`PlanTracking`), the
    scenario's hand events as targets, and the ground truth of every tick in a :class:`RunLog`.
    """

    def __init__(self, spec: RunSpec, params: ControllerParameters | None = None) -> None:
        from wip_planner.model import WipModel
        from wip_planner.params import WipParameters
        from wip_planner.planner import DdpPlanner
        from wip_tvlqr.mpc import MpcController
        from wip_tvlqr.tvlqr import BalanceTracker, hold_point, tvlqr_along_plan
        from wip_wbc.model import FullBodyModel

        from wip_sim_bridge.experiments.closed_loop import ClosedLoop

        self.spec = spec
        sc = spec.experiment.scenario
        self.params = params or ControllerParameters.load(spec.parameter_files)
        p = self.params
        sim = scenario_simulator(sc, spec.physics_dt_s)
        model = FullBodyModel.load(sc.robot)
        self.planar = model.planar
        payload = scene_payload_bodies(sc, spec.experiment.payload_model)
        attached = attach_payload(model, sim, payload, payload_frame(model))
        self.payload_kg = float(attached.mass)
        self.payload_bodies = payload
        self.dt = spec.control_period_s or sc.control_period_s
        self.wbc_config = replace(
            p.wbc,
            controller=spec.low,
            control_period_s=self.dt,
            weights={**p.wbc.weights, **{k: float(v) for k, v in spec.wbc_weights.items()}},
        )
        # simplified model, plan, high level (from the true start state)
        truth = sim.full_state()
        if spec.simplified_model == "lumped":
            self.wip_params, _ = WipParameters.from_lumped(model.lumped_body(truth))
        else:
            self.wip_params = p.wip_file_params
        planner_settings = replace(p.planner, final_time_s=spec.experiment.plan_final_time_s)
        planner = DdpPlanner(self.wip_params, planner_settings, planar=self.planar)
        self.wip = planner.model
        terms = model.compute(model.create_data(), truth)
        theta, theta_dot = terms.theta, float(terms.theta_jacobian @ truth.q_dot)
        if self.planar:
            X0 = np.array([truth.x, theta, truth.x_dot, theta_dot])
        else:
            X0 = np.array(
                [
                    truth.x,
                    truth.psi,
                    theta,
                    truth.x_dot,
                    truth.psi_dot,
                    theta_dot,
                    truth.x0,
                    truth.y0,
                ]
            )
        if sc.goals:
            g = sc.goals[0]
            goal = planner.goal_state(g.x, g.y, g.yaw)
            if not self.planar:
                goal[0] = X0[0] + math.hypot(g.x - truth.x0, g.y - truth.y0)
        else:
            goal = hold_point(self.wip, X0)
        t0 = time.perf_counter()
        self.plan = planner.plan(X0, goal)
        self.plan_time_s = time.perf_counter() - t0
        self.goal = goal
        Q, _, R = p.tvlqr.weights_for(self.wip)
        tracker = BalanceTracker(
            WipModel(self.wip_params, self.planar), Q, R, p.tvlqr.u_max_for(self.wip)
        )
        if spec.high == "tvlqr":
            gains = tvlqr_along_plan(self.wip, self.plan, p.tvlqr)
            policy = gains.control
            self.high_period_s = p.tvlqr_period_s
            self.mpc = None
        elif spec.high == "mpc":
            self.mpc = MpcController(self.wip, self.plan, p.mpc)
            policy = self.mpc.control
            self.high_period_s = p.mpc_period_s
        else:
            raise ValueError(f"unknown high level {spec.high!r}")
        tracker.set_policy(policy, float(self.plan.times_s[-1]), self.plan.X[-1])
        self.high_level = PlanTracking(
            tracker, max(round(self.high_period_s / self.dt), 1), self.planar
        )
        self.loop = ClosedLoop(
            sc.robot,
            self.wbc_config,
            balance=self.high_level,
            use_estimator=spec.state_source != "truth",
            physics_dt=spec.physics_dt_s,
            sim=sim,
            model=model,
        )
        self._cup_ref: FloatArray | None = None
        self._base_id = sim.model.body("base_link").id
        self._tray_site = sim.model.site("tray_top").id if (sc.tray or sc.cup) else None
        self._cup_id = sim.model.body("cup").id if sc.cup else None

    @property
    def sim(self) -> Simulator:
        """The loop's simulator."""
        return self.loop.sim

    @property
    def model(self) -> Any:
        """The controllers' full-body model (carrying the payload)."""
        return self.loop.model

    def _cup_relative(self) -> FloatArray:
        """Cup centre in the tray-top site frame [m] (absolute)."""
        d, site = self.sim.data, self._tray_site
        R = d.site_xmat[site].reshape(3, 3)
        return R.T @ (d.xpos[self._cup_id] - d.site_xpos[site])

    def _hand_targets(self, t: float, initial: Mapping[str, FloatArray]) -> dict[str, FloatArray]:
        """Targets of the scenario's hand events due at tick time t (frame 0)."""
        sc = self.spec.experiment.scenario
        return {
            end_effector_of(sc.robot, ev.hand): hand_target_pose(sc, ev, initial)
            for ev in sc.hand_targets
            if abs(ev.time_s - t) < 0.5 * self.dt or (t == 0.0 and ev.time_s < 0.5 * self.dt)
        }

    # ----------------------------------------------------------------- loop
    def run(self) -> RunLog:
        """Run ``duration_s`` of simulated time (stops at a fall); return the log."""
        spec, loop, sim, model = self.spec, self.loop, self.sim, self.model
        n_ticks = round(spec.experiment.duration_s / self.dt)
        ees = model.end_effectors
        planar, dt, fall_pitch_rad = self.planar, self.dt, spec.fall_pitch_rad
        index = self.wip.index
        i_ref = [index(n) for n in ("x", "theta", "x_dot", "theta_dot")]
        # ref_psi, ref_x0, ref_y0 (the planar plan has none: 0, ref_x, 0)
        i_ref_3d = [] if planar else [index(n) for n in ("psi", "x0", "y0")]
        keys = [*_TICK_KEYS]
        for ee in ees:
            keys += [f"ee_pos_err_{ee}", f"ee_rot_err_{ee}", f"ee_pos_{ee}"]
        keys += ["com", "q", "base_pos", "mj_qpos"]
        if self._tray_site is not None:
            keys += ["tray_pos", "tray_xaxis"]
        if spec.experiment.scenario.cup:
            keys += ["cup_rel", "cup_pos"]
        rows: list[list[Any]] = []  # one per tick, values in ``keys`` order

        truth0 = sim.full_state()
        terms0 = model.compute(model.create_data(), truth0)
        initial_pose = {ee: terms0.frames[ee].pose_in_frame0.copy() for ee in ees}
        if spec.experiment.scenario.cup:
            self._cup_ref = self._cup_relative()
        fell_at = None
        for k in range(n_ticks):
            t = k * dt
            rec = loop.control(self._hand_targets(t, initial_pose), t)
            out, cmd, truth, terms = rec.output, rec.command, rec.truth, loop.truth_terms
            assert terms is not None
            # ground truth of this tick
            th, thd = terms.theta, float(terms.theta_jacobian @ truth.q_dot)
            Xr, ur = self.plan.sample(t)
            if planar:
                row: list[Any] = [truth.x, 0.0, th, truth.x_dot, 0.0, thd, truth.x0, 0.0]
            else:
                row = [truth.x, truth.psi, th, truth.x_dot, truth.psi_dot, thd, truth.x0, truth.y0]
            row += [Xr[i] for i in i_ref]
            row.append(ur[0])
            row += [0.0, Xr[i_ref[0]], 0.0] if planar else [Xr[i] for i in i_ref_3d]
            clf_ok = (
                out.status.value != "error"
                and bool(out.clf_margin)
                and all(
                    m <= 1e-6 * max(1.0, out.clf_V.get(n, 0.0)) for n, m in out.clf_margin.items()
                )
            )
            row += [cmd.theta, cmd.theta_dot, cmd.theta_ddot, cmd.tau0, t]
            row += [np.array(out.tau, dtype=float), STATUS_CODES[out.status.value]]
            row += [float(clf_ok), out.tick_time_s, self.high_level.solve_s]
            for ee in ees:
                T = terms.frames[ee].pose_in_frame0
                Tt = loop.controller.hand_target(ee)
                row.append(float(np.linalg.norm(T[:3, 3] - Tt[:3, 3])))
                row.append(rotation_angle(Tt[:3, :3].T @ T[:3, :3]))
                row.append(T[:3, 3].copy())
            d = sim.data
            row += [np.array(terms.com_in_frame0, dtype=float), truth.q.copy()]
            row += [d.xpos[self._base_id].copy(), d.qpos.copy()]
            if self._tray_site is not None:
                row.append(d.site_xpos[self._tray_site].copy())
                row.append(d.site_xmat[self._tray_site].reshape(3, 3)[:, 0].copy())
            if self._cup_ref is not None:
                row.append(self._cup_relative() - self._cup_ref)
                row.append(d.xpos[self._cup_id].copy())
            rows.append(row)

            loop.advance(rec)
            if sim.fallen(fall_pitch_rad):
                fell_at = t + dt
                break

        # one array per key, column j of the rows (no keys when no tick ran)
        columns = zip(*rows, strict=True)
        arrays = {
            key: np.asarray(column, dtype=float)
            for key, column in zip(keys, columns, strict=bool(rows))
        }
        sc = spec.experiment.scenario
        reach = [end_effector_of(sc.robot, ev.hand) for ev in sc.hand_targets]
        meta = {
            "experiment": spec.experiment.name,
            "scenario": sc.name,
            "scenario_file": sc.source,
            "robot": sc.robot,
            "high": spec.high,
            "low": spec.low,
            "control_period_s": self.dt,
            "high_period_s": self.high_period_s,
            "physics_dt_s": spec.physics_dt_s,
            "state_source": spec.state_source,
            "duration_s": spec.experiment.duration_s,
            "plan_final_time_s": spec.experiment.plan_final_time_s,
            "planned_ticks": n_ticks,
            "fell": fell_at is not None,
            "fell_at_s": fell_at,
            "clamp_count": int(sim.clamp_count),
            "effort_limits": [float(v) for v in model.effort_limits],
            "actuated_joints": list(model.actuated_joint_names),
            "end_effectors": list(ees),
            "reaching_end_effectors": reach,
            "goal": [float(v) for v in self.goal],
            "goal_xy": [float(sc.goals[0].x), float(sc.goals[0].y)] if sc.goals else None,
            "planar": self.planar,
            "tray": bool(sc.tray or sc.cup),
            "cup": bool(sc.cup),
            "plan_iterations": int(self.plan.iterations),
            "plan_solve_s": float(self.plan_time_s),
            "plan_times_s": [float(v) for v in self.plan.times_s],
            "plan_X": self.plan.X.tolist(),
            "plan_U": self.plan.U.tolist(),
            "plan_state_names": list(self.wip.state_names),
            "wip_params": self.wip_params.as_dict(),
            "mpc_failures": int(self.mpc.info.failures) if self.mpc is not None else None,
            "payload_model": spec.experiment.payload_model,
            "payload_bodies": list(self.payload_bodies),
            "payload_kg": self.payload_kg,
            "success_thresholds": dict(spec.experiment.success),
            "wbc_parameters": wbc_parameter_set(self.wbc_config),
            "wbc_parameters_sha1": wbc_parameter_hash(self.wbc_config),
            "high_level_parameters": {
                "tvlqr": asdict(self.params.tvlqr),
                "tvlqr_period_s": self.params.tvlqr_period_s,
                "mpc": asdict(self.params.mpc),
                "mpc_period_s": self.params.mpc_period_s,
                "planner": asdict(self.params.planner),
            },
        }
        return RunLog(meta, arrays)


def execute(spec: RunSpec, output_dir: str | Path | None = None) -> dict[str, Any]:
    """Run ``spec``; with ``output_dir`` write ``<dir>/<experiment>/<label>/{log.npz,
    log_meta.json, metrics.json}``.  Returns the metrics (``metrics.compute_metrics``)."""
    from wip_sim_bridge.experiments.metrics import compute_metrics

    wall0 = time.perf_counter()
    runner = Runner(spec)
    log = runner.run()
    log.meta["wall_time_s"] = time.perf_counter() - wall0
    metrics = compute_metrics(log)
    if output_dir is not None:
        d = Path(output_dir) / spec.experiment.name / spec.label
        log.save(d)
        (d / "metrics.json").write_text(json.dumps(metrics, indent=2, default=float) + "\n")
    return metrics
