"""The low level's closed-loop scenarios on
:class:`~wip_sim_bridge.experiments.closed_loop.ClosedLoop` (the wbc tests and
``bench/bench_wbc.py``): standing off balance, a hand-target step, a torso push and the largest
push recovered, with the figures of a run (:class:`Summary`).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from wip_wbc.config import WbcConfig
from wip_wbc.controllers import WbcStatus

from wip_sim_bridge.experiments.closed_loop import ClosedLoop, TickRecord

V_FLOOR = 4e-4
"""Below this V_eps (about a 1 mm or 1 mrad error at eps = 0.05, Q = I) the sampled decay check of a
task is skipped: the measurement is at the level of the simulator's contact noise."""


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
