"""The certificates of the WIP: goal ROA of the fixed-point LQR and funnel along a TVLQR plan
(``wip_planner.model.WipModel``, ``wip_tvlqr.tvlqr``)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from wip_tvlqr.roa.cache import cached_funnel, options_meta
from wip_tvlqr.roa.fixed_point import GoalRoa, certify_fixed_point
from wip_tvlqr.roa.funnel import Funnel, certify_funnel, terminal_rho
from wip_tvlqr.roa.lyapunov import riccati_sdot
from wip_tvlqr.roa.options import RoaOptions
from wip_tvlqr.roa.taylor import TaylorModel, restrict_polynomial

if TYPE_CHECKING:  # pragma: no cover
    from wip_planner.model import WipModel

    from wip_tvlqr.tvlqr import FixedPointLqr, TvlqrGains

_TAYLOR_CACHE: dict[tuple[Any, ...], TaylorModel] = {}


def wip_taylor_model(model: WipModel, degree: int = 3) -> TaylorModel:
    """TaylorModel of ``wip_planner.model.WipModel`` (``f_components`` on sympy), memoised."""
    import sympy

    key = (model.params, model.planar, degree)
    if key not in _TAYLOR_CACHE:
        _TAYLOR_CACHE[key] = TaylorModel(
            lambda X, u: model.f_components(X, u, ns=sympy), model.nx, model.nu, degree
        )
    return _TAYLOR_CACHE[key]


def _with_u_max(options: RoaOptions, u_max: ArrayLike | None, saturation: bool) -> RoaOptions:
    if not saturation:
        return RoaOptions(**{**asdict(options), "u_max": None})
    if options.u_max is not None or u_max is None:
        return options
    um = tuple(float(v) for v in np.atleast_1d(np.asarray(u_max, float)))
    if not all(math.isfinite(v) for v in um):
        return options
    return RoaOptions(**{**asdict(options), "u_max": um})


def certify_goal(
    model: WipModel,
    lqr: FixedPointLqr,
    options: RoaOptions | None = None,
    saturation: bool = True,
    states: Sequence[int] | None = None,
) -> GoalRoa:
    """Certified ROA of the WIP fixed-point LQR (``wip_tvlqr.tvlqr.FixedPointLqr``), eq. (39).

    Args:
        model: ``WipModel`` (planar or 3-D).
        lqr: ``FixedPointLqr`` with ``K``, ``S``, ``X_eq``, ``u_eq``, ``u_max``.
        options: SOS settings; ``u_max`` defaults to ``lqr.u_max`` when ``saturation``.
        saturation: account for ``|u| <= u_max`` (see module docstring).
        states: states of the certificate (default: those of the first six (3-D; planar: all)
            with a positive diagonal of ``lqr.S`` - x0, y0 are left out as in
            ``lqr_fixed_point``, and so is a state without cost weight such as the 3-D wheel
            travel x; the certificate then bounds those states only).

    Returns:
        the certificate, in the kept coordinates (``x_goal`` etc. are the kept entries).
    """
    opts = _with_u_max(options or RoaOptions(), lqr.u_max, saturation)
    n = model.nx
    S_full = np.asarray(lqr.S, float)
    if states is None:
        cand = range(n) if model.planar else range(6)
        dmax = float(np.max(np.diag(S_full)))
        keep = [i for i in cand if S_full[i, i] > 1e-12 * dmax]
    else:
        keep = [int(i) for i in states]
    dropped = [i for i in range(n) if i not in keep]
    Kf = np.asarray(lqr.K, float)
    if dropped and np.max(np.abs(Kf[:, dropped])) > 1e-9 * np.max(np.abs(Kf)):
        raise ValueError(f"the LQR gain uses the dropped states {dropped}")
    tm = wip_taylor_model(model, opts.taylor_degree)
    fhat = tm.closed_loop(lqr.X_eq, lqr.u_eq, lqr.K)
    if dropped:
        fhat = restrict_polynomial(fhat, n, keep, check=True)
    S = np.asarray(lqr.S, float)[np.ix_(keep, keep)]
    K = np.asarray(lqr.K, float)[:, keep]
    roa = certify_fixed_point(fhat, S, K, np.asarray(lqr.X_eq, float)[keep], lqr.u_eq, opts)
    roa.states = tuple(keep) if len(keep) != n else None
    return roa


def certify_plan(
    model: WipModel,
    gains: TvlqrGains,
    Q: ArrayLike,
    R: ArrayLike,
    goal: GoalRoa,
    options: RoaOptions | None = None,
    saturation: bool = True,
    knots: Sequence[int] | None = None,
    rho_final: float | None = None,
    cache: bool = True,
    directory: str | Path | None = None,
    progress: Callable[[int, float], None] | None = None,
    states: Sequence[int] | None = None,
) -> tuple[Funnel, bool]:
    """Certified funnel along a TVLQR plan (``wip_tvlqr.tvlqr.TvlqrGains``), cached on disk.

    The final level makes the last funnel slice lie inside the goal ROA (:func:`terminal_rho`),
    unless ``rho_final`` (in units of ``X^T S X``) is given.  ``S_dot`` comes from eq. (34)
    with A, B at the knots.  The cache key hashes the plan (times, X0, u0), K, S, Q, R, the
    model parameters, the goal certificate and the options.

    Args:
        model: ``WipModel``.
        gains: ``TvlqrGains`` (times_s, S, K, X0, U0, u_max).
        Q: running state weight of eq. (32) (needed for S_dot).
        R: control weight of eq. (32).
        goal: certificate at the goal (from :func:`certify_goal`).
        options: SOS settings; ``u_max`` defaults to ``gains.u_max`` when ``saturation``.
        saturation: account for ``|u| <= u_max``.
        knots: optional subset of knot indices (ending at the last one).
        rho_final: optional terminal level instead of the goal containment.
        cache: use the on-disk cache.
        directory: cache directory (see :func:`cache_dir`).
        progress: optional callback ``(knot, rho_k)``.
        states: certified states (default: those with a positive diagonal of S at every knot;
            for the 3-D WIP this drops the unweighted wheel travel x).

    Returns:
        ``(funnel, cache_hit)``.
    """
    opts = _with_u_max(options or RoaOptions(), gains.u_max, saturation)
    Q = np.asarray(Q, float)
    R = np.asarray(R, float)
    X0 = np.asarray(gains.X0, float)
    U0 = np.asarray(gains.U0, float)
    S = np.asarray(gains.S, float)
    K = np.asarray(gains.K, float)
    t = np.asarray(gains.times_s, float)
    A, B = model.derivatives(X0, U0)
    S_dot = riccati_sdot(A, B, Q, R, S)
    n = X0.shape[1]
    if states is None:
        dS = np.min(np.diagonal(S, axis1=1, axis2=2), axis=0)
        keep = [i for i in range(n) if dS[i] > 1e-12 * float(np.max(dS))]
    else:
        keep = [int(i) for i in states]
    S = S[:, keep][:, :, keep]
    S_dot = S_dot[:, keep][:, :, keep]
    if rho_final is None:
        rho_f = goal.scale * terminal_rho(goal, S[-1] / goal.scale, X0[-1], final_states=keep)
    else:
        rho_f = float(rho_final)
    tm = wip_taylor_model(model, opts.taylor_degree)

    def compute() -> Funnel:
        return certify_funnel(
            tm,
            t,
            X0,
            U0,
            K,
            S,
            S_dot,
            rho_f,
            opts,
            knots=knots,
            progress=progress,
            states=None if len(keep) == n else keep,
        )

    if not cache:
        return compute(), False
    meta = {
        "params": model.params.as_dict()
        if hasattr(model.params, "as_dict")
        else repr(model.params),
        "planar": bool(model.planar),
        "options": options_meta(opts),
        "knots": None if knots is None else [int(k) for k in knots],
        "rho_final": rho_f,
        "states": keep,
    }
    return cached_funnel(compute, [t, X0, U0, K, S, Q, R], meta, directory)
