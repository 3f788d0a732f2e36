"""Typed values shared by the cores, in the paper's coordinates (no ROS here).

Full model (eq. 1): generalised velocity ``nu = [x_dot, psi_dot, q1_dot ... qn_dot]`` for the
3-D robot and ``nu = [x_dot, q1_dot ... qn_dot]`` for the planar one; ``q1`` is the base pitch
from vertical, ``q2 ... qn`` the body joints.  ``x`` is the distance travelled along the heading,
``(x0, y0)`` the world (``odom``) position of the axle midpoint, ``psi`` the heading (yaw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FullState:
    """State of the full robot in the paper's coordinates.

    Attributes:
        x: heading distance travelled [m].
        psi: heading (yaw) of the axle in ``odom`` [rad]; 0 for the planar robot.
        x0, y0: axle midpoint position in ``odom`` [m].
        q: ``[q1 ... qn]``, base pitch from vertical then body joints [rad].
        nu: ``[x_dot, psi_dot, q_dot]`` (3-D) or ``[x_dot, q_dot]`` (planar) [m/s, rad/s].
        planar: True for the planar 7-DoF robot (no ``psi``).
    """

    x: float
    psi: float
    x0: float
    y0: float
    q: FloatArray
    nu: FloatArray
    planar: bool = False

    @property
    def n_base(self) -> int:
        """Number of wheel-level velocities before ``q_dot`` in ``nu`` (2 in 3-D, 1 planar)."""
        return 1 if self.planar else 2

    @property
    def q_dot(self) -> FloatArray:
        """``[q1_dot ... qn_dot]`` [rad/s]."""
        return self.nu[self.n_base :]

    @property
    def x_dot(self) -> float:
        """Heading speed [m/s]."""
        return float(self.nu[0])

    @property
    def psi_dot(self) -> float:
        """Spin rate [rad/s]; 0 for the planar robot."""
        return 0.0 if self.planar else float(self.nu[1])

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=float)
        nu = np.asarray(self.nu, dtype=float)
        if q.ndim != 1 or nu.ndim != 1 or nu.shape[0] != q.shape[0] + self.n_base:
            raise ValueError(
                f"FullState: len(nu) must be len(q) + {self.n_base}, got {nu.shape} and {q.shape}"
            )
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "nu", nu)
