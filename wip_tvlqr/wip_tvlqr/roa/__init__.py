"""Region-of-attraction (ROA) certificates by sum-of-squares (paper sections III-C and V).

Lyapunov candidate (eq. 37): ``V~(Xbar, t) = Xbar^T Sbar(t) Xbar`` with ``Sbar = S / c`` the
Riccati solution of eq. (34) (or of the algebraic Riccati equation at the goal) divided by one
positive constant ``c`` (kept in the result, so ``Xbar^T S Xbar = c V~``).

Its derivative along the closed loop (eq. 38) uses a Taylor polynomial ``f^`` of the deviation
dynamics (eq. 29) under the TVLQR law ``u = u0 - K Xbar`` (eq. 36):

    f^(Xbar) ~ f(X0 + Xbar, u0 - K Xbar) - f(X0, u0),
    dV~/dt = Xbar^T Sbar_dot Xbar + 2 Xbar^T Sbar f^(Xbar).

**At a fixed point** (goal, time-invariant LQR) the certified level is the largest ``rho`` with
(eq. 39)

    -dV~/dt - eps V~ + N(Xbar) (V~ - rho)  SOS,   N SOS,

found by the bilinear alternation of section V (fix ``rho``, find the multiplier ``N`` that
maximises the slack; fix ``N``, maximise ``rho`` - a linear SDP; repeat until ``rho`` stops
growing), or by bisection on ``rho`` (each step a convex feasibility SDP).  ``eps > 0`` makes
``dV~/dt < 0`` strict.

**Along a plan** (funnel, LQR-trees [Tedrake et al. 2010]) ``rho(t)`` is piecewise linear between
the knots and the invariance condition ``dV~/dt < rho_dot`` is imposed on the boundary
``V~ = rho`` at every knot ``k``:

    (rho_{k+1} - rho_k)/h_k - dV~_k/dt - eps V~_k + L_k(Xbar) (V~_k - rho_k)  SOS,  L_k free,

solved backwards from ``rho`` at the final knot (chosen so that the final funnel slice lies in the
goal ROA) with a bisection on each ``rho_k``.  The condition is checked at the knots only (as in
LQR-trees); between knots it is not certified.

**Input limits** ``|u_i| <= u_max_i``: the certified sets are additionally kept inside the
unsaturated region ``|u0_i - K_i Xbar| <= u_max_i`` (S-procedure on a linear function over an
ellipsoid, which is exact: ``max_{V~<=rho} |K_i Xbar| = sqrt(rho K_i Sbar^-1 K_i^T)``).  Any
sublevel set of a certified one is still invariant, so inside the reduced set the saturated and
unsaturated closed loops coincide and the certificate holds for the saturated controller.

The certificate is for the polynomial ``f^``, not for the true ``f``; tests check it against
simulations of the true model.  Results of :func:`certify_funnel` can be cached on disk
(:func:`cached_funnel`, used by :func:`certify_plan`).

Numerics: every SOS program is posed in whitened coordinates ``Xbar = S^-1/2 z`` (SOS is
invariant under invertible linear maps, the levels do not change, the SDPs are better
conditioned), solved by Clarabel (:mod:`wip_tvlqr.sos`); only ``Solved`` answers certify a level
(an unsolved maximisation is backed off and re-certified).  The certificates are floating-point
SDP solutions, not exact-arithmetic proofs.

Live monitor (not in this package): with ``funnel = certify_plan(...)[0]`` and
``goal = certify_goal(...)``, the margin of a state X at plan time t is
``funnel.margin(X, t)`` for ``t <= funnel.t[-1]`` and ``goal.margin(X)`` afterwards; values
``< 1`` are inside the certified set.  Between knots ``S_bar`` and ``rho`` are interpolated
linearly, ``X0`` too (as ``TvlqrGains.nominal``); the certificate itself holds at the knots.

Modules: :mod:`~wip_tvlqr.roa.options` (:class:`RoaOptions`), :mod:`~wip_tvlqr.roa.taylor`
(the Taylor model f^), :mod:`~wip_tvlqr.roa.lyapunov` (V~, its derivative, whitening, the
Riccati S_dot, the input-limit level), :mod:`~wip_tvlqr.roa.fixed_point` (goal ROA, eq. 39),
:mod:`~wip_tvlqr.roa.funnel` (funnel along a plan), :mod:`~wip_tvlqr.roa.cache` (on-disk cache),
:mod:`~wip_tvlqr.roa.rollout` (RK4 of the true closed loop), :mod:`~wip_tvlqr.roa.wip` (the
WIP's goal and plan certificates).
"""

from wip_tvlqr.roa.cache import cache_dir, cached_funnel, options_meta, plan_hash
from wip_tvlqr.roa.fixed_point import GoalRoa, certify_fixed_point
from wip_tvlqr.roa.funnel import Funnel, certify_funnel, terminal_rho
from wip_tvlqr.roa.lyapunov import closed_loop_vdot, riccati_sdot, saturation_rho
from wip_tvlqr.roa.options import RoaOptions
from wip_tvlqr.roa.rollout import rk4_closed_loop
from wip_tvlqr.roa.taylor import TaylorModel, restrict_polynomial
from wip_tvlqr.roa.wip import certify_goal, certify_plan, wip_taylor_model

__all__ = [
    "Funnel",
    "GoalRoa",
    "RoaOptions",
    "TaylorModel",
    "cache_dir",
    "cached_funnel",
    "certify_fixed_point",
    "certify_funnel",
    "certify_goal",
    "certify_plan",
    "closed_loop_vdot",
    "options_meta",
    "plan_hash",
    "restrict_polynomial",
    "riccati_sdot",
    "rk4_closed_loop",
    "saturation_rho",
    "terminal_rho",
    "wip_taylor_model",
]
