"""Projection of a WIP tree model onto the paper's coordinates (eqs. 1-4), for any WIP tree.

The tree (see ``config/robots/README.md`` and the dynamics notes) has a root carrying the axle
midpoint in the plane, ``(x0, y0, psi)`` (planar: ``x0`` only), the base pitch ``q1`` about the
axle, wheels revolute *relative to the base* and body joints.  Its velocity ``v`` (any order,
described by :class:`WipLayout`) is tied to the paper's ``nu = [x_dot, psi_dot, q1_dot ...
qn_dot]`` (planar ``[x_dot, q1_dot ... qn_dot]``) by rolling without slip:

    x0_dot = x_dot cos(psi),  y0_dot = x_dot sin(psi),
    phi_w_dot = x_dot / R - (y_w / R) psi_dot - q1_dot      (wheel w at lateral offset y_w),

i.e. ``v = S(psi) nu``.  With ``v_dot = S nu_dot + S_dot nu`` the projected dynamics are

    M = S^T M_full S,   H = S^T (M_full S_dot nu + h_full),   B = S^T B_act      (eqs. 1-2)

where ``B_act`` selects the actuated velocities (wheels, then body joints).  The projected terms
do not depend on ``(x0, y0, psi)`` (the floor is invariant to translations and yaw), so the tree
is always evaluated in frame 0, ``x0 = y0 = psi = 0``: there ``S`` is constant and
``S_dot nu = x_dot psi_dot`` in the y0 row only.  Signs: x forward,
psi counter-clockwise about z (REP-103), the left wheel at ``y_w = +L/2``; so the rows of
``B tau`` are ``[(tau_L + tau_R) / R, (L / 2R)(tau_R - tau_L), -(tau_L + tau_R), tau_2 ...]``,
eq. (2).  With ``tau1 = -(tau_L + tau_R)`` and ``tau0 = (L / 2R)(tau_R - tau_L)`` this is
``[-tau1 / R, tau0, Gamma]``, eq. (3).  (The paper writes ``tau0 = (L/2R)(tau_L - tau_R)``,
which contradicts its own eq. (2) for this sign of psi; we keep eq. (2)/(3) and define tau0 as
the psi-row generalised force.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from wip_msgs_py.state import FloatArray


@dataclass(frozen=True)
class WipLayout:
    """Where the paper's coordinates sit in a tree model's velocity vector ``v``.

    Attributes:
        nv_full: length of ``v``.
        x0_index, y0_index, psi_index: root velocities (``None`` for y0/psi in the planar case).
        pitch_index: base pitch velocity q1_dot.
        wheel_indices: wheel joint velocities (relative to the base), in actuator order.
        wheel_lateral_offsets: each wheel's y in the base frame [m] (left positive).
        body_indices: q2_dot ... qn_dot, in the order of ``nu``.
        wheel_radius: R [m].
    """

    nv_full: int
    x0_index: int
    y0_index: int | None
    psi_index: int | None
    pitch_index: int
    wheel_indices: tuple[int, ...]
    wheel_lateral_offsets: tuple[float, ...]
    body_indices: tuple[int, ...]
    wheel_radius: float

    @property
    def planar(self) -> bool:
        """True when there is no spin coordinate psi."""
        return self.psi_index is None

    @property
    def n_base(self) -> int:
        """Number of wheel-level coordinates in ``nu`` before q1 (2 in 3-D, 1 planar)."""
        return 1 if self.planar else 2

    @property
    def n(self) -> int:
        """Number of joint coordinates q1 ... qn."""
        return 1 + len(self.body_indices)

    @property
    def nv(self) -> int:
        """Length of ``nu``."""
        return self.n_base + self.n


class WheelElimination(NamedTuple):
    """Eq. (4): ``Mq q_ddot + kappa_h = Gamma``; ``[x_ddot, psi_ddot] = map q_ddot + offset``."""

    Mq: FloatArray
    kappa_h: FloatArray
    wheel_acc_map: FloatArray
    wheel_acc_offset: FloatArray


@dataclass
class Projection:
    """``S``, ``S_dot nu`` and the projected eq. (1)-(4) terms for one :class:`WipLayout`.

    Everything is evaluated in frame 0 (``x0 = y0 = psi = 0``, see the module docstring).
    """

    layout: WipLayout
    S: FloatArray = field(init=False)
    B: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        lay = self.layout
        R = lay.wheel_radius
        S = np.zeros((lay.nv_full, lay.nv))
        iq1 = lay.n_base
        S[lay.x0_index, 0] = 1.0  # x0_dot = x_dot cos(0)
        S[lay.pitch_index, iq1] = 1.0
        for index, y in zip(lay.wheel_indices, lay.wheel_lateral_offsets, strict=True):
            S[index, 0] = 1.0 / R
            if not lay.planar:
                S[index, 1] = -y / R
            S[index, iq1] = -1.0
        for k, index in enumerate(lay.body_indices):
            S[index, iq1 + 1 + k] = 1.0
        if not lay.planar:
            S[lay.psi_index, 1] = 1.0
        self.S = S
        actuated = (*lay.wheel_indices, *lay.body_indices)
        self.B = S[actuated, :].T.copy()  # S^T B_act: B_act selects rows of S
        self._S_ext = np.zeros((lay.nv_full, lay.nv + 1))
        self._S_ext[:, :-1] = S
        self._St = np.ascontiguousarray(S.T)
        self._n_base, self._planar = lay.n_base, lay.planar

    def s_dot_nu(self, nu: FloatArray, out: FloatArray) -> FloatArray:
        """``S_dot nu`` into ``out`` [m/s^2]: ``x_dot psi_dot`` in the y0 row (psi = 0)."""
        out[:] = 0.0
        if not self._planar:
            out[self.layout.y0_index] = nu[0] * nu[1]
        return out

    def project(self, M_full: FloatArray, h_full: FloatArray, s_dot_nu: FloatArray) -> FloatArray:
        """Eq. (1) as one ``nv x (nv + 1)`` block ``[M | H]``.

        ``M = S^T M_full S`` and ``H = S^T (M_full S_dot nu + h_full)``; :meth:`eliminate_wheels`
        works on this block.
        """
        self._S_ext[:, -1] = s_dot_nu
        X = M_full @ self._S_ext
        X[:, -1] += h_full
        return self._St @ X

    def eliminate_wheels(self, block: FloatArray, tau0: float) -> WheelElimination:
        """Eliminate the wheel-level accelerations from eq. (3), giving eq. (4).

        ``block = [M | H]`` as returned by :meth:`project`.  Rows of eq. (3): x row
        ``= -tau1 / R``, psi row ``= tau0`` (3-D only), q rows ``= Gamma``.  Adding ``R`` times
        the x row to the q1 row removes tau1: ``A a_b + C q_ddot + h = 0`` with
        ``a_b = [x_ddot, psi_ddot]``, the second row being the psi row minus tau0.  So
        ``a_b = map q_ddot + offset`` (``map = -A^-1 C``, ``offset = -A^-1 h``), which substituted
        into the q rows gives ``Mq q_ddot + kappa_h = Gamma`` (``kappa_h`` includes tau0).
        """
        nb, R = self._n_base, self.layout.wheel_radius
        if nb == 1:
            row = R * block[0] + block[1]  # [A | C | h]: x row * R + q1 row
            solved = row[None, 1:] / -row[0]
        else:
            # rows [A | C | h] = combine @ block[:3] with combine = [[R, 0, 1], [0, 1, 0]] (x row
            # * R + q1 row; psi row); A in floats, solved = -A^-1 combine @ block[:3, 2:]
            (m00, m01), (m10, m11), (m20, m21) = block[:3, :2].tolist()
            a, b, c, d = R * m00 + m20, R * m01 + m21, m10, m11
            inv = 1.0 / (a * d - b * c)
            W = ((-d * inv * R, b * inv, -d * inv), (c * inv * R, -a * inv, c * inv))
            solved = np.array(W) @ block[:3, 2:]
            if tau0 != 0.0:  # the psi row minus tau0: + A^-1 [0, tau0]
                solved[0, -1] -= b * inv * tau0
                solved[1, -1] += a * inv * tau0
        reduced = block[nb:, nb:] + block[nb:, :nb] @ solved  # [Mq | kappa_h]
        return WheelElimination(
            Mq=reduced[:, :-1],
            kappa_h=reduced[:, -1],
            wheel_acc_map=solved[:, :-1],
            wheel_acc_offset=solved[:, -1],
        )
