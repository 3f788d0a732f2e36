"""In-process closed loop: MuJoCo simulator + estimator + whole-body controller + balance reference,
in lockstep (no DDS).  Used by the closed-loop tests and the benchmark.

Each tick: read the sensors -> estimate the state (or take the ground truth) -> the balance
reference answers the simplified state -> new hand targets pass the target limits
(:class:`wip_wbc.targets.HandTargetFilter`, as in ``wbc_node``) -> ``controller.step`` -> apply
the efforts -> advance the physics by one control period.

The balance policy is any callable ``(SimplifiedState, t) -> BalanceReference``.  The default,
:class:`LqrStationKeeping`, is the infinite-horizon LQR of the simplified model at its fixed
point (``wip_planner`` model, ``scipy`` CARE) holding x and psi, sending a self-consistent
(theta_r, theta_dot_r, theta_ddot_r) reference (see the class).
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from wip_msgs_py.state import FullState

from wip_wbc.config import WbcConfig
from wip_wbc.controllers import (
    BalanceReference,
    Observation,
    WbcOutput,
    WbcStatus,
    WholeBodyController,
    make_controller,
)
from wip_wbc.estimator import SimplifiedState, StateEstimator, simplified_state
from wip_wbc.model import FullBodyModel
from wip_wbc.targets import HandTargetFilter, TargetLimitation, TargetLimits

if TYPE_CHECKING:  # pragma: no cover
    # wip_sim_bridge depends on wip_wbc; its simulator is imported where the loop builds it
    from wip_sim_bridge.sim.simulator import SensorReadings

FloatArray = NDArray[np.float64]
BalancePolicy = Callable[[SimplifiedState, float], BalanceReference]

V_FLOOR = 4e-4
"""Below this V_eps (about a 1 mm or 1 mrad error at eps = 0.05, Q = I) the sampled decay check of a
task is skipped: the measurement is at the level of the simulator's contact noise."""


class LqrStationKeeping:
    """Fixed-point LQR of the simplified model (station keeping at x_ref, psi_ref) that sends a
    self-consistent balance reference.

    u = -K (X - X_eq) is the LQR of the simplified model linearised at rest (``wip_planner``
    model, ``scipy`` CARE), evaluated on the measured simplified state.  Its theta_ddot is the
    acceleration of a reference COM angle that this object integrates itself with
    :meth:`BalanceReference.propagate` of its previous command (theta_ddot = u held),

        theta_r(t + h) = theta_r + h theta_dot_r + h^2/2 u,
        theta_dot_r(t + h) = theta_dot_r + h u,

    and the command is (theta_r, theta_dot_r, u).  So theta_ddot_ref really is the second
    derivative of theta_ref, the low level's error e = theta - theta_r obeys the normal form of
    eq. (21) exactly, and (with e -> 0) the simplified model sees theta_ddot = u.  The reference
    starts at (and is re-synchronised to, if it drifts more than ``resync_rad`` away) the measured
    theta, theta_dot.

    Args:
        model: full-body model (its lumped body at ``state0`` gives the simplified parameters).
        state0: configuration the simplified model is built at.
        x_ref, psi_ref: station [m, rad].
        Q: state weights on [x, psi, theta, x_dot, psi_dot, theta_dot] (planar: x, theta, x_dot,
            theta_dot entries).
        R: control weights on [theta_ddot, tau0].
        u_max: saturation of [theta_ddot, tau0].
        resync_rad: re-synchronisation threshold [rad].
    """

    def __init__(
        self,
        model: FullBodyModel,
        state0: FullState,
        x_ref: float = 0.0,
        psi_ref: float = 0.0,
        Q: tuple[float, ...] = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0),
        R: tuple[float, float] = (1.0, 0.01),
        u_max: tuple[float, float] = (20.0, 200.0),
        resync_rad: float = 0.2,
    ) -> None:
        from wip_planner.model import WipModel
        from wip_planner.params import WipParameters

        params, _theta0 = WipParameters.from_lumped(model.lumped_body(state0))
        self.theta_eq = 0.0  # the fixed point: whole-body COM above the axle (eq. 5)
        self.planar = model.planar
        wm = WipModel(params, planar=self.planar)
        A, B = wm.derivatives(np.zeros(wm.nx), np.zeros(wm.nu))
        if self.planar:
            keep, Qd, Rd = [0, 1, 2, 3], np.array(Q)[[0, 2, 3, 5]], np.array(R[:1])
        else:
            keep, Qd, Rd = [0, 1, 2, 3, 4, 5], np.array(Q), np.array(R)
        A, B = A[np.ix_(keep, keep)], B[keep]
        S = scipy.linalg.solve_continuous_are(A, B, np.diag(Qd), np.diag(Rd))
        self.K = np.linalg.solve(np.diag(Rd), B.T @ S)
        self.closed_loop_poles = np.linalg.eigvals(A - B @ self.K)
        self.x_ref, self.psi_ref = float(x_ref), float(psi_ref)
        self.u_max = np.array(u_max[: B.shape[1]])
        self.resync_rad = float(resync_rad)
        self._last: tuple[float, BalanceReference] | None = None  # (t, command sent at t)

    def __call__(self, X: SimplifiedState, t: float) -> BalanceReference:
        """Command for the measured simplified state ``X`` at time ``t`` [s]."""
        if self.planar:
            dX = np.array([X.x - self.x_ref, X.theta - self.theta_eq, X.x_dot, X.theta_dot])
        else:
            dX = np.array(
                [
                    X.x - self.x_ref,
                    X.psi - self.psi_ref,
                    X.theta - self.theta_eq,
                    X.x_dot,
                    X.psi_dot,
                    X.theta_dot,
                ]
            )
        u = np.clip(-self.K @ dX, -self.u_max, self.u_max)
        theta_r, theta_dot_r = X.theta, X.theta_dot
        if self._last is not None:
            t_prev, previous = self._last
            ref = previous.propagate(t - t_prev)
            if abs(ref.theta - X.theta) <= self.resync_rad:
                theta_r, theta_dot_r = ref.theta, ref.theta_dot
        command = BalanceReference(
            theta=theta_r,
            theta_dot=theta_dot_r,
            theta_ddot=float(u[0]),
            tau0=0.0 if self.planar else float(u[1]),
        )
        self._last = (t, command)
        return command


