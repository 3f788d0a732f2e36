"""Live region-of-attraction monitor along a TVLQR plan (paper sections III-C and V).

ROS-free core of ``tvlqr_node``'s funnel monitor.  The certificate (:mod:`wip_tvlqr.roa`) is the
funnel of eq. (37), ``V~(X, t) = (X - X0(t))^T Sbar(t) (X - X0(t)) <= rho(t)``, whose invariance
was certified with eqs. (38)-(39) at the plan knots, ending inside the goal ROA of the
station-keeping LQR that runs after the plan (``TvlqrGains.hold``).  The live quantity is the
margin

    margin(X, t) = V~(X, t) / rho(t)        (t <= t_f: the funnel; t > t_f: the goal ROA)

so margin < 1 is inside the certified set.  ``S_bar``, ``rho`` and ``X0`` are interpolated linearly
between knots (as ``TvlqrGains.nominal``); the certificate itself holds at the knots only (LQR
trees), and for the Taylor polynomial of the dynamics, so the monitor is an indicator, not a
proof between knots.

:class:`FunnelMonitor` turns margins into a status (OK inside, WARN outside) and an
out-of-funnel *event* with debounce (``debounce_samples`` consecutive samples at or beyond
``margin_threshold``) and hysteresis (back inside only after ``debounce_samples`` samples below
``clear_threshold``); each crossing out raises one event.  :func:`certify_tracking` certifies a
plan's gains (goal ROA, then the funnel, cached on disk by :func:`wip_tvlqr.roa.certify_plan`);
:func:`slice_states` / :func:`slice_points` give the funnel geometry for markers: the projection
of a funnel slice onto two states (e.g. (x, theta) or the position (x0, y0)) as a closed polyline.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_tvlqr.roa import Funnel, GoalRoa, RoaOptions, certify_goal, certify_plan
from wip_tvlqr.tvlqr import lqr_fixed_point

if TYPE_CHECKING:  # pragma: no cover
    from wip_planner.model import WipModel

    from wip_tvlqr.tvlqr import TvlqrGains

FloatArray = NDArray[np.float64]

__all__ = [
    "CertifiedTracking",
    "FunnelMonitor",
    "MonitorSample",
    "MonitorSettings",
    "certify_tracking",
    "ellipse_projection",
    "knot_subset",
    "slice_points",
    "slice_states",
]


@dataclass(frozen=True)
class MonitorSettings:
    """Funnel monitor settings (``monitor.*`` parameters of ``tvlqr_node``).

    Attributes:
        enabled: certify each plan and monitor the state against its funnel.
        margin_threshold: a sample is *out* when ``margin >= margin_threshold`` (1: the certified
            boundary of eq. 37).
        clear_threshold: hysteresis: after an event the state counts as back inside only when
            ``margin < clear_threshold`` (<= margin_threshold).
        debounce_samples: consecutive out (or back-in) samples before the state changes.
        replan: request a replan from the current state on each out-of-funnel event.
        knot_stride: certify every ``knot_stride``-th knot (1: all; the last knot is always
            kept).  A coarser funnel is checked at fewer instants (see ``certify_funnel``).
        background: certify in a background thread (the node keeps answering with the
            uncertified plan, reporting "funnel pending"); False: in the plan callback.
        cache_dir: funnel cache directory ("" : ``wip_tvlqr.roa.cache_dir()``).
        marker_knot_stride: draw every ``marker_knot_stride``-th funnel knot.
        marker_points: points per drawn ellipse.
        marker_states: the two states each slice is projected onto (planar default (x, theta),
            drawn through the COM map of eq. 5; 3-D: (x0, y0) on the ground).  Empty: the default
            for the model.
    """

    enabled: bool = False
    margin_threshold: float = 1.0
    clear_threshold: float = 0.8
    debounce_samples: int = 2
    replan: bool = True
    knot_stride: int = 10
    background: bool = True
    cache_dir: str = ""
    marker_knot_stride: int = 2
    marker_points: int = 32
    marker_states: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        """Validate the settings."""
        if not (self.margin_threshold > 0.0 and math.isfinite(self.margin_threshold)):
            raise ValueError(f"margin_threshold must be > 0, got {self.margin_threshold}")
        if not 0.0 < self.clear_threshold <= self.margin_threshold:
            raise ValueError("clear_threshold must be in (0, margin_threshold]")
        if self.debounce_samples < 1 or self.knot_stride < 1 or self.marker_knot_stride < 1:
            raise ValueError("debounce_samples, knot_stride, marker_knot_stride must be >= 1")
        if self.marker_points < 8:
            raise ValueError("marker_points must be >= 8")
        if len(self.marker_states) not in (0, 2):
            raise ValueError("marker_states: two state names (or none for the default)")

    def marker_pair(self, planar: bool) -> tuple[str, str]:
        """The two states the drawn slices are projected onto."""
        if self.marker_states:
            return (str(self.marker_states[0]), str(self.marker_states[1]))
        return ("x", "theta") if planar else ("x0", "y0")


# ----------------------------------------------------------------------------- certification
def knot_subset(n_knots: int, stride: int) -> list[int] | None:
    """Every ``stride``-th knot index of ``n_knots``, always ending at the last; None for all."""
    if stride <= 1:
        return None
    knots = list(range(0, n_knots, stride))
    if knots[-1] != n_knots - 1:
        knots.append(n_knots - 1)
    return knots


@dataclass
class CertifiedTracking:
    """A plan's certificates: the funnel (eq. 37 along the plan) and the goal ROA after it.

    Attributes:
        funnel: certified funnel along the plan.
        goal: certified ROA of the station-keeping LQR at the plan's end.
        cache_hit: the funnel came from the on-disk cache.
        solve_time_s: wall time of the whole certification.
        terminal: the goal certificate the funnel's last slice lies in: ``goal`` itself on the
            planar robot; in 3-D the ROA of the fixed-point LQR with the TVLQR weights (the hold
            LQR also regulates the unweighted wheel travel x, so the funnel cannot end inside
            its ROA; the hand-over from funnel to hold is then not certified).
    """

    funnel: Funnel
    goal: GoalRoa
    cache_hit: bool
    solve_time_s: float
    terminal: GoalRoa | None = None


def certify_tracking(
    model: WipModel,
    gains: TvlqrGains,
    Q: ArrayLike,
    R: ArrayLike,
    knot_stride: int = 1,
    directory: str | Path | None = None,
    options: RoaOptions | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> CertifiedTracking:
    """Certify what the TVLQR node runs on a plan (eqs. 37-39, saturation included).

    The goal ROA is that of ``gains.hold``, the LQR that holds the plan's final state after
    ``t_f``; the funnel along ``gains`` ends inside it (``certify_plan``), or, in 3-D, inside
    the ROA of ``CertifiedTracking.terminal`` (see there).

    Args:
        model: ``WipModel``.
        gains: ``TvlqrGains`` with ``hold`` set (``tvlqr_along_plan`` sets it).
        Q: TVLQR running state weight (nx, nx).
        R: TVLQR control weight (nu, nu).
        knot_stride: certify every k-th knot (:func:`knot_subset`).
        directory: funnel cache directory (None: the default).
        options: SOS options.
        progress: optional per-knot callback ``(knot, rho_k)`` of ``certify_plan``; raising in it
            abandons the certification (nothing is cached).
    """
    if gains.hold is None:
        raise ValueError("gains.hold (the LQR after t_f) is needed for the goal certificate")
    t0 = time.perf_counter()
    goal = certify_goal(model, gains.hold, options)
    S = np.asarray(gains.S, dtype=float)
    diag = np.min(np.diagonal(S, axis1=1, axis2=2), axis=0)
    funnel_states = {i for i in range(S.shape[1]) if diag[i] > 1e-12 * float(np.max(diag))}
    terminal = goal
    if not set(goal.states if goal.states is not None else range(S.shape[1])) <= funnel_states:
        # 3-D: the hold LQR regulates the wheel travel x, which has no TVLQR weight; end the
        # funnel in the ROA of the fixed-point LQR with the TVLQR weights (x left free).
        lqr = lqr_fixed_point(
            model, gains.X0[-1], np.zeros(model.nu), Q, R, u_max=np.asarray(gains.u_max)
        )
        terminal = certify_goal(model, lqr, options)
    knots = knot_subset(len(gains.times_s), knot_stride)
    funnel, hit = certify_plan(
        model,
        gains,
        Q,
        R,
        terminal,
        options=options,
        knots=knots,
        directory=directory,
        progress=progress,
    )
    return CertifiedTracking(funnel, goal, hit, time.perf_counter() - t0, terminal)


# ----------------------------------------------------------------------------- monitor
@dataclass(frozen=True)
class MonitorSample:
    """One monitored state.

    Attributes:
        t_plan_s: plan time of the sample.
        margin: ``V~/rho`` (eq. 37; < 1 inside; inf for a non-finite state).
        rho: level at t (funnel) or the goal level.
        phase: ``"funnel"`` (t <= t_f) or ``"goal"`` (after).
        outside: the debounced out-of-funnel state.
        event: True on the sample that turned ``outside`` on (one per crossing).
        events: events so far on this plan.
    """

    t_plan_s: float
    margin: float
    rho: float
    phase: str
    outside: bool
    event: bool
    events: int

    @property
    def level(self) -> str:
        """``"WARN"`` while outside, else ``"OK"``."""
        return "WARN" if self.outside else "OK"


class FunnelMonitor:
    """Margins against a certified funnel (then the goal ROA), debounced out-of-funnel events.

    ``S_bar(t)`` and ``rho(t)`` are interpolated linearly between the funnel's knots.  The centre
    ``X0(t)`` is ``nominal(t)`` when given (``TvlqrGains.nominal``: the plan at its own knot
    spacing, the same reference the controller tracks), else the funnel's ``X0`` interpolated
    between its knots; on a funnel certified on a knot subset (``knot_stride > 1``) the latter
    misses the curvature of the plan between subset knots and inflates the margin (measured on
    the planar 5 m plan with every 5th knot: 1.05 at t = 0.2 s for an unperturbed run whose
    margin against the plan's nominal is 0.003).

    Args:
        funnel: certified funnel along the plan (plan time, as ``TvlqrGains``).
        goal: certified goal ROA, used for ``t > funnel.t[-1]`` (None: the last funnel slice).
        settings: thresholds and debounce.
        nominal: optional ``t -> (X0(t), u0(t))`` (``TvlqrGains.nominal``) for the centre.
    """

    def __init__(
        self,
        funnel: Funnel,
        goal: GoalRoa | None,
        settings: MonitorSettings | None = None,
        nominal: Callable[[float], tuple[FloatArray, FloatArray]] | None = None,
    ) -> None:
        self.funnel = funnel
        self.goal = goal
        self.settings = settings or MonitorSettings()
        self.nominal = nominal
        self.reset()

    def _funnel_margin(self, X: FloatArray, t: float) -> tuple[float, float]:
        f = self.funnel
        if self.nominal is None:
            return float(f.margin(X, t)[0]), f.rho_at(t)
        tc = float(np.clip(t, f.t[0], f.t[-1]))
        k = int(np.clip(np.searchsorted(f.t, tc, side="right") - 1, 0, len(f.t) - 2))
        w = (tc - f.t[k]) / (f.t[k + 1] - f.t[k])
        S = (1.0 - w) * f.S_bar[k] + w * f.S_bar[k + 1]
        rho = float((1.0 - w) * f.rho[k] + w * f.rho[k + 1])
        D = X - np.asarray(self.nominal(tc)[0], dtype=float)
        if f.states is not None:
            D = D[list(f.states)]
        return float(D @ S @ D) / rho, rho

    def reset(self) -> None:
        """Back to inside, no events."""
        self._outside = False
        self._count = 0
        self._events = 0
        self._max_margin = 0.0

    @property
    def events(self) -> int:
        """Out-of-funnel events so far."""
        return self._events

    @property
    def max_margin(self) -> float:
        """Largest margin seen since :meth:`reset`."""
        return self._max_margin

    def margin(self, X: ArrayLike, t_plan_s: float) -> tuple[float, float, str]:
        """``(V~/rho, rho, phase)`` of state X at plan time t (eq. 37)."""
        X = np.asarray(X, dtype=float)
        if not np.all(np.isfinite(X)):
            return math.inf, math.nan, "funnel"
        if t_plan_s <= float(self.funnel.t[-1]) or self.goal is None:
            margin, rho = self._funnel_margin(X, t_plan_s)
            return margin, rho, "funnel"
        return float(self.goal.margin(X)[0]), float(self.goal.rho), "goal"

    def update(self, X: ArrayLike, t_plan_s: float) -> MonitorSample:
        """Monitor one state: margin, debounced outside state, event on the crossing out."""
        s = self.settings
        margin, rho, phase = self.margin(X, t_plan_s)
        self._max_margin = max(self._max_margin, margin)
        event = False
        if not self._outside:
            self._count = self._count + 1 if margin >= s.margin_threshold else 0
            if self._count >= s.debounce_samples:
                self._outside, self._count, event = True, 0, True
                self._events += 1
        else:
            self._count = self._count + 1 if margin < s.clear_threshold else 0
            if self._count >= s.debounce_samples:
                self._outside, self._count = False, 0
        return MonitorSample(
            float(t_plan_s), margin, rho, phase, self._outside, event, self._events
        )


# ----------------------------------------------------------------------------- geometry
def ellipse_projection(
    S_bar: ArrayLike, rho: float, pair: tuple[int, int], n_points: int = 32
) -> FloatArray:
    """Boundary of the projection of ``{D : D^T S_bar D <= rho}`` onto coordinates ``pair``.

    The projection is ``{y : y^T P^-1 y <= 1}`` with ``P = rho (S_bar^-1)[pair, pair]``; returns
    the closed polyline ``(n_points + 1, 2)`` of offsets ``L [cos a, sin a]``, ``L L^T = P``.
    """
    S = np.asarray(S_bar, dtype=float)
    P = rho * np.linalg.inv(S)[np.ix_(pair, pair)]
    L = np.linalg.cholesky(0.5 * (P + P.T))
    a = np.linspace(0.0, 2.0 * math.pi, n_points + 1)
    return (L @ np.vstack([np.cos(a), np.sin(a)])).T


def _local(states: Sequence[int] | None, index: int) -> int:
    if states is None:
        return index
    if index not in states:
        raise ValueError(f"state {index} is not certified (certified states: {list(states)})")
    return list(states).index(index)


def slice_states(
    funnel: Funnel,
    knot: int,
    pair: tuple[int, int],
    n_points: int = 32,
) -> FloatArray:
    """Full model states on the projected boundary of funnel slice ``knot`` (eq. 37).

    The two states ``pair`` (model indices) trace the projection of the slice onto them
    (:func:`ellipse_projection`); the other states are the nominal ``X0`` of that knot.
    Returns ``(n_points + 1, nx)``.
    """
    local = (_local(funnel.states, pair[0]), _local(funnel.states, pair[1]))
    off = ellipse_projection(funnel.S_bar[knot], float(funnel.rho[knot]), local, n_points)
    X = np.tile(funnel.X0[knot], (off.shape[0], 1))
    X[:, pair[0]] += off[:, 0]
    X[:, pair[1]] += off[:, 1]
    return X


def slice_points(model: WipModel, states: ArrayLike, pair: tuple[str, str]) -> FloatArray:
    """World (odom) points ``(n, 3)`` drawing boundary states from :func:`slice_states`.

    ``("x0", "y0")``: the axle-midpoint positions on the ground (z = 0); any other pair: the
    lumped-body COM of each state through the COM map of eq. (5) (for ``("x", "theta")`` on the
    planar robot, the sagittal-plane COM positions the slice admits).
    """
    X = np.atleast_2d(np.asarray(states, dtype=float))
    if tuple(pair) == ("x0", "y0"):
        return np.column_stack([X[:, model.index("x0")], X[:, model.index("y0")], 0.0 * X[:, 0]])
    return np.asarray(model.com_position(X), dtype=float)
