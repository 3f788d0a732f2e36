"""The simulator's stepping, ROS-free: what ``sim_node`` does with each command and timer tick.

:class:`SimStepper` owns a simulator (the ``wip_sim_bridge.sim.simulator.Simulator`` API) and
decides, for every input the node receives, whether the physics advances and what goes out.  It
knows no transport: each entry point takes the wall time and returns the node's :data:`Actions`,
in order -- a log line, the current state to publish, a diagnostics snapshot
(:class:`SteppingReport`) to publish -- which the node carries out (a state it cannot publish,
being non-finite, ends them: the node calls :meth:`SimStepper.fail` and reports that instead).

Entry points (the node calls them from its callbacks):

* :meth:`SimStepper.start`: the initial state may go out (at once, or once ``wait_for_nodes``
  subscribe);
* :meth:`SimStepper.command`: an effort command that passed validation and the stamp rules.
  ``lockstep``: the command stamped with the last published state advances one control period
  (``substeps`` physics steps, the command held); any other stamp is counted stale.
  ``realtime``: it becomes the newest command (an older stamp is counted stale);
* :meth:`SimStepper.pace`: ``realtime`` only, every ``control_period`` of wall time: the
  command watchdog (:class:`~wip_sim_bridge.sim.faults.CommandWatchdog`) judges the newest
  command's age and one period is stepped with it (``ok``), with it held (``hold``), or, after
  ``command_timeout + command_hold``, with the robot-side fallback (``balance``:
  :class:`~wip_sim_bridge.sim.faults.FallbackController` at the physics rate; ``zero``: zero
  effort), until a fresh command arrives;
* :meth:`SimStepper.republish`: every ``republish_period`` of wall time: until the first
  command the initial state goes out again (late starters), after ``end_time`` the final state
  (late readers); in a lockstep wait longer than ``command_timeout`` the state waiting for its
  answer goes out again (a lost state or answer never stalls the loop: the low level answers a
  state it answered already with the same command) and the wait shows on the diagnostics.

Every advance first checks ``end_time`` (reached: stepping stops for good, the final state is
held), applies the scheduled pushes that are due, steps the physics (a
:class:`~wip_sim_bridge.sim.faults.SimulationDivergedError` stops stepping at the last good
state, reported as an ERROR), counts clamped efforts, detects a fall and records the real-time
factor (sim seconds per wall second, over the last ``rtf_window`` and since the first command).
Sim time is ``step_count * control_period`` in integer ns, so lockstep runs are reproducible
bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Protocol

import numpy as np
from wip_msgs_py.rejections import BurstLimiter
from wip_msgs_py.simtime import NS_PER_S, ns_to_seconds, seconds_to_ns
from wip_msgs_py.state import FloatArray

from wip_sim_bridge.sim.faults import (
    BalanceModel,
    CommandWatchdog,
    Divergence,
    FallbackController,
    SimulationDivergedError,
    WatchdogState,
)


class SteppedSimulator(Protocol):
    """What the stepping uses of a simulator: :class:`wip_sim_bridge.sim.simulator.Simulator`'s
    API (the tests' stand-in implements it with a double integrator)."""

    @property
    def actuated_joint_names(self) -> Sequence[str]: ...
    @property
    def n_wheels(self) -> int: ...
    @property
    def effort_limits(self) -> FloatArray: ...
    @property
    def clamp_count(self) -> int: ...
    def apply_effort(self, effort: FloatArray) -> int: ...
    def step(self, n_steps: int = 1) -> None: ...
    def read_sensors(self) -> Any: ...
    def apply_external_force(
        self, body: str, force_in_world: FloatArray, duration_s: float
    ) -> None: ...
    def base_pitch(self) -> float: ...
    def bias_torques(self) -> FloatArray: ...
    def balance_model(self) -> BalanceModel: ...
    def fallen(self, pitch_limit_rad: float) -> bool: ...


MODES = ("lockstep", "realtime")
FALLBACKS = ("balance", "zero")


def substeps_per_period(control_period_s: float, physics_dt_s: float) -> int:
    """Number of physics steps per control period; ValueError unless an integer multiple."""
    if not (physics_dt_s > 0 and control_period_s > 0):
        raise ValueError("physics_dt and control_period must be > 0")
    n = round(control_period_s / physics_dt_s)
    if n < 1 or abs(n * physics_dt_s - control_period_s) > 1e-9:
        raise ValueError(
            f"control_period {control_period_s} is not a multiple of physics_dt {physics_dt_s}"
        )
    return n


class Push(NamedTuple):
    """A scheduled external force: from the first control step at or after ``start_ns``."""

    start_ns: int
    force_n: FloatArray
    """In odom (world) axes [N]."""
    duration_s: float


def parse_pushes(
    start_times_s: Sequence[float], forces_n: Sequence[float], durations_s: Sequence[float]
) -> tuple[Push, ...]:
    """Scheduled pushes from the node's parameter arrays (3 force values per push), by start."""
    n = len(start_times_s)
    if len(forces_n) != 3 * n or len(durations_s) != n:
        raise ValueError(
            "push_start_times, push_forces (3 per push) and push_durations disagree: "
            f"{n}, {len(forces_n)}, {len(durations_s)}"
        )
    forces = np.asarray(forces_n, dtype=float).reshape(n, 3)
    pushes = []
    for t_s, f, d_s in zip(start_times_s, forces, durations_s, strict=True):
        if not (np.all(np.isfinite(f)) and math.isfinite(t_s) and d_s >= 0 and t_s >= 0):
            raise ValueError(f"bad push: start {t_s} s, force {f.tolist()} N, duration {d_s} s")
        pushes.append(Push(seconds_to_ns(t_s), f, float(d_s)))
    return tuple(sorted(pushes, key=lambda push: push.start_ns))


@dataclass(frozen=True)
class SteppingSettings:
    """The stepping's parameters (``sim_node``'s of the same names, ``config/sim.yaml``).

    Attributes:
        mode: ``lockstep`` or ``realtime``.
        control_period_s: sim time advanced per command [s]; a multiple of ``physics_dt_s``.
        physics_dt_s: the simulator's time step [s].
        fall_pitch_limit_rad: |base pitch| beyond which the robot counts as fallen [rad].
        command_timeout_s: realtime: command age (sim s) beyond which it is only held;
            lockstep: wall seconds of waiting before the stepping reports the wait.
        command_hold_s: realtime: sim seconds a stale command is held before the fallback.
        command_fallback: ``balance`` or ``zero`` (see the module docstring).
        rtf_window_s: wall seconds of the windowed real-time factor.
        min_real_time_factor: realtime: the windowed factor below which stepping is slow.
        end_time_s: sim time after which stepping stops (0: never) [s].
        push_body: the body the scheduled pushes act on (at its COM).
        pushes: the scheduled pushes (:func:`parse_pushes`).
    """

    mode: str = "lockstep"
    control_period_s: float = 0.01
    physics_dt_s: float = 0.001
    fall_pitch_limit_rad: float = 1.0
    command_timeout_s: float = 0.05
    command_hold_s: float = 0.1
    command_fallback: str = "balance"
    rtf_window_s: float = 1.0
    min_real_time_factor: float = 0.9
    end_time_s: float = 0.0
    push_body: str = "base_link"
    pushes: tuple[Push, ...] = ()

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        substeps_per_period(self.control_period_s, self.physics_dt_s)
        if not (self.command_timeout_s > 0 and self.command_hold_s >= 0):
            raise ValueError("command_timeout must be > 0 and command_hold >= 0")
        if self.command_fallback not in FALLBACKS:
            raise ValueError(
                f"command_fallback must be one of {FALLBACKS}, got {self.command_fallback!r}"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return substeps_per_period(self.control_period_s, self.physics_dt_s)


@dataclass(frozen=True)
class SteppingReport:
    """A snapshot of the stepping, what the node's diagnostics show (taken when due).

    Attributes:
        mode: the stepping mode.
        sim_time_ns: sim time of the last published state [ns].
        steps: control periods stepped; substeps: physics steps per period.
        stale_commands: commands that answered no state (late, before the start).
        duplicate_commands: lockstep, commands again for the state answered last (the wbc
            answers the initial state again each time it is re-sent: the first answer may
            have been lost before the sim's reader matched); harmless, counted apart.
        started: the initial state went out; first_command: a command was taken.
        waiting: lockstep, waiting longer than ``command_timeout`` (wall) for the command.
        finished: ``end_time`` reached.
        failure: why stepping stopped for good (divergence, invalid state); "" while stepping.
        divergence: the simulator's account of a diverged step (None without one).
        real_time_factor, real_time_factor_total: windowed and since the first command (NaN
            before a step).
        slow: realtime, the windowed factor below ``min_real_time_factor``.
        fallen: |base pitch| passed the limit (latched); base_pitch_rad: the pitch now.
        clamp_count: clamped effort entries in all; clamped_commands: periods with a clamp;
            clamped_now: entries clamped in the last period.
        watchdog: the command watchdog's state; command_age_s: realtime, sim time since the
            newest command's stamp (NaN before one); hold_trips, fallback_trips,
            fallback_steps: its counters.
    """

    mode: str
    sim_time_ns: int
    steps: int
    substeps: int
    stale_commands: int
    duplicate_commands: int
    started: bool
    first_command: bool
    waiting: bool
    finished: bool
    failure: str
    divergence: Divergence | None
    real_time_factor: float
    real_time_factor_total: float
    slow: bool
    fallen: bool
    base_pitch_rad: float
    clamp_count: int
    clamped_commands: int
    clamped_now: int
    watchdog: WatchdogState
    command_age_s: float
    hold_trips: int
    fallback_trips: int
    fallback_steps: int


class Log(NamedTuple):
    """A line for the node's logger; ``level``: ``info``, ``warn`` or ``error``."""

    level: str
    text: str


class PublishState(NamedTuple):
    """Publish the simulator's current state, stamped with :attr:`SimStepper.sim_time_ns`."""


class PublishDiagnostics(NamedTuple):
    """Publish the diagnostics of ``report``."""

    report: SteppingReport


class PublishDiagnosticsIfDue(NamedTuple):
    """Publish the current diagnostics when their sim-time period is due."""


Action = Log | PublishState | PublishDiagnostics | PublishDiagnosticsIfDue
Actions = list[Action]


@dataclass
class _Rtf:
    """(wall ns, sim ns) samples of the real-time factor."""

    window_ns: int
    samples: deque[tuple[int, int]] = field(default_factory=deque)
    first: tuple[int, int] | None = None

    def begin(self, wall_ns: int, sim_ns: int) -> None:
        self.first = (wall_ns, sim_ns)
        self.samples.append(self.first)

    def add(self, wall_ns: int, sim_ns: int) -> None:
        s = self.samples
        s.append((wall_ns, sim_ns))
        while len(s) > 2 and wall_ns - s[1][0] >= self.window_ns:
            s.popleft()

    def factors(self) -> tuple[float, float]:
        s = self.samples
        if self.first is None or len(s) < 2:
            return math.nan, math.nan
        wall0, sim0 = self.first
        window = (s[-1][1] - s[0][1]) / max(1, s[-1][0] - s[0][0])
        total = (s[-1][1] - sim0) / max(1, s[-1][0] - wall0)
        return window, total


class SimStepper:
    """The stepping of one simulator (module docstring).

    Args:
        simulator: the simulator (:class:`SteppedSimulator`).
        settings: the stepping parameters.
        wall_ns: wall time now (monotonic) [ns].
        log_quiet_s: wall seconds without a clamp that end a burst of clamp log lines.
        wall_clock_s: the clock of that burst limit (monotonic seconds).
    """

    def __init__(
        self,
        simulator: SteppedSimulator,
        settings: SteppingSettings,
        wall_ns: int,
        log_quiet_s: float = 1.0,
        wall_clock_s: Callable[[], float] | None = None,
    ) -> None:
        self.sim = simulator
        self.settings = settings
        self.substeps = settings.substeps
        self.period_ns = seconds_to_ns(settings.control_period_s)
        self.end_ns = seconds_to_ns(float(settings.end_time_s))
        self.watchdog = CommandWatchdog(
            seconds_to_ns(settings.command_timeout_s), seconds_to_ns(settings.command_hold_s)
        )
        """realtime: the effort-command watchdog (states, trip counters)."""
        self.actuated: tuple[str, ...] = tuple(simulator.actuated_joint_names)
        self.fallback = FallbackController(
            self.actuated, simulator.n_wheels, simulator.effort_limits, settings.physics_dt_s
        )
        self._pushes = list(settings.pushes)
        self.step_count = 0
        """Control periods stepped."""
        self.sim_time_ns = 0
        """Sim time of the last published state [ns]."""
        self.started = False
        self.first_command = False
        self.finished = False
        self.failure = ""
        self.divergence: Divergence | None = None
        """The simulator's account once the physics diverged (stepping stopped)."""
        self.fallen = False
        self.stale_count = 0
        self.duplicate_count = 0
        self._answered_ns: int | None = None  # lockstep: the stamp of the command stepped last
        self._resent_ns: int | None = None  # lockstep: the stamp of the state last sent again
        self.clamped_commands = 0
        self.clamped_now = 0
        self._latest: tuple[int, FloatArray] | None = None  # realtime: (stamp, effort)
        self._rtf = _Rtf(max(1, seconds_to_ns(float(settings.rtf_window_s))))
        self._last_advance_wall_ns = wall_ns
        clock = {} if wall_clock_s is None else {"clock": wall_clock_s}
        self._clamp_log = BurstLimiter(log_quiet_s, **clock)

    # --- entry points ---------------------------------------------------------------------------

    def start(self, wall_ns: int) -> Actions:
        """The initial state goes out: stepping may begin with the first command."""
        self.started = True
        return [PublishState(), self._diagnostics(wall_ns)]

    def command(self, stamp_ns: int, effort: FloatArray, wall_ns: int) -> Actions:
        """An admitted effort command stamped ``stamp_ns`` [ns] (module docstring)."""
        if not self.started:
            self.stale_count += 1  # no state was published yet: it cannot answer one
            return []
        if not self.first_command:
            self.first_command = True
            self._rtf.begin(wall_ns, self.sim_time_ns)
        if self.settings.mode == "realtime":
            if self._latest is None or stamp_ns >= self._latest[0]:
                self._latest = (stamp_ns, effort)
            else:
                self.stale_count += 1
            return []
        if stamp_ns == self.sim_time_ns:
            self._answered_ns = stamp_ns
            return self._advance(effort, wall_ns)
        if stamp_ns == self._answered_ns:
            self.duplicate_count += 1  # the state stepped last, answered again
        else:
            self.stale_count += 1  # admitted, so not after the state: a late answer
        return []

    def pace(self, wall_ns: int) -> Actions:
        """realtime: one control period, with the command the watchdog allows."""
        if not self.first_command or self.finished or self.failure:
            return []  # wait at t = 0 (republish keeps the initial state visible)
        assert self._latest is not None
        stamp_ns, last_effort = self._latest
        previous = self.watchdog.state
        state = self.watchdog.update(self.sim_time_ns, stamp_ns)
        actions: Actions = []
        if state != previous:
            actions += self._watchdog_transition(state, self.sim_time_ns - stamp_ns, wall_ns)
        if state != WatchdogState.FALLBACK:
            actions += self._advance(last_effort, wall_ns)
        elif self.settings.command_fallback == "zero":
            actions += self._advance(np.zeros(len(self.actuated)), wall_ns)
        else:
            actions += self._advance(None, wall_ns, servo=self._fallback_effort)
        return actions

    def republish(self, wall_ns: int) -> Actions:
        """The republish period: the initial or final state again, or the wait's report."""
        if not self.started:
            return []
        if self.failure:
            return [self._diagnostics(wall_ns)]  # the ERROR stays visible to late subscribers
        if not self.first_command or self.finished:
            # same stamp: late starters get the initial state, late readers the final one
            return [PublishState(), self._diagnostics(wall_ns)]
        if self._waiting(wall_ns):
            # the state again: it, or its answer, may have been lost (a reader's keep-last
            # queue overrun by another publisher), and lockstep would wait for good
            actions: Actions = []
            if self._resent_ns != self.sim_time_ns:
                self._resent_ns = self.sim_time_ns
                waited_s = (wall_ns - self._last_advance_wall_ns) / NS_PER_S
                actions.append(
                    Log(
                        "info",
                        f"no command for the state of t={ns_to_seconds(self.sim_time_ns):.3f} s "
                        f"after {waited_s:.2f} s: sending it again every republish_period",
                    )
                )
            return [*actions, PublishState(), self._diagnostics(wall_ns)]
        return []

    def fail(self, reason: str) -> None:
        """Stop stepping for good (e.g. the node found the state it was to publish invalid)."""
        self.failure = reason

    def report(self, wall_ns: int) -> SteppingReport:
        """The stepping now (:class:`SteppingReport`)."""
        rtf_window, rtf_total = self._rtf.factors()
        latest = self._latest
        wd = self.watchdog
        return SteppingReport(
            mode=self.settings.mode,
            sim_time_ns=self.sim_time_ns,
            steps=self.step_count,
            substeps=self.substeps,
            stale_commands=self.stale_count,
            duplicate_commands=self.duplicate_count,
            started=self.started,
            first_command=self.first_command,
            waiting=self._waiting(wall_ns) and not self.finished,
            finished=self.finished,
            failure=self.failure,
            divergence=self.divergence,
            real_time_factor=rtf_window,
            real_time_factor_total=rtf_total,
            slow=self.settings.mode == "realtime"
            and rtf_window < self.settings.min_real_time_factor,  # False while NaN
            fallen=self.fallen,
            base_pitch_rad=float(self.sim.base_pitch()),
            clamp_count=int(self.sim.clamp_count),
            clamped_commands=self.clamped_commands,
            clamped_now=self.clamped_now,
            watchdog=wd.state,
            command_age_s=(
                ns_to_seconds(self.sim_time_ns - latest[0]) if latest is not None else math.nan
            ),
            hold_trips=wd.hold_trips,
            fallback_trips=wd.fallback_trips,
            fallback_steps=wd.fallback_steps,
        )

    def real_time_factor(self) -> tuple[float, float]:
        """Achieved sim seconds per wall second: over the last ``rtf_window`` wall seconds and
        since the first command, both up to the last step (NaN until a step was made)."""
        return self._rtf.factors()

    # --- stepping -------------------------------------------------------------------------------

    def _diagnostics(self, wall_ns: int) -> PublishDiagnostics:
        return PublishDiagnostics(self.report(wall_ns))

    def _waiting(self, wall_ns: int) -> bool:
        waited_s = (wall_ns - self._last_advance_wall_ns) / NS_PER_S
        return self.settings.mode == "lockstep" and waited_s > self.settings.command_timeout_s

    def _fallback_effort(self) -> FloatArray:
        """The fallback controller's efforts at the current physics state."""
        return self.fallback.effort(self.sim.read_sensors(), self.sim.bias_torques())

    def _watchdog_transition(self, state: WatchdogState, age_ns: int, wall_ns: int) -> Actions:
        """The log line and report of a change of the watchdog state; the fallback controller
        engages where it takes over."""
        s = self.settings
        t_s, age_s = ns_to_seconds(self.sim_time_ns), ns_to_seconds(age_ns)
        if state == WatchdogState.HOLD:
            line = Log(
                "warn",
                f"effort command {age_s:.3f} s old at t={t_s:.3f} s (> command_timeout "
                f"{s.command_timeout_s} s): holding it for at most {s.command_hold_s} s",
            )
        elif state == WatchdogState.FALLBACK:
            if s.command_fallback == "balance":
                self.fallback.engage(self.sim.read_sensors(), self.sim.balance_model())
                action = "fallback: body joints held, balancing on the wheels"
            else:
                action = "applying zero effort"
            line = Log(
                "error",
                f"effort command {age_s:.3f} s old at t={t_s:.3f} s (> command_timeout + "
                f"command_hold = {s.command_timeout_s + s.command_hold_s:g} s): {action}",
            )
        else:
            line = Log("info", f"fresh effort command at t={t_s:.3f} s: watchdog cleared")
        return [line, self._diagnostics(wall_ns)]

    def _advance(
        self,
        effort: FloatArray | None,
        wall_ns: int,
        servo: Callable[[], FloatArray] | None = None,
    ) -> Actions:
        """Step one control period with ``effort`` held, or with ``servo()`` applied at every
        physics step; then the state goes out (the diagnostics when due)."""
        if self.failure:
            return []
        sim, t_s = self.sim, ns_to_seconds(self.sim_time_ns)
        if self.end_ns and self.sim_time_ns >= self.end_ns:
            if self.finished:
                return []
            self.finished = True
            return [
                Log(
                    "info",
                    f"end_time {ns_to_seconds(self.end_ns)} s reached: stepping stopped, the "
                    "final state is re-published every republish_period",
                ),
                self._diagnostics(wall_ns),
            ]
        actions: Actions = []
        body = self.settings.push_body
        while self._pushes and self._pushes[0].start_ns <= self.sim_time_ns:
            push = self._pushes.pop(0)
            sim.apply_external_force(body, push.force_n, push.duration_s)
            actions.append(
                Log(
                    "info",
                    f"push on {body}: {push.force_n.tolist()} N for {push.duration_s} s "
                    f"at t={t_s:.3f} s",
                )
            )
        try:
            if servo is None:
                clamped = int(sim.apply_effort(np.asarray(effort, dtype=float)))
                sim.step(self.substeps)
            else:
                clamped = 0
                for _ in range(self.substeps):
                    clamped = max(clamped, int(sim.apply_effort(servo())))
                    sim.step(1)
        except SimulationDivergedError as exc:
            self.divergence = exc.divergence
            self.failure = str(exc)
            actions.append(
                Log(
                    "error",
                    f"{exc}: stepping stopped; the state of t={t_s:.3f} s stays the last one "
                    "published",
                )
            )
            actions.append(self._diagnostics(wall_ns))
            return actions
        self.clamped_now = clamped
        if clamped:
            self.clamped_commands += 1
            if self._clamp_log.event() is not None:
                actions.append(
                    Log(
                        "warn",
                        f"effort clamped on {clamped} joint(s) at t={t_s:.3f} s "
                        f"({sim.clamp_count} clamps in all)",
                    )
                )
        self.step_count += 1
        self.sim_time_ns = self.step_count * self.period_ns
        self._last_advance_wall_ns = wall_ns
        self._rtf.add(wall_ns, self.sim_time_ns)
        limit = self.settings.fall_pitch_limit_rad
        if sim.fallen(limit) and not self.fallen:
            self.fallen = True
            actions.append(
                Log(
                    "error",
                    f"robot fell: |base pitch| {abs(sim.base_pitch()):.3f} rad > {limit} rad at "
                    f"t={ns_to_seconds(self.sim_time_ns):.3f} s",
                )
            )
            actions += [PublishState(), self._diagnostics(wall_ns)]
            return actions
        actions += [PublishState(), PublishDiagnosticsIfDue()]
        return actions