@dataclass
class TickRecord:
    """What one closed-loop tick produced.

    Attributes:
        t: simulation time of the state [s].
        output: controller output.
        hand_errors_m: per end effector, |p - p_target| in frame 0 (ground truth) [m].
        theta: eq.-(5) COM angle of the true state [rad].
        x: true heading distance [m].
        clamps: simulator clamp count so far.
    """

    t: float
    output: WbcOutput
    hand_errors_m: dict[str, float]
    theta: float
    x: float
    clamps: int


@dataclass
class ClosedLoop:
    """Simulator + estimator + controller + balance reference, lockstep, in one process.

    Args:
        robot: "krang" | "krang_planar".
        config: controller parameters (``config.control_period_s`` is the lockstep period).
        balance: balance policy (default: :class:`LqrStationKeeping` at the start state).
        use_estimator: feed the controller the estimator's state (True) or the ground truth.
        physics_dt: MuJoCo step [s].
        initial_pitch_offset: added to the simulator's balanced base pitch at the start [rad].
    """

    robot: str
    config: WbcConfig = field(default_factory=WbcConfig)
    balance: BalancePolicy | None = None
    use_estimator: bool = True
    physics_dt: float = 0.001
    initial_pitch_offset: float = 0.0

    def __post_init__(self) -> None:
        from wip_sim_bridge.sim.simulator import SimOptions, Simulator

        self.sim = Simulator(SimOptions(robot=self.robot, physics_dt=self.physics_dt))
        if self.initial_pitch_offset:
            s = self.sim.full_state()
            q = s.q.copy()
            q[0] += self.initial_pitch_offset
            self.sim.set_full_state(FullState(s.x, s.psi, s.x0, s.y0, q, s.nu, s.planar))
        self.model = FullBodyModel.load(self.robot)
        self._data = self.model.create_data()
        if tuple(self.sim.actuated_joint_names) != tuple(self.model.actuated_joint_names):
            raise RuntimeError("simulator and model disagree on the actuated joints")
        self.controller: WholeBodyController = make_controller(self.model, self.config)
        self.estimator = StateEstimator.for_model(self.model)
        truth = self.sim.full_state()
        if self.balance is None:
            self.balance = LqrStationKeeping(self.model, truth, x_ref=truth.x, psi_ref=truth.psi)
        self.substeps = round(self.config.control_period_s / self.physics_dt)
        if (
            self.substeps < 1
            or abs(self.substeps * self.physics_dt - self.config.control_period_s) > 1e-9
        ):
            raise ValueError("control period must be a multiple of physics_dt")
        self.hand_targets: dict[str, FloatArray] = {}
        """The targets requested so far (before the target limits)."""
        self.targets = HandTargetFilter(TargetLimits.from_config(self.config))
        self.limitations: list[TargetLimitation] = []
        """Every requested target the target limits changed, in order."""
        self.tick_times_s: list[float] = []
        """Wall time of each WBC tick, from the sensor readings to the torques (estimator + model
        + tasks + QP + output) [s]; the simulator's sensor pass is not in it."""
        self.estimator.reset(truth.x, truth.x0, truth.y0)

    def observe(self, readings: SensorReadings | None = None) -> FullState:
        """State fed to the controller: estimate from the sensors (``readings``, default the
        simulator's now), or the ground truth."""
        if not self.use_estimator:
            return self.sim.full_state()
        if readings is None:
            readings = self.sim.read_sensors()
        return self.estimator.update_from_readings(readings).state

    def com_angle(self, state: FullState, tau0: float = 0.0) -> tuple[float, float]:
        """(theta, theta_dot) of eq. (5) at ``state``."""
        terms = self.model.compute(self._data, state, tau0)
        return terms.theta, float(terms.theta_jacobian @ state.q_dot)

    def tick(self, hand_targets: Mapping[str, FloatArray] | None = None) -> TickRecord:
        """One control period; ``hand_targets`` (new 4x4 targets in frame 0) are sent once, as a
        target message would be, pass the target limits, and are held by the controller."""
        new_targets = dict(hand_targets or {})
        self.hand_targets.update(new_targets)
        t = self.sim.time_s
        # the simulator's sensor pass (its mj_forward) is the simulator's work, not the WBC's
        readings = self.sim.read_sensors() if self.use_estimator else None
        t0 = time.perf_counter()
        state = self.observe(readings)
        t1 = time.perf_counter()
        theta, theta_dot = self.com_angle(state)  # the high level's input (not timed)
        command = self.balance(simplified_state(state, theta, theta_dot), t)  # type: ignore[misc]
        if not self.targets.latched:  # the poses the controller latches on this first tick
            self.targets.latch(self.model.end_effector_poses(self._data, state))
        for ee, T in new_targets.items():
            limitation = self.targets.request(ee, T, t)
            if limitation is not None:
                self.limitations.append(limitation)
        references = self.targets.references(t)
        t2 = time.perf_counter()
        out = self.controller.step(
            Observation(state, command, references), self.config.control_period_s
        )
        # the WBC's tick: estimator + model + tasks + QP + output
        self.tick_times_s.append(t1 - t0 + time.perf_counter() - t2)
        truth = self.sim.full_state()
        terms = self.model.compute(self._data, truth, command.tau0)
        errors = {
            ee: float(
                np.linalg.norm(
                    terms.frames[ee].pose_in_frame0[:3, 3] - self.controller.hand_target(ee)[:3, 3]
                )
            )
            for ee in self.model.end_effectors
        }
        self.sim.apply_effort(out.tau)
        self.sim.step(self.substeps)
        return TickRecord(t, out, errors, terms.theta, truth.x, self.sim.clamp_count)

    def run(
        self,
        seconds: float,
        hand_targets: Mapping[str, FloatArray] | None = None,
        stop_on_fall: float = 1.0,
    ) -> list[TickRecord]:
        """Run ``seconds`` of simulated time; stops early when the base pitch or roll exceeds
        ``stop_on_fall`` [rad]."""
        records = []
        for k in range(round(seconds / self.config.control_period_s)):
            records.append(self.tick(hand_targets if k == 0 else None))
            if self.sim.fallen(stop_on_fall):
                break
        return records


