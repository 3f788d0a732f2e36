"""Simplified WIP model of section II-B: dynamics X_dot = f(X, u), its Jacobians, eq. 5.

Two-body tree (wheels + one lumped body), rolling without slip, motor torque acting between
wheel and body (Krang: the reaction of the wheel torque acts on the body).  Conventions
(REP-103): x forward, y left, z up; the left wheel sits at +y; psi counter-clockwise;
theta = angle from vertical of the line axle-midpoint -> body COM, positive leaning forward.
Wheel torques tau_L, tau_R act on the wheels about +y (positive drives forward), their reaction
-tau on the body.

Equations of motion (Kane's method with speeds [x_dot, psi_dot, theta_dot]; a = m d,
J_theta = m d^2 + I_yy, M_x = m + 2 m_w + 2 J_a / R^2, s = sin(theta), c = cos(theta)):

    x row:     M_x x_dd + a c th_dd - a s (th_d^2 + psi_d^2)   = (tau_L + tau_R) / R = -tau_1 / R
    psi row:   I_psi psi_dd + I_psi' th_d psi_d + a s x_d psi_d = tau_0
    theta row: a c x_dd + J_theta th_dd - I_psi'/2 psi_d^2 - g a s = -(tau_L + tau_R) = tau_1

with I_psi(th) = I_zz + I_w + (m d^2 + I_xx - I_zz) s^2 - I_xz sin(2 th) and
I_w = m_w L^2 / 2 + J_a L^2 / (2 R^2) + 2 J_d.  This is eq. (3) for the two-body tree; its
generalised yaw force is tau_0 = (L / 2R) (tau_R - tau_L) (positive turns left; the paper's eq.
(3) writes (L / 2R)(tau_L - tau_R) with the opposite psi sense).  Eliminating the wheels as in
eq. (4) (R x row + theta row removes tau_1) with u_1 = th_dd as the input:

    x_dd = [R a s (th_d^2 + psi_d^2) + I_psi'/2 psi_d^2 + g a s - (R a c + J_theta) u_1]
           / (R M_x + a c)
    psi_dd = [tau_0 - I_psi' th_d psi_d - a s x_d psi_d] / I_psi

3-D: X = [x, psi, theta, x_dot, psi_dot, theta_dot, x0, y0], u = [theta_ddot, tau_0],
f = [x_d, psi_d, th_d, x_dd, psi_dd, u_1, x_d cos psi, x_d sin psi].
Planar: X = [x, theta, x_dot, theta_dot], u = [theta_ddot] (psi_dot = 0).

For the region-of-attraction Taylor polynomial (eq. 38) call
``WipModel(params, planar).f_components(list_of_sympy_symbols_X, list_of_sympy_symbols_u,
ns=sympy)``: it returns the list of sympy expressions of f.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from wip_planner.params import WipParameters

FloatArray = NDArray[np.float64]

STATE_NAMES_3D = ("x", "psi", "theta", "x_dot", "psi_dot", "theta_dot", "x0", "y0")
CONTROL_NAMES_3D = ("theta_ddot", "tau0")
STATE_NAMES_PLANAR = ("x", "theta", "x_dot", "theta_dot")
CONTROL_NAMES_PLANAR = ("theta_ddot",)


class WipModel:
    """Continuous-time simplified model; values and derivatives in separate methods.

    Args:
        params: physical parameters.
        planar: planar model (X = [x, theta, x_dot, theta_dot], u = [theta_ddot]) if True.
    """

    def __init__(self, params: WipParameters, planar: bool = False) -> None:
        self.params = params
        self.planar = planar
        self.nx = 4 if planar else 8
        self.nu = 1 if planar else 2
        self.state_names = STATE_NAMES_PLANAR if planar else STATE_NAMES_3D
        self.control_names = CONTROL_NAMES_PLANAR if planar else CONTROL_NAMES_3D
        p = params
        R = p.wheel_radius_m
        self._R = R
        self._a = p.body_mass_kg * p.com_distance_m
        self._j_theta = p.body_mass_kg * p.com_distance_m**2 + p.body_inertia_pitch_kgm2
        self._m_x = p.body_mass_kg + 2.0 * p.wheel_mass_kg + 2.0 * p.wheel_inertia_axial_kgm2 / R**2
        self._i_w = (
            p.wheel_mass_kg * p.axle_track_m**2 / 2.0
            + p.wheel_inertia_axial_kgm2 * p.axle_track_m**2 / (2.0 * R**2)
            + 2.0 * p.wheel_inertia_diametral_kgm2
        )
        self._i0 = p.body_inertia_yaw_kgm2 + self._i_w
        self._a1 = (
            p.body_mass_kg * p.com_distance_m**2
            + p.body_inertia_roll_kgm2
            - p.body_inertia_yaw_kgm2
        )
        self._ixz = p.body_inertia_xz_kgm2
        self._g = p.gravity_mps2
        self._ix = (0, None, 1, 2, None, 3) if planar else (0, 1, 2, 3, 4, 5)

    # ------------------------------------------------------------------ index helpers
    def index(self, name: str) -> int:
        """Index of a state component by name (``'theta'`` -> 2 in 3-D, 1 planar)."""
        return self.state_names.index(name)

    # ------------------------------------------------------------------ values
    def f_components(
        self,
        X: Sequence[Any] | NDArray[Any],
        u: Sequence[Any] | NDArray[Any],
        ns: ModuleType = math,
    ) -> list[Any]:
        """f(X, u) component by component, on any number type (float, numpy array, sympy).

        Args:
            X: state components in model order (floats, arrays broadcasting together, symbols).
            u: control components.
            ns: namespace providing ``sin`` and ``cos`` (``math``, ``numpy`` or ``sympy``).

        Returns:
            list of the nx components of X_dot.
        """
        R, a, jt, mx, g = self._R, self._a, self._j_theta, self._m_x, self._g
        if self.planar:
            _, th, xd, thd = X
            u1 = u[0]
            s, c = ns.sin(th), ns.cos(th)
            xdd = (R * a * s * thd * thd + g * a * s - (R * a * c + jt) * u1) / (R * mx + a * c)
            return [xd, thd, xdd, u1]
        _, psi, th, xd, psid, thd, _, _ = X
        u1, tau0 = u
        s, c = ns.sin(th), ns.cos(th)
        s2, c2 = 2 * s * c, c * c - s * s
        i_psi = self._i0 + self._a1 * s * s - self._ixz * s2
        di_psi = self._a1 * s2 - 2 * self._ixz * c2
        xdd = (
            R * a * s * (thd * thd + psid * psid)
            + 0.5 * di_psi * psid * psid
            + g * a * s
            - (R * a * c + jt) * u1
        ) / (R * mx + a * c)
        psidd = (tau0 - di_psi * thd * psid - a * s * xd * psid) / i_psi
        return [xd, psid, thd, xdd, psidd, u1, xd * ns.cos(psi), xd * ns.sin(psi)]

    def f(self, X: ArrayLike, u: ArrayLike) -> FloatArray:
        """X_dot = f(X, u), batched over leading dimensions: X (..., nx), u (..., nu)."""
        X = np.asarray(X, dtype=float)
        u = np.asarray(u, dtype=float)
        out = self.f_components(np.moveaxis(X, -1, 0), np.moveaxis(u, -1, 0), ns=np)
        shape = np.broadcast_shapes(X.shape[:-1], u.shape[:-1])
        return np.stack([np.broadcast_to(o, shape) for o in out], axis=-1)

    # ------------------------------------------------------------------ derivatives
    def derivatives(self, X: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Analytic Jacobians (eq. 31) batched over knots.

        Args:
            X: states, shape (..., nx).
            u: controls, shape (..., nu).

        Returns:
            ``(f_X, f_u)`` of shapes (..., nx, nx) and (..., nx, nu).
        """
        X = np.asarray(X, dtype=float)
        u = np.asarray(u, dtype=float)
        shape = np.broadcast_shapes(X.shape[:-1], u.shape[:-1])
        X = np.broadcast_to(X, (*shape, self.nx))
        u = np.broadcast_to(u, (*shape, self.nu))
        R, a, jt, mx, g = self._R, self._a, self._j_theta, self._m_x, self._g
        fx = np.zeros((*shape, self.nx, self.nx))
        fu = np.zeros((*shape, self.nx, self.nu))
        if self.planar:
            th, thd, u1 = X[..., 1], X[..., 3], u[..., 0]
            s, c = np.sin(th), np.cos(th)
            den = R * mx + a * c
            num = R * a * s * thd * thd + g * a * s - (R * a * c + jt) * u1
            xdd = num / den
            dnum_dth = R * a * c * thd * thd + g * a * c + R * a * s * u1
            fx[..., 0, 2] = 1.0
            fx[..., 1, 3] = 1.0
            fx[..., 2, 1] = (dnum_dth + xdd * a * s) / den
            fx[..., 2, 3] = 2.0 * R * a * s * thd / den
            fu[..., 2, 0] = -(R * a * c + jt) / den
            fu[..., 3, 0] = 1.0
            return fx, fu
        psi, th, xd, psid, thd = X[..., 1], X[..., 2], X[..., 3], X[..., 4], X[..., 5]
        u1, tau0 = u[..., 0], u[..., 1]
        s, c = np.sin(th), np.cos(th)
        s2, c2 = 2 * s * c, c * c - s * s
        i_psi = self._i0 + self._a1 * s * s - self._ixz * s2
        di_psi = self._a1 * s2 - 2 * self._ixz * c2
        ddi_psi = 2 * self._a1 * c2 + 4 * self._ixz * s2
        den = R * mx + a * c
        w2 = thd * thd + psid * psid
        num = R * a * s * w2 + 0.5 * di_psi * psid * psid + g * a * s - (R * a * c + jt) * u1
        xdd = num / den
        dnum_dth = R * a * c * w2 + 0.5 * ddi_psi * psid * psid + g * a * c + R * a * s * u1
        npsi = tau0 - di_psi * thd * psid - a * s * xd * psid
        psidd = npsi / i_psi
        # kinematic rows
        fx[..., 0, 3] = 1.0
        fx[..., 1, 4] = 1.0
        fx[..., 2, 5] = 1.0
        # x_dd row (index 3)
        fx[..., 3, 2] = (dnum_dth + xdd * a * s) / den
        fx[..., 3, 4] = (2.0 * R * a * s * psid + di_psi * psid) / den
        fx[..., 3, 5] = 2.0 * R * a * s * thd / den
        fu[..., 3, 0] = -(R * a * c + jt) / den
        # psi_dd row (index 4)
        fx[..., 4, 2] = (-ddi_psi * thd * psid - a * c * xd * psid - psidd * di_psi) / i_psi
        fx[..., 4, 3] = -a * s * psid / i_psi
        fx[..., 4, 4] = (-di_psi * thd - a * s * xd) / i_psi
        fx[..., 4, 5] = -di_psi * psid / i_psi
        fu[..., 4, 1] = 1.0 / i_psi
        # theta_dd row (index 5)
        fu[..., 5, 0] = 1.0
        # x0, y0 rows
        cp, sp = np.cos(psi), np.sin(psi)
        fx[..., 6, 1] = -xd * sp
        fx[..., 6, 3] = cp
        fx[..., 7, 1] = xd * cp
        fx[..., 7, 3] = sp
        return fx, fu

    # ------------------------------------------------------------------ wheel level
    def _split(self, X: FloatArray) -> tuple[Any, Any, Any, Any]:
        """(theta, x_dot, psi_dot, theta_dot) of a state (psi_dot = 0 planar)."""
        if self.planar:
            return X[..., 1], X[..., 2], np.zeros_like(X[..., 1]), X[..., 3]
        return X[..., 2], X[..., 3], X[..., 4], X[..., 5]

    def wheel_torques(self, X: ArrayLike, u: ArrayLike) -> FloatArray:
        """Inverse dynamics: wheel torques [tau_L, tau_R] [N m] that realise u (eqs. 3-4).

        tau_L + tau_R = R (M_x x_dd + a c u_1 - a s (th_d^2 + psi_d^2)) with x_dd = f's x_dd;
        tau_R - tau_L = 2 R tau_0 / L.  Batched over leading dimensions.
        """
        X = np.asarray(X, dtype=float)
        u = np.asarray(u, dtype=float)
        th, _, psid, thd = self._split(X)
        xdd = self.f(X, u)[..., 2 if self.planar else 3]
        s, c = np.sin(th), np.cos(th)
        u1 = u[..., 0]
        tau_sum = self._R * (self._m_x * xdd + self._a * c * u1 - self._a * s * (thd**2 + psid**2))
        tau0 = np.zeros_like(tau_sum) if self.planar else u[..., 1]
        tau_diff = 2.0 * self._R * tau0 / self.params.axle_track_m
        return np.stack([0.5 * (tau_sum - tau_diff), 0.5 * (tau_sum + tau_diff)], axis=-1)

    def f_wheel_torques(self, X: ArrayLike, tau_lr: ArrayLike) -> FloatArray:
        """Forward dynamics with wheel torques [tau_L, tau_R] as inputs (eq. 3 solved).

        Solves the x and theta rows for (x_dd, th_dd); psi_dd from the psi row.
        """
        X = np.asarray(X, dtype=float)
        tau = np.asarray(tau_lr, dtype=float)
        th, _, psid, thd = self._split(X)
        s, c = np.sin(th), np.cos(th)
        s2, c2 = 2 * s * c, c * c - s * s
        di_psi = self._a1 * s2 - 2 * self._ixz * c2
        tau_sum = tau[..., 0] + tau[..., 1]
        a, jt, mx = self._a, self._j_theta, self._m_x
        r1 = tau_sum / self._R + a * s * (thd**2 + psid**2)
        r2 = -tau_sum + 0.5 * di_psi * psid**2 + self._g * a * s
        det = mx * jt - (a * c) ** 2
        th_dd = (mx * r2 - a * c * r1) / det
        if self.planar:
            return self.f(X, th_dd[..., None])
        tau0 = self.params.axle_track_m / (2.0 * self._R) * (tau[..., 1] - tau[..., 0])
        return self.f(X, np.stack([th_dd, tau0], axis=-1))

    # ------------------------------------------------------------------ COM, eq. 5
    def com_position(self, X: ArrayLike) -> FloatArray:
        """World COM of the lumped body, eq. (5): [x0 + d s cos psi, y0 + d s sin psi, R + d c].

        Planar: x0 = x, y0 = 0, psi = 0.
        """
        X = np.asarray(X, dtype=float)
        d, R = self.params.com_distance_m, self._R
        psi: float | FloatArray
        if self.planar:
            th, x0, y0, psi = X[..., 1], X[..., 0], np.zeros_like(X[..., 0]), 0.0
        else:
            th, x0, y0, psi = X[..., 2], X[..., 6], X[..., 7], X[..., 1]
        return np.stack(
            [
                x0 + d * np.sin(th) * np.cos(psi),
                y0 + d * np.sin(th) * np.sin(psi),
                R + d * np.cos(th) + 0 * x0,
            ],
            axis=-1,
        )