@dataclass(frozen=True)
class Summary:
    """Figures of a closed-loop run.

    Attributes:
        fell: the robot fell.
        max_hand_error_m: largest EE position error over the run (ground truth, frame 0).
        final_hand_error_m: largest EE position error at the end.
        max_abs_theta: largest |theta| [rad].
        clamps: simulator clamp count.
        status_counts: ticks per status.
        clf_satisfied_fraction: feasible (non-ERROR) ticks whose predicted CLF margins are all
            <= 0 (within 1e-6 relative), per task aggregated.
        relaxation_events: relaxed ticks.
        limit_ticks: ticks with at least one actuator at its (controller) torque limit.
        clf_measured_fraction: consecutive OK-tick pairs whose sampled V of every task with
            V(t) > ``V_FLOOR`` obeys V(t + dt) <= V(t) exp(-c dt) (1 + 1e-9).
    """

    fell: bool
    max_hand_error_m: float
    final_hand_error_m: float
    max_abs_theta: float
    clamps: int
    status_counts: dict[str, int]
    clf_satisfied_fraction: float
    relaxation_events: int
    limit_ticks: int
    clf_measured_fraction: float


def summarize(
    records: list[TickRecord],
    fell: bool,
    skip_s: float = 0.0,
    rates: Mapping[str, float] | None = None,
) -> Summary:
    """Summary of ``records`` (hand errors and theta after ``skip_s``); ``rates``: per task CLF
    rate c for the measured decay check (``controller.clf_rates()``)."""
    rec = [r for r in records if r.t >= records[0].t + skip_s] or records
    counts = {s.value: 0 for s in WbcStatus}
    satisfied = feasible = 0
    for r in records:
        counts[r.output.status.value] += 1
        if r.output.status is WbcStatus.OK:
            feasible += 1
            if all(m <= 1e-6 * max(1.0, r.output.clf_V[n]) for n, m in r.output.clf_margin.items()):
                satisfied += 1
    return Summary(
        fell=fell,
        max_hand_error_m=max(max(r.hand_errors_m.values()) for r in rec),
        final_hand_error_m=max(records[-1].hand_errors_m.values()),
        max_abs_theta=max(abs(r.theta) for r in rec),
        clamps=records[-1].clamps,
        status_counts=counts,
        clf_satisfied_fraction=satisfied / feasible if feasible else 0.0,
        relaxation_events=counts[WbcStatus.RELAXED.value],
        limit_ticks=sum(1 for r in records if r.output.active_limits),
        clf_measured_fraction=_measured_decay_fraction(records, rates or {}),
    )


def _measured_decay_fraction(records: list[TickRecord], rates: Mapping[str, float]) -> float:
    ok = total = 0
    for a, b in itertools.pairwise(records):
        if a.output.status is not WbcStatus.OK or b.output.status is not WbcStatus.OK:
            continue
        dt = b.t - a.t
        total += 1
        if all(
            b.output.clf_V[n] <= a.output.clf_V[n] * np.exp(-c * dt) * (1.0 + 1e-9)
            for n, c in rates.items()
            if a.output.clf_V[n] > V_FLOOR
        ):
            ok += 1
    return ok / total if total else 0.0


# --- Scenarios (tests and benchmark) ---------------------------------------------------------

TORSO_BODY = {"krang": "Bracket", "krang_planar": "trunk"}
"""Simulator body pushed in the push scenario (the torso link)."""


def make_loop(
    robot: str, controller: str, initial_pitch_offset: float = 0.0, **config: object
) -> ClosedLoop:
    """Closed loop with the default parameters (``config/wbc.yaml`` when present), overridden
    by ``config`` (fields of :class:`WbcConfig`)."""
    from wip_msgs_py.paths import ConfigNotFoundError, config_path

    try:
        base = WbcConfig.from_yaml(config_path("wbc.yaml"))
    except ConfigNotFoundError:
        base = WbcConfig()
    params = {f: getattr(base, f) for f in base.__dataclass_fields__}
    params.update(config)
    params["controller"] = controller
    return ClosedLoop(
        robot,
        WbcConfig(**params),
        initial_pitch_offset=initial_pitch_offset,
    )


def scenario_standing(
    robot: str, controller: str, seconds: float = 10.0, pitch_offset: float = 0.02, **config: object
) -> Summary:
    """Stand for ``seconds`` from a base pitch ``pitch_offset`` [rad] off balance, hands held."""
    loop = make_loop(robot, controller, initial_pitch_offset=pitch_offset, **config)
    records = loop.run(seconds)
    return summarize(records, loop.sim.fallen(1.0), rates=loop.controller.clf_rates())


@dataclass(frozen=True)
class StepResult:
    """Step of one hand's target.

    Attributes:
        summary: run summary.
        promised_rate: CLF rate c of the stepped task's position CLF [1/s] (on V).
        measured_rate: -log(V(t_1e-3) / V(0)) / t_1e-3: mean decay rate of V until it falls by
            1e3 (nan if it never does) [1/s].
        worst_excess: max over the run of log(V(t) / V(0)) + c t (<= 0: V always under the
            promised envelope V(0) exp(-c t)).
        final_error_m: the stepped hand's position error at the end [m].
        orientation_max_error_rad: largest orientation error of the stepped hand [rad].
        other_hand_max_error_m: largest position error of the other hand (0 planar) [m].
    """

    summary: Summary
    promised_rate: float
    measured_rate: float
    worst_excess: float
    final_error_m: float
    orientation_max_error_rad: float
    other_hand_max_error_m: float


def scenario_step(
    robot: str, controller: str, step_m: float = 0.10, seconds: float = 1.5, **config: object
) -> StepResult:
    """Step the first end effector's target by ``step_m`` along frame-0 x, the rest held."""
    loop = make_loop(robot, controller, initial_pitch_offset=0.0, **config)
    ee = loop.model.end_effectors[0]
    loop.run(loop.config.control_period_s)  # latch the targets
    target = loop.controller.hand_target(ee)
    target[0, 3] += step_m
    records = loop.run(seconds, {ee: target})
    name = f"{ee}_position"
    rate = loop.controller.clf_rates()[name]
    V = np.array([r.output.clf_V[name] for r in records])
    t = np.array([r.t for r in records]) - records[0].t
    below = np.flatnonzero(V / V[0] < 1e-3)
    measured = float(np.log(V[0] / V[below[0]]) / t[below[0]]) if below.size else float("nan")
    excess = float(np.max(np.log(np.maximum(V, 1e-300) / V[0]) + rate * t))
    others = [e for e in loop.model.end_effectors if e != ee]
    return StepResult(
        summary=summarize(records, loop.sim.fallen(1.0), rates=loop.controller.clf_rates()),
        promised_rate=rate,
        measured_rate=measured,
        worst_excess=excess,
        final_error_m=records[-1].hand_errors_m[ee],
        orientation_max_error_rad=max(r.output.task_errors[f"{ee}_orientation"] for r in records),
        other_hand_max_error_m=max(
            (r.hand_errors_m[e] for r in records for e in others), default=0.0
        ),
    )


def scenario_push(
    robot: str,
    controller: str,
    force_n: float = 40.0,
    duration_s: float = 0.2,
    seconds: float = 3.0,
    **config: object,
) -> Summary:
    """Push the torso forward with ``force_n`` for ``duration_s`` after 0.2 s of standing;
    ``seconds`` of simulation after the push starts."""
    loop = make_loop(robot, controller, initial_pitch_offset=0.0, **config)
    records = loop.run(0.2)
    loop.sim.apply_external_force(TORSO_BODY[robot], np.array([force_n, 0.0, 0.0]), duration_s)
    records += loop.run(seconds)
    return summarize(records, loop.sim.fallen(1.0), rates=loop.controller.clf_rates())


def push_recovered(summary: Summary, tolerance_m: float = 0.01) -> bool:
    """No fall and every hand back within ``tolerance_m`` at the end."""
    return not summary.fell and summary.final_hand_error_m < tolerance_m


def max_survivable_push(
    robot: str,
    controller: str,
    low_n: float = 0.0,
    high_n: float = 2000.0,
    iterations: int = 8,
    duration_s: float = 0.2,
    seconds: float = 3.0,
    **config: object,
) -> float:
    """Largest forward torso push [N] (``duration_s`` long) recovered by
    :func:`push_recovered`, by bisection between ``low_n`` (recovered) and ``high_n``."""
    if not push_recovered(scenario_push(robot, controller, low_n, duration_s, seconds, **config)):
        return float("nan")
    for _ in range(iterations):
        mid = 0.5 * (low_n + high_n)
        ok = push_recovered(scenario_push(robot, controller, mid, duration_s, seconds, **config))
        low_n, high_n = (mid, high_n) if ok else (low_n, mid)
    return low_n
